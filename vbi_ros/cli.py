"""``vbi-ros`` command line: one sub-command per module in :mod:`vbi_ros.commands`.

Sub-command modules are imported only when used, so ``vbi-ros simulate`` never imports ROS.
Each module defines ``add_arguments(parser)`` and ``run(args) -> int``. Errors in user input
raise :class:`vbi_ros.errors.UserError` and exit with code 2 and one clear line; a closed
stdout pipe (``| head -1``) ends the command quietly with 141.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from vbi_ros._blas_startup import single_thread_blas
from vbi_ros._numba_startup import lean_numba
from vbi_ros._scipy_startup import skip_docstring_notes
from vbi_ros.errors import UserError
from vbi_ros.extras import extra_for, missing_extra_line

COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("vbi_ros.commands.simulate", "simulate a drive over the VBI model and write a rosbag2 MCAP"),
    "reference": ("vbi_ros.commands.reference", "build or inspect bridge reference signatures"),
    "detect": ("vbi_ros.commands.detect", "detect bridge entry/exit events in bags (JSON lines)"),
    "discover": ("vbi_ros.commands.discover", "find candidate bridges in bags without a reference"),
    "sweep": ("vbi_ros.commands.sweep", "the paper's speed x noise experiment and accuracy suites"),
    "plot": ("vbi_ros.commands.plot", "draw the paper's per-pass figures for a bag"),
    "demo": ("vbi_ros.commands.demo", "live demo: sim_node + detector over ROS 2 on an isolated domain"),
    "record": ("vbi_ros.commands.record", "record topics (any type; contract topics by default) from a live ROS 2 graph to MCAP"),
    "fleet": ("vbi_ros.commands.fleet", "run the detector over many bags on Dask"),
    "report": ("vbi_ros.commands.report", "per-bridge report (HTML/PNG) from a fleet output directory"),
    "vehicle": ("vbi_ros.commands.vehicle", "identify the vehicle from ordinary driving; check a vehicle file"),
    "mqtt-bridge": ("vbi_ros.commands.mqtt_bridge", "forward bridge events to an MQTT broker (QoS 1, disk-backed)"),
}


def _build_parser(selected: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vbi-ros", description="vbi-ros: bridge entry/exit detection from two "
                                     "axle accelerometers (simulate, detect, live ROS 2 nodes, fleet tools)")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        if name == selected:
            importlib.import_module(module_name).add_arguments(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    single_thread_blas()        # OpenBLAS without its spinning thread pool: ~0.1-0.2 s of a command
    skip_docstring_notes()      # SciPy's import-time docstring rewrite: ~0.3 s of every start
    lean_numba()                # numba without its cffi/BLAS probes: ~0.25 s of simulate
    argv = list(sys.argv[1:] if argv is None else argv)
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = _build_parser(selected if selected in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.version:
        from vbi_ros import __version__
        print(__version__)
        return 0
    if not args.command:
        parser.print_help()
        return 2
    try:
        module = importlib.import_module(COMMANDS[args.command][0])
        return int(module.run(args) or 0)
    except UserError as exc:
        print(f"vbi-ros {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:      # an optional extra not installed: one line, exit 2
        extra = extra_for(exc)
        if extra is None:
            raise
        print(missing_extra_line(f"vbi-ros {args.command}", extra, exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. ``vbi-ros detect ... | head -1``: the reader left, quietly
        _silence_stdout()
        return 141  # 128 + SIGPIPE, as other tools that lose their reader


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush raises nothing."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
