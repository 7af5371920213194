"""Twins of a bag in the other layouts real users have, written by the independent libraries:
an unchunked MCAP (mcap's ``Writer(use_chunking=False)``), a rosbag2 sqlite3 bag (rosbags'
``Writer`` with the SQLITE3 storage plugin) and copies with other topic names.

Messages are copied byte for byte (rosbags' AnyReader gives the raw CDR), with their log times.
Used by the tests and bench/bench_unchunked.py.
"""
from __future__ import annotations

from pathlib import Path


def _raw_messages(src):
    """(connections, iterator of (connection, log_time_ns, raw CDR)) of a rosbag2 bag."""
    from rosbags.highlevel import AnyReader

    from vbi_ros.bag.typestore import get_typestore

    reader = AnyReader([Path(src)], default_typestore=get_typestore())
    reader.open()
    return reader


def write_unchunked_mcap(src, dst, rename: dict[str, str] | None = None) -> Path:
    """``src`` (a rosbag2 bag) as one bare ``.mcap`` with every message outside chunks."""
    from mcap.writer import Writer

    from vbi_ros.bag.typestore import get_typestore

    store = get_typestore()
    rename = rename or {}
    dst = Path(dst)
    reader = _raw_messages(src)
    try:
        with open(dst, "wb") as fh:
            w = Writer(fh, use_chunking=False)
            w.start("ros2", "vbi_ros test twin")
            ids = {}
            for con in reader.connections:
                sid = w.register_schema(con.msgtype, "ros2msg",
                                        store.generate_msgdef(con.msgtype)[0].encode())
                ids[con.id] = w.register_channel(rename.get(con.topic, con.topic), "cdr", sid)
            for seq, (con, t, raw) in enumerate(reader.messages()):
                w.add_message(ids[con.id], t, bytes(raw), t, sequence=seq)
            w.finish()
    finally:
        reader.close()
    return dst


def write_rosbag2(src, dst, *, storage: str = "sqlite3", rename: dict[str, str] | None = None) -> Path:
    """``src`` rewritten by rosbags' Writer as a rosbag2 directory (``sqlite3`` or ``mcap``)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from vbi_ros.bag.typestore import get_typestore

    store = get_typestore()
    rename = rename or {}
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    reader = _raw_messages(src)
    try:
        with Writer(Path(dst), version=8, storage_plugin=plugin) as w:
            conns = {con.id: w.add_connection(rename.get(con.topic, con.topic), con.msgtype,
                                              typestore=store)
                     for con in reader.connections}
            for con, t, raw in reader.messages():
                w.write(conns[con.id], t, bytes(raw))
    finally:
        reader.close()
    return Path(dst)


def write_modified_mcap(src, dst, modify) -> Path:
    """``src`` as one zstd-chunked ``.mcap`` (mcap's Writer), each message's raw CDR passed
    through ``modify(topic, log_time_ns, bytearray)`` (in place); log times kept as recorded."""
    from mcap.writer import CompressionType, Writer

    from vbi_ros.bag.typestore import get_typestore

    store = get_typestore()
    dst = Path(dst)
    reader = _raw_messages(src)
    try:
        with open(dst, "wb") as fh:
            w = Writer(fh, compression=CompressionType.ZSTD)
            w.start("ros2", "vbi_ros test twin")
            ids = {}
            for con in reader.connections:
                sid = w.register_schema(con.msgtype, "ros2msg",
                                        store.generate_msgdef(con.msgtype)[0].encode())
                ids[con.id] = w.register_channel(con.topic, "cdr", sid)
            for seq, (con, t, raw) in enumerate(reader.messages()):
                data = bytearray(raw)
                modify(con.topic, t, data)
                w.add_message(ids[con.id], t, bytes(data), t, sequence=seq)
            w.finish()
    finally:
        reader.close()
    return dst


def write_restamped_mcap(src, dst, shift_ns) -> Path:
    """``src`` whose header stamps are moved by ``shift_ns(topic, log_time_ns) -> int`` while the
    log times stay as recorded (a sensor clock stepping while the recorder's clock does not).
    The stamp is the first field after the CDR encapsulation header (int32 sec, uint32 nanosec)."""
    import struct

    def restamp(topic, t, data):
        sec, nsec = struct.unpack_from("<iI", data, 4)
        stamp = sec * 1_000_000_000 + nsec + int(shift_ns(topic, t))
        struct.pack_into("<iI", data, 4, stamp // 1_000_000_000, stamp % 1_000_000_000)

    return write_modified_mcap(src, dst, restamp)
