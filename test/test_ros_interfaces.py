"""The typed event, static TF and /diagnostics levels over real DDS (detector_node in-process,
detection core replaced by a stand-in: these check the node's outputs, not the detection)."""
from __future__ import annotations

import json
import time

import pytest

from ros_helpers import ros_session, wait_until  # noqa: F401

pytestmark = pytest.mark.ros


class QuietDetector:
    """Core stand-in: no events of its own; counters for the diagnostics."""

    def feed_imu(self, axle, stamp_ns, acc):
        return []

    def feed_odom(self, stamp_ns, distance_m, speed_mps):
        return []

    def feed_gps(self, stamp_ns, lat, lon):
        return []

    def flush(self):
        return []

    def diagnostics(self):
        return {}


def _event(**kw):
    from vbi_ros.detector.events import BridgeEvent
    d = dict(bridge_id="B1", event="exit", stamp_ns=1_767_225_600_123_456_789, odom_m=80.004, latitude=48.1,
             longitude=11.5, score=0.93, method="fingerprint", gps_offset_m=-6.2, vehicle_id="bus042",
             speed_mps=14.0, indicator={"ok": True, "peak_frequency_hz": 4.25})
    d.update(kw)
    return BridgeEvent(**d)


def _node(session, **params):
    from rclpy.parameter import Parameter

    from vbi_ros.ros.detector_node import DetectorNode
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return session.add(DetectorNode(detector_factory=QuietDetector, context=session.context,
                                    parameter_overrides=overrides))


def test_typed_event_is_echoed_beside_the_json_line(ros_session):
    pytest.importorskip("vbi_ros_interfaces.msg", reason="vbi_ros_interfaces not built (.ci/build_interfaces)")
    import rclpy
    from std_msgs.msg import String
    from vbi_ros_interfaces.msg import BridgeEvent as BridgeEventMsg

    from vbi_ros.ros import qos

    node = _node(ros_session, event_format="both")
    assert node.event_format == "both"
    typed, lines = [], []
    sub = ros_session.add(rclpy.create_node("echo", context=ros_session.context))
    sub.create_subscription(BridgeEventMsg, "bridge_events_typed", typed.append, qos.events_qos())
    sub.create_subscription(String, "bridge_events", lambda m: lines.append(json.loads(m.data)), qos.events_qos())
    ros_session.spin()
    ev = _event()
    assert wait_until(lambda: node.typed_pub.get_subscription_count() >= 1, 10.0)
    node._publish_event(ev, None)
    assert wait_until(lambda: typed and lines, 10.0)
    m, line = typed[0], lines[0]
    assert (m.bridge_id, m.event, m.vehicle_id, m.method, m.event_id) == ("B1", "exit", "bus042", "fingerprint",
                                                                          ev.event_id) and m.event_id
    assert m.stamp.sec * 1_000_000_000 + m.stamp.nanosec == ev.stamp_ns == line["stamp_ns"]
    assert (m.odom_m, m.score, m.gps_offset_m, m.peak_frequency_hz) == (80.004, 0.93, -6.2, 4.25)
    assert m.schema == line["schema"] and m.pass_id == line["pass_id"]


def test_without_the_interface_package_events_stay_json(ros_session, monkeypatch):
    import rclpy
    from std_msgs.msg import String

    from vbi_ros.ros import qos, typed_events
    monkeypatch.setattr(typed_events, "bridge_event_type", lambda: None)   # as when it is not built
    node = _node(ros_session, event_format="typed")
    assert node.event_format == "json" and node.typed_pub is None
    lines = []
    sub = ros_session.add(rclpy.create_node("echo", context=ros_session.context))
    sub.create_subscription(String, "bridge_events", lambda m: lines.append(json.loads(m.data)), qos.events_qos())
    ros_session.spin()
    node._publish_event(_event(event="entry", indicator=None), None)
    assert wait_until(lambda: lines, 10.0)
    assert lines[0]["event"] == "entry" and lines[0]["bridge_id"] == "B1"
    assert node.diagnostics_dict()["event_format"] == "json"


def test_static_tf_of_the_sensor_frames_reaches_a_late_subscriber(ros_session):
    pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs not built (.ci/build_interfaces)")
    import rclpy
    from tf2_msgs.msg import TFMessage

    from vbi_ros.params import VehicleParams
    from vbi_ros.ros.tf_frames import tf_static_qos
    _node(ros_session)
    ros_session.spin()
    time.sleep(0.5)
    got = []
    late = ros_session.add(rclpy.create_node("tf_listener", context=ros_session.context))
    late.create_subscription(TFMessage, "/tf_static", got.append, tf_static_qos())
    assert wait_until(lambda: got, 10.0), "no /tf_static for a late subscriber"
    tf = {t.child_frame_id: t for t in got[0].transforms}
    v = VehicleParams()
    assert set(tf) == {"front_axle", "rear_axle", "gps"}
    assert all(t.header.frame_id == "base_link" and t.transform.rotation.w == 1.0 for t in tf.values())
    assert tf["front_axle"].transform.translation.x == v.d1_m and tf["rear_axle"].transform.translation.x == -v.d2_m
    assert tf["front_axle"].transform.translation.x - tf["rear_axle"].transform.translation.x == v.wheelbase_m
    assert tf["gps"].transform.translation.x == v.d1_m


def _imu(stamp_ns: int, frame: str):
    from sensor_msgs.msg import Imu
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.header.frame_id = frame
    m.linear_acceleration.z = 9.81
    return m


def _odom(stamp_ns: int, x: float):
    from nav_msgs.msg import Odometry
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.header.frame_id, m.child_frame_id = "odom", "base_link"
    m.pose.pose.position.x, m.twist.twist.linear.x = x, 10.0
    return m


def test_diagnostics_ok_then_warn_on_drops_then_error_when_an_imu_falls_silent(ros_session):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu

    from vbi_ros.ros import qos
    node = _node(ros_session, diagnostics_period_s=0.25, silent_error_s=0.6)
    node.start_worker()
    levels = []
    src = ros_session.add(rclpy.create_node("sensors", context=ros_session.context))
    src.create_subscription(DiagnosticArray, "/diagnostics",
                            lambda m: levels.extend((ord(s.level), s.message) for s in m.status), 10)
    front = src.create_publisher(Imu, "vehicle/front_axle/imu", qos.sensor_qos(1000))
    rear = src.create_publisher(Imu, "vehicle/rear_axle/imu", qos.sensor_qos(1000))
    odom = src.create_publisher(Odometry, "vehicle/odom", qos.sensor_qos(200))
    ros_session.spin()
    assert wait_until(lambda: front.get_subscription_count() and rear.get_subscription_count()
                      and odom.get_subscription_count(), 10.0)
    t0 = 1_767_225_600_000_000_000
    period = 5_000_000                          # 200 Hz, 5 ms

    def play(k0: int, k1: int, front_on=True, skip=()):
        for k in range(k0, k1):
            t = t0 + k * period
            if front_on and k not in skip:
                front.publish(_imu(t, "front_axle"))
            rear.publish(_imu(t, "rear_axle"))
            if k % 4 == 0:
                odom.publish(_odom(t, 0.05 * k))
            time.sleep(0.004)

    def phase(k0, k1, **kw):
        n = len(levels)
        play(k0, k1, **kw)
        return levels[n:]

    ok = phase(0, 300)                                           # 1.2 s of clean input
    warn = phase(300, 450, skip=set(range(330, 340)))            # 10 front samples lost
    err = phase(450, 800, front_on=False)                        # front IMU dead, the rest flows
    node.stop_worker()
    assert any(lv == DiagnosticStatus.OK[0] and msg == "running" for lv, msg in ok), ok
    assert any(lv == DiagnosticStatus.WARN[0] and "front IMU samples dropped" in msg for lv, msg in warn), warn
    assert any(lv == DiagnosticStatus.ERROR[0] and "front input silent" in msg for lv, msg in err), err
    assert not any(lv == DiagnosticStatus.ERROR[0] for lv, _ in ok + warn), ok + warn


def test_health_levels_follow_the_counters():
    from vbi_ros.ros.health import ERROR, OK, WARN, Health
    h = Health(silent_error_s=1.0)
    flowing = {"front": 0.01, "rear": 0.01, "odom": 0.02, "gps": 0.1}
    base = {"front.dropped": 0, "core.passes_rejected": 0, "core.gps_no_fix": 0}
    assert h.assess(base, flowing, 2) == (OK, "running")
    assert h.assess({**base, "front.dropped": 7}, flowing, 2)[0] == WARN
    assert h.assess({**base, "front.dropped": 7}, flowing, 2) == (OK, "running")       # no new drops
    lvl, msg = h.assess({**base, "front.dropped": 7, "core.passes_rejected": 1}, flowing, 2)
    assert lvl == WARN and "reference did not fit" in msg
    lvl, msg = h.assess({**base, "front.dropped": 7, "core.passes_rejected": 1, "core.gps_no_fix": 3},
                        {**flowing, "gps": 5.0}, 2)
    assert lvl == WARN and "GPS without fix" in msg and "GPS silent" in msg
    lvl, msg = h.assess(base, {**flowing, "rear": 2.5}, 2)
    assert lvl == ERROR and "rear input silent for 2.5 s" in msg
    assert h.assess(base, {k: 30.0 for k in flowing}, 2) == (OK, "idle: no input")     # vehicle off
    assert h.assess(base, {k: None for k in flowing}, 0) == (WARN, "no references loaded")
    wrong = {**base, "core.vehicle_mismatch": "the axles show a wheelbase of 6.00 m, configured 3.75 m"}
    for _ in range(2):                       # a set-up to correct: it stays WARN, unlike a counter
        lvl, msg = h.assess(wrong, flowing, 2)
        assert lvl == WARN and "vehicle mismatch: the axles show a wheelbase of 6.00 m" in msg
    assert h.assess({**base, "core.vehicle_mismatch": ""}, flowing, 2) == (OK, "running")


def test_record_writes_bridge_events_and_diagnostics_with_qos_crcs_and_distro(ros_session, tmp_path):
    import sys

    import yaml

    from vbi_ros.ros import procs
    node = _node(ros_session, diagnostics_period_s=0.2)
    node.start_worker()
    ros_session.spin()
    bag = tmp_path / "events_bag"
    rec = procs.start([sys.executable, "-m", "vbi_ros.cli", "record", "-o", str(bag), "--duration", "6", "--quiet",
                       "--topics", "bridge_events", "/diagnostics", "bridge_events_typed", "/never/published"],
                      ros_session.env, tmp_path / "rec.log")
    try:
        assert wait_until(lambda: node.events_pub.get_subscription_count() >= 1, 15.0), \
            (tmp_path / "rec.log").read_text()
        sent = [_event(stamp_ns=1_767_225_600_000_000_000 + k * 10**9, event=("entry", "exit")[k % 2])
                for k in range(4)]
        for ev in sent:
            node._publish_event(ev, None)
        assert rec.wait(timeout=30) == 0, (tmp_path / "rec.log").read_text()
    finally:
        procs.stop(rec)
        node.stop_worker()
    assert "no publisher appeared on /never/published" in (tmp_path / "rec.log").read_text()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    ev_meta = topics["/bridge_events"]
    assert ev_meta["topic_metadata"]["type"] == "std_msgs/msg/String" and ev_meta["message_count"] == 4
    offered = ev_meta["topic_metadata"]["offered_qos_profiles"]
    offered = yaml.safe_load(offered) if isinstance(offered, str) else offered
    assert offered and offered[0]["reliability"] in (1, "reliable"), offered
    assert offered[0]["durability"] in (1, "transient_local"), offered          # what the node offers
    assert topics["/diagnostics"]["message_count"] >= 3
    # the events decode back to what was published, in order
    from rosbags.highlevel import AnyReader
    from vbi_ros.bag.typestore import get_typestore
    with AnyReader([bag], default_typestore=get_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == "/bridge_events"]
        got = [json.loads(reader.deserialize(raw, c.msgtype).data) for c, _, raw in reader.messages(conns)]
    assert [g["event_id"] for g in got] == [e.event_id for e in sent]
    if "/bridge_events_typed" in topics:
        assert topics["/bridge_events_typed"]["message_count"] == 4
    # chunk CRCs are written and right (the mcap reader checks them)
    from mcap.reader import make_reader
    mcap_file = next(bag.glob("*.mcap"))
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        n = sum(1 for _ in reader.iter_messages())
    assert n == meta["message_count"]
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    with open(mcap_file, "rb") as fh:    # validate_crcs: a chunk whose records do not match its CRC raises
        crcs = [r.uncompressed_crc for r in StreamReader(fh, emit_chunks=True, validate_crcs=True).records
                if isinstance(r, Chunk)]
    assert crcs and all(c != 0 for c in crcs), crcs
