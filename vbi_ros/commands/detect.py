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
from typing import IO

from vbi_ros.commands.topic_args import add_topic_arguments, topic_map_from_args
from vbi_ros.detector.config import DetectorConfig, load_detector_config
from vbi_ros.errors import UserError
from vbi_ros.outputs import atomic_output, check_output_path
from vbi_ros.vehicle_file import add_vehicle_argument, vehicle_settings


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory or .mcap file")
    p.add_argument("--references", "-r", nargs="+", required=True, metavar="REF",
                   help="reference file(s) or directory (library)")
    p.add_argument("-o", "--output", default=None, help="events JSON-lines file (default stdout)")
    p.add_argument("--config", "--detector-config", dest="config", default=None, metavar="YAML",
                   help="detector parameters (vbi_ros/config/detector.yaml or a plain mapping, with an "
                        "'align:' section for the alignment's thresholds and a 'topics:' section for the topic "
                        "map); the options below override it")
    p.add_argument("--vehicle-id", default=None, help="vehicle id stamped on events (default vehicle)")
    add_vehicle_argument(p)
    p.add_argument("--search-m", type=float, default=None,
                   help=f"GPS search window (m, default {DetectorConfig.search_m:g})")
    p.add_argument("--min-score", type=float, default=None, help="reject alignments scoring below (default 0.5)")
    p.add_argument("--diagnostics", action="store_true", help="print detector counters per bag to stderr")
    p.add_argument("-v", "--verbose", action="store_true", help="log passes and reasons to stderr")
    add_topic_arguments(p, config_option=False)


def _detect_all(args: argparse.Namespace, refs, cfg: DetectorConfig, out: IO[str]) -> int:
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_bag

    n = 0
    for b in args.bags:
        det = Detector(refs, cfg)
        events = detect_bag(b, refs, cfg, detector=det, topic_map=topic_map_from_args(args))
        for ev in events:
            out.write(ev.to_json() + "\n")
        n += len(events)
        out.flush()
        if args.diagnostics:
            print(json.dumps({"bag": str(b), **det.diagnostics()}, default=str), file=sys.stderr)
    return n


def run(args: argparse.Namespace) -> int:
    from vbi_ros.detector.reference import load_library

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.output:
        check_output_path(args.output)  # before any work: a bad -o is refused at once
    try:
        cfg = load_detector_config(args.config) if args.config else DetectorConfig()
        given = {k: v for k, v in (("vehicle_id", args.vehicle_id), ("search_m", args.search_m),
                                   ("min_score", args.min_score)) if v is not None}
        cfg = dataclasses.replace(cfg, **given, **vehicle_settings(args))
        cfg.validate()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    refs = load_library(args.references)
    for b in args.bags:
        if not Path(b).exists():
            raise UserError(f"{b}: no such bag")
    if args.output:  # every bag is detected before the file replaces a previous one
        with atomic_output(args.output) as out:
            n = _detect_all(args, refs, cfg, out)
    else:
        n = _detect_all(args, refs, cfg, sys.stdout)
    if args.output:
        print(f"{n} events from {len(args.bags)} bag(s) -> {args.output}", file=sys.stderr)
    return 0
