"""The data contract shared by bag/, ros/, detector/ and fleet/: topic names and types, the
:class:`Batch` record, and the :class:`TopicMap` that puts other topic names on the contract.

Contract topics (issue 2), by their short names:

============ ============================ ============================ =======
name         bag topic (root namespace)   ROS 2 type                   kind
============ ============================ ============================ =======
front_imu    /vehicle/front_axle/imu      sensor_msgs/msg/Imu          imu
rear_imu     /vehicle/rear_axle/imu       sensor_msgs/msg/Imu          imu
gps          /gps/fix                     sensor_msgs/msg/NavSatFix    gps
odom         /vehicle/odom                nav_msgs/msg/Odometry        odom
truth        /ground_truth/odom           nav_msgs/msg/Odometry        truth
============ ============================ ============================ =======

A topic map (the ``topics:`` section of ``detector.yaml``, ``--topic NAME=TOPIC`` on the
command line) says where each contract stream is found in a bag or on the ROS graph, e.g.
``front_imu=/imu_front/data``. Names without a leading slash are relative (the node resolves
them in its namespace; a bag records them under the root namespace ``/``).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from vbi_ros.errors import UserError

IMU = "sensor_msgs/msg/Imu"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
ODOMETRY = "nav_msgs/msg/Odometry"
CUSTOM_DATA_KEY = "vbi_ros"   # rosbag2 metadata custom_data key of the drive's truth and parameters (JSON)


@dataclass(frozen=True)
class TopicSpec:
    """One contract stream: short ``key``, relative ROS ``name``, reader ``kind``, ROS type."""

    key: str
    name: str
    kind: str
    type_name: str
    axle: str | None = None

    @property
    def bag_topic(self) -> str:
        return "/" + self.name


FRONT_IMU = TopicSpec("front_imu", "vehicle/front_axle/imu", "imu", IMU, "front")
REAR_IMU = TopicSpec("rear_imu", "vehicle/rear_axle/imu", "imu", IMU, "rear")
GPS = TopicSpec("gps", "gps/fix", "gps", NAVSATFIX)
ODOM = TopicSpec("odom", "vehicle/odom", "odom", ODOMETRY)
TRUTH = TopicSpec("truth", "ground_truth/odom", "truth", ODOMETRY)
SENSOR_SPECS = (FRONT_IMU, REAR_IMU, GPS, ODOM)
ALL_SPECS = SENSOR_SPECS + (TRUTH,)
SPECS = {s.key: s for s in ALL_SPECS}

FRONT_IMU_TOPIC = FRONT_IMU.bag_topic
REAR_IMU_TOPIC = REAR_IMU.bag_topic
GPS_TOPIC = GPS.bag_topic
ODOM_TOPIC = ODOM.bag_topic
TRUTH_TOPIC = TRUTH.bag_topic
#: bag topic -> message type of the contract, in tie-break order for equal stamps.
CONTRACT_TOPICS: dict[str, str] = {s.bag_topic: s.type_name for s in ALL_SPECS}
#: the topics the detector needs.
DETECTOR_TOPICS = tuple(s.bag_topic for s in SENSOR_SPECS)
IMU_TOPICS = (FRONT_IMU_TOPIC, REAR_IMU_TOPIC)


@dataclass
class Batch:
    """Consecutive messages of one topic. ``stamp_ns`` is header.stamp (not the log time);
    ``values`` holds contract arrays (``acc_z_mps2``, ``distance_m``, ``speed_mps``,
    ``latitude_deg``... and ``frame_id``); ``log_time_ns`` is the bag's log time, if known."""

    topic: str
    kind: str  # "imu" | "odom" | "gps" | "truth"
    stamp_ns: np.ndarray
    values: dict[str, object]
    log_time_ns: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.stamp_ns)

    def slice(self, i0: int, i1: int) -> Batch:
        """Messages ``i0:i1`` (per-message arrays sliced, scalars such as one frame_id kept)."""
        n = self.stamp_ns.shape
        vals = {k: (v[i0:i1] if isinstance(v, np.ndarray) and v.shape[:1] == n else v)
                for k, v in self.values.items()}
        log = self.log_time_ns[i0:i1] if self.log_time_ns is not None else None
        return Batch(self.topic, self.kind, self.stamp_ns[i0:i1], vals, log)

    def renamed(self, topic: str) -> Batch:
        return Batch(topic, self.kind, self.stamp_ns, self.values, self.log_time_ns)


def _spec_of(name: str) -> TopicSpec:
    """The contract stream called ``name``: a short key or its contract topic (with or without /)."""
    if name in SPECS:
        return SPECS[name]
    bare = name.lstrip("/")
    for s in ALL_SPECS:
        if s.name == bare:
            return s
    raise UserError(f"unknown contract topic {name!r} (one of {', '.join(SPECS)})")


@dataclass(frozen=True)
class TopicMap:
    """Contract key -> topic where that stream is found (relative or absolute ROS name)."""

    topics: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        clean: dict[str, str] = {}
        for name, topic in dict(self.topics).items():
            if not isinstance(topic, str) or not topic.strip("/ ") or any(c.isspace() for c in topic):
                raise UserError(f"topic map: {name} must be a topic name, got {topic!r}")
            clean[_spec_of(str(name)).key] = topic
        object.__setattr__(self, "topics", clean)

    @classmethod
    def parse(cls, items: Iterable[str] = (), base: TopicMap | Mapping[str, str] | None = None
              ) -> TopicMap:
        """``NAME=TOPIC`` strings (``--topic``) on top of ``base`` (a ``topics:`` section)."""
        out = dict(base.topics if isinstance(base, TopicMap) else (base or {}))
        for item in items:
            name, sep, topic = item.partition("=")
            if not sep or not name.strip():
                raise UserError(f"--topic {item!r}: expected NAME=TOPIC, e.g. front_imu=/imu_front/data")
            out[_spec_of(name.strip()).key] = topic.strip()
        return cls(out)

    def name(self, key: str) -> str:
        """The (possibly relative) ROS name of stream ``key`` (the node resolves it)."""
        return self.topics.get(key, SPECS[key].name)

    def bag_topic(self, contract_topic: str) -> str:
        """The bag topic holding ``contract_topic`` (relative names under the root namespace)."""
        spec = _spec_of(contract_topic)
        t = self.topics.get(spec.key)
        if t is None:
            return spec.bag_topic
        return t if t.startswith("/") else "/" + t

    def to_bag(self, contract_topics: Iterable[str]) -> dict[str, str]:
        """contract topic -> bag topic, refusing two streams read from one topic."""
        out = {t: self.bag_topic(t) for t in contract_topics}
        seen: dict[str, str] = {}
        for c, b in out.items():
            if b in seen:
                raise UserError(f"topic map: {seen[b]} and {c} both read {b}")
            seen[b] = c
        return out

    def is_identity(self, contract_topics: Iterable[str] = DETECTOR_TOPICS) -> bool:
        return all(self.bag_topic(t) == t for t in contract_topics)


def topic_map_from_config(doc: object) -> TopicMap:
    """The ``topics:`` section of a detector.yaml document (the node's params file, or a plain
    mapping of parameters); an empty map when there is none."""
    if isinstance(doc, Mapping):
        for value in doc.values():  # /**/detector_node: ros__parameters: ...
            if isinstance(value, Mapping) and isinstance(value.get("ros__parameters"), Mapping):
                doc = value["ros__parameters"]
                break
        section = doc.get("topics") if isinstance(doc, Mapping) else None
        if section is None:
            return TopicMap()
        if not isinstance(section, Mapping):
            raise UserError(f"topics: must map contract names to topics, got {section!r}")
        return TopicMap(dict(section))
    return TopicMap()
