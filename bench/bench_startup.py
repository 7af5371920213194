#!/usr/bin/env python3
"""Whole-process time of one-shot commands (one command, a few minutes): ``python bench/bench_startup.py``

Measured in ONE run, each command ``--repeat`` times (median; CPU = user + sys of the child, the
figure that counts on a shared machine; wall beside it):

* ``vbi-ros detect bags/sample_drive --references bags/references`` (the README's offline example),
* ``vbi-ros simulate -o BAG`` of the paper's 90 m crossing (``vbi_ros/config/paper.yaml``),

each beside the baseline of the same run: the same command on the code of ``--baseline-rev``
(default 7772ef1, main before the issue-12 performance work; ``git archive`` into a temporary
directory, run from there with the same venv), interleaved so both see the same machine load.
Also printed: the import CPU of ``vbi_ros.cli`` + the detector core, scipy.signal and numba (each
in a fresh interpreter) and the CPU split of one detect (imports / reference preparation /
detection; this code with the CLI's :func:`vbi_ros._scipy_startup.skip_docstring_notes`).
Targets (issue 12): each command <= 1.0 s.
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


def _import_s(module: str, quick: bool = False) -> float:
    """CPU s (user + sys) of a fresh interpreter importing ``module`` (``quick``: after the CLI's
    skip_docstring_notes), minus that of an interpreter importing nothing."""
    pre = "from vbi_ros._scipy_startup import skip_docstring_notes; skip_docstring_notes(); " if quick else ""
    return statistics.median(_run(f"{pre}import {module}", REPO)[1] - _run("pass", REPO)[1] for _ in range(3))


def _baseline_tree(rev: str) -> Path:
    out = Path(tempfile.mkdtemp(prefix=f"vbi_bench_startup_{rev}_"))
    arch = subprocess.run(["git", "-C", str(REPO), "archive", rev], capture_output=True, check=False)
    if arch.returncode != 0:
        raise SystemExit(f"bench_startup: git archive {rev} failed: {arch.stderr.decode()[-500:]}")
    subprocess.run(["tar", "-x", "-C", str(out)], input=arch.stdout, check=True)
    return out


SPLIT = """
import sys, time
t0 = time.process_time()
try:                     # as the CLI does (this code; the baseline tree has no such module)
    from vbi_ros._scipy_startup import skip_docstring_notes
    skip_docstring_notes()
except ImportError:
    pass
from pathlib import Path
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import detect_bag
from vbi_ros.detector.reference import load_library
t1 = time.process_time()
refs = load_library([Path('bags/references')])
det = Detector(refs)
det.prepare()
t2 = time.process_time()
events = detect_bag(Path('bags/sample_drive'), refs, detector=det)
t3 = time.process_time()
print(f'{t1 - t0:.2f} {t2 - t1:.2f} {t3 - t2:.2f} {len(events)}')
"""


def _split(cwd: Path) -> list[float]:
    res = subprocess.run([sys.executable, "-c", SPLIT], cwd=cwd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"bench_startup: split failed\n{res.stderr[-2000:]}")
    return [float(x) for x in res.stdout.split()]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per command (median is printed)")
    ap.add_argument("--baseline-rev", default="7772ef1", help="git revision measured beside this code")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vbi_bench_startup_"))
    base = _baseline_tree(args.baseline_rev)
    cmds = {
        "detect sample_drive": "from vbi_ros.cli import main; import sys; sys.stdout = open(__import__('os').devnull, 'w'); "
                               "raise SystemExit(main(['detect', 'bags/sample_drive', '--references', 'bags/references']))",
        "simulate paper 90 m": "from vbi_ros.cli import main; import sys, uuid; "
                               f"raise SystemExit(main(['simulate', '-o', '{tmp}/' + uuid.uuid4().hex]))",
    }
    print(f"bench_startup: this code vs {args.baseline_rev} (median of {args.repeat}, interleaved)")
    print(f"{'command':<22} {'CPU s':>8} {'wall s':>8}   {'baseline CPU s':>15} {'wall s':>8}   [target <= 1.0 s]")
    for name, code in cmds.items():
        now, old = [], []
        for _ in range(args.repeat):      # interleaved: both see the same machine load
            now.append(_run(code, REPO))
            old.append(_run(code, base))
        m = lambda xs, i: statistics.median(x[i] for x in xs)  # noqa: E731
        print(f"{name:<22} {m(now, 1):>8.2f} {m(now, 0):>8.2f}   {m(old, 1):>15.2f} {m(old, 0):>8.2f}")
    for label, cwd in (("this code", REPO), (args.baseline_rev, base)):
        imp, prep, det, n = _split(cwd)
        print(f"detect CPU split, {label:<10}: imports {imp:.2f} s, references + prepare {prep:.2f} s, "
              f"detection {det:.2f} s ({n:.0f} events)")
    print(f"import CPU (fresh interpreter minus an empty one, median of 3): vbi_ros.cli + vbi_ros.detector.core "
          f"{_import_s('vbi_ros.cli, vbi_ros.detector.core', quick=True):.2f} s as the CLI imports them "
          f"({_import_s('vbi_ros.cli, vbi_ros.detector.core'):.2f} s with SciPy's docstring notes); "
          f"scipy.signal {_import_s('scipy.signal', quick=True):.2f} s ({_import_s('scipy.signal'):.2f} s); "
          f"numba {_import_s('numba'):.2f} s (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
