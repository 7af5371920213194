"""Static TF of the sensor frames from the vehicle set-up (``/tf_static``, REP 105 names).

``base_link`` is the body's centre of gravity (the half-car model's reference point, paper Table I);
x forward, z up. ``front_axle`` is ``d1_m`` ahead of it, ``rear_axle`` ``d2_m`` behind it (the
IMU topics' frame ids), ``gps`` above the front axle (the simulator's antenna). Heights are not
part of the vehicle set-up and are left 0. Published once, reliable + transient local (depth 1),
as tf2's static broadcaster does, so a late subscriber still gets it. tf2_msgs is not among the
ROS 2 wheels: ``.ci/build_interfaces`` builds it (upstream definition); without it no TF is sent
and the node says so once.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

TF_STATIC_TOPIC = "/tf_static"
BASE_FRAME = "base_link"


def tf_static_qos() -> QoSProfile:
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def sensor_offsets_m(vehicle) -> dict[str, tuple[float, float, float]]:
    """Child frame -> (x, y, z) relative to base_link, m."""
    return {"front_axle": (float(vehicle.d1_m), 0.0, 0.0), "rear_axle": (-float(vehicle.d2_m), 0.0, 0.0),
            "gps": (float(vehicle.d1_m), 0.0, 0.0)}


def tf_message_type():
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


def static_transforms(msg_cls, vehicle, stamp, prefix: str = ""):
    """A TFMessage of :func:`sensor_offsets_m` (identity rotations); ``prefix`` namespaces the
    frame ids (e.g. ``bus042/``) for several vehicles on one graph."""
    from geometry_msgs.msg import TransformStamped

    out = msg_cls()
    for child, (x, y, z) in sensor_offsets_m(vehicle).items():
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = prefix + BASE_FRAME
        t.child_frame_id = prefix + child
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = x, y, z
        t.transform.rotation.w = 1.0
        out.transforms.append(t)
    return out
