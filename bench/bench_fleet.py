"""Fleet throughput: `vbi-ros fleet` on Dask vs a plain serial loop over the same bags.

    python bench/bench_fleet.py [--bags 20] [--road smooth|A] [--workers 1 2] [--keep DIR]

Simulates a fleet (vbi_ros.fleet.simfleet: 4 vehicles, 10-20 m/s, GPS offsets +-10 m, two
bridges, ~230 m drives), then times, on the same bags:

  serial   for bag in bags: process_bag(bag)                (the per-bag work, no Dask, no ledger)
  fleet-N  run_fleet(..., workers=N) incl. hashing, ledger writes and the merge, cold outputs
  rerun    run_fleet again over a complete output (everything skipped: hash + merge only)

and prints bags/s and IMU messages/s for each, the accuracy of the fleet's result against the
simulation's truth, and a scaling model for N workers fitted to the measured parts:

  T(N) = T_start + T_merge + n * t_client + n * (t_task + t_hash) / min(N, C)

(T_start: cluster start, T_merge: rebuilding the merged outputs, t_client: the client's serial
per-bag work (scheduling, ledger writes with fsync), t_task + t_hash: the per-bag detector work
and content hash on a worker; C: cores available to the workers). This machine has about one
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

from vbi_ros.fleet.bags import content_hash, discover_bags
from vbi_ros.fleet.merge import merge_outputs
from vbi_ros.fleet.process import process_bag
from vbi_ros.fleet.runner import run_fleet
from vbi_ros.fleet.simfleet import FleetSpec, make_fleet, score_fleet


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, default=20)
    ap.add_argument("--road", default="smooth", help="smooth, or an ISO class (A: MEMS sensor sigma 0.01)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=2, help="best of this many timed runs")
    ap.add_argument("--keep", default=None, help="keep the fleet in this directory (reused if present)")
    ap.add_argument("--short-bags", type=int, default=20,
                    help="also time the per-bag overhead on this many short snippets (0: skip)")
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

    # warm-up (imports, reference library cache, first cluster start), not timed
    process_bag(bags[0].path, options)
    warm = root / "out-warmup"
    shutil.rmtree(warm, ignore_errors=True)
    run_fleet(bags[:1], str(warm), options, workers=1, progress_stream=None)

    rows = []
    t_serial = float("inf")
    for _ in range(args.repeat):  # shared machine: best of a few runs
        t0 = time.perf_counter()
        n_imu = 0
        for b in bags:
            n_imu += process_bag(b.path, options)["n_imu_msgs"]
        t_serial = min(t_serial, time.perf_counter() - t0)
    rows.append(("serial loop", t_serial, n_imu))

    t0 = time.perf_counter()
    for b in bags:
        content_hash(b)
    t_hash = time.perf_counter() - t0

    fleet_out = {}
    for n in args.workers:
        for procs in ((False, True) if n > 1 else (False,)):
            out = root / f"out-w{n}{'p' if procs else 't'}"
            best = float("inf")
            for _ in range(args.repeat):
                shutil.rmtree(out, ignore_errors=True)
                t0 = time.perf_counter()
                s = run_fleet(bags, str(out), options, workers=n, processes=procs, progress_stream=None)
                best = min(best, time.perf_counter() - t0)
            label = f"fleet {n} {'process' if procs else 'thread'}{'es' if procs and n > 1 else ('s' if n > 1 else '')}"
            rows.append((label, best, s.n_imu_msgs))
            fleet_out[(n, procs)] = (out, best, s)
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
    from dask.distributed import Client, LocalCluster, as_completed

    from vbi_ros.fleet.ledger import Ledger
    n = len(bags)
    t0 = time.perf_counter()
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as c, \
            Client(c) as client:
        t_start = time.perf_counter() - t0
        t0 = time.perf_counter()
        for f in as_completed([client.submit(len, [i], pure=False) for i in range(2 * n)]):
            f.result()
        t_sched = (time.perf_counter() - t0) / n  # two round trips (hash + task) per bag
    header, events = Ledger(out1).read_result(Ledger(out1).done_hashes()[0])
    led = Ledger(root / "out-ledger-bench")
    t0 = time.perf_counter()
    for i in range(n):
        led.write_result(f"{i:064x}", header, events)
    t_ledger = (time.perf_counter() - t0) / n
    t_task = t_serial / n
    t_h = t_hash / n
    t_client = t_sched + t_ledger
    print("\nscaling model T(N) = T_start + T_merge + n*t_client + n*(t_task + t_hash)/min(N, C)")
    print(f"  measured separately: T_start {t_start:.2f} s (LocalCluster + client, warm), T_merge {t_merge:.2f} s, "
          f"t_task {t_task * 1e3:.0f} ms, t_hash {t_h * 1e3:.0f} ms (on the workers), t_client "
          f"{t_client * 1e3:.1f} ms/bag (scheduling {t_sched * 1e3:.1f} + ledger write {t_ledger * 1e3:.1f})")
    print(f"{'N workers (C = N cores)':<26}{'T for ' + str(n) + ' bags':>16}{'bags/s':>9}{'IMU msg/s':>12}  source")
    msgs_per_bag = n_imu / n

    def model(nb: int, workers: int) -> float:
        return t_start + t_merge * nb / n + nb * t_client + nb * (t_task + t_h) / workers

    for w in (1, 2, 4, 8, 16, 64):
        T = model(n, w)
        src = f"model; measured fleet-1: {t_fleet1:.2f} s" if w == 1 else "projected"
        print(f"{w:<26}{T:>16.2f}{n / T:>9.2f}{n * msgs_per_bag / T:>12,.0f}  {src}")
    nb = 10000
    for w in (1, 16, 64):
        print(f"  {nb} bags ({nb * msgs_per_bag / 1e6:.0f} M IMU msgs) on {w} cores: {model(nb, w) / 60:.1f} min "
              f"(serial client part {nb * t_client / 60:.1f} min; speed-up limit "
              f"{(t_task + t_h + t_client) / max(t_client, 1e-9):.0f}x)")

    if args.short_bags:
        short_bag_overhead(root, spec, args.short_bags, args.repeat)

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


def write_snippets(root: Path, spec: FleetSpec, n: int) -> None:
    """``n`` snippet bags (45 m, ~3 s, away from the bridges) under ``root/short`` (kept if present)."""
    import dataclasses

    from vbi_ros.bag.writer import write_drive_bag
    from vbi_ros.fleet.simfleet import _scenario_dict
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate

    short = dataclasses.replace(spec, start_m=260.0, end_m=305.0)
    for i in range(n):
        p = root / "short" / f"bus-{i % 4:02d}" / f"snip{i:03d}"
        if not p.exists():
            write_drive_bag(simulate(scenario_from_dict(_scenario_dict(
                short, speed=10.0 + 0.5 * (i % 20), seed=500 + i, noise_pct=1.0, gps_offset_m=0.0,
                t0_ns=spec.t0_ns + (i + 1) * 3600 * 10**9, name=f"snip{i}"))), p)


def short_bag_overhead(root: Path, spec: FleetSpec, n: int, repeat: int) -> None:
    """Per-bag cost of a fleet of snippets (45 m, ~3 s, away from the bridges): process_bag
    reading each bag once (default) vs the streaming reads of detect_bag + bag_info + the truth
    (the previous per-bag path), and the whole run_fleet per bag (hashing, Dask, ledger)."""
    write_snippets(root, spec, n)
    bags = discover_bags([str(root / "short")])
    options = {"references": [str(root / "references")]}
    process_bag(bags[0].path, options)
    rows = {}
    for label, opts in (("streaming reads (previous)", dict(options, read_once=False)),
                        ("read once (now)", options)):
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            for b in bags:
                process_bag(b.path, opts)
            best = min(best, (time.perf_counter() - t0) / len(bags))
        rows[label] = best
    out = root / "out-short"
    best = float("inf")
    for _ in range(repeat):
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        run_fleet(bags, str(out), options, workers=1, progress_stream=None, merge=False)
        best = min(best, (time.perf_counter() - t0) / len(bags))
    print(f"\nper-bag overhead, {len(bags)} short bags (45 m, ~3-4 s of driving, no bridge in reach):")
    for label, t in rows.items():
        print(f"  process_bag, {label:<28} {t * 1e3:7.1f} ms/bag")
    print(f"  run_fleet 1 worker (hash + Dask + ledger, incl. cluster start) {best * 1e3:7.1f} ms/bag   target <= 100 ms")


if __name__ == "__main__":
    sys.exit(main())
