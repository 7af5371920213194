"""``vbi-ros reference build BAG -o REF --bridge-id ID [--entry-odom M --exit-odom M]`` and
``vbi-ros reference info REF``.

``build`` synchronises the whole pass onto the distance grid and stores the signature window
around the bridge (format in :mod:`vbi_ros.detector.reference`). With ``--entry-odom`` and
``--exit-odom`` (surveyed ends, in that bag's odometer metres) they are used as given;
without, the ends are estimated from the signal by ``vbi_ros.alignment.estimate_ends`` (the
kinks of du, paired by ``--span-m`` when given). ``--near-odom`` restricts the estimate to +- (``--search-m``) of a guess.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from vbi_ros.commands.topic_args import add_topic_arguments, topic_map_from_args
from vbi_ros.errors import UserError
from vbi_ros.vehicle_file import add_vehicle_argument, vehicle_settings


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build a reference signature from a reference pass")
    b.add_argument("bag", metavar="BAG", help="drive bag (rosbag2 directory or .mcap) over the bridge")
    b.add_argument("-o", "--output", required=True, metavar="REF", help="output file (.npz)")
    b.add_argument("--bridge-id", required=True, help="id of the bridge (events carry it)")
    b.add_argument("--entry-odom", type=float, default=None, metavar="M", help="surveyed entry (odometer m)")
    b.add_argument("--exit-odom", type=float, default=None, metavar="M", help="surveyed exit (odometer m)")
    b.add_argument("--span-m", type=float, default=None, help="known span for estimated ends")
    b.add_argument("--near-odom", type=float, default=None, metavar="M",
                   help="approximate entry (odometer m) to restrict the end estimate")
    add_vehicle_argument(b)
    b.add_argument("--search-m", type=float, default=30.0,
                   help="search around the given/estimated ends (m, default 30)")
    b.add_argument("--context-m", type=float, default=20.0,
                   help="road kept on both sides of the bridge for the fingerprint (m, default 20)")
    add_topic_arguments(b)
    i = sub.add_parser("info", help="print what a reference file holds (validates it)")
    i.add_argument("refs", nargs="+", metavar="REF", help="reference files or directories")
    _add_bootstrap_arguments(sub)


def run(args: argparse.Namespace) -> int:
    from vbi_ros.detector.reference import load_reference
    if args.action == "info":
        for r in args.refs:
            print(load_reference(r).describe())
        return 0
    if args.action == "bootstrap":
        return _bootstrap(args)
    return _build(args)


def _build(args) -> int:
    import dataclasses

    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.offline import gridded_pass
    from vbi_ros.detector.reference import make_reference, save_reference
    from vbi_ros.alignment import AlignConfig, estimate_ends
    from vbi_ros.outputs import check_output_path
    check_output_path(args.output, "-o")  # before reading the bag; a missing directory is refused

    if (args.entry_odom is None) != (args.exit_odom is None):
        raise UserError("give both --entry-odom and --exit-odom (surveyed ends), or neither")
    try:
        cfg = DetectorConfig(search_m=args.search_m, context_m=args.context_m, **vehicle_settings(args))
        cfg.validate()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    gp = gridded_pass(args.bag, cfg, topic_map=topic_map_from_args(args))
    grid = gp.grid
    if args.entry_odom is not None:
        entry, exit_ = float(args.entry_odom), float(args.exit_odom)
        source = "surveyed"
    else:
        lo, hi = grid.x0_m, grid.x_end_m
        if args.near_odom is not None:
            lo, hi = args.near_odom - args.search_m, args.near_odom + args.search_m + (args.span_m or 100.0)
        acfg = AlignConfig(search_m=args.search_m, context_m=args.context_m, wheelbase_m=cfg.wheelbase_m,
                           vehicle=cfg.vehicle)
        est = estimate_ends(grid.slice_m(lo, hi), acfg, span_m=args.span_m)
        if not est.ok:
            raise UserError(f"could not estimate the bridge ends ({est.method}): {est.reason}; "
                            f"give --entry-odom/--exit-odom")
        entry, exit_, source = est.entry_m, est.exit_m, f"estimated:{est.method}"
    meta = dict(fs_hz=gp.fs_hz, wheelbase_m=cfg.wheelbase_m, source_bag=str(args.bag),
                vehicle=dataclasses.asdict(cfg.vehicle), software="vbi_ros",
                step_m=cfg.step_m)
    try:
        from vbi_ros import __version__
        meta["software"] = f"vbi_ros {__version__}"
    except ImportError:
        pass
    ref = make_reference(grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id=args.bridge_id,
                         entry_m=entry, exit_m=exit_, ends_source=source, search_m=cfg.search_m,
                         context_m=cfg.context_m, meta=meta)
    path = save_reference(ref, args.output)
    print(f"{path}: bridge {ref.bridge_id}, entry {ref.entry_m:.3f} m, exit {ref.exit_m:.3f} m ({source}), "
          f"{len(ref.window)} samples", file=sys.stderr)
    return 0


def _add_bootstrap_arguments(sub) -> None:
    b = sub.add_parser("bootstrap", help="references without a survey: a bridge inventory + many passes")
    b.add_argument("bags", nargs="+", metavar="BAG", help="bags (rosbag2 directories, .mcap, globs, directories)")
    b.add_argument("--inventory", required=True, metavar="BRIDGES.geojson",
                   help="RFC 7946 GeoJSON: a LineString (or a Point with span_m) per bridge, property bridge_id")
    b.add_argument("-o", "--output", required=True, metavar="REFDIR",
                   help="reference directory (<bridge_id>.npz + bootstrap.json; an earlier result there is refined)")
    b.add_argument("--min-passes", type=int, default=3, help="consistent passes needed for a reference (default 3)")
    b.add_argument("--search-m", type=float, default=40.0,
                   help="look for the bridge this far from its inventory ends (inventory + GPS error; default 40)")
    b.add_argument("--max-cross-track-m", type=float, default=8.0,
                   help="passes whose GPS track is farther from the bridge's axis are another road (default 8)")
    b.add_argument("--vehicle-id-from", choices=("dirname", "metadata"), default="dirname",
                   help="which vehicle a bag comes from: its parent directory's name (default) or its metadata")
    b.add_argument("--json", action="store_true", help="print bootstrap.json's summary as JSON on stdout")


def _bootstrap(args) -> int:
    """``vbi-ros reference bootstrap``: measure every bag, then the consensus per bridge."""
    import json
    import logging

    from vbi_ros.bootstrap.inventory import load_inventory
    from vbi_ros.bootstrap.passes import BootstrapConfig
    from vbi_ros.bootstrap.run import bootstrap_library, measure_bag, summary_lines
    from vbi_ros.fleet.bags import discover_bags, vehicle_id_for

    logging.getLogger("vbi_ros.detector").setLevel(logging.ERROR)
    inventory = load_inventory(args.inventory)
    try:
        config = BootstrapConfig(min_passes=args.min_passes, search_m=args.search_m,
                                 max_cross_track_m=args.max_cross_track_m)
        config.validate()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    bags = discover_bags(args.bags)
    evidence = []
    for bag in bags:
        vid = vehicle_id_for(bag, args.vehicle_id_from) or ""
        try:
            evidence += measure_bag(bag.path, inventory, config, vehicle_id=vid)
        except UserError as exc:            # one unreadable bag does not stop the others
            print(f"vbi-ros reference bootstrap: skipped {bag.path}: {exc}", file=sys.stderr)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:   # data the DSP refuses
            print(f"vbi-ros reference bootstrap: skipped {bag.path}: {type(exc).__name__}: {exc}", file=sys.stderr)
    doc = bootstrap_library(inventory, evidence, args.output, config, n_bags=len(bags))
    for line in summary_lines(doc):
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps(doc["summary"]))
    return 0
