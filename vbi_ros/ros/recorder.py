"""Record topics from a live graph into a rosbag2 MCAP (the pip wheels have no ``ros2 bag``).

Any topic: the contract topics by their known types, any other (``bridge_events``,
``/diagnostics``, ``/tf_static``, ...) by the type the graph advertises, subscribed as soon as a
publisher appears. Raw subscriptions hand over the serialized CDR; those bytes go unchanged into a
rosbags ``Writer`` (rosbag2 version 9, MCAP storage, optional zstd chunk compression), as
``ros2 bag record`` would write them: each topic with the QoS profiles its publishers offer
(``offered_qos_profiles``, and subscribed with QoS compatible with all of them: reliable /
transient local only if every publisher is), chunks with their CRC-32, ``ros_distro: jazzy``.
The log time of the contract sensor topics is the header stamp, as in the simulator's bags, so
``vbi-ros detect`` reads a recording exactly like a simulated drive; other topics are logged at
their receive time (rosbag2's rule).
"""
from __future__ import annotations

import os
import threading
import time
import zlib
from pathlib import Path

from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter, write_uint32

from sim_node.playlist import header_stamp_ns
from vbi_ros.bag.typestore import get_typestore
from vbi_ros.errors import BagError
from vbi_ros.ros import qos
from vbi_ros.ros.topics import ALL_TOPICS, by_bag_name, msg_class

ROS_DISTRO = "jazzy"
# a recorder has no latency budget: deep queues (5 s at 1 kHz) ride out a starved moment
_DEPTHS = {"imu": 5 * qos.IMU_DEPTH, "odom": 5 * qos.ODOM_DEPTH, "truth": 5 * qos.ODOM_DEPTH,
           "gps": 5 * qos.GPS_DEPTH}
OTHER_DEPTH = 1000
_CHUNK_CRC_AT = 1 + 8 + 3 * 8     # opcode, record length, start/end time, uncompressed size


def default_topics() -> list[str]:
    return [spec.name for spec in ALL_TOPICS]


class _CrcMcapStorage(McapWriter):
    """rosbags' MCAP storage with the CRC-32 of every chunk's records (rosbags writes 0, "not
    computed") and ``ros_distro: jazzy`` in the embedded rosbag2 metadata."""

    def close_chunk(self) -> None:
        records, at = self.chunk.bio.getvalue(), self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        self.bio.seek(at + _CHUNK_CRC_AT)
        write_uint32(self.bio, zlib.crc32(records))
        self.bio.seek(end)

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata.replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}"))


class _Rosbag2Writer(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CrcMcapStorage}

    def close(self) -> None:
        super().close()
        meta = Path(self.metapath)
        text = meta.read_text(encoding="utf-8").replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}")
        tmp = meta.with_suffix(".yaml.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, meta)


def _rosbags_qos(p) -> Qos:
    """rclpy QoSProfile -> rosbags Qos (same enum values as rmw)."""
    def t(duration) -> QosTime:
        sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)
    return Qos(QosHistory(int(p.history)), int(p.depth), QosReliability(int(p.reliability)),
               QosDurability(int(p.durability)), t(p.deadline), t(p.lifespan), QosLiveliness(int(p.liveliness)),
               t(p.liveliness_lease_duration), bool(p.avoid_ros_namespace_conventions))


def subscription_qos(offered: list, depth: int) -> QoSProfile:
    """QoS that matches every offered profile: reliable / transient local only if all are; reliable
    volatile publishers (sim_node ``lossless``) get keep all, so a recording never drops a sample a
    reliable publisher would resend (the publisher waits while the recorder lags)."""
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    keep_all = reliable and not latched
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _register_type(store, type_name: str) -> None:
    """Make a type rosbags' store does not know (our own interfaces) known from its installed
    ``share/<pkg>/msg/<Name>.msg`` on AMENT_PREFIX_PATH."""
    if type_name in store.types:
        return
    from rosbags.typesys import get_types_from_msg
    pkg, _, name = type_name.split("/")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        path = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            store.register(get_types_from_msg(path.read_text(encoding="utf-8"), type_name))
            return
    raise BagError(f"{type_name}: no message definition found (share/{pkg}/msg/{name}.msg on AMENT_PREFIX_PATH)")


class Recorder(Node):
    """Subscribes to ``topics`` (relative names resolve in the node's namespace) and writes ``path``."""

    def __init__(self, path: str | Path, topics: list[str] | None = None, compression: str | None = None,
                 **kwargs) -> None:
        super().__init__("vbi_recorder", **kwargs)
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already")
        if compression not in (None, "none", "zstd"):
            raise BagError(f"compression must be 'zstd' or 'none', got {compression!r}")
        names = list(topics or default_topics())
        if not names or any(not n.strip() for n in names):
            raise BagError("--topics: empty topic name")
        try:
            self._wanted = {self.resolve_topic_name(n): n for n in names}   # namespace applied, as in the bag
        except (NameValidationException, RuntimeError, ValueError) as exc:   # an invalid topic name
            raise BagError(f"--topics: {exc}") from None
        self._writer = _Rosbag2Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._closed = False
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._pending: list = []
        self._store = get_typestore()
        self.counts: dict[str, int] = {}
        self._subs = []
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._thread.start()
        self.discover()

    @property
    def missing(self) -> list[str]:
        """Requested topics not subscribed yet (no publisher seen)."""
        return [t for t in self._wanted if t not in self.counts]

    def discover(self) -> None:
        """Subscribe to every requested topic that now has a publisher (called periodically)."""
        if not self.missing:
            return
        advertised = dict(self.get_topic_names_and_types())
        for topic in self.missing:
            try:
                spec = by_bag_name(topic)
            except KeyError:
                spec = None
            types = advertised.get(topic)
            if not types:
                continue
            type_name = spec.type_name if spec is not None else types[0]
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue
            self._subscribe(topic, type_name, spec, offered)

    def _subscribe(self, topic: str, type_name: str, spec, offered: list) -> None:
        _register_type(self._store, type_name)
        with self._lock:
            conn = self._writer.add_connection(topic, type_name, typestore=self._store,
                                               offered_qos_profiles=[_rosbags_qos(p) for p in offered])
        self.counts[topic] = 0
        depth = _DEPTHS[spec.kind] if spec is not None else OTHER_DEPTH
        stamp = header_stamp_ns if spec is not None else None
        holder: list = []
        sub = self.create_subscription(msg_class(type_name), topic, self._make_callback(holder, conn, topic, stamp),
                                       subscription_qos(offered, depth), raw=True)
        holder.append(sub)
        self._subs.append(sub)

    def _make_callback(self, holder: list, conn, topic: str, stamp):
        def callback(raw: bytes) -> None:
            got_all = [raw]
            sub = holder[0]
            with sub.handle:
                while True:
                    got = sub.handle.take_message(sub.msg_type, True)
                    if got is None:
                        break
                    got_all.append(got[0])
            now = time.time_ns()
            with self._lock:
                self._pending.append((conn, topic, [(stamp(m) if stamp else now, m) for m in got_all]))
            self._wake.set()
        return callback

    def _write_loop(self) -> None:
        """Writer thread: the executor only drains the DDS queues, the (slower) bag writing happens
        here, so a busy moment never leaves samples to overflow the bounded reader history."""
        while True:
            self._wake.wait(0.05)
            self._wake.clear()
            with self._lock:
                batch, self._pending = self._pending, []
                write = self._writer.write
                for conn, topic, msgs in batch:
                    for t, msg in msgs:
                        write(conn, t, msg)
                    self.counts[topic] += len(msgs)
            if self._stopping.is_set():
                with self._lock:
                    if not self._pending:
                        return

    def close(self) -> dict[str, int]:
        """Write what is still pending and close the bag (idempotent)."""
        if not self._closed:
            self._closed = True
            self._stopping.set()
            self._wake.set()
            self._thread.join()
            self._writer.close()
        return dict(self.counts)
