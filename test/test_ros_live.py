"""The live system over real DDS, each test on its own ROS_DOMAIN_ID: sim_node and detector_node as
processes, the real detection core, a simulated one-bridge drive on an
ISO class A road.

* live events == ``detect_bag`` on the bag recorded from the same live run (same bridges and ends,
  stamps within one sample) and both near the simulation's truth; SIGINT ends the node with 0;
* the detector survives sim_node being killed (SIGKILL) mid-bridge and restarted: the broken pass
  is dropped with a logged reason, the next pass gives its entry and exit.
"""
from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import ros_session, wait_until  # noqa: F401

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REF_YAML = """
name: live-ref
seed: 2
start_m: -80.0
end_m: 110.0
bridges: [{bridge_id: T1, span_m: 30.0, start_chainage_m: 0.0}]
road: {type: iso, class: A, seed: 3}
speed: 10.0
sensors: {imu: {noise_pct: null, sigma_mps2: 0.01}}
"""
DRIVE_YAML = """
name: live-drive
seed: 9
start_m: -50.0
end_m: 110.0
bridges: [{bridge_id: T1, span_m: 30.0, start_chainage_m: 0.0}]
road: {type: iso, class: A, seed: 3}
speed: 14.0
sensors: {imu: {noise_pct: null, sigma_mps2: 0.01}, gps: {offset_m: 6.0}}
"""
SAMPLE_NS = 1_000_000   # one IMU sample at 1 kHz


@pytest.fixture(scope="module")
def drive_files(tmp_path_factory):
    pytest.importorskip("vbi_ros.detector.core")
    from vbi_ros.ros.sample import make_references
    d = tmp_path_factory.mktemp("live")
    (d / "ref.yaml").write_text(REF_YAML)
    (d / "drive.yaml").write_text(DRIVE_YAML)
    make_references(d / "refs", d / "ref.yaml")
    return d


class EventSink:
    def __init__(self, session, namespace=""):
        from nav_msgs.msg import Odometry
        from std_msgs.msg import String

        from vbi_ros.ros import qos
        from vbi_ros.ros.msg_codec import decode_batch
        import rclpy
        self.events, self.truth_t, self.truth_x = [], [], []
        node = session.add(rclpy.create_node("sink", namespace=namespace, context=session.context))
        node.create_subscription(String, "bridge_events", lambda m: self.events.append(json.loads(m.data)),
                                 qos.events_qos())

        def on_truth(raw):
            dec = decode_batch("truth", [raw])
            self.truth_t.append(int(dec.stamp_ns[0]))
            self.truth_x.append(float(dec.values["distance_m"][0]))
        node.create_subscription(Odometry, "ground_truth/odom", on_truth, qos.sensor_qos(200), raw=True)

    def chainage(self):
        return self.truth_x[-1] if self.truth_x else -1e9


def _detector(session, refs: Path, log: Path, flush_after_silence_s: float = 1.0, lossless: bool = False,
              **params):
    from vbi_ros.ros import procs
    cmd = procs.node_command("detector_node", params={"references": [str(refs)], "lossless": lossless,
                                                      "flush_after_silence_s": flush_after_silence_s, **params})
    return procs.start(cmd, session.env, log)


def _sim(session, scenario: Path, log: Path, subscribers: int, lossless: bool = False, **params):
    """sim_node in fast mode; ``lossless``: reliable keep-all topics, so lossless subscribers
    (detector_node lossless, ``vbi-ros record``) never lose a sample on a loaded machine: sim_node
    waits for them instead."""
    from vbi_ros.ros import procs
    p = {"scenario": str(scenario), "mode": "fast", "rate": 3.0, "wait_for_subscribers": subscribers,
         "lossless": lossless}
    p.update(params)
    return procs.start(procs.node_command("sim_node", params=p), session.env, log)


def _truth_error(drive, ev):
    x = np.interp((ev["stamp_ns"] - drive.t0_ns) / 1e9, drive.truth.t_s, drive.truth.chainage_m)
    return x - (0.0 if ev["event"] == "entry" else 30.0)


def _diag_values(diags) -> list[dict]:
    return [{kv.key: kv.value for kv in st.values} for d in diags for st in d.status]


def test_live_events_equal_detect_on_recorded_bag(ros_session, drive_files, tmp_path):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from vbi_ros.detector.offline import detect_bag
    from vbi_ros.detector.reference import load_library
    from vbi_ros.ros import procs
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate

    sink = EventSink(ros_session)
    diags = []
    probe = ros_session.add(rclpy.create_node("diag_probe", context=ros_session.context))
    probe.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ros_session.spin()
    # lossless playback: on a loaded machine a starved subscriber would lose samples and the
    # detector would rightly refuse the pass with a data gap; here sim_node waits instead
    det = _detector(ros_session, drive_files / "refs", tmp_path / "det.log", lossless=True)
    # `vbi-ros record` in its own process, like a user would run it next to the live graph
    rec = procs.start([sys.executable, "-m", "vbi_ros.cli", "record", "-o", str(tmp_path / "recorded"),
                       "--idle-stop", "1.5", "--quiet"], ros_session.env, tmp_path / "rec.log")
    time.sleep(2.0)   # let both finish starting up: on one shared core their start-up starves the others
    try:
        sim = _sim(ros_session, drive_files / "drive.yaml", tmp_path / "sim.log", subscribers=2, lossless=True)
        assert sim.wait(timeout=400) == 0, (tmp_path / "sim.log").read_text()[-2000:]
        assert rec.wait(timeout=90) == 0, (tmp_path / "rec.log").read_text()[-2000:]
        assert wait_until(lambda: len(sink.events) >= 2, 60.0), (tmp_path / "det.log").read_text()[-3000:]
        n_imu = simulate(load_scenario(drive_files / "drive.yaml")).imu.t_s.size
        assert wait_until(lambda: any(int(v["rear.received"]) == n_imu for v in _diag_values(diags)), 60.0)
    finally:
        rc = procs.stop(det)
        procs.stop(rec)
    assert rc == 0, "detector_node did not exit 0 on SIGINT"
    from vbi_ros.bag.reader import bag_info
    counts = {t: info.count for t, info in bag_info(tmp_path / "recorded").topics.items()}
    assert counts["/vehicle/front_axle/imu"] == counts["/vehicle/rear_axle/imu"] > 0
    offline = [json.loads(e.to_json()) for e in detect_bag(tmp_path / "recorded", load_library([drive_files / "refs"]))]
    live = sink.events
    assert [(e["bridge_id"], e["event"]) for e in live] == [(e["bridge_id"], e["event"]) for e in offline] \
        == [("T1", "entry"), ("T1", "exit")]
    for a, b in zip(live, offline):
        assert abs(a["stamp_ns"] - b["stamp_ns"]) <= SAMPLE_NS, (a, b)
        assert abs(a["odom_m"] - b["odom_m"]) < 0.02
    drive = simulate(load_scenario(drive_files / "drive.yaml"))
    n_imu = drive.imu.t_s.size
    assert counts["/vehicle/front_axle/imu"] == n_imu, "the recorder lost samples: the comparison would be moot"
    for ev in live:
        assert abs(_truth_error(drive, ev)) < 0.3, ev
    # /diagnostics: input rates (fast mode, 3 x 1 kHz), counts, references, buffer, last score
    values = _diag_values(diags)
    assert values and all(v["references_loaded"] == "1" for v in values)
    assert max(float(v["front.rate_hz"]) for v in values) > 1000.0
    last = next(v for v in values if int(v["rear.received"]) == n_imu)
    assert int(last["front.received"]) == int(last["rear.received"]) == n_imu
    assert last["front.dropped"] == last["front.nan"] == last["front.out_of_order"] == "0"
    assert "core.buffer_samples" in last and math.isfinite(float(last["last_score"]))


def test_detector_survives_sim_node_kill_and_restart_mid_bridge(ros_session, drive_files, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy

    from vbi_ros.ros import procs
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate

    sink = EventSink(ros_session)
    diags = []
    probe = ros_session.add(rclpy.create_node("diag_probe", context=ros_session.context))
    probe.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ros_session.spin()
    det_log = tmp_path / "det.log"
    # a long silence would end the pass as "end of drive" (flush); here the restart must be caught
    # by the stamps jumping back (fast mode replays the same stamps), however long the second
    # sim_node takes to start on a loaded machine (it simulates the drive first)
    det = _detector(ros_session, drive_files / "refs", det_log, flush_after_silence_s=900.0, lossless=True)
    try:
        first = _sim(ros_session, drive_files / "drive.yaml", tmp_path / "sim1.log", subscribers=1, rate=1.0,
                     lossless=True)
        assert wait_until(lambda: sink.chainage() >= 15.0, 120.0), "first pass never reached mid-bridge"
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=60)
        second = _sim(ros_session, drive_files / "drive.yaml", tmp_path / "sim2.log", subscribers=1, rate=3.0,
                      lossless=True)
        assert second.wait(timeout=400) == 0
        assert wait_until(lambda: len(sink.events) >= 2, 60.0), det_log.read_text()[-3000:]
        def breaks():   # the diagnostics of the next period(s) report it (no fixed sleep: load)
            return [s for d in list(diags) for s in d.status for kv in s.values
                    if kv.key == "core.stream_breaks" and int(kv.value) >= 1]
        wait_until(lambda: bool(breaks()), 60.0)
        dropped = breaks()
    finally:
        rc = procs.stop(det)
    assert rc == 0
    log = det_log.read_text()
    assert "stream break" in log and "jumped back" in log and "pass(es) in progress end here" in log, log[-3000:]
    assert dropped, "diagnostics never reported the stream break"
    assert [(e["bridge_id"], e["event"]) for e in sink.events] == [("T1", "entry"), ("T1", "exit")]
    drive = simulate(load_scenario(drive_files / "drive.yaml"))
    for ev in sink.events:
        assert abs(_truth_error(drive, ev)) < 0.3, ev


def _set_parameters(node, target: str, **values):
    """SetParameters over DDS (as ``ros2 param set`` does); returns the results in order."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = node.create_client(SetParameters, f"{target}/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0), f"{target}/set_parameters not offered"
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    # a request sent while the server's reader is still matching the client is lost (the service
    # is in the graph before the node spins): ask again, as `ros2 param set` users do
    for _ in range(4):
        future = client.call_async(req)
        if wait_until(future.done, 5.0):
            break
    assert future.done(), "no answer from set_parameters"
    node.destroy_client(client)
    return future.result().results


def test_parameters_rejected_with_a_reason_and_min_score_applied_live(ros_session, drive_files, tmp_path):
    import rclpy

    from vbi_ros.ros import procs

    sink = EventSink(ros_session)
    probe = ros_session.add(rclpy.create_node("param_probe", context=ros_session.context))
    ros_session.spin()
    det_log = tmp_path / "det.log"
    # lossless: on a machine loaded by other jobs a starved moment must not punch holes in the drive
    # no flush between the drives: the second one (same stamps again: a stream break) runs through
    # the very detector whose min_score was changed
    det = _detector(ros_session, drive_files / "refs", det_log, flush_after_silence_s=900.0, lossless=True)
    try:
        # invalid values and read-only parameters are refused, each with its reason
        bad = _set_parameters(probe, "/detector_node", search_m=-10.0)
        assert not bad[0].successful and "search_m" in bad[0].reason, bad[0].reason
        ro = _set_parameters(probe, "/detector_node", step_m=0.005)
        assert not ro[0].successful and "read-only" in ro[0].reason.lower(), ro[0].reason
        ro = _set_parameters(probe, "/detector_node", wheelbase_m=3.0)
        assert not ro[0].successful, "the wheelbase must not change under a running detector"
        # a pass is detected with the start-up min_score ...
        sim = _sim(ros_session, drive_files / "drive.yaml", tmp_path / "sim1.log", subscribers=1, rate=1.0,
                   lossless=True)
        assert sim.wait(timeout=400) == 0, (tmp_path / "sim1.log").read_text()[-2000:]
        assert wait_until(lambda: len(sink.events) >= 2, 60.0), det_log.read_text()[-3000:]
        scores = [e["score"] for e in sink.events]
        assert all(s < 1.0 for s in scores), scores
        # ... raised live above every score, the same drive played again gives no event
        ok = _set_parameters(probe, "/detector_node", min_score=1.0)
        assert ok[0].successful, ok[0].reason
        n_before = len(sink.events)
        sim = _sim(ros_session, drive_files / "drive.yaml", tmp_path / "sim2.log", subscribers=1, rate=1.0,
                   lossless=True)
        assert sim.wait(timeout=400) == 0, (tmp_path / "sim2.log").read_text()[-2000:]
        # the second drive's pass is decided (road after the bridge): refused below min_score
        wait_until(lambda: "below 1.0" in det_log.read_text(), 60.0)
    finally:
        rc = procs.stop(det)
    assert rc == 0
    log = det_log.read_text()
    summary = [(e["event"], round(e["score"], 3), e["stamp_ns"]) for e in sink.events]
    assert len(sink.events) == n_before == 2, (n_before, summary, log[-3000:])
    assert "min_score=1.0" in log and "below 1.0" in log, log[-3000:]


def test_renamed_node_is_one_node_in_the_graph(ros_session, tmp_path):
    import rclpy

    from vbi_ros.ros import procs

    probe = ros_session.add(rclpy.create_node("graph_probe", context=ros_session.context))
    ros_session.spin()
    cmd = procs.node_command("detector_node", remaps=["__node:=det7", "__ns:=/bus042"])
    det = procs.start(cmd, ros_session.env, tmp_path / "det.log")
    try:
        names = lambda: probe.get_node_names_and_namespaces()  # noqa: E731
        # start-up is complete once its last entity, the events publisher, is in the graph
        assert wait_until(lambda: probe.count_publishers("/bus042/bridge_events") >= 1, 30.0), \
            (tmp_path / "det.log").read_text()
        time.sleep(2.0)     # the graph has caught up with every node of the process by now
        mine = [n for n in names() if n[1] == "/bus042"]
    finally:
        rc = procs.stop(det)
    assert rc == 0
    assert mine == [("det7", "/bus042")], mine
