"""Unchunked MCAP read time next to its chunked twin (issue 11, case 1).

Writes (or reuses) a synthetic 10-minute drive as a zstd-chunked rosbag2 bag (vbi_ros writer)
and its twin with every message outside chunks (mcap's ``Writer(use_chunking=False)``, bytes and
log times copied), then reads both with ``iter_batches`` (all contract topics) in the same run.
Target: the unchunked read within 2x the chunked one (before the fix it was quadratic: a 21 s
drive did not finish in 300 s).

    python bench/bench_unchunked.py [--duration-s 600] [--repeat 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))
sys.path.insert(0, str(REPO / "bench"))

from bag_twins import write_unchunked_mcap
from bench_bag_decode import synthetic_drive

from vbi_ros.bag.reader import iter_batches
from vbi_ros.bag.writer import write_drive_bag


def read_s(path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    n = sum(len(b) for b in iter_batches(path))
    return time.perf_counter() - t0, n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=3, help="reads of each bag (best time kept)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    out = args.out or Path(f"/tmp/vbi_ros_bench_unchunked_{int(args.duration_s)}s")
    chunked, loose = out / "chunked", out / "loose.mcap"
    if not chunked.exists():
        out.mkdir(parents=True, exist_ok=True)
        write_drive_bag(synthetic_drive(args.duration_s), chunked, compression="zstd")
    if not loose.exists():
        t0 = time.perf_counter()
        write_unchunked_mcap(chunked, loose)
        print(f"twin   : {loose} written by mcap Writer(use_chunking=False) in "
              f"{time.perf_counter() - t0:.1f} s")
    size = {p: sum(f.stat().st_size for f in ([p] if p.is_file() else p.iterdir())) / 1e6
            for p in (chunked, loose)}
    best = {}
    for p in (chunked, loose):
        runs = [read_s(p) for _ in range(args.repeat)]
        best[p] = min(r[0] for r in runs), runs[0][1]
    (tc, nc), (tl, nl) = best[chunked], best[loose]
    print(f"{args.duration_s:.0f} s drive, iter_batches over all topics, best of {args.repeat}:")
    print(f"  chunked (zstd)   : {tc:7.2f} s  {nc:9d} msgs  {size[chunked]:7.1f} MB")
    print(f"  unchunked (mcap) : {tl:7.2f} s  {nl:9d} msgs  {size[loose]:7.1f} MB")
    ratio = tl / tc
    print(f"  ratio unchunked/chunked {ratio:.2f} (target <= 2): {'met' if ratio <= 2 else 'NOT met'}")
    return 0 if nc == nl else 1


if __name__ == "__main__":
    sys.exit(main())
