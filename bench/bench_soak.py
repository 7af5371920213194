#!/usr/bin/env python3
"""Soak bench (issue 11): a long stretch of 2 x 1 kHz IMU through detector_node in fast mode.

sim_node plays the sample drive (21.4 s, bridges B1 and B2) ``--passes`` times back to back in
fast mode at ``--rate`` x real time on an isolated domain; detector_node (the packaged
detector.yaml, the sample references) detects; a listener collects every bridge event. The RSS of
detector_node is sampled every few seconds. Printed: hours of data, RSS after the first 10 % of the
data (warm) and at the end (target: within 5 %), events received against 4 per pass (both ends
of B1 and B2), passes with both ends of each bridge, and that every event is unique (event_id and
(bridge, end, stamp)).

By default the playback is lossless (sim_node and detector_node ``lossless``: reliable keep-all
topics): when the detector lags, sim_node waits, so no pass loses its event to dropped samples and
the effective pace (printed) is what the machine sustains; the detector's backlog is bounded by
``max_pending_messages`` per topic + the middleware's history (printed: the largest
``pending_messages`` seen in /diagnostics). ``--best-effort`` plays as a vehicle does (drops under
load are counted, the passes they break are lost).

    nice -n 10 python bench/bench_soak.py [--passes 168 (one hour)] [--rate 3] [--best-effort]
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
    ap.add_argument("--rate", type=float, default=3.0, help="fast-mode pacing, x real time")
    ap.add_argument("--sample-s", type=float, default=5.0, help="RSS sampling period (wall s)")
    ap.add_argument("--best-effort", action="store_true", help="real-time best-effort topics (lossy under load)")
    ap.add_argument("--max-pending", type=int, default=10_000,
                    help="detector_node max_pending_messages (per topic): the bound of its backlog")
    args = ap.parse_args(argv)
    lossless = not args.best_effort

    from diagnostic_msgs.msg import DiagnosticArray

    from sim_node.playlist import load_bag
    from vbi_ros.ros import procs
    from vbi_ros.ros.demo import _Listener
    from vbi_ros.ros.env import isolated_env, lease_domain_id
    from vbi_ros.ros.sample import REPO_BAGS, config_path

    bag = REPO_BAGS / "sample_drive"
    refs = [str(p) for p in sorted((REPO_BAGS / "references").glob("*.npz"))]
    drive_s = load_bag(bag).duration_ns / 1e9
    pass_s = drive_s + 1.0
    expected_wall = args.passes * pass_s / (args.rate if args.rate > 0 else 4.0)   # rate 0: unpaced
    tmp = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    lease = lease_domain_id()
    env = isolated_env(lease.domain_id)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "AMENT_PREFIX_PATH"):
        os.environ[k] = env[k]
    events: list[dict] = []
    diag: dict[str, str] = {}
    max_pending = [0]
    listener = _Listener(lease.domain_id, "", lambda line: events.append(json.loads(line)))
    listener.node.create_subscription(DiagnosticArray, "/diagnostics",
                                      lambda m: _on_diag(m, diag, max_pending), 10)
    det = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                         params={"references": refs, "lossless": lossless,
                                                 "max_pending_messages": int(args.max_pending)}),
                      env, tmp / "det.log")
    time.sleep(3.0)
    sim = procs.start(procs.node_command("sim_node", params={
        "bag": str(bag), "mode": "fast", "rate": float(args.rate), "repeat": int(args.passes),
        "gap_s": 1.0, "wait_for_subscribers": 1, "lossless": lossless,
        "stats_file": str(tmp / "sim.json")}), env, tmp / "sim.log")
    samples: list[tuple[float, int, float]] = []   # (wall s, events so far, RSS MiB)
    t0 = time.monotonic()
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
    data_h = passes * drive_s / 3600
    warm = [s for s in samples if s[0] >= 0.1 * wall]
    rss_start, rss_end = warm[0][2], samples[-1][2]
    rss_max = max(s[2] for s in warm)
    ids = [e.get("event_id") for e in events]
    keys = [(e.get("bridge_id"), e.get("event"), e.get("stamp_ns")) for e in events]
    unique = len(set(ids)) == len(ids) and len(set(keys)) == len(keys)
    drift = 100.0 * (rss_end - rss_start) / rss_start
    sim_stats = _read_json(tmp / "sim.json")
    print(f"bench_soak: {passes} passes of the sample drive = {data_h * 60:.1f} min of 2 x 1 kHz IMU in fast mode "
          f"at {args.rate:g}x ({'lossless' if lossless else 'best effort'}), wall {wall / 60:.1f} min "
          f"(effective {data_h * 3600 / wall:.2f}x; sim_node waited {sim_stats.get('waited_s', 0):.0f} s in "
          f"{sim_stats.get('waits', 0)} publish calls for the detector), ROS_DOMAIN_ID={lease.domain_id}")
    print(f"  detector_node RSS: {samples[0][2]:.1f} MiB at start, {rss_start:.1f} MiB after 10 % (warm), "
          f"{rss_end:.1f} MiB at the end, max {rss_max:.1f} MiB: drift {drift:+.2f} % [target within 5 %]"
          f" -> {'met' if abs(drift) <= 5 else 'NOT met'}")
    # both ends of B1 and B2 every pass (B2 is decided when the next pass's stream break or the
    # final flush ends the pass)
    expected = 4 * passes
    print(f"  events: {len(events)} received, {expected} expected (entry + exit of B1 and B2 every pass); "
          f"every event unique: {unique}")
    by = {}
    for e in events:
        by[(e['bridge_id'], e['event'])] = by.get((e['bridge_id'], e['event']), 0) + 1
    full = {b: _passes_with_both_ends(events, b, pass_s) for b in ("B1", "B2")}
    print(f"  passes detected (entry and exit): B1 {full['B1']}/{passes}, B2 {full['B2']}/{passes}; "
          f"per bridge end: {by}")
    gap_holes = max(passes - 1, 0) * 999    # the 1 s stamp gap between passes counts as 999 missing samples
    print(f"  detector input: largest backlog {max_pending[0]} messages waiting (pending_messages), "
          f"last diagnostics: front.dropped {diag.get('front.dropped')}, rear.dropped {diag.get('rear.dropped')} "
          f"({gap_holes} of them the 1 s gaps between passes), "
          f"overflow_dropped {diag.get('overflow_dropped')}, held_back {diag.get('held_back')}, "
          f"stream breaks {diag.get('core.stream_breaks')}; logs in {tmp}")
    (tmp / "rss.json").write_text(json.dumps(samples))
    return 0 if unique and abs(drift) <= 5 and len(events) == expected else 1


def _on_diag(msg, diag: dict[str, str], max_pending: list[int]) -> None:
    for st in msg.status:
        for kv in st.values:
            diag[kv.key] = kv.value
    try:
        max_pending[0] = max(max_pending[0], int(diag.get("pending_messages", 0)))
    except ValueError:
        pass


def _passes_with_both_ends(events: list[dict], bridge_id: str, pass_s: float) -> int:
    """Passes (told apart by stamp: one pass every ``pass_s``) with both ends of ``bridge_id``."""
    stamps = {end: [int(e["stamp_ns"]) for e in events if e.get("bridge_id") == bridge_id and e.get("event") == end]
              for end in ("entry", "exit")}
    if not stamps["entry"]:
        return 0
    first = min(stamps["entry"])
    index = {end: {round((s - first) / (pass_s * 1e9)) for s in v} for end, v in stamps.items()}
    return len(index["entry"] & index["exit"])


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


if __name__ == "__main__":
    sys.exit(main())
