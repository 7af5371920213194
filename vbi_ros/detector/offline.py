"""Offline use of the streaming detector: feed a whole bag (nothing else differs from live).

``detect_batches(batches, references, config)`` feeds time-ordered reader batches
(:class:`vbi_ros.contract.Batch`) into one :class:`Detector`; ``detect_bag(path, references,
config, topic_map=...)`` reads a rosbag2 directory (MCAP or sqlite3) or a bare ``.mcap`` with
``vbi_ros.bag.reader.iter_batches``, other topic names mapped onto the contract.
``gridded_pass(path, config)`` returns a whole pass on the distance grid plus its GPS (for
building references and plots).
"""
from __future__ import annotations

import itertools
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbi_ros.contract import (
    CONTRACT_TOPICS,
    DETECTOR_TOPICS,
    FRONT_IMU_TOPIC,
    GPS_TOPIC,
    ODOM_TOPIC,
    REAR_IMU_TOPIC,
    Batch,
    TopicMap,
)
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.dsp.subtraction import JoinedChunk, SpatialPipeline
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.errors import BagError

TOPIC_FRONT, TOPIC_REAR, TOPIC_GPS, TOPIC_ODOM = FRONT_IMU_TOPIC, REAR_IMU_TOPIC, GPS_TOPIC, ODOM_TOPIC
FEED_ORDER = (TOPIC_GPS, TOPIC_ODOM, TOPIC_FRONT, TOPIC_REAR)   # per slice: GPS ahead of the grid
FEED_SLICE_S = 20.0
_Batch = Batch   # the former private record (tests build batches with it): the contract's Batch
log = logging.getLogger("vbi_ros.detector")


def iter_bag(path, topics=DETECTOR_TOPICS, topic_map: TopicMap | None = None) -> Iterator[Batch]:
    """Batches of the contract ``topics`` of a bag (rosbag2 MCAP or sqlite3 directory, or a bare
    ``.mcap``), read from the topics ``topic_map`` names, delivered under the contract names.
    A missing topic or one of another type is a BagError (raised here, before any batch)."""
    from vbi_ros.bag.reader import iter_batches

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    to_bag = (topic_map or TopicMap()).to_bag(topics)
    batches = iter_batches(path, topics=list(to_bag.values()),
                           types={b: CONTRACT_TOPICS[c] for c, b in to_bag.items()})
    back = {b: c for c, b in to_bag.items()}
    if all(b == c for b, c in back.items()):
        return batches
    return (b.renamed(back[b.topic]) for b in batches)


def bag_topics(path) -> set[str]:
    """Topics present in a bag (any storage the reader knows)."""
    from vbi_ros.bag.reader import bag_info
    return set(bag_info(path).topics)


def check_topics(path, needed=DETECTOR_TOPICS, topic_map: TopicMap | None = None) -> None:
    have = bag_topics(path)
    missing = [t for t in (topic_map or TopicMap()).to_bag(needed).values() if t not in have]
    if missing:
        raise BagError(f"{path}: missing topic(s) {', '.join(missing)} (has: {', '.join(sorted(have))})")


def _feed(det: Detector, b) -> list[BridgeEvent]:
    if b.topic == TOPIC_FRONT:
        return det.feed_imu("front", b.stamp_ns, b.values["acc_z_mps2"])
    if b.topic == TOPIC_REAR:
        return det.feed_imu("rear", b.stamp_ns, b.values["acc_z_mps2"])
    if b.topic == TOPIC_ODOM:
        return det.feed_odom(b.stamp_ns, b.values["distance_m"], b.values["speed_mps"])
    if b.topic == TOPIC_GPS:
        lat = np.asarray(b.values["latitude_deg"], float)
        lon = np.asarray(b.values["longitude_deg"], float)
        status = b.values.get("status")
        if status is not None:   # NavSatStatus.STATUS_NO_FIX = -1: not a position
            nofix = np.asarray(status) < 0
            lat = np.where(nofix, np.nan, lat)
            lon = np.where(nofix, np.nan, lon)
        return det.feed_gps(b.stamp_ns, lat, lon)
    return []


def interleave_batches(batches: Iterable, topics, slice_s: float = 1.0,
                       backjump_s: float = 0.5) -> Iterator[Batch]:
    """Re-cut batches into slices of ``slice_s`` interleaved across ``topics``, in arrival order.

    Batches that carry their log time (a bag: the order the messages arrived in, what a live
    node sees) are cut on the log time (:func:`_interleave_by_log_time`); others on their stamps
    (:func:`_interleave_by_stamp`).
    """
    it = iter(batches)
    first = next(it, None)
    if first is None:
        return iter(())
    chained = itertools.chain([first], it)
    if getattr(first, "log_time_ns", None) is not None:
        return _interleave_by_log_time(chained, topics, slice_s, backjump_s)
    return _interleave_by_stamp(chained, topics, slice_s, backjump_s)


def _interleave_by_log_time(batches: Iterable, topics, slice_s: float, backjump_s: float
                            ) -> Iterator[Batch]:
    """Slices ``[T_k, T_k+1)`` of log time, each fed topic by topic in ``topics`` order, with an
    extra cut at the log time of every stamp back-jump (more than ``backjump_s`` below that
    topic's newest stamp: a clock step): whatever arrived before the jump is fed, on every
    topic, before anything after it, as a live node receives them. A slice is released once
    every topic has data at or beyond its end (the end of input flushes the rest)."""
    topics = list(topics)
    pend: dict[str, list[Batch]] = {t: [] for t in topics}
    newest: dict[str, int | None] = {t: None for t in topics}
    stamp_max: dict[str, int | None] = {t: None for t in topics}
    jumps: dict[str, list[int]] = {t: [] for t in topics}   # log times of back-jumps, ascending
    slice_ns, back_ns = int(slice_s * 1e9), int(backjump_s * 1e9)

    def release(horizon: int | None) -> Iterator[Batch]:
        while True:
            heads = [int(pend[t][0].log_time_ns[0]) for t in topics if pend[t]]
            if not heads:
                return
            start = min(heads)
            cut = start - start % slice_ns + slice_ns
            for t in topics:
                while jumps[t] and jumps[t][0] <= start:
                    jumps[t].pop(0)
                if jumps[t]:
                    cut = min(cut, jumps[t][0])
            if horizon is not None and cut > horizon:
                return
            for t in topics:
                keep: list[Batch] = []
                for b in pend[t]:
                    n = len(b) if keep else int(np.searchsorted(b.log_time_ns, cut, side="left"))
                    if n == len(b) and not keep:
                        yield b
                        continue
                    if n:
                        yield b.slice(0, n)
                    keep.append(b.slice(n, len(b)) if n else b)
                pend[t] = keep

    for b in batches:
        if b.topic not in pend or len(b) == 0:
            if len(b):
                yield b
            continue
        st = np.asarray(b.stamp_ns, np.int64)
        prev = stamp_max[b.topic]
        run = np.maximum.accumulate(np.concatenate(([st[0] if prev is None else prev], st)))
        at = np.flatnonzero(st < run[:-1] - back_ns)
        if at.size:   # the newest stamp restarts after each jump
            for i in at.tolist():
                jumps[b.topic].append(int(b.log_time_ns[i]))
            tail = st[at[-1]:]
            stamp_max[b.topic] = int(tail.max())
        else:
            stamp_max[b.topic] = int(run[-1])
        pend[b.topic].append(b)
        newest[b.topic] = int(b.log_time_ns[-1])
        if all(v is not None for v in newest.values()):
            yield from release(min(v for v in newest.values() if v is not None))
    yield from release(None)


def _interleave_by_stamp(batches: Iterable, topics, slice_s: float = 1.0,
                         backjump_s: float = 0.5) -> Iterator[Batch]:
    """Re-cut batches into time slices of ``slice_s`` interleaved across ``topics``.

    A reader may deliver a long batch of one topic before the same period of another; the
    detector needs the streams within its GPS dropout timeout of each other. Data of a topic is
    released up to the smallest newest stamp over all ``topics`` (the end flushes the rest).
    Batches of other topics pass through unchanged. A topic's stamps jumping back by more than
    ``backjump_s`` (a clock step, a restarted sensor) first releases everything pending, so each
    topic keeps its arrival order and the detector sees the break (:class:`Detector`).
    """
    topics = list(topics)
    pend: dict[str, list] = {t: [] for t in topics}
    newest: dict[str, int | None] = {t: None for t in topics}
    slice_ns = int(slice_s * 1e9)
    next_cut: list[int | None] = [None]

    def release(horizon: int | None) -> Iterator[Batch]:
        while True:
            heads = [int(pend[t][0].stamp_ns[0]) for t in topics if pend[t]]
            if not heads:
                return
            start = min(heads)
            if next_cut[0] is None or next_cut[0] <= start:
                next_cut[0] = start - start % slice_ns + slice_ns
            cut = next_cut[0]
            if horizon is not None and cut > horizon + 1:
                return
            for t in topics:
                keep: list = []
                for b in pend[t]:
                    if keep:
                        keep.append(b)
                        continue
                    n = int(np.searchsorted(b.stamp_ns, cut, side="left"))
                    if n == len(b.stamp_ns):
                        yield b
                    else:
                        if n:
                            yield _slice_batch(b, 0, n)
                        keep.append(_slice_batch(b, n, len(b.stamp_ns)))
                pend[t] = keep
            next_cut[0] = cut + slice_ns

    back_ns = int(backjump_s * 1e9)
    seen_max: dict[str, int | None] = {t: None for t in topics}
    for b in batches:
        if b.topic not in pend or len(b.stamp_ns) == 0:
            if len(b.stamp_ns):
                yield b
            continue
        st = np.asarray(b.stamp_ns, np.int64)
        last = seen_max[b.topic]
        run = np.maximum.accumulate(np.concatenate(([st[0] if last is None else last], st)))
        jumps = np.flatnonzero(st < run[:-1] - back_ns)
        bounds = [0, *jumps.tolist(), st.size]
        for p, (a, c) in enumerate(itertools.pairwise(bounds)):
            if c <= a:
                continue
            if p > 0:   # this topic's clock jumped back: release everything before the jump
                yield from release(None)
                next_cut[0] = None
                for t in topics:
                    newest[t] = None
            piece = b if (a, c) == (0, st.size) else _slice_batch(b, a, c)
            pend[b.topic].append(piece)
            top = int(st[a:c].max())
            seen_max[b.topic] = top if p > 0 or seen_max[b.topic] is None else max(seen_max[b.topic], top)
            newest[b.topic] = top if newest[b.topic] is None else max(newest[b.topic], top)
            if all(v is not None for v in newest.values()):
                yield from release(min(newest.values()))
    yield from release(None)


def _slice_batch(b, i0: int, i1: int) -> Batch:
    if isinstance(b, Batch):
        return b.slice(i0, i1)
    return Batch(b.topic, b.kind, b.stamp_ns, b.values).slice(i0, i1)


def detect_batches(batches: Iterable, references, config: DetectorConfig | None = None,
                   detector: Detector | None = None, interleave: bool = True,
                   slice_s: float = FEED_SLICE_S) -> list[BridgeEvent]:
    """Feed batches into a (new) detector; return all events (flush included).

    ``interleave`` re-cuts them into time slices of ``slice_s`` across the detector topics, each
    slice fed GPS first, then odometry, then the IMUs (:func:`interleave_batches`, ``FEED_ORDER``):
    with GPS ahead of the grid the detector's result does not depend on the slice length (see
    :mod:`vbi_ros.detector.core`), and long slices keep the per-call overhead low. Pass False
    for batches already interleaved.
    """
    det = detector or Detector(references, config)
    events: list[BridgeEvent] = []
    it = interleave_batches(batches, FEED_ORDER, slice_s) if interleave else batches
    for b in it:
        events += _feed(det, b)
    events += det.flush()
    return events


def detect_bag(path, references, config: DetectorConfig | None = None,
               detector: Detector | None = None, topic_map: TopicMap | None = None) -> list[BridgeEvent]:
    """Run the detector over one bag (rosbag2 directory or bare .mcap), its topics read through
    ``topic_map`` (default: the contract names)."""
    det = detector or Detector(references, config)
    events = detect_batches(iter_bag(path, topic_map=topic_map), references, config, det)
    check_usable_streams(det.diagnostics(), path, topic_map)
    return events


def check_usable_streams(diagnostics: dict, where, topic_map: TopicMap | None = None) -> None:
    """BagError naming an IMU or odometry stream whose every sample was NaN/inf (a dead sensor
    is reported as such, not as a pass that ended too early)."""
    tm = topic_map or TopicMap()
    for stream, contract in (("front", TOPIC_FRONT), ("rear", TOPIC_REAR), ("odom", TOPIC_ODOM)):
        n_in = int(diagnostics.get(f"{stream}_samples_in", 0) or 0)
        n_bad = int(diagnostics.get(f"{stream}_nonfinite_dropped", 0) or 0)
        if n_in > 0 and n_bad >= n_in:
            raise BagError(f"{where}: every one of the {n_in} samples of {tm.bag_topic(contract)} "
                           "is NaN or infinite (a dead sensor): nothing to detect on")


@dataclass
class GriddedPass:
    """A whole pass on the distance grid plus its GPS fixes (odometer at each fix)."""

    grid: DistanceWindow
    gps_stamp_ns: np.ndarray
    gps_odom_m: np.ndarray
    gps_lat: np.ndarray
    gps_lon: np.ndarray
    fs_hz: float
    counters: dict


def gridded_pass(path, config: DetectorConfig | None = None,
                 topic_map: TopicMap | None = None) -> GriddedPass:
    """Synchronise a whole bag onto the distance grid (pipeline steps 1-3, no detection)."""
    return gridded_batches(iter_bag(path, topic_map=topic_map), config, where=str(path))


def gridded_batches(batches: Iterable, config: DetectorConfig | None = None,
                    where: str = "input") -> GriddedPass:
    """Synchronise batches (DESIGN.md Batch contract) of a whole pass onto the distance grid."""
    config = config or DetectorConfig()
    pipe = SpatialPipeline(step_m=config.step_m, wheelbase_m=config.wheelbase_m,
                           gravity_mps2=config.gravity_mps2, max_imu_gap_s=config.max_imu_gap_s,
                           max_odom_gap_s=config.max_odom_gap_s,
                                    stuck_samples=config.stuck_samples, saturation_mps2=config.saturation_mps2)
    chunks: list[JoinedChunk] = []
    gps: list[tuple] = []
    first_front: list[np.ndarray] = []
    n_front = 0
    for b in batches:
        if b.topic in (TOPIC_FRONT, TOPIC_REAR):
            axle = "front" if b.topic == TOPIC_FRONT else "rear"
            pipe.add_imu(axle, b.stamp_ns, b.values["acc_z_mps2"])
            if axle == "front" and n_front < 2000:
                first_front.append(np.asarray(b.stamp_ns))
                n_front += len(b.stamp_ns)
        elif b.topic == TOPIC_ODOM:
            pipe.add_odom(b.stamp_ns, b.values["distance_m"], b.values["speed_mps"])
        elif b.topic == TOPIC_GPS:
            lat = np.asarray(b.values["latitude_deg"], float)
            lon = np.asarray(b.values["longitude_deg"], float)
            st = b.values.get("status")
            if st is not None:
                lat = np.where(np.asarray(st) < 0, np.nan, lat)
            pipe.add_gps(b.stamp_ns, lat, lon)
        out = pipe.process()
        if len(out):
            chunks.append(out)
        gps.append(pipe.take_gps())
    out = pipe.process(final=True)
    if len(out):
        chunks.append(out)
    gps.append(pipe.take_gps())
    j = JoinedChunk.concat(chunks)
    if len(j) < 2:
        raise BagError(f"{where}: no usable IMU + odometry data (nothing on the distance grid)")
    grid = DistanceWindow(j.k0 * config.step_m, config.step_m, j.front_mps2, j.rear_mps2, j.speed_mps,
                          j.stamp_ns)
    g = [np.concatenate([x[i] for x in gps]) for i in range(4)]
    ts = np.concatenate(first_front) if first_front else np.zeros(0)
    fs = float(1e9 / np.median(np.diff(ts))) if ts.size > 2 else float("nan")
    counters = {k: v.counters for k, v in pipe.axles.items()}
    return GriddedPass(grid, g[0], g[1], g[2], g[3], fs, counters)
