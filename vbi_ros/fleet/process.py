"""The default per-bag fleet task: run the detector over one bag, attach the bridge indicator.

``process_bag(bag_path, options) -> dict`` (runs on a Dask worker; plain JSON-able result):

* ``options["references"]``: reference files/directories (``vbi_ros.detector.reference.load_library``)
* ``options["detector"]``: flat DetectorConfig overrides (``DetectorConfig.from_dict``)
* ``options["vehicle_id"]``: vehicle id for the detector's event ids (set per bag by the runner)
* ``options["indicator"]``: IndicatorConfig overrides
* ``options["capture_windows"]`` (default True): keep the indicator the detector attached to
  each exit event (computed on the very window it aligned); False: recompute it from
  ``gridded_pass`` of the whole bag (a second pass over the bag; a cross-check)
* ``options["read_once"]`` (default True): a bag up to 64 MB is read once, whole (one metadata
  parse, one decode for the topic check, the detector, the info and the truth); False: the
  streaming reads of :func:`vbi_ros.detector.offline.detect_bag` (long bags always)
* ``options["with_truth"]`` (default True): if the bag carries ``/ground_truth/odom`` (simulated
  drives), add ``truth_chainage_m`` (true front-axle chainage at the event's stamp) to each
  event and the bag's true bridge ends to ``info`` -- for evaluation only; the detector never
  sees it.

The detector computes the indicator itself (``Detector(..., indicator=IndicatorConfig)``,
:func:`vbi_ros.dsp.indicators.bridge_indicators` over the aligned on-bridge stretch) and
attaches it to the exit event as ``indicator``; with ``capture_windows=False``, or for an exit
event without one, the detector's ``gridded_pass`` of the whole bag is used between the pass's
entry and exit.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from vbi_ros.contract import TRUTH_TOPIC, TopicMap
from vbi_ros.dsp.indicators import (
    IndicatorConfig,
    bridge_indicators,
    vehicle_exclusion_bands,
)


@functools.lru_cache(maxsize=8)
def _library(paths: tuple[str, ...]):
    from vbi_ros.detector.reference import load_library
    return load_library(list(paths))


def indicator_config(options: dict, vehicle=None) -> IndicatorConfig:
    """IndicatorConfig from ``options["indicator"]``; unless ``exclude_hz`` is given, the bands
    of the vehicle's own modes (body, axle hop; :func:`vehicle_exclusion_bands`) are excluded."""
    d = dict(options.get("indicator") or {})
    if "exclude_hz" in d:
        d["exclude_hz"] = tuple(tuple(map(float, b)) for b in d["exclude_hz"])
    elif vehicle is not None:
        from vbi_ros.physics.vehicle import vehicle_frequencies_hz
        d["exclude_hz"] = vehicle_exclusion_bands(vehicle_frequencies_hz(vehicle))
    return IndicatorConfig(**d)


_WHOLE_READ_BYTES = 64 << 20   # bags up to this size are read once, whole, into memory


def _bag_bytes(bag_path: str) -> int:
    from pathlib import Path
    p = Path(bag_path)
    files = [p] if p.is_file() else list(p.glob("*.mcap"))
    return sum(f.stat().st_size for f in files if f.is_file())


def _read_once(bag_path: str):
    """A short bag read once (one metadata parse, one decode) instead of once per question
    (topics, batches, info, truth): the per-bag overhead of a fleet of snippets."""
    from vbi_ros.bag.reader import read_bag
    from vbi_ros.detector.offline import DETECTOR_TOPICS
    from vbi_ros.errors import BagError

    data = read_bag(bag_path)
    have = set(data.info.topics)
    missing = [t for t in DETECTOR_TOPICS if t not in have]
    if missing:
        raise BagError(f"{bag_path}: missing topic(s) {', '.join(missing)} (has: {', '.join(sorted(have))})")
    return data


def detector_config(options: dict):
    """The DetectorConfig of a fleet task: ``options["detector"]`` overrides, the bag's
    ``vehicle_id`` and the ``--vehicle`` half-car (``options["vehicle"]``, already validated)."""
    from vbi_ros.detector.config import DetectorConfig

    det_opts = dict(options.get("detector") or {})
    if options.get("vehicle_id"):
        det_opts.setdefault("vehicle_id", str(options["vehicle_id"]))
    config = DetectorConfig.from_dict(det_opts)
    if options.get("vehicle"):
        import dataclasses
        from vbi_ros.params import VehicleParams
        config = dataclasses.replace(config, vehicle=VehicleParams(**options["vehicle"]))
    return config


def process_bag(bag_path: str, options: dict) -> dict:
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import DETECTOR_TOPICS, detect_bag, detect_batches

    refs = _library(tuple(str(p) for p in options["references"]))
    config = detector_config(options)
    icfg = indicator_config(options, config.vehicle)
    det = Detector(refs, config, indicator=icfg)

    topic_map = TopicMap(options.get("topics") or {})
    read_once = (bool(options.get("read_once", True)) and topic_map.is_identity()
                 and _bag_bytes(bag_path) <= _WHOLE_READ_BYTES)
    data = _read_once(bag_path) if read_once else None
    if data is not None:
        batches = [data[t] for t in DETECTOR_TOPICS if len(data[t].stamp_ns)]
        raw = detect_batches(batches, refs, config, detector=det)
        info = data.info
    else:
        from vbi_ros.bag.reader import bag_info
        raw = detect_bag(bag_path, refs, config, detector=det, topic_map=topic_map)
        info = bag_info(bag_path)
    events = [e.to_dict() for e in raw]
    own = bool(options.get("capture_windows", True))
    whole_pass = None
    n_fallback = 0
    for i, ev in enumerate(events):
        if ev.get("event") != "exit" or (own and isinstance(ev.get("indicator"), dict)):
            continue
        # the detector's own gridding of the whole bag, between this pass's entry and exit
        entry = next((e for e in reversed(events[:i]) if e.get("event") == "entry"
                      and e.get("bridge_id") == ev["bridge_id"]), None)
        if entry is None:
            continue
        if whole_pass is None:
            from vbi_ros.detector.offline import gridded_pass
            whole_pass = gridded_pass(bag_path, config, topic_map=topic_map).grid
        ev["indicator"] = bridge_indicators(whole_pass, float(entry["odom_m"]), float(ev["odom_m"]), icfg)
        n_fallback += 1

    n_imu = sum(t.count for name, t in info.topics.items() if t.kind == "imu")
    out_info: dict = {"diagnostics": _plain(det.diagnostics()), "duration_s": info.duration_s,
                      "indicator_from_whole_pass": n_fallback}
    truth_topic = topic_map.bag_topic(TRUTH_TOPIC)
    if options.get("with_truth", True) and truth_topic in info.topics:
        truth = data[truth_topic] if data is not None else None
        _attach_truth(bag_path, events, truth, truth_topic)
        if info.vbi_ros and isinstance(info.vbi_ros.get("bridges"), list):
            out_info["truth_bridges"] = info.vbi_ros["bridges"]
    return {"events": events, "n_imu_msgs": int(n_imu), "info": out_info}


def _attach_truth(bag_path: str, events: list[dict], truth=None, topic: str = TRUTH_TOPIC) -> None:
    if truth is None:
        from vbi_ros.bag.reader import read_bag
        truth = read_bag(bag_path, topics=[topic])[topic]
    t = np.asarray(truth.stamp_ns, dtype=np.int64)
    x = np.asarray(truth.values["distance_m"], dtype=float)
    if t.size < 2:
        return
    for ev in events:
        s = ev.get("stamp_ns")
        if s is not None and t[0] <= s <= t[-1]:
            ev["truth_chainage_m"] = float(np.interp(float(s - t[0]), (t - t[0]).astype(float), x))


def _plain(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.integer,)):
            v = int(v)
        elif isinstance(v, (np.floating,)):
            v = float(v)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        if isinstance(v, (int, float, str, bool)) or v is None:
            out[k] = v
    return out
