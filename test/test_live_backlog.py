"""The live node's feed of a backlog: one batch holding the end of one drive and the start of the
next (soak pass 79), fed the node's way (odometry, GPS, then the IMUs), gives the events of the
two drives alone. The node is real (rclpy), its input injected as the CDR bytes DDS delivers."""
from __future__ import annotations

import numpy as np
import pytest

from fakes import ncc_align
from ros_helpers import ros_session  # noqa: F401
from test_detector_stream import TOPIC_FRONT, TOPIC_GPS, TOPIC_ODOM, TOPIC_REAR, _two_drives, run, synth_reference, make_drive

pytestmark = pytest.mark.ros

_NODE_STREAM = {TOPIC_FRONT: "front", TOPIC_REAR: "rear", TOPIC_ODOM: "odom", TOPIC_GPS: "gps"}


def _messages(batches) -> dict[str, list[bytes]]:
    """Every batch serialised, per node stream, in arrival order."""
    from vbi_ros.bag.cdr import encode_imu, encode_navsatfix, encode_odometry

    out: dict[str, list[bytes]] = {name: [] for name in _NODE_STREAM.values()}
    for b in batches:
        name = _NODE_STREAM[b.topic]
        if name in ("front", "rear"):
            rows = encode_imu(b.stamp_ns, b.values["acc_z_mps2"], f"{name}_axle", 1e-4)
        elif name == "odom":
            rows = encode_odometry(b.stamp_ns, b.values["distance_m"], b.values["speed_mps"], "odom", "base_link")
        else:
            rows = encode_navsatfix(b.stamp_ns, b.values["latitude_deg"], b.values["longitude_deg"],
                                    np.zeros(len(b.stamp_ns)), "gps", 3.0)
        out[name] += [r.tobytes() for r in rows]
    return out


def test_backlog_over_an_odometer_reset_gives_both_drives_events_live(ros_session):
    from rclpy.parameter import Parameter

    from vbi_ros.detector.core import Detector
    from vbi_ros.ros.detector_node import DetectorNode

    ref = synth_reference(make_drive(speed_mps=10.0, seed=1))
    d1, d2, both = _two_drives()
    alone = [e.to_json() for d in (d1, d2) for e in run(d, [ref])[0]]
    assert len(alone) == 4
    node = ros_session.add(DetectorNode(detector_factory=lambda: Detector([ref], align=ncc_align),
                                        context=ros_session.context,
                                        parameter_overrides=[Parameter("max_pending_messages", value=100_000)]))
    published: list[str] = []
    publish = node._publish_event
    node._publish_event = lambda e, arrival: (published.append(e.to_json()), publish(e, arrival))
    for name, msgs in _messages(both).items():
        node._append(name, msgs)
    node.process()          # the whole backlog in one batch per stream
    node.finish()
    diag = node.detector.diagnostics()
    assert published == alone, diag
    assert diag["stream_breaks"] == 1 and diag["front_samples_in"] == d1.t_ns.size + d2.t_ns.size, diag
