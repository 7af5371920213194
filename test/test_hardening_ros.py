"""Issue 11 on the live node (real DDS): malformed CDR on every input, the topic map as node
parameters (the front IMU on another topic), and events decided at the flush logged without a
NaN latency. The sample drive is played by sim_node in fast mode."""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import pytest
from ros_helpers import ros_session, wait_until  # noqa: F401

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "sample_drive"
REFS = REPO / "bags" / "references"
MALFORMED = [b"", b"\x00", b"\x00\x01\x00\x00garbage", b"\x00\x01\x00\x00" + b"\xff" * 40, b"\x07" * 400]


def test_live_node_malformed_cdr_topic_map_and_flush_events(ros_session):  # noqa: F811
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu, NavSatFix

    from vbi_ros.ros import qos
    from vbi_ros.ros.detector_node import DetectorNode
    from vbi_ros.ros.procs import node_command

    node = ros_session.add(DetectorNode(context=ros_session.context, parameter_overrides=[
        Parameter("references", value=[str(REFS)]),
        Parameter("topics.front_imu", value="imu_front/data"),   # the topic map, as detector.yaml topics:
        Parameter("flush_after_silence_s", value=2.0),
        Parameter("lossless", value=True)]))    # a loaded machine must not punch holes into the drive
    node.start_worker()
    pub_node = ros_session.add(rclpy.create_node("malformed_publisher", context=ros_session.context))
    pubs = [pub_node.create_publisher(t, name, qos.lossless_qos()) for t, name in
            ((Imu, "imu_front/data"), (Imu, "vehicle/rear_axle/imu"), (Odometry, "vehicle/odom"),
             (NavSatFix, "gps/fix"))]
    ros_session.spin()
    assert wait_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs), 60.0)
    for p in pubs:
        for raw in MALFORMED:
            p.publish(raw)      # serialized bytes straight onto the wire
    assert wait_until(lambda: node.decode_rejected >= 4 * len(MALFORMED) - 4, 60.0), node.decode_rejected
    cmd = node_command("sim_node", params={"bag": str(SAMPLE), "mode": "fast", "rate": 2.0, "lossless": True,
                                           "wait_for_subscribers": 1, "publish_truth": False}) + \
        ["-r", "vehicle/front_axle/imu:=imu_front/data"]
    res = subprocess.run(cmd, env=ros_session.env, capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    assert wait_until(lambda: node.events_published >= 4, 120.0), node.events_published
    assert node.detector_restarts == 0
    assert node.decode_rejected >= 4 * len(MALFORMED) - 4     # counted, not fatal (an empty one may pass)
    assert node.events_published == 4
    assert node.latencies_s and all(math.isfinite(x) for x in node.latencies_s), node.latencies_s
    # an event decided at the flush (end of input) has no arrival latency: not a NaN among the
    # latencies (before: logged as "event latency nan s" and kept in the list)
    from vbi_ros.detector.offline import detect_bag
    flushed = detect_bag(SAMPLE, node.detector.references, node.detector.config)[0]
    n = len(node.latencies_s)
    node._publish_event(flushed, None)
    assert len(node.latencies_s) == n and all(math.isfinite(x) for x in node.latencies_s)
