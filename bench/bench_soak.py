#!/usr/bin/env python3
"""Soak bench (issue 11): a long stretch of 2 x 1 kHz IMU through detector_node in fast mode.

sim_node plays the sample drive (21.4 s, bridges B1 and B2) ``--passes`` times back to back in
fast mode at ``--rate`` x real time on an isolated domain; detector_node (the packaged
detector.yaml, the sample references) detects; a listener collects every bridge event. The RSS of
detector_node is sampled every few seconds. Printed: hours of data, RSS after the first 10 % of the
data (warm) and at the end (target: within 5 %), events received against 4 per pass, and that
every event is unique (event_id and (bridge, end, stamp)). B2 of the sample drive is decided only
at a flush (its window ends past the drive's end), so back-to-back passes give B1 each time and
B2 once, at the end.

    nice -n 10 python bench/bench_soak.py [--passes 168 (one hour)] [--rate 4]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--passes", type=int, default=168, help="passes of the 21.4 s drive (168 = 1 h)")
    ap.add_argument("--rate", type=float, default=4.0, help="fast-mode pacing, x real time")
    ap.add_argument("--sample-s", type=float, default=5.0, help="RSS sampling period (wall s)")
    args = ap.parse_args(argv)

    from vbi_ros.ros import procs
    from vbi_ros.ros.demo import _Listener
    from vbi_ros.ros.env import isolated_env, lease_domain_id
    from vbi_ros.ros.sample import REPO_BAGS, config_path

    bag = REPO_BAGS / "sample_drive"
    refs = [str(p) for p in sorted((REPO_BAGS / "references").glob("*.npz"))]
    tmp = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    lease = lease_domain_id()
    env = isolated_env(lease.domain_id)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "AMENT_PREFIX_PATH"):
        os.environ[k] = env[k]
    events: list[dict] = []
    listener = _Listener(lease.domain_id, "", lambda line: events.append(json.loads(line)))
    det = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                         params={"references": refs}), env, tmp / "det.log")
    time.sleep(3.0)
    sim = procs.start(procs.node_command("sim_node", params={
        "bag": str(bag), "mode": "fast", "rate": float(args.rate), "repeat": int(args.passes),
        "gap_s": 1.0, "wait_for_subscribers": 1, "stats_file": str(tmp / "sim.json")}), env, tmp / "sim.log")
    samples: list[tuple[float, int, float]] = []   # (wall s, events so far, RSS MiB)
    t0 = time.monotonic()
    pass_s = 21.428 + 1.0
    expected_wall = args.passes * pass_s / args.rate
    try:
        while sim.poll() is None and time.monotonic() - t0 < 3 * expected_wall + 120:
            samples.append((time.monotonic() - t0, len(events), rss_mb(det.pid)))
            time.sleep(args.sample_s)
        time.sleep(max(5.0, 4.0 * 1.0))  # the last pass is flushed after flush_after_silence_s
        samples.append((time.monotonic() - t0, len(events), rss_mb(det.pid)))
    finally:
        procs.stop(sim)
        procs.stop(det)
        listener.close()
        lease.release()
    wall = time.monotonic() - t0
    import re
    done = re.findall(r"pass (\d+) done", (tmp / "sim.log").read_text())
    passes = int(done[-1]) if done else 0   # fewer than asked if sim_node was stopped early
    data_h = passes * 21.428 / 3600
    warm = [s for s in samples if s[0] >= 0.1 * wall]
    rss_start, rss_end = warm[0][2], samples[-1][2]
    rss_max = max(s[2] for s in warm)
    ids = [e.get("event_id") for e in events]
    keys = [(e.get("bridge_id"), e.get("event"), e.get("stamp_ns")) for e in events]
    unique = len(set(ids)) == len(ids) and len(set(keys)) == len(keys)
    drift = 100.0 * (rss_end - rss_start) / rss_start
    print(f"bench_soak: {passes} passes of the sample drive = {data_h:.2f} h of 2 x 1 kHz IMU in fast mode at "
          f"{args.rate:g}x, wall {wall:.0f} s, ROS_DOMAIN_ID={lease.domain_id}")
    print(f"  detector_node RSS: {samples[0][2]:.1f} MiB at start, {rss_start:.1f} MiB after 10 % (warm), "
          f"{rss_end:.1f} MiB at the end, max {rss_max:.1f} MiB: drift {drift:+.2f} % [target within 5 %]"
          f" -> {'met' if abs(drift) <= 5 else 'NOT met'}")
    # B2's decision point lies past the end of the drive: it is decided at the flush, so only the
    # last pass (followed by silence) gives it; earlier passes end at the next pass's odometer
    # reset (a stream break drops the pass in progress, by design)
    expected = 2 * passes + 2
    print(f"  events: {len(events)} received, {expected} expected (B1 entry+exit every pass, B2 at the "
          f"final flush); every event unique: {unique}")
    by = {}
    for e in events:
        by[(e['bridge_id'], e['event'])] = by.get((e['bridge_id'], e['event']), 0) + 1
    print(f"  per bridge end: {by}; logs in {tmp}")
    (tmp / "rss.json").write_text(json.dumps(samples))
    return 0 if unique and abs(drift) <= 5 else 1


if __name__ == "__main__":
    sys.exit(main())
