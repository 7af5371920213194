"""Live plumbing over real DDS (each test on its own ROS_DOMAIN_ID): sim_node -> detector_node.

The detection core is replaced here by a recording stand-in, so these tests check the transport
alone: every sample of a recorded drive arrives with its exact stamp and value, namespaces and
remapping work, diagnostics flow, and a late subscriber still gets the events.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ros_helpers import REF_DRIVE, ros_session, wait_until  # noqa: F401

pytestmark = pytest.mark.ros


class RecordingDetector:
    """Stand-in for vbi_ros.detector.core.Detector: keeps every sample, emits one event per 5 m of odometer."""

    def __init__(self):
        self.imu = {"front": ([], []), "rear": ([], [])}
        self.odom = ([], [])
        self.gps = ([], [])
        self.emitted = 0

    def feed_imu(self, axle, stamp_ns, acc):
        self.imu[axle][0].append(np.array(stamp_ns))
        self.imu[axle][1].append(np.array(acc))
        return []

    def feed_odom(self, stamp_ns, distance_m, speed_mps):
        from vbi_ros.detector.events import BridgeEvent
        self.odom[0].append(np.array(stamp_ns))
        self.odom[1].append(np.array(distance_m))
        out = []
        for t, d in zip(stamp_ns, distance_m):
            if d >= 5.0 * (self.emitted + 1):
                self.emitted += 1
                out.append(BridgeEvent(bridge_id="STANDIN", event="entry", stamp_ns=int(t), odom_m=float(d),
                                       latitude=0.0, longitude=0.0, score=1.0, method="standin",
                                       gps_offset_m=0.0))
        return out

    def feed_gps(self, stamp_ns, lat, lon):
        self.gps[0].append(np.array(stamp_ns))
        self.gps[1].append(np.array(lat))
        return []

    def flush(self):
        return []

    def diagnostics(self):
        return {"buffer_length": 0}


def _run_sim(session, extra_args, timeout_s=300):
    """sim_node on the reference drive, lossless (the detector's input is lossless too): on a
    machine loaded by other jobs a starved moment must not punch holes into an exact comparison."""
    import subprocess

    from vbi_ros.ros.procs import node_command
    cmd = node_command("sim_node", params={"bag": str(REF_DRIVE), "mode": "fast", "rate": 5.0, "lossless": True,
                                           "wait_for_subscribers": 1, "publish_truth": False}) + extra_args
    return subprocess.run(cmd, env=session.env, capture_output=True, text=True, timeout=timeout_s)


def _cat(parts):
    return np.concatenate(parts) if parts else np.zeros(0)


@pytest.mark.skipif(not REF_DRIVE.is_dir(), reason="shared reference drive missing")
@pytest.mark.parametrize("namespace,remap", [("", False), ("bus042", True)])
def test_every_sample_arrives_exactly(ros_session, namespace, remap):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from vbi_ros.bag.reader import iter_batches
    from vbi_ros.ros.detector_node import DetectorNode

    fake = RecordingDetector()
    cli = ["--ros-args", "-r", "gps/fix:=gnss/fix"] if remap else None
    node = ros_session.add(DetectorNode(detector_factory=lambda: fake, context=ros_session.context,
                                        namespace=namespace, cli_args=cli,
                                        parameter_overrides=[Parameter("lossless", value=True)]))
    node.start_worker()
    diags = []
    probe = ros_session.add(__import__("rclpy").create_node("probe", context=ros_session.context))
    probe.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    ros_session.spin()
    sim_args = (["-r", f"__ns:=/{namespace}"] if namespace else []) + (["-r", "gps/fix:=gnss/fix"] if remap else [])
    res = _run_sim(ros_session, sim_args)
    assert res.returncode == 0, res.stderr[-2000:]
    # the bag's own content, decoded by the bag reader
    want = {"front": [[], []], "rear": [[], []], "odom": [[], []], "gps": [[], []]}
    key = {"/vehicle/front_axle/imu": ("front", "acc_z_mps2"), "/vehicle/rear_axle/imu": ("rear", "acc_z_mps2"),
           "/vehicle/odom": ("odom", "distance_m"), "/gps/fix": ("gps", "latitude_deg")}
    for b in iter_batches(REF_DRIVE):
        if b.topic in key:
            name, field = key[b.topic]
            want[name][0].append(b.stamp_ns)
            want[name][1].append(b.values[field])
    n_front = sum(len(x) for x in want["front"][0])
    assert wait_until(lambda: sum(len(x) for x in fake.imu["rear"][0]) >= n_front, 60.0), \
        (n_front, {k: m.as_dict() for k, m in node.monitors.items()}, node.overflow_dropped, res.stderr[-1500:])
    got = {"front": fake.imu["front"], "rear": fake.imu["rear"], "odom": fake.odom, "gps": fake.gps}
    for name in want:
        ws, wv = _cat(want[name][0]), _cat(want[name][1])
        gs, gv = _cat(got[name][0]), _cat(got[name][1])
        assert gs.size == ws.size, f"{name}: received {gs.size} of {ws.size} samples"
        np.testing.assert_array_equal(gs.astype(np.int64), ws)       # exact stamps, same order
        np.testing.assert_array_equal(gv, wv)                        # exact values
    assert node.monitors["front"].dropped == 0 and node.detector_restarts == 0 and node.overflow_dropped == 0
    assert wait_until(lambda: any(s.hardware_id == node.get_fully_qualified_name() for d in diags
                                  for s in d.status), 60.0)
    # late-joining subscriber: created after all events went out, still receives them (transient local)
    assert node.events_published == fake.emitted >= 10
    late = []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    topic = f"/{namespace}/bridge_events" if namespace else "/bridge_events"
    probe.create_subscription(String, topic, lambda m: late.append(json.loads(m.data)), qos)
    assert wait_until(lambda: len(late) >= fake.emitted, 60.0), f"late subscriber got {len(late)}/{fake.emitted}"
    assert [e["odom_m"] for e in late] == sorted(e["odom_m"] for e in late)
    assert late[0]["bridge_id"] == "STANDIN"


class SlowRecordingDetector(RecordingDetector):
    """A detector that lags far behind the input: every front-IMU batch takes ``delay_s``."""

    def __init__(self, delay_s: float):
        super().__init__()
        self.delay_s = delay_s
        self.batch_sizes: list[int] = []

    def feed_imu(self, axle, stamp_ns, acc):
        if axle == "front":
            self.batch_sizes.append(len(stamp_ns))
            import time
            time.sleep(self.delay_s)
        return super().feed_imu(axle, stamp_ns, acc)


@pytest.mark.skipif(not REF_DRIVE.is_dir(), reason="shared reference drive missing")
def test_lossless_input_holds_back_a_lagging_detector_without_losing_a_sample(ros_session, tmp_path):
    """Lossless playback into a detector far slower than the (unpaced) publisher: the node takes no
    more than ``max_pending_messages`` (+ one drain of the middleware queue) per topic, leaves the
    rest in the reliable keep-all queue, and every sample still arrives, exactly once, in order."""
    import subprocess

    from rclpy.parameter import Parameter

    from vbi_ros.bag.reader import iter_batches
    from vbi_ros.ros.detector_node import DetectorNode
    from vbi_ros.ros.procs import node_command

    max_pending, history = 1000, 5000        # the node's bound; Fast DDS's keep-all history (resource limit)
    fake = SlowRecordingDetector(delay_s=1.0)
    node = ros_session.add(DetectorNode(detector_factory=lambda: fake, context=ros_session.context,
                                        parameter_overrides=[Parameter("lossless", value=True),
                                                             Parameter("max_pending_messages", value=max_pending)]))
    node.start_worker()
    ros_session.spin()
    cmd = node_command("sim_node", params={"bag": str(REF_DRIVE), "mode": "fast", "rate": 0.0, "lossless": True,
                                           "wait_for_subscribers": 1, "publish_truth": False,
                                           "stats_file": str(tmp_path / "sim.json")})
    res = subprocess.run(cmd, env=ros_session.env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    want = np.concatenate([b.stamp_ns for b in iter_batches(REF_DRIVE) if b.topic == "/vehicle/front_axle/imu"])
    def arrived(axle: str) -> int:
        return sum(len(x) for x in fake.imu[axle][0])
    # both axles: each topic is held back on its own, so one may still be in the queue
    assert wait_until(lambda: min(arrived("front"), arrived("rear")) >= want.size, 120.0), \
        ({k: m.as_dict() for k, m in node.monitors.items()}, node.held_back, fake.batch_sizes)
    np.testing.assert_array_equal(_cat(fake.imu["front"][0]).astype(np.int64), want)   # all, once, in order
    assert arrived("rear") == want.size
    assert node.monitors["front"].dropped == node.monitors["rear"].dropped == node.overflow_dropped == 0
    assert node.held_back > 0, "the detector never lagged: the test proves nothing"
    assert max(fake.batch_sizes) <= max_pending + history, fake.batch_sizes


@pytest.mark.skipif(not REF_DRIVE.is_dir(), reason="shared reference drive missing")
def test_best_effort_backlog_of_a_lagging_detector_is_bounded_and_counted(ros_session):
    """Best effort (a vehicle's sensors never wait): a detector far slower than its input holds at
    most ``max_pending_messages`` per topic; what does not fit is dropped and counted."""
    import subprocess

    from rclpy.parameter import Parameter

    from vbi_ros.ros.detector_node import DetectorNode
    from vbi_ros.ros.procs import node_command

    max_pending = 1000
    fake = SlowRecordingDetector(delay_s=1.0)
    node = ros_session.add(DetectorNode(detector_factory=lambda: fake, context=ros_session.context,
                                        parameter_overrides=[Parameter("max_pending_messages", value=max_pending)]))
    node.start_worker()
    ros_session.spin()
    cmd = node_command("sim_node", params={"bag": str(REF_DRIVE), "mode": "fast", "rate": 0.0,
                                           "wait_for_subscribers": 1, "publish_truth": False})
    res = subprocess.run(cmd, env=ros_session.env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]

    def drained():      # the worker has taken everything the node kept
        with node._lock:
            return not any(node._pending.values())
    assert wait_until(drained, 120.0)
    with node._core_lock:   # the batch being fed, if any, is done
        pass
    assert node.overflow_dropped > 0, "the detector never lagged past the bound: the test proves nothing"
    assert max(fake.batch_sizes) <= max_pending, fake.batch_sizes
