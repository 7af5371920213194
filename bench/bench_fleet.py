"""Fleet throughput: `vbi-ros fleet` on Dask vs a plain serial loop over the same bags.

    python bench/bench_fleet.py [--bags 20] [--road smooth|A] [--workers 1 2] [--keep DIR]

Simulates a fleet (vbi_ros.fleet.simfleet: 4 vehicles, 10-20 m/s, GPS offsets +-10 m, two
bridges, ~230 m drives), then times, on the same bags:

  serial   for bag in bags: process_bag(bag)                (the per-bag work, no Dask, no ledger)
  fleet-N  run_fleet(..., workers=N) incl. hashing, ledger writes and the merge, cold outputs
  rerun    run_fleet again over a complete output (everything skipped: hash + merge only)

and prints bags/s and IMU messages/s for each, the accuracy of the fleet's result against the
simulation's truth, and a scaling model for N workers fitted to the measured parts:

  T(N) = T_fixed + n * t_client + n * t_task / min(N, C)

(T_fixed: cluster start + merge, t_client: hashing + ledger per bag on the client, t_task: the
per-bag detector work; C: cores available to the workers). This machine has about one
effective core, so only N=1 (and N=2 on that core) are measured; larger N are projections.
"""
from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_ros.fleet.bags import content_hash, discover_bags  # noqa: E402
from vbi_ros.fleet.merge import merge_outputs  # noqa: E402
from vbi_ros.fleet.process import process_bag  # noqa: E402
from vbi_ros.fleet.runner import run_fleet  # noqa: E402
from vbi_ros.fleet.simfleet import FleetSpec, make_fleet, score_fleet  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, default=20)
    ap.add_argument("--road", default="smooth", help="smooth, or an ISO class (A: MEMS sensor sigma 0.01)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--keep", default=None, help="keep the fleet in this directory (reused if present)")
    args = ap.parse_args()
    logging.getLogger("vbi_ros.detector").setLevel(logging.ERROR)
    logging.getLogger("distributed").setLevel(logging.ERROR)

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="vbi-fleet-bench-"))
    spec = FleetSpec(n_bags=args.bags, road=args.road, sigma_mps2=None if args.road == "smooth" else 0.01)
    t0 = time.perf_counter()
    truth = make_fleet(root, spec)
    t_gen = time.perf_counter() - t0
    bags = discover_bags([str(root / "bags")])
    options = {"references": [str(root / "references")]}
    print(f"fleet: {len(bags)} bags ({args.road} road) in {root}; simulated + written in {t_gen:.1f} s; "
          f"cores visible: {os.cpu_count()}, sched_getaffinity: {len(os.sched_getaffinity(0))}")

    # warm-up (imports, reference library cache), not timed
    process_bag(bags[0].path, options)

    rows = []
    t0 = time.perf_counter()
    n_imu = 0
    for b in bags:
        n_imu += process_bag(b.path, options)["n_imu_msgs"]
    t_serial = time.perf_counter() - t0
    rows.append(("serial loop", t_serial, n_imu))

    t0 = time.perf_counter()
    for b in bags:
        content_hash(b)
    t_hash = time.perf_counter() - t0

    fleet_out = {}
    for n in args.workers:
        for procs in ((False, True) if n > 1 else (False,)):
            out = root / f"out-w{n}{'p' if procs else 't'}"
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            s = run_fleet(bags, str(out), options, workers=n, processes=procs, progress_stream=None)
            dt = time.perf_counter() - t0
            label = f"fleet {n} {'process' if procs else 'thread'}{'es' if procs and n > 1 else ('s' if n > 1 else '')}"
            rows.append((label, dt, s.n_imu_msgs))
            fleet_out[(n, procs)] = (out, dt, s)
    out1, t_fleet1, _ = fleet_out[(args.workers[0], False)]
    t0 = time.perf_counter()
    s = run_fleet(bags, str(out1), options, workers=1, progress_stream=None)
    t_rerun = time.perf_counter() - t0
    assert s.n_processed == 0 and s.n_skipped == len(bags)
    t0 = time.perf_counter()
    merge_outputs(out1)
    t_merge = time.perf_counter() - t0

    print(f"\n{'run':<22}{'wall s':>9}{'bags/s':>9}{'IMU msg/s':>12}{'vs serial':>11}")
    for label, dt, n in rows:
        print(f"{label:<22}{dt:>9.2f}{len(bags) / dt:>9.2f}{n / dt:>12,.0f}{t_serial / dt:>10.2f}x")
    print(f"{'rerun (all skipped)':<22}{t_rerun:>9.2f}   hashing {t_hash:.2f} s ({t_hash / len(bags) * 1e3:.0f} ms/bag), "
          f"merge {t_merge:.2f} s")

    # scaling model from the measured parts
    t_task = t_serial / len(bags)
    t_client = t_hash / len(bags) + 0.005  # hashing + ledger write (fsyncs) per bag
    t_fixed = max(t_fleet1 - len(bags) * (t_task + t_client), 0.0)
    print(f"\nscaling model T(N) = {t_fixed:.2f} s + n*{t_client * 1e3:.0f} ms + n*{t_task:.3f} s / min(N, C)"
          f"   (fitted: fixed = fleet-1 wall - n*(t_task + t_client))")
    print(f"{'N workers (C = N cores)':<26}{'T for ' + str(len(bags)) + ' bags':>16}{'bags/s':>9}{'IMU msg/s':>12}  source")
    msgs_per_bag = n_imu / len(bags)
    for n in (1, 2, 4, 8, 16, 64):
        T = t_fixed + len(bags) * t_client + len(bags) * t_task / n
        src = "measured (1 core)" if n == 1 else "projected"
        print(f"{n:<26}{T:>16.2f}{len(bags) / T:>9.2f}{len(bags) * msgs_per_bag / T:>12,.0f}  {src}")
    nb = 10000
    for n in (1, 16, 64):
        T = t_fixed + nb * t_client + nb * t_task / n
        print(f"  {nb} bags on {n} cores: {T / 60:.1f} min (client-side hashing bound: "
              f"{nb * t_client / 60:.1f} min; Amdahl limit {1 + t_task / t_client:.0f}x)")

    score = score_fleet(out1, truth)
    print("\naccuracy of the fleet output against the simulation's truth:")
    for bid, r in score.items():
        if not r.get("found"):
            print(f"  {bid}: no passes")
            continue
        print(f"  {bid}: {r['n_passes']} passes; consensus entry {r['entry_consensus_error_m']:+.4f} m "
              f"(MAD {r['entry_mad_m']:.4f}), exit {r['exit_consensus_error_m']:+.4f} m (MAD {r['exit_mad_m']:.4f}); "
              f"worst single pass {max(r['entry_max_pass_error_m'], r['exit_max_pass_error_m']):.3f} m; "
              f"f1 {r['frequency_hz']:.3f} Hz vs FEM {r['fem_f1_hz']:.3f} Hz ({100 * r['frequency_error_rel']:+.1f} %), "
              f"single-pass median {r['per_pass_frequency']['median']:.3f} Hz")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
