"""The one rosbags typestore of ROS 2 Jazzy message types used by the bag writer and reader."""
from __future__ import annotations

from functools import lru_cache

from rosbags.typesys import Stores
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from vbi_ros.contract import IMU, NAVSATFIX, ODOMETRY

STRING = "std_msgs/msg/String"
CLOCK = "rosgraph_msgs/msg/Clock"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

#: Message types this project writes or reads (all in the stock Jazzy store).
MSGTYPES: tuple[str, ...] = (IMU, NAVSATFIX, ODOMETRY, STRING, CLOCK, DIAGNOSTIC_ARRAY)


@lru_cache(maxsize=1)
def get_typestore() -> Typestore:
    """The cached ROS 2 Jazzy typestore (sensor_msgs, nav_msgs, std_msgs, rosgraph_msgs, diagnostic_msgs)."""
    store = _rosbags_typestore(Stores.ROS2_JAZZY)
    missing = [t for t in MSGTYPES if t not in store.types]
    if missing:  # pragma: no cover - a rosbags release without them
        raise RuntimeError(f"rosbags Jazzy typestore lacks {missing}")
    return store


def msg_class(msgtype: str):
    """The rosbags message class of ``msgtype`` (e.g. ``sensor_msgs/msg/Imu``)."""
    return get_typestore().types[msgtype]
