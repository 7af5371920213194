#!/usr/bin/env python3
"""Live ROS 2 benchmark (one command, about a minute): ``python bench/bench_ros.py``

In ONE run on an isolated domain, sim_node plays the demo route (two bridges, 2 x 1 kHz IMU) in real
time to three subscriber processes at once:

* detector_node (raw subscriptions drained per burst, numpy batch decode, the real detection core);
* the naive baseline: one Python message object per sample, a single-threaded executor and a
  callback per message that reads the field (the usual rclpy subscriber);
* an event listener that timestamps each bridge event on arrival.

Printed: CPU (% of one core) per second of 2 x 1 kHz IMU input for both subscribers, from
/proc/<pid>/stat over the playback; event latency = arrival of the event - the wall time at which
its signature window was complete (the rear axle past the window's far end: stamps follow the wall
clock in real-time mode); sim_node's real-time factor and p99 stamp-to-publish delay.
Targets (issue 4): detector <= 15 % of a core (naive ~50 %), latency <= 0.2 s, RTF >= 1, p99 <= 20 ms;
issue 12: detector <= 8 % of a core, latency <= 0.10 s after the signature window.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--naive", metavar="OUT", help=argparse.SUPPRESS)
    ap.add_argument("--scenario", default=None, help="route (default: the packaged demo route)")
    ap.add_argument("--process-period", type=float, default=None, help="detector_node process_period_s")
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
    lease = lease_domain_id()
    env = isolated_env(lease.domain_id)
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
                diag.update({kv.key: kv.value for kv in st.values})
    listener.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    det = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                         params={"references": [str(r) for r in refs],
                                                 **({"process_period_s": args.process_period}
                                                    if args.process_period else {})}), env, tmp / "det.log")
    naive = procs.start([sys.executable, __file__, "--naive", str(tmp / "naive.json")], env, tmp / "naive.log")
    # the same node without references: transport + decode + stream checks, the core only synchronises
    bare = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                          remaps=["__node:=detector_bare", "bridge_events:=bare_events"]),
                       env, tmp / "bare.log")
    time.sleep(3.0)   # both up and idle
    sim = procs.start(procs.node_command("sim_node", params={"scenario": str(scenario), "mode": "realtime",
                                                             "wait_for_subscribers": 3,
                                                             "stats_file": str(tmp / "sim.json")}),
                      env, tmp / "sim.log")
    # CPU is integrated from the first to the last published sample (sim_node's log tells when)
    while "drive ready" not in (tmp / "sim.log").read_text() and sim.poll() is None:
        time.sleep(0.02)
    c0 = {"det": _cpu_s(det.pid), "naive": _cpu_s(naive.pid), "bare": _cpu_s(bare.pid)}
    w0 = time.monotonic()
    sim.wait(timeout=120)
    c1 = {"det": _cpu_s(det.pid), "naive": _cpu_s(naive.pid), "bare": _cpu_s(bare.pid)}
    w1 = time.monotonic()
    time.sleep(2.0)
    procs.stop(det)
    procs.stop(naive)
    procs.stop(bare)
    listener.close()
    lease.release()

    stats = json.loads((tmp / "sim.json").read_text())
    counts = json.loads((tmp / "naive.json").read_text())
    sim_s = stats["sim_s"]
    # sim_node waits ~1 s (settle) after "drive ready" before playing; charge CPU per second of input
    imu_seconds = sim_s
    det_pct = 100.0 * (c1["det"] - c0["det"]) / imu_seconds
    naive_pct = 100.0 * (c1["naive"] - c0["naive"]) / imu_seconds
    bare_pct = 100.0 * (c1["bare"] - c0["bare"]) / imu_seconds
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
          f"ROS_DOMAIN_ID={lease.domain_id}")
    print("  subscriber CPU per second of 2 x 1 kHz IMU input (same run, same stream):")
    print(f"    naive (message objects, callback per sample) : {naive_pct:6.1f} % of a core "
          f"(received {counts['front']} + {counts['rear']} IMU)")
    print(f"    detector_node (raw, drained, batch decode + detection core): {det_pct:6.1f} % of a core"
          f"   [target <= 15 %]")
    print(f"    detector_node without references (plumbing: take, decode, checks, sync): {bare_pct:6.1f} % of a core")
    if lat:
        print("  event latency, end to end (rear axle reaches the core's decision point -> event received "
              "by a subscriber): "
              + ", ".join(f"{x:.3f} s" for x in lat))
    import re
    node_lat = re.findall(r"event latency ([0-9.]+) s .*?compute ([0-9.]+) s", (tmp / "det.log").read_text())
    if node_lat:
        print("  event latency in detector_node (data completing the window arrives -> published): "
              + ", ".join(f"{float(a):.3f} s (of which detection core {float(b):.3f} s)" for a, b in node_lat[1::2])
              + "   [target <= 0.2 s]")
    if diag:
        print(f"  detector_node input: front {diag.get('front.received')} received / {diag.get('front.dropped')} "
              f"dropped, rear {diag.get('rear.received')} / {diag.get('rear.dropped')}, odom "
              f"{diag.get('odom.received')} / {diag.get('odom.dropped')}, gps {diag.get('gps.received')}")
    print(f"  events: {len(arrivals)} ({', '.join(e['bridge_id'] + ' ' + e['event'] for _, e in arrivals)})")
    d = stats["stamp_to_publish_delay"]
    print(f"  sim_node: real-time factor {stats['real_time_factor']:.3f} [>= 1], stamp-to-publish p50 "
          f"{d['p50_s'] * 1e3:.1f} ms, p99 {d['p99_s'] * 1e3:.1f} ms [<= 20 ms], max {d['max_s'] * 1e3:.1f} ms")
    alone = _sim_alone(env, tmp)
    print(f"  sim_node alone (one recorder subscribed, no detector computing): real-time factor "
          f"{alone['real_time_factor']:.3f}, p99 stamp-to-publish {alone['stamp_to_publish_delay']['p99_s'] * 1e3:.1f} ms, "
          f"max {alone['stamp_to_publish_delay']['max_s'] * 1e3:.1f} ms")
    print(f"  sim_node CPU while playing: {100.0 * stats.get('play_cpu_s', float('nan')) / sim_s:.1f} % of a core")
    print(f"  wall {w1 - w0:.1f} s; logs in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
