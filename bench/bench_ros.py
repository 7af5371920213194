#!/usr/bin/env python3
"""Live ROS 2 benchmark (one command, about a minute): ``python bench/bench_ros.py``

In ONE run on an isolated domain, sim_node plays the demo route (two bridges, 2 x 1 kHz IMU) in real
time to these subscriber processes at once (the same stream, the same machine load):

* detector_node (raw subscriptions drained per burst, numpy batch decode, the real detection core);
* the baseline detector_node: the same node from the code of ``--baseline-rev`` (default 7772ef1,
  main before the issue-12 performance work: ``git archive`` into a temporary directory, run with the
  same venv; ``--baseline-rev none`` skips it);
* with ``--naive``, the naive baseline of issue 4: one Python message object per sample, a
  single-threaded executor and a callback per message that reads the field (the usual rclpy
  subscriber); with ``--bare``, detector_node without references (plumbing only);
* an event listener that timestamps each bridge event on arrival.

Printed: CPU (% of one core) per second of 2 x 1 kHz IMU input for both subscribers, from
/proc/<pid>/stat over the playback; event latency = arrival of the event - the wall time at which
its signature window was complete (the rear axle past the window's far end: stamps follow the wall
clock in real-time mode); sim_node's real-time factor and p99 stamp-to-publish delay.
Targets (issue 4): detector <= 15 % of a core (naive ~50 %), latency <= 0.2 s, RTF >= 1, p99 <= 20 ms;
issue 12: detector <= 8 % of a core, latency <= 0.10 s after the signature window.
CPU counts from sim_node's first published sample to its last (start-up, e.g. the node's warm-up and
reference preparation, is not charged: it is paid once per process).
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


def naive_subscriber(out: str) -> int:
    """The baseline subscriber process: message objects, one callback per message."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import Imu, NavSatFix

    from vbi_ros.ros import qos

    rclpy.init()
    node = rclpy.create_node("naive_subscriber")
    store = {"front": [], "rear": [], "odom": [], "gps": []}

    def imu_cb(key):
        def cb(m):
            store[key].append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.linear_acceleration.z))
        return cb
    node.create_subscription(Imu, "vehicle/front_axle/imu", imu_cb("front"), qos.sensor_qos(qos.IMU_DEPTH))
    node.create_subscription(Imu, "vehicle/rear_axle/imu", imu_cb("rear"), qos.sensor_qos(qos.IMU_DEPTH))
    node.create_subscription(Odometry, "vehicle/odom", lambda m: store["odom"].append(m.pose.pose.position.x),
                             qos.sensor_qos(qos.ODOM_DEPTH))
    node.create_subscription(NavSatFix, "gps/fix", lambda m: store["gps"].append(m.latitude),
                             qos.sensor_qos(qos.GPS_DEPTH))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        Path(out).write_text(json.dumps({k: len(v) for k, v in store.items()}))
        rclpy.try_shutdown()
    return 0


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _sim_alone(env: dict, tmp: Path) -> dict:
    """Real-time playback of the sample drive (21 s) with only `vbi-ros record` listening."""
    from vbi_ros.ros import procs
    from vbi_ros.ros.sample import REPO_BAGS
    rec = procs.start([sys.executable, "-m", "vbi_ros.cli", "record", "-o", str(tmp / "alone_rec"), "--idle-stop",
                       "1.0", "--quiet"], env, tmp / "alone_rec.log")
    time.sleep(2.0)
    sim = procs.start(procs.node_command("sim_node", params={
        "bag": str(REPO_BAGS / "sample_drive"), "mode": "realtime", "wait_for_subscribers": 1,
        "stats_file": str(tmp / "alone.json")}), env, tmp / "alone_sim.log")
    end = time.monotonic() + 40.0
    while sim.poll() is None and time.monotonic() < end:
        time.sleep(0.1)
    procs.stop(sim)
    procs.stop(rec)
    return json.loads((tmp / "alone.json").read_text()) if (tmp / "alone.json").exists() else {
        "real_time_factor": float("nan"), "stamp_to_publish_delay": {"p99_s": float("nan"), "max_s": float("nan")}}


def _baseline_tree(rev: str, tmp: Path) -> Path | None:
    """The code of ``rev`` (``git archive``) in a temporary directory, or None (``none``)."""
    if rev.lower() == "none":
        return None
    import subprocess
    out = tmp / f"baseline_{rev}"
    out.mkdir()
    arch = subprocess.run(["git", "-C", str(REPO), "archive", rev], capture_output=True, check=False)
    if arch.returncode != 0:
        raise SystemExit(f"bench_ros: git archive {rev} failed: {arch.stderr.decode()[-500:]}")
    subprocess.run(["tar", "-x", "-C", str(out)], input=arch.stdout, check=True)
    return out


def _wait_for_lines(sim, logs: list[Path], text: str, timeout_s: float = 300.0) -> None:
    """Until every log holds ``text`` (or sim_node ended, or the timeout passed)."""
    end = time.monotonic() + timeout_s
    while sim.poll() is None and time.monotonic() < end:
        if all(log.exists() and text in log.read_text() for log in logs):
            return
        time.sleep(0.02)


def _node_latencies(log: Path) -> list[tuple[float, float]]:
    """(arrival -> publication, detection compute) of every event the node logged."""
    import re
    return [(float(a), float(b)) for a, b in
            re.findall(r"event latency ([0-9.]+) s .*?compute ([0-9.]+) s", log.read_text())]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--naive", metavar="OUT", help=argparse.SUPPRESS)
    ap.add_argument("--scenario", default=None, help="route (default: the packaged demo route)")
    ap.add_argument("--process-period", type=float, default=None, help="detector_node process_period_s")
    ap.add_argument("--baseline-rev", default="7772ef1",
                    help="git revision whose detector_node runs beside this one as the baseline (none: skip)")
    ap.add_argument("--transport", choices=("udp", "shm"), default="udp",
                    help="Fast DDS transports: udp (UDPv4 only, as the tests run: kill -9 leaves no shared-memory "
                         "segments) or shm (Fast DDS's default, shared memory + UDPv4: what nodes on one "
                         "vehicle computer use unless told otherwise)")
    ap.add_argument("--with-naive", action="store_true", help="also run issue 4's naive rclpy subscriber")
    ap.add_argument("--with-bare", action="store_true", help="also run detector_node without references")
    ap.add_argument("--sim-alone", action="store_true",
                    help="afterwards, play the sample drive with only a recorder listening (sim_node alone)")
    args = ap.parse_args()
    if args.naive:
        return naive_subscriber(args.naive)

    import numpy as np

    from vbi_ros.ros import procs
    from vbi_ros.ros.demo import _Listener
    from vbi_ros.ros.env import isolated_env, lease_domain_id
    from vbi_ros.ros.sample import config_path, demo_references, demo_route
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate

    scenario = Path(args.scenario) if args.scenario else demo_route()
    refs = demo_references()
    drive = simulate(load_scenario(scenario))      # the same drive sim_node will play (deterministic)
    wheelbase = drive.wheelbase_m
    tmp = Path(tempfile.mkdtemp(prefix="bench_ros_"))
    base_tree = _baseline_tree(args.baseline_rev, tmp)
    lease = lease_domain_id()
    env = isolated_env(lease.domain_id)
    if args.transport == "shm":
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "DEFAULT"    # Fast DDS's default: shared memory + UDPv4
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "AMENT_PREFIX_PATH"):
        os.environ[k] = env[k]
    arrivals: list[tuple[float, dict]] = []
    listener = _Listener(lease.domain_id, "", lambda line: arrivals.append((time.time(), json.loads(line))))
    from diagnostic_msgs.msg import DiagnosticArray
    diag: dict = {}

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.hardware_id == "/detector_node":
                vals = {kv.key: kv.value for kv in st.values}
                used = max(int(float(diag.get("ahead_used", 0))), int(float(vals.get("core.alignments_ahead_used", 0))))
                diag.update(vals, ahead_used=used)     # (a flush at the end of the drive starts a new core)
    listener.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    with_refs = {"references": [str(r) for r in refs],
                 **({"process_period_s": args.process_period} if args.process_period else {})}
    nodes: dict[str, object] = {}
    nodes["det"] = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                                  params=with_refs), env, tmp / "det.log")
    if base_tree is not None:
        base_env = dict(env, PYTHONPATH=str(base_tree) + os.pathsep + env["PYTHONPATH"])
        nodes["base"] = procs.start(procs.node_command(
            "detector_node", params_file=config_path("detector.yaml"), params=with_refs,
            remaps=["__node:=detector_base", "bridge_events:=base_events", "bridge_events_typed:=base_events_typed"]),
            base_env, tmp / "base.log", cwd=base_tree)    # python -m puts the cwd first on sys.path
    if args.with_naive:
        nodes["naive"] = procs.start([sys.executable, __file__, "--naive", str(tmp / "naive.json")], env,
                                     tmp / "naive.log")
    if args.with_bare:
        # the same node without references: transport + decode + stream checks, the core only synchronises
        nodes["bare"] = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                                       remaps=["__node:=detector_bare", "bridge_events:=bare_events",
                                                               "bridge_events_typed:=bare_events_typed"]),
                                    env, tmp / "bare.log")
    base_cwd = os.readlink(f"/proc/{nodes['base'].pid}/cwd") if "base" in nodes else None
    time.sleep(3.0)   # sim_node waits for the subscribers anyway; this only staggers the start-up
    sim = procs.start(procs.node_command("sim_node", params={"scenario": str(scenario), "mode": "realtime",
                                                             "wait_for_subscribers": len(nodes),
                                                             "stats_file": str(tmp / "sim.json")}),
                      env, tmp / "sim.log")
    # CPU is integrated from the first to the last published sample: sim_node's drive is ready AND
    # every node has finished its start-up (warm-up, reference preparation) and subscribed, which it
    # logs as "listening on"; sim_node plays only then. (Starting at "drive ready" alone charged the
    # rest of a node's start-up to the drive: 1-2 s of CPU, 5-10 points of a 21 s drive.)
    _wait_for_lines(sim, [tmp / "sim.log"], "drive ready")
    _wait_for_lines(sim, [tmp / f"{k}.log" for k in nodes if k != "naive"], "listening on")
    c0 = {k: _cpu_s(p.pid) for k, p in nodes.items()}
    w0 = time.monotonic()
    sim.wait(timeout=300)
    c1 = {k: _cpu_s(p.pid) for k, p in nodes.items()}
    w1 = time.monotonic()
    time.sleep(2.0)
    for p in nodes.values():
        procs.stop(p)
    listener.close()

    stats = json.loads((tmp / "sim.json").read_text())
    sim_s = stats["sim_s"]
    pct = {k: 100.0 * (c1[k] - c0[k]) / sim_s for k in nodes}    # per second of 2 x 1 kHz input
    # end-to-end latency: the core decides when D(x) reaches pred_entry + span + search + context
    # (pred_entry = GPS-predicted entry = true entry - gps_offset_m), i.e. when the REAR axle is
    # there; in real time stamps follow the wall clock, so that moment is t0_play + t(odometer)
    from vbi_ros.detector.config import DetectorConfig
    cfg = DetectorConfig()
    t_odom = drive.odom.t_s
    d_odom = drive.odom.distance_m
    lat = []
    t0_play_ns = int(np.concatenate(listener.truth.stamps)[0]) if listener.truth.stamps else None
    for wall, ev in arrivals:
        if ev["event"] != "exit" or t0_play_ns is None:
            continue
        dec_m = ev["odom_m"] - (ev.get("gps_offset_m") or 0.0) + cfg.search_m + cfg.context_m
        t_done = float(np.interp(dec_m + wheelbase, d_odom, t_odom))     # s into the drive
        lat.append(wall - (t0_play_ns / 1e9 + t_done))
    print(f"bench_ros: demo route {scenario.name}, {sim_s:.1f} s of drive in real time, "
          f"ROS_DOMAIN_ID={lease.domain_id}, Fast DDS transports {env['FASTDDS_BUILTIN_TRANSPORTS']}, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("  CPU per second of 2 x 1 kHz IMU input (same run, same stream; % of one core):")
    labels = {"det": "detector_node (this code)", "base": f"detector_node at {args.baseline_rev} (baseline)",
              "naive": "naive subscriber (message objects, callback per sample)",
              "bare": "detector_node without references (plumbing)"}
    for k in nodes:
        print(f"    {labels[k]:<58}: {pct[k]:6.1f} %" + ("   [target <= 8 %]" if k == "det" else ""))
    if args.with_naive and (tmp / "naive.json").exists():
        counts = json.loads((tmp / "naive.json").read_text())
        print(f"    (naive received {counts['front']} + {counts['rear']} IMU)")
    if "base" in nodes:
        print(f"  baseline node ran from {base_cwd} (python -m: its code first on sys.path)")
    print("  event latency in the node (data completing the window arrives -> published; detection compute):")
    for k, log in (("det", tmp / "det.log"), ("base", tmp / "base.log")):
        if k in nodes:
            got = _node_latencies(log)
            print(f"    {labels[k]:<58}: " + (", ".join(f"{a:.3f} ({b:.3f})" for a, b in got) or "no events")
                  + (f"; max {max(a for a, _ in got):.3f} s" if got else "")
                  + ("   [target <= 0.10 s]" if k == "det" else ""))
    if lat:
        print("  end to end, this node (rear axle reaches the decision point -> exit event received): "
              + ", ".join(f"{x:.3f} s" for x in lat))
    if diag:
        print(f"  detector_node input: front {diag.get('front.received')} received / {diag.get('front.dropped')} "
              f"dropped, rear {diag.get('rear.received')} / {diag.get('rear.dropped')}, odom "
              f"{diag.get('odom.received')} / {diag.get('odom.dropped')}, gps {diag.get('gps.received')}; "
              f"narrow alignments computed ahead and used {diag.get('ahead_used', '-')}")
    print(f"  events: {len(arrivals)} ({', '.join(e['bridge_id'] + ' ' + e['event'] for _, e in arrivals)})")
    d = stats["stamp_to_publish_delay"]
    print(f"  sim_node: real-time factor {stats['real_time_factor']:.3f} [>= 1], stamp-to-publish p50 "
          f"{d['p50_s'] * 1e3:.1f} ms, p99 {d['p99_s'] * 1e3:.1f} ms [<= 20 ms], max {d['max_s'] * 1e3:.1f} ms")
    if args.sim_alone:
        alone = _sim_alone(env, tmp)
        print(f"  sim_node alone (one recorder subscribed, no detector computing): real-time factor "
              f"{alone['real_time_factor']:.3f}, p99 stamp-to-publish "
              f"{alone['stamp_to_publish_delay']['p99_s'] * 1e3:.1f} ms, "
              f"max {alone['stamp_to_publish_delay']['max_s'] * 1e3:.1f} ms")
    lease.release()
    print(f"  sim_node CPU while playing: {100.0 * stats.get('play_cpu_s', float('nan')) / sim_s:.1f} % of a core")
    print(f"  wall {w1 - w0:.1f} s; logs in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
