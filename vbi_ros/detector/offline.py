"""Offline use of the streaming detector: feed a whole bag (nothing else differs from live).

``detect_batches(batches, references, config)`` feeds time-ordered reader batches (contract in
DESIGN.md: ``Batch(topic, kind, stamp_ns, values)``) into one :class:`Detector`;
``detect_bag(path, references, config)`` reads a rosbag2 directory or a bare ``.mcap`` with
``vbi_ros.bag.reader.iter_batches``.
``gridded_pass(path, config)`` returns a whole pass on the distance grid plus its GPS (for
building references and plots).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.dsp.subtraction import JoinedChunk, SpatialPipeline
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.errors import BagError

TOPIC_FRONT = "/vehicle/front_axle/imu"
TOPIC_REAR = "/vehicle/rear_axle/imu"
TOPIC_GPS = "/gps/fix"
TOPIC_ODOM = "/vehicle/odom"
DETECTOR_TOPICS = (TOPIC_FRONT, TOPIC_REAR, TOPIC_GPS, TOPIC_ODOM)
FEED_ORDER = (TOPIC_GPS, TOPIC_ODOM, TOPIC_FRONT, TOPIC_REAR)   # per slice: GPS ahead of the grid
FEED_SLICE_S = 20.0
log = logging.getLogger("vbi_ros.detector")


@dataclass
class _Batch:
    topic: str
    kind: str
    stamp_ns: np.ndarray
    values: dict


def iter_bag(path, topics=DETECTOR_TOPICS) -> Iterator:
    """Batches of a bag via :func:`vbi_ros.bag.reader.iter_batches`; checks the path first."""
    from vbi_ros.bag.reader import iter_batches

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    return iter_batches(path, topics=list(topics))


def bag_topics(path) -> set[str]:
    """Topics present in a bag (for a clear 'missing topic' error)."""
    path = Path(path)
    try:
        from rosbags.highlevel import AnyReader
        with AnyReader([path]) as r:
            return {c.topic for c in r.connections}
    except Exception as exc:
        raise BagError(f"{path}: cannot open bag ({type(exc).__name__}: {exc})") from None


def check_topics(path, needed=DETECTOR_TOPICS) -> None:
    have = bag_topics(path)
    missing = [t for t in needed if t not in have]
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
                       backjump_s: float = 0.5) -> Iterator[_Batch]:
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

    def release(horizon: int | None) -> Iterator[_Batch]:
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
        for p, (a, c) in enumerate(zip(bounds[:-1], bounds[1:])):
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


def _slice_batch(b, i0: int, i1: int) -> _Batch:
    vals = {k: (v[i0:i1] if isinstance(v, np.ndarray) and v.shape[:1] == b.stamp_ns.shape else v)
            for k, v in b.values.items()}
    return _Batch(b.topic, b.kind, b.stamp_ns[i0:i1], vals)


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
               detector: Detector | None = None) -> list[BridgeEvent]:
    """Run the detector over one bag (rosbag2 directory or bare .mcap)."""
    check_topics(path)
    return detect_batches(iter_bag(path), references, config, detector)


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


def gridded_pass(path, config: DetectorConfig | None = None) -> GriddedPass:
    """Synchronise a whole bag onto the distance grid (pipeline steps 1-3, no detection)."""
    check_topics(path)
    return gridded_batches(iter_bag(path), config, where=str(path))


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
