#!/usr/bin/env python3
"""Whole-process time of one-shot commands (one command, about a minute): ``python bench/bench_startup.py``

Measured in ONE run, each command ``--repeat`` times (median; wall and CPU = user + sys of the child):

* ``vbi-ros detect bags/sample_drive --references bags/references`` (the README's offline example),
* ``vbi-ros simulate -o BAG`` of the paper's 90 m crossing (``vbi_ros/config/paper.yaml``),

each beside the baseline of the same run: the same command with the imports the code made at
start-up before the lazy imports (numba and scipy.signal loaded up front, as
``vbi_ros.dsp.sync``/``odometry`` and ``vbi_ros.dsp.indicators`` did), so the difference is what
start-up no longer pays. Also printed: the import time of ``vbi_ros.cli`` + the detector core
(``python -X importtime``). Targets (issue 12): each command <= 1.0 s wall on a quiet machine.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EAGER = "import numba, scipy.signal; "     # what start-up imported before


def _run(code: str, cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s) of ``python -c code`` as a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"benchmark command failed: {code}\n{res.stderr[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _import_s(module: str) -> float:
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], capture_output=True,
                         text=True, cwd=REPO, check=False)
    total = 0
    for line in res.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and not parts[2].startswith("  ") and parts[1].strip().isdigit():
            total += int(parts[1])
    return total / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per command (median is printed)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vbi_bench_startup_"))
    cmds = {
        "detect sample_drive": "from vbi_ros.cli import main; import sys; sys.stdout = open(__import__('os').devnull, 'w'); "
                               "raise SystemExit(main(['detect', 'bags/sample_drive', '--references', 'bags/references']))",
        "simulate paper 90 m": "from vbi_ros.cli import main; import sys, uuid; "
                               f"raise SystemExit(main(['simulate', '-o', '{tmp}/' + uuid.uuid4().hex]))",
    }
    print(f"{'command':<22} {'wall s (median)':>16} {'CPU s':>8}   {'baseline wall s':>16} {'CPU s':>8}")
    for name, code in cmds.items():
        now, base = [], []
        for _ in range(args.repeat):      # interleaved: both see the same machine load
            now.append(_run(code, REPO))
            base.append(_run(EAGER + code, REPO))
        m = lambda xs, i: statistics.median(x[i] for x in xs)  # noqa: E731
        print(f"{name:<22} {m(now, 0):>16.2f} {m(now, 1):>8.2f}   {m(base, 0):>16.2f} {m(base, 1):>8.2f}")
    print(f"import vbi_ros.cli + vbi_ros.detector.core: {_import_s('vbi_ros.cli, vbi_ros.detector.core'):.2f} s; "
          f"numba + scipy.signal alone: {_import_s('numba, scipy.signal'):.2f} s "
          f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
