"""The typed bridge event (``vbi_ros_interfaces/msg/BridgeEvent``) beside the JSON line.

``event_format`` (detector_node parameter): ``json`` = std_msgs/String on ``bridge_events`` (the
JSON line of ``vbi-ros detect``), ``typed`` = vbi_ros_interfaces/BridgeEvent on
``bridge_events_typed``, ``both``. The interface package is built separately (colcon, see
``.ci/build_interfaces``); when it is not installed the node falls back to JSON with one warning.
"""
from __future__ import annotations

import math

FORMATS = ("json", "typed", "both")
TYPED_TOPIC = "bridge_events_typed"


def bridge_event_type():
    """The message class, or None when vbi_ros_interfaces is not built/installed."""
    try:
        from vbi_ros_interfaces.msg import BridgeEvent
    except ImportError:
        return None
    return BridgeEvent


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def to_message(msg_cls, event):
    """A ``vbi_ros_interfaces/BridgeEvent`` with the fields of a core BridgeEvent."""
    m = msg_cls()
    for name in ("schema", "vehicle_id", "bridge_id", "event", "event_id", "pass_id", "method", "ends_source"):
        setattr(m, name, str(getattr(event, name, "") or ""))
    m.stamp.sec, m.stamp.nanosec = divmod(int(event.stamp_ns), 1_000_000_000)
    for name in ("odom_m", "latitude", "longitude", "score", "gps_offset_m", "speed_mps"):
        setattr(m, name, _float(getattr(event, name, math.nan)))
    ind = getattr(event, "indicator", None)
    m.peak_frequency_hz = _float(ind.get("peak_frequency_hz")) if isinstance(ind, dict) and ind.get("ok") else math.nan
    return m
