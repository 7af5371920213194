"""rosbag2 sqlite3 bags (``.db3``, the Humble/Iron default) read with rosbags' ``Reader``.

The raw CDR of the selected topics is taken from rosbags in log-time order and decoded in
groups by the same numpy path as MCAP chunks (:func:`vbi_ros.bag.reader._decode_channel`,
rosbags' deserialiser as the per-message fallback), then emitted by the same time-slice merger,
so a sqlite3 bag gives the same batches as its MCAP twin.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from vbi_ros.bag import reader as _r
from vbi_ros.contract import Batch
from vbi_ros.errors import BagError

_GROUP_MESSAGES = 50_000  # decode this many messages at once


def _open(path: Path):
    from rosbags.rosbag2 import Reader

    try:
        rd = Reader(path)
        rd.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises its own types for a damaged bag
        raise BagError(f"{path}: cannot open sqlite3 bag ({type(exc).__name__}: {exc})") from None
    return rd


def _present(path: Path, rd) -> dict[str, str]:
    present: dict[str, str] = {}
    for con in rd.connections:
        if present.setdefault(con.topic, con.msgtype) != con.msgtype:
            raise BagError(f"{path}: topic {con.topic} has two types ({present[con.topic]}, {con.msgtype})")
    return present


def bag_info(path) -> _r.BagInfo:
    """Topics, counts and time range of a sqlite3 bag (from rosbags' metadata; nothing decoded)."""
    path = Path(path)
    rd = _open(path)
    try:
        counts: dict[str, int] = {}
        for con in rd.connections:
            counts[con.topic] = counts.get(con.topic, 0) + int(con.msgcount)
        present = _present(path, rd)
        topics = {t: _r.TopicInfo(t, m, counts.get(t, 0), _r._kind(t, m)) for t, m in present.items()}
        start = int(rd.start_time) if rd.message_count else None
        end = int(rd.end_time) - 1 if rd.message_count else None  # rosbags: end = last + 1
        files = sorted(path.glob("*.db3"))
        return _r.BagInfo(path, files, topics, start, end, [str(rd.compression_format or "none")],
                          False, {}, None)
    finally:
        rd.close()


def iter_batches(path, topics: Iterable[str] | None, max_batch: int, stats: _r.ReadStats,
                 types: Mapping[str, str] | None) -> Iterator[Batch]:
    """Time-ordered batches of a sqlite3 bag (same contract as :func:`reader.iter_batches`)."""
    path = Path(path)
    rd = _open(path)
    try:
        selected = _r.select_topics(path, _present(path, rd), topics, types)
    except BaseException:
        rd.close()
        raise
    return _iter(path, rd, selected, max_batch, stats)


def _iter(path: Path, rd, selected: dict[str, str], max_batch: int,
          stats: _r.ReadStats) -> Iterator[Batch]:
    kinds = {t: _r._kind(t, m) for t, m in selected.items()}
    stats.files = len(list(path.glob("*.db3")))
    stats.messages = {t: 0 for t in selected}
    merger = _r._Merger(kinds, max_batch)
    pending: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in selected}
    n = 0
    try:
        conns = [c for c in rd.connections if c.topic in selected]
        try:
            for con, t, raw in rd.messages(connections=conns):
                ts, raws = pending[con.topic]
                ts.append(int(t))
                raws.append(raw)
                n += 1
                if n >= _GROUP_MESSAGES:
                    _decode(path, pending, selected, kinds, merger, stats)
                    n = 0
                    yield from merger.emit(float(t))
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged database or message table
            raise BagError(f"{path}: cannot read sqlite3 bag ({type(exc).__name__}: {exc})") from None
        _decode(path, pending, selected, kinds, merger, stats)
        yield from merger.emit(math.inf)
    finally:
        rd.close()
    stats.messages_lost = 0


def _decode(path: Path, pending: dict[str, tuple[list[int], list[bytes]]], selected: dict[str, str],
            kinds: dict[str, str], merger, stats: _r.ReadStats) -> None:
    for topic, (ts, raws) in pending.items():
        if not ts:
            continue
        length = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
        off = np.concatenate(([0], np.cumsum(length)[:-1])).astype(np.int64)
        buf = np.frombuffer(b"".join(raws), dtype=np.uint8)
        t = np.array(ts, dtype=np.int64)
        piece = _r._decode_channel(topic, selected[topic], kinds[topic], buf, t, off, length, stats,
                                   f"{path}: sqlite3 messages")
        stats.messages[topic] += len(piece.log)
        merger.add(topic, piece)
        ts.clear()
        raws.clear()
