"""``vbi-ros detect BAG [BAG ...] --references REF [REF ...] [-o EVENTS.jsonl]``.

Runs the streaming detector over each bag (rosbag2 directory or bare ``.mcap``) exactly as the
ROS node would, and writes one JSON bridge event per line (schema in
:mod:`vbi_ros.detector.events`) to stdout or ``-o``. REF may be a file or a directory of
references (a library). Diagnostics go to stderr with ``--diagnostics``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path

from vbi_ros.detector.config import DetectorConfig, load_detector_config
from vbi_ros.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory or .mcap file")
    p.add_argument("--references", "-r", nargs="+", required=True, metavar="REF",
                   help="reference file(s) or directory (library)")
    p.add_argument("-o", "--output", default=None, help="events JSON-lines file (default stdout)")
    p.add_argument("--config", default=None, metavar="YAML",
                   help="detector parameters (vbi_ros/config/detector.yaml or a plain mapping, with an "
                        "'align:' section for the alignment's thresholds); the options below override it")
    p.add_argument("--vehicle-id", default=None, help="vehicle id stamped on events (default vehicle)")
    p.add_argument("--wheelbase-m", type=float, default=None, help="front-to-rear axle distance (m, default 3.75)")
    p.add_argument("--search-m", type=float, default=None,
                   help=f"GPS search window (m, default {DetectorConfig.search_m:g})")
    p.add_argument("--min-score", type=float, default=None, help="reject alignments scoring below (default 0.5)")
    p.add_argument("--diagnostics", action="store_true", help="print detector counters per bag to stderr")
    p.add_argument("-v", "--verbose", action="store_true", help="log passes and reasons to stderr")


def run(args: argparse.Namespace) -> int:
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_bag
    from vbi_ros.detector.reference import load_library

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    refs = load_library(args.references)
    try:
        cfg = load_detector_config(args.config) if args.config else DetectorConfig()
        given = {k: v for k, v in (("vehicle_id", args.vehicle_id), ("wheelbase_m", args.wheelbase_m),
                                   ("search_m", args.search_m), ("min_score", args.min_score)) if v is not None}
        cfg = dataclasses.replace(cfg, **given)
        cfg.validate()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    for b in args.bags:
        if not Path(b).exists():
            raise UserError(f"{b}: no such bag")
    out = open(args.output, "w", encoding="utf-8") if args.output else sys.stdout
    n = 0
    try:
        for b in args.bags:
            det = Detector(refs, cfg)
            events = detect_bag(b, refs, cfg, detector=det)
            for ev in events:
                out.write(ev.to_json() + "\n")
            n += len(events)
            out.flush()
            if args.diagnostics:
                print(json.dumps({"bag": str(b), **det.diagnostics()}, default=str), file=sys.stderr)
    finally:
        if out is not sys.stdout:
            out.close()
    if args.output:
        print(f"{n} events from {len(args.bags)} bag(s) -> {args.output}", file=sys.stderr)
    return 0
