"""Record contract topics from a live graph into a rosbag2 MCAP (the pip wheels have no ``ros2 bag``).

Raw subscriptions hand over the serialized CDR; those bytes go unchanged into a rosbags
``Writer`` (rosbag2 version 9, MCAP storage, optional zstd chunk compression). The message log time
is the header stamp, as in the simulator's bags, so ``vbi-ros detect`` reads a recording exactly
like a simulated drive.
"""
from __future__ import annotations

import threading
from pathlib import Path

from rclpy.node import Node

from vbi_ros.bag.typestore import get_typestore
from vbi_ros.errors import BagError
from vbi_ros.ros import qos
from vbi_ros.ros.topics import ALL_TOPICS, by_bag_name, msg_class
from sim_node.playlist import header_stamp_ns

# a recorder has no latency budget: deep queues (5 s at 1 kHz) ride out a starved moment
_DEPTHS = {"imu": 5 * qos.IMU_DEPTH, "odom": 5 * qos.ODOM_DEPTH, "truth": 5 * qos.ODOM_DEPTH,
           "gps": 5 * qos.GPS_DEPTH}


def default_topics() -> list[str]:
    return [spec.name for spec in ALL_TOPICS]


class Recorder(Node):
    """Subscribes to ``topics`` (relative names resolve in the node's namespace) and writes ``path``."""

    def __init__(self, path: str | Path, topics: list[str] | None = None, compression: str | None = None,
                 **kwargs) -> None:
        super().__init__("vbi_recorder", **kwargs)
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already")
        topics = topics or default_topics()
        specs = []
        for name in topics:    # validate everything before anything is created on disk
            try:
                specs.append((name, by_bag_name(name)))
            except KeyError:
                raise BagError(f"--topics: {name} is not a contract topic "
                               f"({', '.join(s.name for s in ALL_TOPICS)})") from None
        if compression not in (None, "none", "zstd"):
            raise BagError(f"compression must be 'zstd' or 'none', got {compression!r}")
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._closed = False
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._pending: list = []
        store = get_typestore()
        self.counts: dict[str, int] = {}
        self._subs = []
        for name, spec in specs:
            topic = self.resolve_topic_name(name)   # namespace applied, as the bag will name it
            conn = self._writer.add_connection(topic, spec.type_name, typestore=store)
            self.counts[topic] = 0
            holder: list = []
            sub = self.create_subscription(msg_class(spec.type_name), name, self._make_callback(holder, conn, topic),
                                           qos.sensor_qos(_DEPTHS[spec.kind]), raw=True)
            holder.append(sub)
            self._subs.append(sub)
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._thread.start()

    def _make_callback(self, holder: list, conn, topic: str):
        def callback(raw: bytes) -> None:
            got_all = [raw]
            sub = holder[0]
            with sub.handle:
                while True:
                    got = sub.handle.take_message(sub.msg_type, True)
                    if got is None:
                        break
                    got_all.append(got[0])
            with self._lock:
                self._pending.append((conn, topic, got_all))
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
            for conn, topic, msgs in batch:
                write = self._writer.write
                for msg in msgs:
                    write(conn, header_stamp_ns(msg), msg)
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
