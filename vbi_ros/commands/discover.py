"""``vbi-ros discover BAG [BAG ...] [--json]``: bridges found without a reference.

Synchronises each bag (rosbag2 directory or bare ``.mcap``) onto the distance grid
(:func:`vbi_ros.detector.offline.gridded_pass`) and runs :func:`vbi_ros.dsp.discovery.discover`:
stretches where the wheel-input difference of the two axles says "bridge". Each candidate is
one line: with ``--json`` a JSON object (``bag``, ``start_m``, ``end_m`` in that bag's odometer
metres, ``length_m``, ``peak_db``, ``mean_db``, ``start_stamp_ns``/``end_stamp_ns`` of the front
axle, ``latitude``/``longitude`` of the GPS fix nearest the start when there is one), else a
short text line. This seeds a reference::

    vbi-ros reference build BAG --near-odom START_M --bridge-id ID -o ID.npz

Diagnostics (lag residual, road residual, fitted rear axle) go to stderr with ``--diagnostics``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from vbi_ros.commands.topic_args import add_topic_arguments, topic_map_from_args
from vbi_ros.errors import UserError
from vbi_ros.vehicle_file import add_vehicle_argument, vehicle_settings


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory or .mcap file")
    p.add_argument("--json", action="store_true", help="one JSON object per candidate")
    add_vehicle_argument(p)
    p.add_argument("--threshold-db", type=float, default=None, help="energy ratio for a candidate (dB)")
    p.add_argument("--min-length-m", type=float, default=None, help="shortest candidate (m)")
    p.add_argument("--method", choices=("wheel_inputs", "subtraction"), default="wheel_inputs",
                   help="statistic (default wheel_inputs: any speed profile, axle mismatch fitted)")
    p.add_argument("--diagnostics", action="store_true", help="print what discovery did per bag to stderr")
    add_topic_arguments(p)


def _config(args):
    import dataclasses

    from vbi_ros.dsp.discovery import DiscoveryConfig
    kw = {"wheelbase_m": 3.75, "method": args.method, **vehicle_settings(args)}
    if args.threshold_db is not None:
        kw["threshold_db"] = args.threshold_db
    if args.min_length_m is not None:
        kw["min_length_m"] = args.min_length_m
    try:
        cfg = dataclasses.replace(DiscoveryConfig(), **kw)
        cfg.validate()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    return cfg


def _nearest_fix(gp, x_m: float) -> tuple[float, float] | None:
    odom = np.asarray(gp.gps_odom_m, float)
    lat = np.asarray(gp.gps_lat, float)
    lon = np.asarray(gp.gps_lon, float)
    ok = np.isfinite(odom) & np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        return None
    i = int(np.argmin(np.abs(odom[ok] - x_m)))
    return float(lat[ok][i]), float(lon[ok][i])


def candidate_record(bag: str, cand, gp) -> dict:
    """The JSON object of one candidate (keys in a fixed order)."""
    rec = {"bag": bag, **cand.to_dict(), "length_m": round(cand.length_m, 3)}
    fix = _nearest_fix(gp, cand.start_m)
    if fix is not None:
        rec["latitude"], rec["longitude"] = round(fix[0], 7), round(fix[1], 7)
    return rec


def run(args: argparse.Namespace) -> int:
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.offline import gridded_pass
    from vbi_ros.dsp.discovery import discover_with_info

    cfg = _config(args)
    try:
        dcfg = DetectorConfig(**vehicle_settings(args))
        dcfg.validate()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    for b in args.bags:
        if not Path(b).exists():
            raise UserError(f"{b}: no such bag")
    topic_map = topic_map_from_args(args)
    for b in args.bags:
        gp = gridded_pass(b, dcfg, topic_map=topic_map)
        cands, info = discover_with_info(gp.grid, cfg)
        for c in cands:
            rec = candidate_record(str(b), c, gp)
            if args.json:
                print(json.dumps(rec, allow_nan=False, default=_nan_none), flush=True)
            else:
                print(f"{b}: candidate {c.start_m:.1f} .. {c.end_m:.1f} m ({c.length_m:.1f} m), "
                      f"peak {c.peak_db:.1f} dB", flush=True)
        if args.diagnostics:
            diag = {k: (_nan_none(v) if isinstance(v, float) else v) for k, v in info.to_dict().items()}
            print(json.dumps({"bag": str(b), "candidates": len(cands), **diag}, default=_nan_none),
                  file=sys.stderr)
    return 0


def _nan_none(v):
    if isinstance(v, (np.floating, float)):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return str(v)
