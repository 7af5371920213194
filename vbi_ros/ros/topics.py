"""The contract topics (issue 2 table) as the live nodes see them.

Nodes use relative names (no leading slash) so ``-r __ns:=/bus042`` moves a whole vehicle into its
namespace; a bag records them with the leading slash of the root namespace.
"""
from __future__ import annotations

from vbi_ros.contract import ALL_SPECS as ALL_TOPICS
from vbi_ros.contract import FRONT_IMU, GPS, ODOM, REAR_IMU, TRUTH, TopicSpec  # noqa: F401 - the one contract
from vbi_ros.contract import SENSOR_SPECS as SENSOR_TOPICS  # noqa: F401

EVENTS_TOPIC = "bridge_events"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"


def by_bag_name(name: str) -> TopicSpec:
    """The spec of a bag topic (``/vehicle/odom`` or ``vehicle/odom``)."""
    bare = name.lstrip("/")
    for spec in ALL_TOPICS:
        if spec.name == bare:
            return spec
    raise KeyError(name)


def msg_class(type_name: str):
    """The rclpy message class of a ROS 2 type name (imports ROS)."""
    import importlib

    pkg, _, cls = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), cls)
