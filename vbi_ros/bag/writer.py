"""``Drive`` -> rosbag2 MCAP directory (the bag topics of issue 2), written with rosbags.

Message payloads are built for whole arrays at once by :mod:`vbi_ros.bag.cdr` (template
serialised by rosbags, stamps and values patched in with numpy); the container (MCAP chunks,
message indexes, summary, ``metadata.yaml``, rosbag2 version 9) is rosbags' writer, with its
MCAP storage extended to take whole chunks at once (same bytes as its per-message loop, plus
chunk CRC-32s, and zstd frames with content checksums). Optional zstd chunk compression is
rosbags' ``CompressionMode.STORAGE``.

Bridge truth and drive parameters go in rosbag2 ``custom_data["vbi_ros"]`` (a JSON string, see
:func:`drive_custom_data`); rosbags also copies ``custom_data`` into the MCAP ``rosbag2``
metadata record, so a bare ``.mcap`` carries it too (:func:`vbi_ros.bag.reader.bag_info`).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import zlib
from collections import defaultdict
from collections.abc import Callable
from io import BytesIO
from pathlib import Path
from typing import Any, cast

import numpy as np

if sys.version_info >= (3, 14):  # the zstd module rosbags itself uses
    from compression import zstd as _zstd
else:
    from backports import zstd as _zstd
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import (
    McapWriter,
    PendingChunk,
    write_record,
    write_string,
    write_uint16,
    write_uint32,
    write_uint64,
)

from vbi_ros.bag import cdr
from vbi_ros.bag.msgdefs import connection_definition
from vbi_ros.contract import (
    CONTRACT_TOPICS,
    CUSTOM_DATA_KEY,
    FRONT_IMU_TOPIC,
    GPS_TOPIC,
    ODOM_TOPIC,
    REAR_IMU_TOPIC,
    TRUTH_TOPIC,
)
from vbi_ros.drive import Drive
from vbi_ros.errors import BagError
from vbi_ros.params import GRAVITY_MPS2

CUSTOM_DATA_VERSION = 1
COMPRESSIONS = (None, "none", "zstd")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "__dataclass_fields__"):
        return {k: getattr(obj, k) for k in obj.__dataclass_fields__}
    return str(obj)


def drive_custom_data(drive: Drive) -> str:
    """The ``custom_data["vbi_ros"]`` JSON: format version, sampling, wheelbase, bridge truth
    (chainage of entry/exit supports), sensor sigmas and ``drive.metadata``."""
    doc = {
        "version": CUSTOM_DATA_VERSION,
        "t0_ns": int(drive.t0_ns),
        "fs_hz": float(drive.fs_hz),
        "wheelbase_m": float(drive.wheelbase_m),
        "gravity_mps2": float(_gravity(drive)),
        "bridges": [{"bridge_id": b.bridge_id, "entry_chainage_m": float(b.entry_chainage_m),
                     "exit_chainage_m": float(b.exit_chainage_m)} for b in drive.bridges],
        "imu_sigma_mps2": {"front": float(drive.imu.sigma_front_mps2),
                           "rear": float(drive.imu.sigma_rear_mps2)},
        "gps_sigma_m": float(drive.gps.sigma_m),
        "metadata": drive.metadata,
    }
    return json.dumps(doc, default=_jsonable, allow_nan=True)


def _gravity(drive: Drive) -> float:
    g = drive.metadata.get("gravity_mps2", GRAVITY_MPS2) if drive.metadata else GRAVITY_MPS2
    try:
        g = float(g)
    except (TypeError, ValueError):
        raise BagError(f"drive.metadata['gravity_mps2'] must be a number, got {g!r}") from None
    if not math.isfinite(g):
        raise BagError(f"drive.metadata['gravity_mps2'] must be finite, got {g!r}")
    return g


def _series(name: str, t_s: np.ndarray, **cols: np.ndarray) -> None:
    """Check one time series: 1-D finite non-decreasing times, columns of the same length."""
    t = np.asarray(t_s)
    if t.ndim != 1:
        raise BagError(f"drive.{name}.t_s must be 1-D, got shape {t.shape}")
    if t.size and not np.isfinite(t).all():
        raise BagError(f"drive.{name}.t_s contains NaN/inf")
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise BagError(f"drive.{name}.t_s is not non-decreasing")
    for col, values in cols.items():
        if np.shape(values) != t.shape:
            raise BagError(f"drive.{name}.{col} has shape {np.shape(values)}, "
                           f"expected {t.shape} like drive.{name}.t_s")


def _stamps(drive: Drive, name: str, t_s: np.ndarray) -> np.ndarray:
    stamps = drive.stamp_ns(t_s)
    if stamps.size and (stamps.min() < 0 or stamps.max() // cdr.NS_PER_S >= 2**31):
        raise BagError(f"drive.{name}: stamps t0_ns + t_s must lie in [0, 2**31) s, "
                       f"got {stamps.min()}..{stamps.max()} ns")
    return stamps


Rows = Callable[[int, int], np.ndarray]
"""A lazy message array: ``rows(i0, i1)`` -> serialised messages i0..i1-1, uint8 ``[n, size]``."""


def _lazy(encode: Callable[..., np.ndarray], columns: list[np.ndarray], *args) -> Rows:
    return lambda i0, i1: encode(*(c[i0:i1] for c in columns), *args)


def encode_drive(drive: Drive) -> dict[str, tuple[np.ndarray, Rows]]:
    """topic -> (stamp_ns int64[n], lazy serialised messages) for every contract topic.

    Validates the drive's arrays (BagError naming the field). Encoding is lazy so that a long
    drive is serialised chunk by chunk while writing, never all at once in memory.
    """
    imu, odom, gps, truth = drive.imu, drive.odom, drive.gps, drive.truth
    _series("imu", imu.t_s, acc_front_mps2=imu.acc_front_mps2, acc_rear_mps2=imu.acc_rear_mps2)
    _series("odom", odom.t_s, distance_m=odom.distance_m, speed_mps=odom.speed_mps)
    _series("gps", gps.t_s, latitude_deg=gps.latitude_deg, longitude_deg=gps.longitude_deg,
            altitude_m=gps.altitude_m)
    _series("truth", truth.t_s, chainage_m=truth.chainage_m, speed_mps=truth.speed_mps)
    g = _gravity(drive)
    t_imu = _stamps(drive, "imu", imu.t_s)
    t_odom = _stamps(drive, "odom", odom.t_s)
    t_gps = _stamps(drive, "gps", gps.t_s)
    t_truth = _stamps(drive, "truth", truth.t_s)
    f = lambda a: np.asarray(a, dtype=float)
    return {
        FRONT_IMU_TOPIC: (t_imu, _lazy(cdr.encode_imu, [t_imu, f(imu.acc_front_mps2) + g],
                                       "front_axle", float(imu.sigma_front_mps2) ** 2)),
        REAR_IMU_TOPIC: (t_imu, _lazy(cdr.encode_imu, [t_imu, f(imu.acc_rear_mps2) + g],
                                      "rear_axle", float(imu.sigma_rear_mps2) ** 2)),
        GPS_TOPIC: (t_gps, _lazy(cdr.encode_navsatfix, [t_gps, f(gps.latitude_deg),
                                                        f(gps.longitude_deg), f(gps.altitude_m)],
                                 "gps", float(gps.sigma_m))),
        ODOM_TOPIC: (t_odom, _lazy(cdr.encode_odometry, [t_odom, f(odom.distance_m),
                                                         f(odom.speed_mps)], "odom", "base_link")),
        TRUTH_TOPIC: (t_truth, _lazy(cdr.encode_odometry, [t_truth, f(truth.chainage_m),
                                                           f(truth.speed_mps)], "map",
                                     "front_axle")),
    }


def _zstd_with_checksum(data: bytes) -> bytes:
    return _zstd.compress(data, options={_zstd.CompressionParameter.checksum_flag: 1})


_RECORD_HEADER = np.dtype([("op", "u1"), ("len", "<u8"), ("cid", "<u2"), ("seq", "<u4"),
                           ("log", "<u8"), ("pub", "<u8")])  # packed: 31 bytes
_CHUNK_LIMIT = 2**20  # rosbags closes a chunk once it exceeds 1 MiB


class _BulkMcapStorage(McapWriter):
    """rosbags' MCAP storage plus :meth:`write_bulk`: whole chunks built from numpy arrays.

    The bytes are those rosbags' per-message ``write`` would produce (same chunking, message
    indexes and chunk indexes; checked by a test), at a fraction of the per-message cost, except
    that each chunk carries the CRC-32 of its uncompressed records (rosbags writes 0, "not
    computed") and zstd frames carry a content checksum, so a reader detects flipped bytes in
    message payloads.
    """

    write_crc = True

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        if self.compression == "zstd" and self.write_crc:
            # zstd frames with a content checksum (XXH64): a reader's decompressor verifies it
            # far faster than the chunk CRC-32; rosbags' own frames carry none.
            self.compressor = _zstd_with_checksum

    def write_bulk(self, cids: list[int], stamps: list[np.ndarray], rows: list[Rows],
                   sizes: list[int]) -> None:
        """Write topic i's messages ``rows[i]`` (``sizes[i]`` bytes each) on channel ``cids[i]``
        at log times ``stamps[i]`` (non-decreasing), interleaved by time (ties in topic order)."""
        source = np.concatenate([np.full(len(t), i, dtype=np.int64) for i, t in enumerate(stamps)])
        all_t = np.concatenate(stamps).astype(np.int64)
        order = np.lexsort((source, all_t))  # stable: each topic's rows stay in order
        source, times = source[order], all_t[order]
        cid = np.asarray(cids, dtype=np.int64)[source]
        widths = np.asarray(sizes, dtype=np.int64) + 31
        rec_sizes = widths[source]
        csum = np.cumsum(rec_sizes)
        next_row = [0] * len(stamps)
        n, a = len(times), 0
        while a < n:
            prefix = self.chunk.bio.getvalue()  # schema/channel records of the first chunk
            base = int(csum[a - 1]) if a else 0
            k = int(np.searchsorted(csum, _CHUNK_LIMIT - len(prefix) + base, side="right"))
            b = min(k + 1, n)
            offsets = len(prefix) + csum[a:b] - rec_sizes[a:b] - base  # record starts
            data = np.empty(len(prefix) + int(csum[b - 1]) - base, dtype=np.uint8)
            data[:len(prefix)] = np.frombuffer(prefix, dtype=np.uint8)
            src = source[a:b]
            for i in range(len(stamps)):
                sel = src == i
                m = int(np.count_nonzero(sel))
                if not m:
                    continue
                r0 = next_row[i]
                next_row[i] = r0 + m
                payload = rows[i](r0, r0 + m)
                if payload.shape != (m, sizes[i]):
                    raise AssertionError(f"topic {i}: rows {payload.shape}, expected {(m, sizes[i])}")
                head = np.zeros(m, dtype=_RECORD_HEADER)
                head["op"], head["len"], head["cid"] = 0x05, 22 + sizes[i], cids[i]
                head["log"] = head["pub"] = stamps[i][r0:r0 + m]
                at = offsets[sel][:, None]
                data[at + np.arange(31)] = head.view(np.uint8).reshape(m, 31)
                data[at + 31 + np.arange(sizes[i])] = payload
            self._emit_chunk(data.tobytes(), cid[a:b], times[a:b], offsets)
            self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
            a = b

    def _emit_chunk(self, data: bytes, cids: np.ndarray, times: np.ndarray, offsets: np.ndarray
                    ) -> None:
        start, end = int(times.min()), int(times.max())
        self.message_start_time = min(start, self.message_start_time)
        self.message_end_time = max(end, self.message_end_time)
        rec = BytesIO()
        write_uint64(rec, start)
        write_uint64(rec, end)
        write_uint64(rec, len(data))
        write_uint32(rec, zlib.crc32(data) if self.write_crc else 0)
        compressed = self.compressor(data)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        rec.write(compressed)
        chunk_start = self.bio.tell()
        write_record(self.bio, 0x06, rec)
        chunk_end = self.bio.tell()

        uniq, first = np.unique(cids, return_index=True)
        index_offsets = []
        for cid in uniq[np.argsort(first)].tolist():  # channels in order of first message
            sel = cids == cid
            self.channel_stats[cid] += int(sel.sum())
            index_offsets.append((cid, self.bio.tell()))
            pairs = np.empty((int(sel.sum()), 2), dtype="<u8")
            pairs[:, 0] = times[sel]
            pairs[:, 1] = offsets[sel]
            rec = BytesIO()
            write_uint16(rec, cid)
            write_uint32(rec, pairs.nbytes)
            rec.write(pairs.tobytes())
            write_record(self.bio, 0x07, rec)

        rec = BytesIO()
        write_uint64(rec, start)
        write_uint64(rec, end)
        write_uint64(rec, chunk_start)
        write_uint64(rec, chunk_end - chunk_start)
        write_uint32(rec, len(index_offsets) * 10)
        for cid, offset in index_offsets:
            write_uint16(rec, cid)
            write_uint64(rec, offset)
        write_uint64(rec, self.bio.tell() - chunk_end)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        write_uint64(rec, len(data))
        self.chunks.append(rec)


class _BulkWriter(Writer):
    """rosbags' rosbag2 Writer whose MCAP storage also takes whole arrays of messages."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _BulkMcapStorage}

    def write_bulk(self, conns: list, stamps: list[np.ndarray], rows: list[Rows],
                   sizes: list[int]) -> None:
        assert isinstance(self.storage, _BulkMcapStorage)
        if sum(len(t) for t in stamps):
            self.storage.write_bulk([c.id for c in conns], stamps, rows, sizes)
        for conn, t in zip(conns, stamps):
            self.counts[conn.id] += len(t)
            if len(t):
                self.min_timestamp = min(int(np.min(t)), self.min_timestamp)
                self.max_timestamp = max(int(np.max(t)), self.max_timestamp)


class _BulkMcapStorageNoCrc(_BulkMcapStorage):
    write_crc = False


class _BulkWriterNoCrc(_BulkWriter):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _BulkMcapStorageNoCrc}


def _as_rows(rows: np.ndarray | Rows) -> Rows:
    if callable(rows):
        return rows
    arr = np.ascontiguousarray(rows, dtype=np.uint8)
    return lambda i0, i1: arr[i0:i1]


def write_encoded_bag(path: Path, topics: dict[str, tuple[str, np.ndarray, np.ndarray | Rows]],
                      *, compression: str | None = None, custom_data: dict[str, str] | None = None,
                      bulk: bool = True, crc: bool = True) -> None:
    """Write serialised messages ``topic -> (msgtype, stamp_ns, rows)`` as one rosbag2 MCAP at
    ``path`` (must not exist), interleaved by stamp (ties in the given topic order); the message
    log time equals the stamp. ``rows``: uint8 ``[n, size]`` (one fixed-size message per row) or
    a lazy ``rows(i0, i1)``. ``bulk=False`` uses rosbags' per-message ``write`` (same bytes
    but chunk CRCs 0, slower); ``crc=False`` makes the bulk writer omit chunk CRCs too."""
    if compression not in COMPRESSIONS:
        raise BagError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
    names = list(topics)
    stamps = [np.asarray(topics[name][1], dtype=np.int64) for name in names]
    for name, t in zip(names, stamps):
        if t.ndim != 1 or (t.size > 1 and np.any(np.diff(t) < 0)):
            raise BagError(f"{name}: stamps must be a non-decreasing 1-D array")
    rows = [_as_rows(topics[name][2]) for name in names]
    sizes = [int(r(0, 1).shape[1]) if len(t) else 0 for r, t in zip(rows, stamps)]
    cls: type[Writer] = (_BulkWriter if crc else _BulkWriterNoCrc) if bulk else Writer
    writer = cls(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    if compression == "zstd":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    for key, value in (custom_data or {}).items():
        writer.set_custom_data(key, value)
    writer.open()
    try:
        conns = []
        for name in names:
            msgdef, rihs01 = connection_definition(topics[name][0])
            conns.append(writer.add_connection(name, topics[name][0], msgdef=msgdef, rihs01=rihs01))
        if bulk:
            cast(_BulkWriter, writer).write_bulk(conns, stamps, rows, sizes)
        else:
            all_t = np.concatenate(stamps)
            all_topic = np.concatenate([np.full(len(s), i) for i, s in enumerate(stamps)])
            all_row = np.concatenate([np.arange(len(s)) for s in stamps])
            order = np.lexsort((all_topic, all_t))
            views = [memoryview(r(0, len(t)).tobytes()) for r, t in zip(rows, stamps)]
            for t, ti, r in zip(all_t[order].tolist(), all_topic[order].tolist(),
                                all_row[order].tolist()):
                writer.write(conns[ti], t, views[ti][r * sizes[ti]:(r + 1) * sizes[ti]])
        writer.close()
    except BaseException:
        writer.abort()
        raise


def write_drive_bag(drive: Drive, path: str | os.PathLike, *, compression: str | None = None,
                    overwrite: bool = False) -> Path:
    """Write ``drive`` as a rosbag2 MCAP directory at ``path`` and return the path.

    Topics and fields as issue 2's table: the two axle Imu topics (``linear_acceleration.z`` =
    acc + g, variance on the covariance diagonal, orientation/angular velocity marked unknown),
    ``/gps/fix``, ``/vehicle/odom``, ``/ground_truth/odom``. ``compression``: None or ``"zstd"``
    (MCAP chunk compression). Atomic: the bag is written in a temporary directory beside
    ``path`` and renamed into place; on any error nothing is left behind.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise BagError(f"{path}: exists already (pass overwrite=True to replace it)")
    if compression not in COMPRESSIONS:
        raise BagError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
    encoded = encode_drive(drive)
    parent = path.parent
    parent.mkdir(parents=True, exist_ok=True)
    try:
        tmp_root = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=parent))
    except OSError as exc:
        raise BagError(f"{path}: cannot write in {parent} ({exc.strerror or exc})") from None
    try:
        staged = tmp_root / path.name  # rosbags names the .mcap after its directory
        write_encoded_bag(
            staged,
            {topic: (CONTRACT_TOPICS[topic], t, rows) for topic, (t, rows) in encoded.items()},
            compression=compression,
            custom_data={CUSTOM_DATA_KEY: drive_custom_data(drive)},
        )
        old = tmp_root / (path.name + ".old")
        if path.exists():
            os.replace(path, old)
        try:
            os.replace(staged, path)
        except OSError:
            if old.exists():
                os.replace(old, path)  # put the previous bag back
            raise
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return path
