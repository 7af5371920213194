"""Fast batched reading of rosbag2 MCAP bags (directories or bare ``.mcap`` files) into numpy.

The MCAP file is scanned record by record at top level (chunk contents are skipped by seeking),
then each chunk is decompressed (none / zstd / lz4) and its messages located through the chunk's
MessageIndex records; the contract messages (Imu, Odometry, NavSatFix) of one topic are decoded
all at once by :func:`vbi_ros.bag.cdr.decode_fixed`, with rosbags' deserialiser as the per-message
fallback for anything of another layout (e.g. big-endian CDR).

Ordering (:func:`iter_batches`): a batch holds messages of ONE topic, consecutive in log time.
Batches come in time slices ``[T_k, T_k+1)``: every message of slice k has a log time before
every message of slice k+1; within a slice there is one batch per topic, ordered by their first
log time. So feeding batches in order equals feeding the messages in log-time order up to the
interleaving of topics inside one slice (at most ``max_batch`` messages per topic).
"""
from __future__ import annotations

import json
import logging
import math
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vbi_ros.bag import cdr
from vbi_ros.bag.typestore import IMU, NAVSATFIX, ODOMETRY
from vbi_ros.contract import CONTRACT_TOPICS, CUSTOM_DATA_KEY, DETECTOR_TOPICS, TRUTH_TOPIC, Batch  # noqa: F401
from vbi_ros.errors import BagError

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
DECODABLE = (IMU, ODOMETRY, NAVSATFIX)

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MSG_INDEX, _OP_CHUNK_INDEX, _OP_METADATA, _OP_DATA_END = 0x06, 0x07, 0x08, 0x0C, 0x0F
_MESSAGE_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("cid", "<u2"), ("seq", "<u4"),
                          ("log", "<u8")])  # first 23 bytes of a Message record (packed)


# ---------------------------------------------------------------------------------------------
# public data types


@dataclass
class ReadStats:
    """What a read did: counts per topic, slow-path decodes, truncation and loss."""

    files: int = 0
    chunks: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    fallback_messages: int = 0  # decoded one by one by rosbags (not the fixed numpy layout)
    rejected: dict[str, int] = field(default_factory=dict)  # undecodable messages, dropped
    truncated: bool = False
    bytes_unread: int = 0
    messages_expected: dict[str, int] | None = None
    messages_lost: int | None = None  # None = unknown (truncated bare .mcap without metadata)

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int
    kind: str | None


@dataclass
class BagInfo:
    """Summary of a bag: topics with types and counts, time range, and vbi_ros custom data."""

    path: Path
    files: list[Path]
    topics: dict[str, TopicInfo]
    start_ns: int | None
    end_ns: int | None
    compression: list[str]
    truncated: bool
    custom_data: dict[str, str]
    vbi_ros: dict | None  # parsed custom_data["vbi_ros"] of bags written by vbi_ros

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def rate_hz(self, topic: str) -> float:
        """Mean message rate of ``topic`` over the bag's time range."""
        n = self.topics[topic].count
        return (n - 1) / self.duration_s if n > 1 and self.duration_s > 0 else 0.0


@dataclass
class BagData:
    """A whole bag in memory: topic -> one concatenated :class:`Batch`."""

    path: Path
    topics: dict[str, Batch]
    info: BagInfo
    stats: ReadStats

    def __getitem__(self, topic: str) -> Batch:
        return self.topics[topic]


# ---------------------------------------------------------------------------------------------
# MCAP scanning


@dataclass
class _Channel:
    id: int
    topic: str
    msgtype: str
    encoding: str


@dataclass
class _Chunk:
    data_offset: int
    data_length: int
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    index: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # cid->(t, off)
    index_complete: bool = True  # False: the file was cut before all of this chunk's indexes
    loose: bool = False  # a run of messages outside chunks, read as if one uncompressed chunk
    record_offset: int = -1  # file offset of the Chunk record


@dataclass
class _McapFile:
    path: Path
    size: int
    channels: dict[int, _Channel] = field(default_factory=dict)
    schemas: dict[int, str] = field(default_factory=dict)
    chunks: list[_Chunk] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False
    bytes_unread: int = 0
    summary_chunk_offsets: list[int] = field(default_factory=list)  # from ChunkIndex records


class _Cursor:
    """Little-endian reads from a bytes object, raising BagError when a record is too short."""

    def __init__(self, data: bytes, where: str):
        self.data, self.pos, self.where = data, 0, where

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise BagError(f"{self.where}: record too short (corrupt MCAP)")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        try:
            return self.take(self.u32()).decode("utf-8")
        except UnicodeDecodeError:
            raise BagError(f"{self.where}: invalid UTF-8 string (corrupt MCAP)") from None

    def string_map(self) -> dict[str, str]:
        end = self.pos + self.u32()
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out


def _parse_schema(c: _Cursor, into: dict[int, str]) -> None:
    sid = c.u16()
    into[sid] = c.string()


def _parse_channel(c: _Cursor, schemas: dict[int, str], into: dict[int, _Channel], where: str) -> None:
    cid = c.u16()
    sid = c.u16()
    topic = c.string()
    encoding = c.string()
    if sid not in schemas:
        raise BagError(f"{where}: channel {topic!r} refers to unknown schema {sid}")
    into[cid] = _Channel(cid, topic, schemas[sid], encoding)


def _scan_file(path: Path) -> _McapFile:
    """Walk the top-level records of one MCAP file (seeking over chunk payloads)."""
    size = path.stat().st_size
    info = _McapFile(path=path, size=size)
    with path.open("rb") as f:
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic)")
        pos = 8
        in_summary = False
        while True:
            head = f.read(9)
            if len(head) < 9 or pos + 9 + struct.unpack("<BQ", head)[1] > size:
                info.bytes_unread = size - pos  # cut inside a record, or no footer: truncated
                if info.chunks and not in_summary and not info.chunks[-1].loose:
                    info.chunks[-1].index_complete = False
                return info
            op, length = struct.unpack("<BQ", head)
            where = f"{path}: record 0x{op:02x} at byte {pos}"
            if op == _OP_CHUNK:
                fixed = f.read(min(length, 40 + 256))
                c = _Cursor(fixed, where)
                start, end, usize, crc = c.u64(), c.u64(), c.u64(), c.u32()
                compression = c.string()
                rec_len = c.u64()
                data_offset = pos + 9 + c.pos
                if data_offset + rec_len > pos + 9 + length:
                    raise BagError(f"{where}: chunk payload overruns its record (corrupt MCAP)")
                if not in_summary:
                    info.chunks.append(_Chunk(data_offset, rec_len, start, end, usize, crc,
                                              compression, record_offset=pos))
            elif op == _OP_CHUNK_INDEX:
                body = f.read(min(length, 32))
                c = _Cursor(body, where)
                c.u64(), c.u64()
                info.summary_chunk_offsets.append(c.u64())
            elif op == _OP_MSG_INDEX:
                body = f.read(length)
                c = _Cursor(body, where)
                cid = c.u16()
                nbytes = c.u32()
                if nbytes % 16 or nbytes > len(body) - 6:
                    raise BagError(f"{where}: malformed message index (corrupt MCAP)")
                pairs = np.frombuffer(body, dtype="<u8", count=nbytes // 8, offset=6).reshape(-1, 2)
                if info.chunks and not in_summary:
                    info.chunks[-1].index[cid] = (pairs[:, 0].astype(np.int64),
                                                  pairs[:, 1].astype(np.int64))
            elif op == _OP_MESSAGE and not in_summary and (end := _scan_loose(f, info, pos, size)) > pos:
                pos = end  # a run of messages outside chunks (an unchunked MCAP), indexed in blocks
                f.seek(pos)
                continue
            elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_METADATA, _OP_MESSAGE, _OP_HEADER):
                body = f.read(length)
                c = _Cursor(body, where)
                if op == _OP_SCHEMA:
                    _parse_schema(c, info.schemas)
                elif op == _OP_CHANNEL:
                    _parse_channel(c, info.schemas, info.channels, where)
                elif op == _OP_METADATA:
                    name = c.string()
                    info.metadata[name] = c.string_map()
                elif op == _OP_MESSAGE and not in_summary:
                    _add_loose_record(info, pos, body)
            elif op == _OP_DATA_END:
                in_summary = True
                f.seek(length, 1)
            elif op == _OP_FOOTER:
                f.seek(length, 1)
                info.complete = f.read(8) == MCAP_MAGIC
                if not info.complete:
                    raise BagError(f"{path}: no closing MCAP magic after the footer (corrupt MCAP)")
                found = [ch.record_offset for ch in info.chunks if not ch.loose]
                if info.summary_chunk_offsets and sorted(info.summary_chunk_offsets) != found:
                    raise BagError(f"{path}: the data section has {len(found)} chunks, the summary "
                                   f"indexes {len(info.summary_chunk_offsets)} (corrupt MCAP)")
                return info
            else:
                f.seek(length, 1)
            pos += 9 + length
            if f.tell() != pos:
                f.seek(pos)


_LOOSE_BLOCK = 8 << 20  # messages outside chunks are indexed in blocks of this many bytes
_LOOSE_HEAD = struct.Struct("<BQHIQ")  # opcode, length, then a Message's channel, sequence, log time
_RECORD_HEAD = struct.Struct("<BQ")


def _scan_loose(f, info: _McapFile, pos: int, size: int) -> int:
    """Index the run of top-level Message records (and the Schema/Channel records between them)
    starting at ``pos``: read in blocks of ``_LOOSE_BLOCK`` bytes, each block of whole records
    becoming one uncompressed pseudo-chunk with its message index (linear in the file size).
    Returns the position after the run (``pos`` when not even one record fits in a block)."""
    head, rec = _LOOSE_HEAD.unpack_from, _RECORD_HEAD.unpack_from
    while pos < size:
        f.seek(pos)
        block = f.read(min(_LOOSE_BLOCK, size - pos))
        p, n, stop = 0, len(block), False
        cids: list[int] = []
        times: list[int] = []
        offsets: list[int] = []
        while p + 9 <= n:
            if p + 23 <= n:
                op, length, cid, _, log_time = head(block, p)
            else:
                (op, length), cid, log_time = rec(block, p), 0, 0
            end = p + 9 + length
            if end > n:
                break  # continues in the next block (or the file is cut there)
            if op == _OP_MESSAGE:
                if length < 22:
                    raise BagError(f"{info.path}: message record at byte {pos + p} too short "
                                   "(corrupt MCAP)")
                cids.append(cid)
                times.append(log_time)
                offsets.append(p)
            elif op == _OP_SCHEMA or op == _OP_CHANNEL:
                where = f"{info.path}: record 0x{op:02x} at byte {pos + p}"
                c = _Cursor(block[p + 9:end], where)
                if op == _OP_SCHEMA:
                    _parse_schema(c, info.schemas)
                else:
                    _parse_channel(c, info.schemas, info.channels, where)
            else:
                stop = True
                break
            p = end
        if cids:
            cid_a = np.array(cids, dtype=np.int64)
            t_a, off_a = np.array(times, dtype=np.uint64).astype(np.int64), np.array(offsets, np.int64)
            index = {}
            for cid in np.unique(cid_a).tolist():
                sel = cid_a == cid
                index[cid] = (t_a[sel], off_a[sel])
            info.chunks.append(_Chunk(pos, p, int(t_a.min()), int(t_a.max()), p, 0, "", index=index,
                                      loose=True, record_offset=pos))
        pos += p
        if stop or p == 0:
            break
    return pos


def _add_loose_record(info: _McapFile, pos: int, body: bytes) -> None:
    """One message record outside chunks too large for a block: a pseudo-chunk of its own."""
    if len(body) < 22:
        raise BagError(f"{info.path}: message record at byte {pos} too short (corrupt MCAP)")
    cid, _, log_time = struct.unpack_from("<HIQ", body)
    index = {cid: (np.array([log_time], np.int64), np.array([0], np.int64))}
    info.chunks.append(_Chunk(pos, 9 + len(body), log_time, log_time, 9 + len(body), 0, "",
                              index=index, loose=True, record_offset=pos))


def _zstd_checksummed(ch: _Chunk, raw: bytes) -> bool:
    """True when the chunk is one zstd frame with a content checksum, which the decompressor has
    just verified (XXH64): the CRC-32 of the same bytes would add nothing but time."""
    return (ch.compression == "zstd" and raw[:4] == b"\x28\xb5\x2f\xfd" and len(raw) > 4
            and bool(raw[4] & 0x04))


_MAX_CHUNK_BYTES = 512 << 20   # no chunk decompresses to more than this
_MAX_CHUNK_RATIO = 1000        # nor to more than this times its compressed size (+ 1 MiB)


def _check_expansion(ch: _Chunk, n_raw: int, where: str) -> None:
    """Refuse a chunk whose declared size cannot be real before allocating it (a decompression
    bomb, or a corrupt header): memory stays bounded by the bag's own size."""
    usize = ch.uncompressed_size
    if ch.compression == "" and usize != n_raw:
        raise BagError(f"{where}: uncompressed chunk of {n_raw} B declares {usize} B (corrupt MCAP)")
    if usize > _MAX_CHUNK_BYTES or usize > _MAX_CHUNK_RATIO * n_raw + (1 << 20):
        raise BagError(f"{where}: {ch.compression} chunk of {n_raw} B declares {usize} B "
                       f"uncompressed (beyond {_MAX_CHUNK_RATIO}x or {_MAX_CHUNK_BYTES >> 20} MiB: "
                       "refused as corrupt or a decompression bomb)")


def _decompress(info: _McapFile, ch: _Chunk, f, verify_crc: bool = True) -> bytes:
    f.seek(ch.data_offset)
    raw = f.read(ch.data_length)
    if ch.loose:
        return raw
    where = f"{info.path}: chunk at byte {ch.data_offset}"
    _check_expansion(ch, len(raw), where)
    try:
        if ch.compression == "":
            data = raw
        elif ch.compression == "zstd":
            import zstandard
            declared = zstandard.frame_content_size(raw)
            if declared > ch.uncompressed_size:
                raise BagError(f"{where}: zstd frame declares {declared} B, the chunk header "
                               f"{ch.uncompressed_size} B (corrupt MCAP)")
            data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=ch.uncompressed_size)
        elif ch.compression == "lz4":
            import lz4.frame
            dec = lz4.frame.LZ4FrameDecompressor()
            data = dec.decompress(raw, max_length=ch.uncompressed_size)
            if not dec.eof:
                raise BagError(f"{where}: lz4 chunk does not end within its declared "
                               f"{ch.uncompressed_size} B (corrupt or truncated MCAP)")
        else:
            raise BagError(f"{where}: unsupported chunk compression {ch.compression!r}")
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own error types
        raise BagError(f"{where}: cannot decompress {ch.compression} chunk ({exc}) (corrupt MCAP)") from None
    if len(data) != ch.uncompressed_size:
        raise BagError(f"{where}: chunk decompressed to {len(data)} B, header says "
                       f"{ch.uncompressed_size} B (corrupt MCAP)")
    if verify_crc and ch.crc and not _zstd_checksummed(ch, raw) and zlib.crc32(data) != ch.crc:
        raise BagError(f"{where}: chunk CRC mismatch (corrupt MCAP)")
    return data


def _walk_chunk(info: _McapFile, data: bytes, where: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Slow path: walk every record of a chunk (no message index); learns schemas/channels."""
    pos, n = 0, len(data)
    found: dict[int, tuple[list[int], list[int]]] = {}
    while pos < n:
        if pos + 9 > n:
            raise BagError(f"{where}: record header cut at byte {pos} (corrupt MCAP)")
        op, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > n:
            raise BagError(f"{where}: record at byte {pos} overruns the chunk (corrupt MCAP)")
        body_at = pos + 9
        if op == _OP_MESSAGE:
            if length < 22:
                raise BagError(f"{where}: message record at byte {pos} too short (corrupt MCAP)")
            cid, _, log_time = struct.unpack_from("<HIQ", data, body_at)
            ts, offs = found.setdefault(cid, ([], []))
            ts.append(log_time)
            offs.append(pos)
        elif op == _OP_SCHEMA:
            _parse_schema(_Cursor(data[body_at:body_at + length], where), info.schemas)
        elif op == _OP_CHANNEL:
            _parse_channel(_Cursor(data[body_at:body_at + length], where), info.schemas,
                           info.channels, where)
        pos = body_at + length
    return {cid: (np.array(t, dtype=np.int64), np.array(o, dtype=np.int64))
            for cid, (t, o) in found.items()}


def _chunk_index(info: _McapFile, ch: _Chunk, data: bytes) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """cid -> (log_time, record offset) of a decompressed chunk: its MessageIndex records, or a
    walk over its records when it has none (or refers to channels not yet known)."""
    where = f"{info.path}: chunk at byte {ch.data_offset}"
    index = ch.index
    if (not index or not ch.index_complete
            or any(cid not in info.channels for cid in index)):
        index = _walk_chunk(info, data, where)
    for t, off in index.values():
        if off.size and (off.min() < 0 or off.max() + 31 > len(data)):
            raise BagError(f"{where}: message index points outside the chunk (corrupt MCAP)")
        if t.size and (t.min() < ch.start_ns or t.max() > ch.end_ns):
            raise BagError(f"{where}: message log times outside the chunk's time range "
                           "(corrupt MCAP)")
    return index


def _locate(buf: np.ndarray, t: np.ndarray, off: np.ndarray, end: np.ndarray, cid: int,
            where: str) -> tuple[np.ndarray, np.ndarray]:
    """Check the Message records at ``off`` (each within its chunk, ending by ``end``) against
    the index; returns (data offset, data length)."""
    head = cdr.byte_rows(buf, off, 23).view(_MESSAGE_HEAD).reshape(-1)
    reclen = head["len"].astype(np.int64)
    if (np.any(head["op"] != _OP_MESSAGE) or np.any(head["cid"] != cid)
            or np.any(head["log"].astype(np.int64) != t) or np.any(reclen < 22)
            or np.any(off + 9 + reclen > end)):
        raise BagError(f"{where}: message index disagrees with the chunk's records (corrupt MCAP)")
    return off + 31, reclen - 22


# ---------------------------------------------------------------------------------------------
# bag resolution


# libyaml's safe loader when available (same documents as yaml.safe_load, ~30x faster: the
# metadata parse was most of a short bag's fleet overhead)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Sqlite3Bag(Exception):
    """Raised by :func:`_resolve` for a rosbag2 sqlite3 bag (read by :mod:`vbi_ros.bag.sqlite_storage`)."""

    def __init__(self, path: Path):
        super().__init__(str(path))
        self.path = path


def _resolve(path) -> tuple[Path, list[Path], dict | None]:
    """(bag path, mcap files, parsed metadata.yaml or None); :class:`_Sqlite3Bag` for sqlite3."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such bag (neither a rosbag2 directory nor an .mcap file)")
    if p.is_file():
        if p.name == "metadata.yaml":
            return _resolve(p.parent)
        if p.suffix == ".db3":
            if (p.parent / "metadata.yaml").is_file():
                return _resolve(p.parent)
            raise BagError(f"{p}: a sqlite3 bag needs its rosbag2 directory (metadata.yaml)")
        return p, [p], None
    meta_path = p / "metadata.yaml"
    if not meta_path.is_file():
        files = sorted(p.glob("*.mcap"))
        if not files:
            raise BagError(f"{p}: not a rosbag2 bag (no metadata.yaml and no .mcap file)")
        return p, files, None
    try:
        doc = yaml.load(meta_path.read_text("utf-8"), Loader=_YAML_LOADER)
        meta = doc["rosbag2_bagfile_information"]
        storage = meta.get("storage_identifier", "mcap")
        rel = list(meta.get("relative_file_paths") or [])
    except Exception as exc:  # noqa: BLE001 - any malformed YAML document
        raise BagError(f"{meta_path}: unreadable rosbag2 metadata ({exc})") from None
    if storage == "sqlite3":
        raise _Sqlite3Bag(p)
    if storage != "mcap":
        raise BagError(f"{p}: storage {storage!r} is not supported (mcap or sqlite3)")
    if meta.get("compression_mode") == "file":
        raise BagError(f"{p}: file-compressed bags are not supported (decompress them first)")
    files = [p / r for r in rel]
    if not files:
        raise BagError(f"{meta_path}: lists no storage files")
    for f in files:
        if not f.is_file():
            raise BagError(f"{p}: storage file {f.name} listed in metadata.yaml is missing")
    return p, files, meta


def _expected_counts(meta: dict | None) -> dict[str, int] | None:
    if not meta:
        return None
    try:
        return {t["topic_metadata"]["name"]: int(t["message_count"])
                for t in meta.get("topics_with_message_count") or []}
    except (KeyError, TypeError, ValueError):
        return None


def _kind(topic: str, msgtype: str) -> str | None:
    if msgtype == IMU:
        return "imu"
    if msgtype == NAVSATFIX:
        return "gps"
    if msgtype == ODOMETRY:
        return "truth" if topic == TRUTH_TOPIC else "odom"
    return None


def _open(path, allow_truncated: bool) -> tuple[Path, list[_McapFile], dict | None]:
    bag, files, meta = _resolve(path)
    scanned = []
    for fp in files:
        try:
            info = _scan_file(fp)
        except OSError as exc:
            raise BagError(f"{fp}: cannot read ({exc})") from None
        if not info.complete and not allow_truncated:
            raise BagError(f"{fp}: truncated MCAP (no footer; {info.size} B, {len(info.chunks)} "
                           f"complete chunks); pass allow_truncated=True to read what is readable")
        scanned.append(info)
    for info in scanned:  # channels only stored inside chunks (truncated rosbags files)
        unknown = {cid for ch in info.chunks for cid in ch.index if cid not in info.channels}
        if unknown:
            with info.path.open("rb") as f:
                for ch in info.chunks:
                    if unknown & set(ch.index):
                        _walk_chunk(info, _decompress(info, ch, f), f"{info.path}: chunk")
                        unknown -= set(info.channels)
                    if not unknown:
                        break
    return bag, scanned, meta


def _select(bag: Path, files: list[_McapFile], topics: Iterable[str] | None,
            types: Mapping[str, str] | None = None) -> dict[str, str]:
    """topic -> msgtype of the topics to decode; BagError for missing or mistyped topics."""
    present: dict[str, str] = {}
    for info in files:
        for chan in info.channels.values():
            if present.setdefault(chan.topic, chan.msgtype) != chan.msgtype:
                raise BagError(f"{bag}: topic {chan.topic} has two types "
                               f"({present[chan.topic]}, {chan.msgtype})")
    return select_topics(bag, present, topics, types)


def select_topics(bag: Path, present: dict[str, str], topics: Iterable[str] | None,
                  types: Mapping[str, str] | None = None) -> dict[str, str]:
    """The topics to decode among ``present`` (topic -> msgtype); ``types``: required types of
    requested topics (e.g. a remapped topic standing for a contract one)."""
    if topics is not None:
        topics = list(dict.fromkeys(topics))
        for t, want in (types or {}).items():
            if t in present and t in topics and present[t] != want:
                raise BagError(f"{bag}: topic {t} has type {present[t]}, expected {want}")
    for topic, msgtype in present.items():
        want = CONTRACT_TOPICS.get(topic)
        if want and msgtype != want and (topics is None or topic in topics):
            raise BagError(f"{bag}: topic {topic} has type {msgtype}, the contract says {want}")
    if topics is None:
        return {t: m for t, m in present.items() if m in DECODABLE}
    missing = [t for t in topics if t not in present]
    if missing:
        raise BagError(f"{bag}: missing topics {missing} (the bag has {sorted(present)})")
    bad = [f"{t} ({present[t]})" for t in topics if present[t] not in DECODABLE]
    if bad:
        raise BagError(f"{bag}: cannot decode {bad}; decodable types are {list(DECODABLE)}")
    return {t: present[t] for t in topics}


# ---------------------------------------------------------------------------------------------
# decoding and merging


@dataclass
class _Piece:
    log: np.ndarray
    stamp: np.ndarray
    values: dict[str, Any]


def _to_contract(kind: str, v: Mapping[str, Any]) -> dict[str, object]:
    if kind == "imu":
        return {"acc_z_mps2": v["acc_z"], "acc_x_mps2": v["acc_x"], "acc_y_mps2": v["acc_y"],
                "frame_id": v["frame_id"]}
    if kind == "gps":
        return {"latitude_deg": v["lat"], "longitude_deg": v["lon"], "altitude_m": v["alt"],
                "status": v["status"].astype(np.int8), "frame_id": v["frame_id"]}
    out = {"distance_m": v["pos_x"], "speed_mps": v["twist_x"], "frame_id": v["frame_id"]}
    if kind == "truth":
        out["chainage_m"] = v["pos_x"]
    return out


def _decode_channel(topic: str, msgtype: str, kind: str, buf: np.ndarray, t: np.ndarray,
                    off: np.ndarray, length: np.ndarray, stats: ReadStats, where: str) -> _Piece:
    stamp, values, ok = cdr.decode_fixed(msgtype, buf, off, length)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        if isinstance(values["frame_id"], str):  # pragma: no cover - decode_fixed keeps arrays then
            values["frame_id"] = np.full(len(t), values["frame_id"], dtype=object)
        keep = np.ones(len(t), dtype=bool)
        for i in bad.tolist():
            raw = bytes(buf[off[i]:off[i] + length[i]])
            try:
                s, vals = cdr.decode_with_rosbags(msgtype, raw)
            except Exception as exc:  # noqa: BLE001 - not a valid message of its type: dropped
                keep[i] = False
                stats.rejected[topic] = stats.rejected.get(topic, 0) + 1
                log.warning("%s: dropped a %s message at log time %d: not a valid %s (%s: %s)",
                            where, topic, t[i], msgtype, type(exc).__name__, exc)
                continue
            stamp[i] = s
            for k, val in vals.items():
                values[k][i] = val
        stats.fallback_messages += int(keep[bad].sum())
        log.info("%s: %d %s messages decoded by the slow path", where, int(keep[bad].sum()), topic)
        if not keep.all():
            t, stamp = t[keep], stamp[keep]
            values = {k: v[keep] for k, v in values.items()}
        frames = values["frame_id"]
        if len(frames) and all(fr == frames[0] for fr in frames):
            values["frame_id"] = frames[0]
    return _Piece(t, stamp, _to_contract(kind, values))


def _concat(pieces: list[_Piece]) -> _Piece:
    if len(pieces) == 1:
        return pieces[0]
    values: dict[str, object] = {}
    for key in pieces[0].values:
        parts = [p.values[key] for p in pieces]
        if all(isinstance(x, str) for x in parts) and len(set(parts)) == 1:
            values[key] = parts[0]
        else:
            values[key] = np.concatenate([
                np.full(len(p.log), x, dtype=object) if isinstance(x, str) else x
                for p, x in zip(pieces, parts)])
    return _Piece(np.concatenate([p.log for p in pieces]),
                  np.concatenate([p.stamp for p in pieces]), values)


def _slice(p: _Piece, sel) -> _Piece:
    return _Piece(p.log[sel], p.stamp[sel],
                  {k: (v if isinstance(v, str) else v[sel]) for k, v in p.values.items()})


class _Merger:
    """Per-topic pending messages, emitted in time slices (see the module docstring)."""

    def __init__(self, kinds: dict[str, str], max_batch: int):
        self.kinds = kinds
        self.order = {t: i for i, t in enumerate(kinds)}
        self.max_batch = max_batch
        self.pending: dict[str, list[_Piece]] = {t: [] for t in kinds}
        self.count = {t: 0 for t in kinds}
        self.unsorted = {t: False for t in kinds}  # pending log times not non-decreasing
        self.last = {t: -1 for t in kinds}

    def add(self, topic: str, piece: _Piece) -> None:
        if len(piece.log):
            if piece.log[0] < self.last[topic] or (len(piece.log) > 1 and np.any(np.diff(piece.log) < 0)):
                self.unsorted[topic] = True
            self.last[topic] = max(self.last[topic], int(piece.log.max()))
        self.pending[topic].append(piece)
        self.count[topic] += len(piece.log)

    def emit(self, safe_ns: float) -> Iterator[Batch]:
        final = math.isinf(safe_ns)
        while True:
            full = [t for t, n in self.count.items() if n >= self.max_batch]
            if not full and not (final and any(self.count.values())):
                return
            merged = {}
            for t, pieces in self.pending.items():
                if pieces:
                    p = _concat(pieces)
                    if self.unsorted[t]:  # e.g. overlapping chunks: restore log-time order
                        p = _slice(p, np.argsort(p.log, kind="stable"))
                        self.unsorted[t] = False
                    merged[t] = p
                    self.pending[t] = [p]
            cut = safe_ns
            for t in full:
                if self.count[t] > self.max_batch:
                    cut = min(cut, float(merged[t].log[self.max_batch]))
            out = []
            for t, p in merged.items():
                n = int(np.searchsorted(p.log, cut, side="left")) if not math.isinf(cut) else len(p.log)
                if n:
                    out.append((t, _slice(p, slice(0, n)), _slice(p, slice(n, None))))
            if not out:
                if not final:
                    return  # nothing is final yet: read on
                # pathological ties at the cut: emit the tied messages too
                for t, p in merged.items():
                    n = int(np.searchsorted(p.log, cut, side="right"))
                    if n:
                        out.append((t, _slice(p, slice(0, n)), _slice(p, slice(n, None))))
            out.sort(key=lambda x: (int(x[1].log[0]), self.order[x[0]]))
            for t, head, rest in out:
                self.pending[t] = [rest] if len(rest.log) else []
                self.count[t] = len(rest.log)
                yield Batch(t, self.kinds[t], head.stamp, head.values, head.log)


def iter_batches(path, topics: Iterable[str] | None = None, max_batch: int = 50_000, *,
                 allow_truncated: bool = False, stats: ReadStats | None = None,
                 verify_crc: bool = True, types: Mapping[str, str] | None = None) -> Iterator[Batch]:
    """Time-ordered batches of decoded messages from a rosbag2 directory (MCAP, or sqlite3 via
    :mod:`vbi_ros.bag.sqlite_storage`) or a bare ``.mcap``. ``types``: topic -> required message type.

    ``topics``: the topics to read (all must exist, else BagError); default every topic of a
    decodable type (Imu, Odometry, NavSatFix). A contract topic (issue 2) of another type is a
    BagError. A truncated file is a BagError unless ``allow_truncated``: then the complete chunks
    are read and ``stats`` (a :class:`ReadStats` filled in as the read goes) tells how many
    messages were lost (known when the bag's metadata.yaml lists the counts). Chunk CRCs (written
    by vbi_ros and the mcap library; rosbags writes none) are checked unless ``verify_crc=False``
    (zstd frame checksums are always checked by the decompressor).
    """
    if not (isinstance(max_batch, int) and max_batch >= 1):
        raise ValueError(f"max_batch must be a positive int, got {max_batch!r}")
    stats = stats if stats is not None else ReadStats()
    try:
        bag, files, meta = _open(path, allow_truncated)
    except _Sqlite3Bag as sq:
        from vbi_ros.bag import sqlite_storage as sqlite3
        return sqlite3.iter_batches(sq.path, topics, max_batch, stats, types)
    selected = _select(bag, files, topics, types)
    return _iter(bag, files, meta, selected, max_batch, stats, verify_crc)


_GROUP_BYTES = 8 << 20  # decode ~8 MiB of chunks at once (fewer, larger numpy operations)


def _decode_group(info: _McapFile, group: list[tuple[bytes, dict]], selected: dict[str, str],
                  kinds: dict[str, str], stats: ReadStats) -> Iterator[tuple[str, _Piece]]:
    """Decode the selected channels of consecutive chunks of one file in one pass."""
    where = f"{info.path}: chunks of {len(group)}"
    buf = np.frombuffer(b"".join(d for d, _ in group) if len(group) > 1 else group[0][0],
                        dtype=np.uint8)
    bases = np.cumsum([0] + [len(d) for d, _ in group])
    cids: dict[int, list[int]] = {}
    for i, (_, index) in enumerate(group):
        for cid, (t, _) in index.items():
            if t.size:
                cids.setdefault(cid, []).append(i)
    for cid, members in cids.items():
        chan = info.channels.get(cid)
        if chan is None:
            raise BagError(f"{where}: messages on unknown channel {cid} (corrupt MCAP)")
        if chan.topic not in selected:
            continue
        if chan.encoding != "cdr":
            raise BagError(f"{info.path}: topic {chan.topic} has message encoding "
                           f"{chan.encoding!r}, expected 'cdr'")
        t = np.concatenate([group[i][1][cid][0] for i in members])
        off = np.concatenate([group[i][1][cid][1] + bases[i] for i in members])
        end = np.concatenate([np.full(group[i][1][cid][1].size, bases[i + 1]) for i in members])
        data_off, data_len = _locate(buf, t, off, end, cid, where)
        yield chan.topic, _decode_channel(chan.topic, chan.msgtype, kinds[chan.topic], buf, t,
                                          data_off, data_len, stats, where)


def _iter(bag: Path, files: list[_McapFile], meta: dict | None, selected: dict[str, str],
          max_batch: int, stats: ReadStats, verify_crc: bool = True) -> Iterator[Batch]:
    kinds = {t: _kind(t, m) for t, m in selected.items()}
    stats.files = len(files)
    stats.truncated = any(not f.complete for f in files)
    stats.bytes_unread = sum(f.bytes_unread for f in files)
    stats.messages = {t: 0 for t in selected}
    order = sorted(((ch.start_ns, fi, ci) for fi, info in enumerate(files)
                    for ci, ch in enumerate(info.chunks)))
    merger = _Merger(kinds, max_batch)
    handles = [info.path.open("rb") for info in files]
    group: list[tuple[bytes, dict]] = []  # decompressed chunks decoded together
    group_bytes = 0
    try:
        for k, (_, fi, ci) in enumerate(order):
            info, ch = files[fi], files[fi].chunks[ci]
            wanted = {cid for cid, c in info.channels.items() if c.topic in selected}
            skip = (ch.index and ch.index_complete
                    and not (set(ch.index) & wanted)
                    and all(cid in info.channels for cid in ch.index))
            if not skip:  # else nothing we want in this chunk
                data = _decompress(info, ch, handles[fi], verify_crc)
                group.append((data, _chunk_index(info, ch, data)))
                group_bytes += len(data)
                stats.chunks += 1
            last = k + 1 == len(order)
            if group and (last or group_bytes >= _GROUP_BYTES or order[k + 1][1] != fi):
                for topic, piece in _decode_group(info, group, selected, kinds, stats):
                    stats.messages[topic] += len(piece.log)
                    merger.add(topic, piece)
                group, group_bytes = [], 0
                yield from merger.emit(math.inf if last else float(order[k + 1][0]))
        yield from merger.emit(math.inf)
    finally:
        for h in handles:
            h.close()
    expected = _expected_counts(meta)
    if expected is not None:
        stats.messages_expected = {t: expected.get(t, 0) for t in selected}
        stats.messages_lost = sum(max(0, stats.messages_expected[t] - stats.messages[t])
                                  for t in selected)
    elif not stats.truncated:
        stats.messages_lost = 0
    if stats.truncated:
        log.warning("%s: truncated bag, read %d messages, lost %s", bag, stats.total_messages,
                    "unknown" if stats.messages_lost is None else stats.messages_lost)


def read_bag(path, topics: Iterable[str] | None = None, *, allow_truncated: bool = False) -> BagData:
    """The whole bag in memory: topic -> one concatenated Batch (stamps, contract values)."""
    stats = ReadStats()
    try:
        bag, files, meta = _open(path, allow_truncated)
    except _Sqlite3Bag as sq:
        from vbi_ros.bag import sqlite_storage as sqlite3
        info = sqlite3.bag_info(sq.path)
        selected = select_topics(sq.path, {t: i.msgtype for t, i in info.topics.items()}, topics)
        batches = sqlite3.iter_batches(sq.path, list(selected), 1 << 62, stats, None)
        return _whole(sq.path, selected, batches, info, stats)
    selected = _select(bag, files, topics)
    return _whole(bag, selected, _iter(bag, files, meta, selected, 1 << 62, stats),
                  _info(bag, files, meta), stats)


def _whole(bag: Path, selected: dict[str, str], batches: Iterable[Batch], info: BagInfo,
           stats: ReadStats) -> BagData:
    pieces: dict[str, list[Batch]] = {}
    for batch in batches:
        pieces.setdefault(batch.topic, []).append(batch)
    out: dict[str, Batch] = {}
    for topic, msgtype in selected.items():
        batches = pieces.get(topic, [])
        kind = _kind(topic, msgtype)
        if not batches:
            p = _Piece(np.zeros(0, np.int64), np.zeros(0, np.int64),
                       _to_contract(kind, cdr.empty_values(msgtype, 0)))
        else:
            p = _concat([_Piece(b.log_time_ns, b.stamp_ns, b.values) for b in batches])
        out[topic] = Batch(topic, kind, p.stamp, p.values, p.log)
    return BagData(bag, out, info, stats)


def _custom_data(files: list[_McapFile], meta: dict | None) -> dict[str, str]:
    if meta and isinstance(meta.get("custom_data"), dict):
        return {str(k): str(v) for k, v in meta["custom_data"].items()}
    for info in files:
        serialized = info.metadata.get("rosbag2", {}).get("serialized_metadata")
        if serialized:
            try:
                doc = yaml.load(serialized, Loader=_YAML_LOADER)
                if isinstance(doc, dict) and isinstance(doc.get("rosbag2_bagfile_information"), dict):
                    doc = doc["rosbag2_bagfile_information"]
                if isinstance(doc, dict) and isinstance(doc.get("custom_data"), dict):
                    return {str(k): str(v) for k, v in doc["custom_data"].items()}
            except yaml.YAMLError:
                log.warning("%s: unreadable rosbag2 metadata record", info.path)
    return {}


def bag_info(path, *, allow_truncated: bool = False) -> BagInfo:
    """Topics (type, count, kind), time range, chunk compressions and custom data of a bag,
    from the MCAP message indexes (no message is decoded; sqlite3: from its database)."""
    try:
        return _info(*_open(path, allow_truncated))
    except _Sqlite3Bag as sq:
        from vbi_ros.bag import sqlite_storage as sqlite3
        return sqlite3.bag_info(sq.path)


def _info(bag: Path, files: list[_McapFile], meta: dict | None) -> BagInfo:
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    start, end = None, None
    compressions: set[str] = set()
    for info in files:
        for chan in info.channels.values():
            types.setdefault(chan.topic, chan.msgtype)
            counts.setdefault(chan.topic, 0)
        with info.path.open("rb") as f:
            for ch in info.chunks:
                index = ch.index
                if not index or not ch.index_complete:
                    index = _chunk_index(info, ch, _decompress(info, ch, f))
                for cid, (t, _) in index.items():
                    chan = info.channels.get(cid)
                    if chan is None:
                        raise BagError(f"{info.path}: messages on unknown channel {cid} (corrupt MCAP)")
                    counts[chan.topic] = counts.get(chan.topic, 0) + len(t)
                    types.setdefault(chan.topic, chan.msgtype)
                    if len(t):
                        lo, hi = int(t.min()), int(t.max())
                        start = lo if start is None else min(start, lo)
                        end = hi if end is None else max(end, hi)
                if not ch.loose:
                    compressions.add(ch.compression or "none")
    custom = _custom_data(files, meta)
    vbi = None
    if CUSTOM_DATA_KEY in custom:
        try:
            vbi = json.loads(custom[CUSTOM_DATA_KEY])
        except json.JSONDecodeError:
            log.warning("%s: custom_data[%r] is not JSON", bag, CUSTOM_DATA_KEY)
    topics = {t: TopicInfo(t, types[t], counts.get(t, 0), _kind(t, types[t])) for t in types}
    return BagInfo(bag, [i.path for i in files], topics, start, end, sorted(compressions),
                   any(not i.complete for i in files), custom, vbi)
