"""Offline ``detect`` throughput (issue 3 benchmark): IMU messages per second, end to end.

Writes (or reuses) the bag of a synthetic 10-minute drive (600 s x 1 kHz x 2 IMU topics plus
odometry and GPS; ``bench_bag_decode.synthetic_drive``), builds a reference for a stretch of it,
then times in the same run:

  (a) baseline: rosbags' AnyReader + ``deserialize_cdr`` per IMU message (the first
      ``--baseline-messages``, extrapolated), i.e. just getting the data out, the naive way;
  (b) ``vbi_ros.bag.reader.iter_batches`` alone (decode);
  (c0) the detector core on pre-decoded batches re-cut the previous way (2.5 s slices, IMU
       first: ~4 x 240 feed calls), for comparison in the same run;
  (c) the detector core alone on pre-decoded batches as ``detect_batches`` feeds them now
      (``FEED_SLICE_S`` slices, GPS and odometry first), including alignment;
  (d) ``detect_bag`` end to end (what ``vbi-ros detect`` does per bag).

One untimed warm-up run first (numba kernels loaded from the cache or compiled, alignment
imports). Target (issue 3): (d) >= 1 M IMU msg/s.

    python bench/bench_detect.py [--duration-s 600] [--repeat 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_bag_decode import baseline_rate, synthetic_drive  # noqa: E402

from vbi_ros.bag.writer import write_drive_bag  # noqa: E402
from vbi_ros.detector.core import Detector  # noqa: E402
from vbi_ros.detector.offline import (DETECTOR_TOPICS, FEED_ORDER, FEED_SLICE_S,  # noqa: E402
                                      detect_bag, detect_batches, gridded_batches,
                                      interleave_batches, iter_bag)
from vbi_ros.detector.reference import make_reference  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--baseline-messages", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=3, help="best of N for (b)-(d)")
    args = ap.parse_args(argv)
    path = args.out or Path(f"/tmp/vbi_ros_bench_detect_{int(args.duration_s)}s")
    if not path.exists():
        write_drive_bag(synthetic_drive(args.duration_s), path)
    raw = list(iter_bag(path))
    batches = list(interleave_batches(raw, DETECTOR_TOPICS, 2.5))
    now = list(interleave_batches(raw, FEED_ORDER, FEED_SLICE_S))
    n_imu = sum(len(b.stamp_ns) for b in batches if b.kind == "imu")
    gp = gridded_batches(batches)
    mid = 0.5 * (gp.grid.x0_m + gp.grid.x_end_m)
    ref = make_reference(gp.grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id="BENCH",
                         entry_m=mid, exit_m=mid + 30.0, ends_source="surveyed")

    base, n_base = baseline_rate(path, args.baseline_messages)

    def best(fn):
        """Best wall and best CPU (process) time of N runs: on a shared machine the CPU time is
        the figure that does not depend on the other load."""
        walls, cpus = [], []
        for _ in range(max(1, args.repeat)):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        return min(walls), min(cpus)

    detect_batches(now, [ref], detector=Detector([ref]), interleave=False)   # warm-up
    t_dec = best(lambda: sum(len(b.stamp_ns) for b in iter_bag(path)))
    t_core0 = best(lambda: detect_batches(batches, [ref], detector=Detector([ref]), interleave=False))
    t_core = best(lambda: detect_batches(now, [ref], detector=Detector([ref]), interleave=False))
    t_e2e = best(lambda: detect_bag(path, [ref], detector=Detector([ref])))
    def line(label, t):
        wall, cpu = t
        return (f"{label:<46}: {n_imu / wall:12,.0f} IMU msg/s wall ({wall:.2f} s), "
                f"{n_imu / cpu:12,.0f} per CPU s ({cpu:.2f} s)")

    print(f"bag: {path} ({n_imu} IMU messages, {args.duration_s:.0f} s of driving)")
    print(f"{'(a) baseline rosbags per-message deserialise':<46}: {base:12,.0f} IMU msg/s  (first {n_base})")
    print(line("(b) iter_batches decode only", t_dec))
    print(line(f"(c0) core, previous feeding (2.5 s, {len(batches)} calls)", t_core0))
    print(line(f"(c) core, detect_batches feeding ({len(now)} calls)", t_core))
    print(line("(d) detect_bag end to end", t_e2e))
    print(f"(d) = {n_imu / t_e2e[0] / base:.0f}x the baseline; 1 h of driving in {3600 / args.duration_s * t_e2e[0]:.1f} s wall, "
          f"{3600 / args.duration_s * t_e2e[1]:.1f} CPU s; target >= 1,000,000 IMU msg/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
