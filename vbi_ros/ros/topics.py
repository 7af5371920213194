"""The contract topics (issue 2 table) as the live nodes see them.

Nodes use relative names (no leading slash) so ``-r __ns:=/bus042`` moves a whole vehicle into its
namespace; a bag records them with the leading slash of the root namespace.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TopicSpec:
    name: str          # relative ROS name
    kind: str          # "imu" | "odom" | "gps" | "truth" (the bag reader's Batch.kind)
    type_name: str     # ROS 2 type, e.g. "sensor_msgs/msg/Imu"
    axle: str | None = None


FRONT_IMU = TopicSpec("vehicle/front_axle/imu", "imu", "sensor_msgs/msg/Imu", "front")
REAR_IMU = TopicSpec("vehicle/rear_axle/imu", "imu", "sensor_msgs/msg/Imu", "rear")
GPS = TopicSpec("gps/fix", "gps", "sensor_msgs/msg/NavSatFix")
ODOM = TopicSpec("vehicle/odom", "odom", "nav_msgs/msg/Odometry")
TRUTH = TopicSpec("ground_truth/odom", "truth", "nav_msgs/msg/Odometry")

SENSOR_TOPICS = (FRONT_IMU, REAR_IMU, GPS, ODOM)
ALL_TOPICS = SENSOR_TOPICS + (TRUTH,)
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
