"""Bag write and decode throughput (issue 3 benchmark): IMU messages per second.

Times writing (rosbags' per-message ``Writer.write`` loop vs the bulk chunk writer, same
bytes), writes (or reuses) the bag of a synthetic 10-minute drive (600 s x 1 kHz x 2 IMU topics
plus odometry, truth and GPS), then times decoding, in the same run:

  (a) baseline: rosbags' AnyReader + ``deserialize_cdr`` per message (timed on the first
      ``--baseline-messages`` IMU messages and extrapolated, since the full loop takes minutes);
  (b) ``vbi_ros.bag.reader.iter_batches`` over the whole bag (all contract topics decoded).

    python bench/bench_bag_decode.py [--duration-s 600] [--compression zstd|none] [--out DIR]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_ros.bag.reader import bag_info, iter_batches  # noqa: E402
from vbi_ros.bag.typestore import get_typestore  # noqa: E402
from vbi_ros.bag.writer import (CONTRACT_TOPICS, FRONT_IMU_TOPIC, REAR_IMU_TOPIC,  # noqa: E402
                                encode_drive, write_drive_bag, write_encoded_bag)
from vbi_ros.drive import (BridgeSite, Drive, GpsSeries, ImuSeries, OdomSeries,  # noqa: E402
                           SimulationTrace, TruthSeries)
from vbi_ros.geo import chainage_to_latlon  # noqa: E402

IMU_TOPICS = (FRONT_IMU_TOPIC, REAR_IMU_TOPIC)


def synthetic_drive(duration_s: float, fs_hz: float = 1000.0, speed_mps: float = 12.0) -> Drive:
    """A drive with realistic array sizes (the physics does not matter for I/O speed)."""
    rng = np.random.default_rng(1)
    n = int(round(duration_s * fs_hz)) + 1
    t = np.arange(n) / fs_hz
    acc_f = 0.1 * np.sin(2 * np.pi * 1.5 * t) + rng.normal(0, 0.01, n)
    acc_r = 0.1 * np.sin(2 * np.pi * 1.5 * t - 0.3) + rng.normal(0, 0.01, n)
    t_odom = np.arange(0, duration_s + 1e-9, 0.01)
    t_gps = np.arange(0, duration_s + 1e-9, 0.1)
    lat, lon = chainage_to_latlon(speed_mps * t_gps, 36.08, 140.11)
    empty = np.zeros(0)
    trace = SimulationTrace(t, speed_mps * t, speed_mps * t - 3.75, acc_f, acc_r, *([empty] * 5))
    return Drive(
        t0_ns=1_767_225_600_000_000_000, fs_hz=fs_hz,
        imu=ImuSeries(t, acc_f, acc_r, 0.01, 0.01),
        odom=OdomSeries(t_odom, speed_mps * t_odom, np.full(t_odom.size, speed_mps)),
        gps=GpsSeries(t_gps, lat, lon, np.full(t_gps.size, 20.0), 0.3),
        truth=TruthSeries(t_odom, speed_mps * t_odom, np.full(t_odom.size, speed_mps)),
        trace=trace, bridges=[BridgeSite("P30", 1000.0, 1030.0)], wheelbase_m=3.75)


def baseline_rate(path: Path, max_messages: int) -> tuple[float, int]:
    """rosbags AnyReader + deserialize_cdr, one Python message object per IMU message."""
    from rosbags.highlevel import AnyReader

    store = get_typestore()
    n = 0
    acc = 0.0
    t0 = time.perf_counter()
    with AnyReader([path], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic in IMU_TOPICS]
        for conn, _, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            acc += msg.linear_acceleration.z
            n += 1
            if n >= max_messages:
                break
    return n / (time.perf_counter() - t0), n


def fast_rate(path: Path, max_batch: int, verify_crc: bool = True
              ) -> tuple[float, int, int, float]:
    """iter_batches over the whole bag; returns (IMU msg/s, IMU msgs, all msgs, seconds)."""
    n_imu = n_all = 0
    t0 = time.perf_counter()
    for batch in iter_batches(path, max_batch=max_batch, verify_crc=verify_crc):
        n_all += len(batch)
        if batch.kind == "imu":
            n_imu += len(batch)
            float(batch.values["acc_z_mps2"][-1])
    dt = time.perf_counter() - t0
    return n_imu / dt, n_imu, n_all, dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--compression", choices=["zstd", "none"], default="zstd")
    ap.add_argument("--out", type=Path, default=None, help="bag directory (default /tmp/...)")
    ap.add_argument("--rewrite", action="store_true", help="rewrite the bag even if it exists")
    ap.add_argument("--baseline-messages", type=int, default=100_000)
    ap.add_argument("--max-batch", type=int, default=50_000)
    ap.add_argument("--write-baseline-s", type=float, default=60.0,
                    help="drive length for the per-message vs bulk write comparison")
    args = ap.parse_args(argv)
    comp = None if args.compression == "none" else args.compression
    path = args.out or Path(f"/tmp/vbi_ros_bench_bag_{int(args.duration_s)}s_{args.compression}")

    # write baseline: rosbags' per-message Writer.write loop (same bytes), on a shorter drive
    short = synthetic_drive(args.write_baseline_s)
    encoded = {t: (CONTRACT_TOPICS[t], st, rows) for t, (st, rows) in encode_drive(short).items()}
    n_short = sum(len(st) for _, st, _ in encoded.values())
    rates = {}
    for bulk in (False, True):
        tmp = Path(tempfile.mkdtemp(prefix="vbi_bench_w")) / "bag"
        t0 = time.perf_counter()
        write_encoded_bag(tmp, encoded, compression=comp, bulk=bulk)
        rates[bulk] = n_short / (time.perf_counter() - t0)
        shutil.rmtree(tmp.parent)
    print(f"write  : {args.write_baseline_s:.0f} s drive, {n_short} msgs: rosbags Writer.write loop "
          f"{rates[False]:,.0f} msg/s, vbi_ros bulk {rates[True]:,.0f} msg/s "
          f"({rates[True] / rates[False]:.1f}x; both incl. numpy encode)")

    if args.rewrite and path.exists():
        shutil.rmtree(path)
    if not path.exists():
        drive = synthetic_drive(args.duration_s)
        t0 = time.perf_counter()
        write_drive_bag(drive, path, compression=comp)
        dt = time.perf_counter() - t0
        n_msgs = sum(t.count for t in bag_info(path).topics.values())
        n_imu = 2 * drive.imu.t_s.size
        print(f"write  : {args.duration_s:.0f} s bag {n_msgs} msgs ({n_imu} IMU) in {dt:.2f} s = {n_msgs / dt:,.0f} msg/s "
              f"(incl. numpy encode; compression={args.compression})")
    else:
        print(f"write  : reusing {path} (pass --rewrite to time writing)")
    size_mb = sum(f.stat().st_size for f in path.iterdir()) / 1e6
    info = bag_info(path)
    print(f"bag    : {path}  {size_mb:.1f} MB  {info.duration_s:.0f} s  "
          f"{sum(info.topics[t].count for t in IMU_TOPICS)} IMU msgs  chunks={info.compression}")

    base, n_base = baseline_rate(path, args.baseline_messages)
    fast, n_imu, n_all, dt = fast_rate(path, args.max_batch)
    nocrc, _, _, dt2 = fast_rate(path, args.max_batch, verify_crc=False)
    print(f"(a) rosbags AnyReader + deserialize_cdr : {base:12,.0f} IMU msg/s "
          f"(timed on the first {n_base} IMU msgs, extrapolated)")
    print(f"(b) vbi_ros iter_batches (all topics)  : {fast:12,.0f} IMU msg/s "
          f"({n_imu} IMU of {n_all} msgs in {dt:.2f} s; chunk CRCs checked, the default)")
    print(f"(c) the same, verify_crc=False         : {nocrc:12,.0f} IMU msg/s ({dt2:.2f} s)")
    print(f"speed-up {fast / base:.1f}x; target >= 1,000,000 IMU msg/s: "
          f"{'met' if fast >= 1e6 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
