#!/usr/bin/env python3
"""Run every benchmark in sequence (one command): ``python bench/run_all.py [NAME ...]``.

Each benchmark prints its figures next to the baseline it is compared with, measured in the same
run. NAME is a script stem without ``bench_`` (simulator, road, bag_decode, detect, ros, fleet,
real_world); default all but real_world (which takes ~15 min; run it by name). The machine has
about one effective core: run benchmarks on an otherwise idle machine.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT = ["simulator", "road", "bag_decode", "detect", "ros", "fleet"]


def main(argv: list[str]) -> int:
    names = argv or DEFAULT
    failed = []
    for name in names:
        script = HERE / f"bench_{name}.py"
        if not script.is_file():
            print(f"unknown benchmark {name!r}; have: {', '.join(p.stem[6:] for p in sorted(HERE.glob('bench_*.py')))}")
            return 2
        print(f"\n=== {script.name} ===", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, str(script)])
        print(f"=== {script.name}: exit {rc}, {time.perf_counter() - t0:.1f} s ===", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
