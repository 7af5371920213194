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

from vbi_ros.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build a reference signature from a reference pass")
    b.add_argument("bag", metavar="BAG")
    b.add_argument("-o", "--output", required=True, metavar="REF", help="output file (.npz)")
    b.add_argument("--bridge-id", required=True)
    b.add_argument("--entry-odom", type=float, default=None, metavar="M", help="surveyed entry (odometer m)")
    b.add_argument("--exit-odom", type=float, default=None, metavar="M", help="surveyed exit (odometer m)")
    b.add_argument("--span-m", type=float, default=None, help="known span for estimated ends")
    b.add_argument("--near-odom", type=float, default=None, metavar="M",
                   help="approximate entry (odometer m) to restrict the end estimate")
    b.add_argument("--wheelbase-m", type=float, default=3.75)
    b.add_argument("--search-m", type=float, default=30.0)
    b.add_argument("--context-m", type=float, default=20.0)
    i = sub.add_parser("info", help="print what a reference file holds (validates it)")
    i.add_argument("refs", nargs="+", metavar="REF")


def run(args: argparse.Namespace) -> int:
    from vbi_ros.detector.reference import load_reference
    if args.action == "info":
        for r in args.refs:
            print(load_reference(r).describe())
        return 0
    return _build(args)


def _build(args) -> int:
    import dataclasses
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.offline import gridded_pass
    from vbi_ros.detector.reference import make_reference, save_reference
    from vbi_ros.alignment import AlignConfig, estimate_ends

    if (args.entry_odom is None) != (args.exit_odom is None):
        raise UserError("give both --entry-odom and --exit-odom (surveyed ends), or neither")
    try:
        cfg = DetectorConfig(wheelbase_m=args.wheelbase_m, search_m=args.search_m, context_m=args.context_m)
        cfg.validate()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    gp = gridded_pass(args.bag, cfg)
    grid = gp.grid
    if args.entry_odom is not None:
        entry, exit_ = float(args.entry_odom), float(args.exit_odom)
        source = "surveyed"
    else:
        lo, hi = grid.x0_m, grid.x_end_m
        if args.near_odom is not None:
            lo, hi = args.near_odom - args.search_m, args.near_odom + args.search_m + (args.span_m or 100.0)
        acfg = AlignConfig(search_m=args.search_m, context_m=args.context_m, wheelbase_m=args.wheelbase_m,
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
