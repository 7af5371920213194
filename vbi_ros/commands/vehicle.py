"""``vbi-ros vehicle identify BAG... -o VEHICLE.yaml [--template FILE.yaml]`` and
``vbi-ros vehicle check FILE.yaml``.

``identify`` estimates, from ordinary driving (no bridge needed), the wheelbase and each axle's
hop frequency and damping (:mod:`vbi_ros.identify`), each with its 1-sigma, prints them and writes
a vehicle file (:mod:`vbi_ros.vehicle_file`) built on ``--template`` (default: the paper's
half-car; see :func:`vbi_ros.identify.vehicle_from_identification`). Several bags are identified
one by one and combined (inverse-variance); a bag too short or too smooth is skipped with its
reason; when none identifies anything, nothing is written and the command exits 2.
``check`` validates a vehicle file (one line naming the bad field, exit 2).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from vbi_ros.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    i = sub.add_parser("identify", help="estimate wheelbase and axle hops from ordinary driving")
    i.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directory or .mcap file")
    i.add_argument("-o", "--output", required=True, metavar="VEHICLE.yaml", help="vehicle file to write")
    i.add_argument("--template", default=None, metavar="FILE.yaml",
                   help="vehicle file giving what driving does not show (body, stiffnesses); default Table I")
    i.add_argument("--json", action="store_true", help="print the estimates as JSON")
    c = sub.add_parser("check", help="validate a vehicle file")
    c.add_argument("file", metavar="FILE.yaml", help="the vehicle file to check")


def _combine(values):
    """Inverse-variance mean of (value, sigma) pairs."""
    from vbi_ros.identify import Estimate
    ok = [(v, s) for v, s in values if math.isfinite(v) and math.isfinite(s) and s > 0]
    if not ok:
        v = [v for v, _ in values if math.isfinite(v)]
        return Estimate(v[0] if v else float("nan"), float("inf"))
    w = [1.0 / (s * s) for _, s in ok]
    return Estimate(sum(wi * v for wi, (v, _) in zip(w, ok)) / sum(w), 1.0 / math.sqrt(sum(w)))


def run(args: argparse.Namespace) -> int:
    from vbi_ros.vehicle_file import load_vehicle_file, save_vehicle_file
    if args.action == "check":
        v = load_vehicle_file(args.file)
        print(f"{args.file}: ok (wheelbase {v.wheelbase_m:g} m)")
        return 0
    import dataclasses

    from vbi_ros.detector.offline import check_topics, iter_bag
    from vbi_ros.identify import (
        Identification,
        IdentifyError,
        identify,
        series_from_batches,
        vehicle_from_identification,
    )
    from vbi_ros.params import VehicleParams

    template = load_vehicle_file(args.template) if args.template else VehicleParams()
    out = Path(args.output)
    if not out.parent.exists():
        raise UserError(f"{out}: directory {out.parent} does not exist")
    got: list[Identification] = []
    reasons = []
    for b in args.bags:
        if not Path(b).exists():
            raise UserError(f"{b}: no such bag")
        check_topics(b)
        try:
            got.append(identify(series_from_batches(iter_bag(b))))
        except IdentifyError as exc:
            reasons.append(f"{b}: {exc}")
            print(f"vbi-ros vehicle identify: skipped {exc}", file=sys.stderr)
    if not got:
        raise UserError("nothing identified, no file written: " + "; ".join(reasons))
    keys = ("wheelbase_m", "hop_front_hz", "hop_rear_hz", "damping_front", "damping_rear")
    comb = {k: _combine([(getattr(g, k).value, getattr(g, k).sigma) for g in got]) for k in keys}
    ident = dataclasses.replace(got[0], **comb, distance_m=sum(g.distance_m for g in got))
    veh, comments = vehicle_from_identification(ident, template)
    header = (f"identified by vbi-ros vehicle identify from {len(got)} bag(s), {ident.distance_m:.0f} m of road\n"
              + "\n".join(f"{k}: {comb[k]}" for k in keys))
    save_vehicle_file(veh, out, comments, header)
    if args.json:
        print(json.dumps({**ident.to_dict(), "output": str(out)}, default=str))
    else:
        for k in keys:
            print(f"{k:14s} {comb[k]}")
        print(f"-> {out}")
    return 0
