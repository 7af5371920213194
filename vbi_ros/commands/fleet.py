"""``vbi-ros fleet BAG_DIR_OR_GLOB... --references DIR -o OUT/``: the detector over many bags on Dask.

One task per bag on a dask.distributed LocalCluster (threads by default; ``--processes`` for
process workers) or on an existing cluster (``--scheduler tcp://host:8786``; the workers must
see the bag and reference paths). Bags are keyed by the SHA-256 of their MCAP bytes: a rerun
skips bags already done, so an interrupted run loses and duplicates nothing. A failing bag is
listed with its reason in OUT/failures.jsonl and does not stop the others. Outputs (rebuilt
from the per-bag results OUT/bags/<hash>.jsonl at the end of every run): events.parquet,
events.geojson, bridges.json, bridges.csv, failures.jsonl, summary.json.
Needs the ``fleet`` extra (dask[distributed], pyarrow).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys

from vbi_ros.commands.topic_args import (
    add_topic_arguments,
    load_yaml_mapping,
    topic_map_from_args,
)
from vbi_ros.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG_DIR_OR_GLOB",
                   help="bags (rosbag2 directories or .mcap), globs, or directories searched recursively")
    p.add_argument("--references", nargs="+", default=None, metavar="REF",
                   help="reference signature files or directories (optional with --inventory)")
    p.add_argument("--inventory", default=None, metavar="BRIDGES.geojson",
                   help="bootstrap references from this bridge inventory first (OUT/references), then detect")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output directory")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="existing Dask scheduler to use")
    p.add_argument("--workers", type=int, default=1, help="local workers (default 1; this is I/O + numpy work)")
    p.add_argument("--processes", action="store_true", help="local workers as processes (default: threads)")
    p.add_argument("--dashboard", nargs="?", const="127.0.0.1:8787", default=None, metavar="ADDRESS",
                   help="serve the Dask dashboard of the local cluster (default: none; ADDRESS default "
                        "127.0.0.1:8787)")
    p.add_argument("--vehicle-id-from", choices=("dirname", "metadata"), default="dirname",
                   help="vehicle id = the directory holding each bag (default) or custom_data.vehicle_id")
    p.add_argument("--detector-config", default=None, metavar="YAML",
                   help="flat mapping of DetectorConfig overrides (YAML/JSON); a topics: key maps the topics")
    add_topic_arguments(p, config_option=False)
    p.add_argument("--vehicle", default=None, metavar="FILE.yaml",
                   help="the vehicles' half-car (vehicle file; wheelbase = d1_m + d2_m)")
    p.add_argument("--no-truth", action="store_true",
                   help="ignore /ground_truth/odom even when present (it is only used for evaluation columns)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("-v", "--verbose", action="store_true", help="log every rejected pass")


def run(args: argparse.Namespace) -> int:
    from vbi_ros.fleet.bags import discover_bags
    from vbi_ros.fleet.runner import run_fleet

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="vbi-ros fleet: %(name)s: %(message)s")
    import distributed  # noqa: F401 - its import configures its loggers; quieten them after
    logging.getLogger("distributed").setLevel(logging.INFO if args.verbose else logging.ERROR)
    if not args.verbose:  # rejected passes are counted in the per-bag diagnostics instead
        logging.getLogger("vbi_ros.detector").setLevel(logging.ERROR)
    detector = load_yaml_mapping(args.detector_config)
    topic_map = topic_map_from_args(args)  # the config's topics: section, then --topic
    detector.pop("topics", None)
    if detector:
        try:
            from vbi_ros.detector.config import DetectorConfig
            DetectorConfig.from_dict(detector)
        except (TypeError, ValueError) as exc:
            raise UserError(f"--detector-config {args.detector_config}: {exc}") from exc
    if not args.references and not args.inventory:
        raise UserError("give --references, --inventory, or both")
    if args.vehicle:
        import dataclasses
        from vbi_ros.vehicle_file import load_vehicle_file
        veh = load_vehicle_file(args.vehicle)
        if "wheelbase_m" in detector and abs(float(detector["wheelbase_m"]) - veh.wheelbase_m) > 1e-6:
            raise UserError(f"--detector-config wheelbase_m {detector['wheelbase_m']} contradicts --vehicle "
                            f"{args.vehicle} (d1_m + d2_m = {veh.wheelbase_m:g} m)")
        detector = {**detector, "wheelbase_m": veh.wheelbase_m}
    # fail early and clearly on a bad reference library (rather than once per bag)
    from vbi_ros.detector.reference import load_library
    refs = load_library(args.references) if args.references else []
    bags = discover_bags(args.bags)
    options = {"references": [str(p) for p in args.references or []], "detector": detector,
               "vehicle": dataclasses.asdict(veh) if args.vehicle else None,
               "with_truth": not args.no_truth, "topics": dict(topic_map.topics)}
    if args.inventory:
        return _with_inventory(args, bags, options)
    summary = run_fleet(bags, args.output, options, scheduler=args.scheduler, workers=args.workers,
                        processes=args.processes, vehicle_id_from=args.vehicle_id_from, dashboard=args.dashboard,
                        progress_stream=None if args.quiet else sys.stderr)
    d = summary.to_dict()
    print(json.dumps({"bags": d["n_bags"], "processed": d["n_processed"], "skipped_done": d["n_skipped"],
                      "failed": d["n_failed"], "events": d["n_events"], "references": len(refs),
                      "bags_per_s": round(d["bags_per_s"], 3), "imu_msgs_per_s": round(d["imu_msgs_per_s"]),
                      "output": args.output}))
    for f in summary.failures:
        print(f"vbi-ros fleet: failed: {f['bag_path']}: {f['reason']}", file=sys.stderr)
    return 0 if summary.n_failed == 0 else 1


def _with_inventory(args: argparse.Namespace, bags, options: dict) -> int:
    """``--inventory``: bootstrap (Dask), consensus, then detection with the new references,
    with the same ``options`` (vehicle, topics, detector settings) as a plain fleet run."""
    from vbi_ros.bootstrap.fleet import run_fleet_with_inventory

    res = run_fleet_with_inventory(bags, args.output, options, args.inventory, scheduler=args.scheduler,
                                   workers=args.workers, processes=args.processes,
                                   vehicle_id_from=args.vehicle_id_from,
                                   progress_stream=None if args.quiet else sys.stderr)
    det = res["detect"].to_dict() if res["detect"] is not None else {}
    print(json.dumps({"bags": len(bags), "bootstrap": res["bootstrap"], "bootstrap_report": res["report"],
                      "measured": res["measure"].n_processed, "processed": det.get("n_processed", 0),
                      "skipped_done": det.get("n_skipped", 0), "events": det.get("n_events", 0),
                      "failed": res["measure"].n_failed + det.get("n_failed", 0), "references": res["references"],
                      "output": args.output}))
    failures = res["measure"].failures + (res["detect"].failures if res["detect"] is not None else [])
    for f in failures:
        print(f"vbi-ros fleet: failed: {f['bag_path']}: {f['reason']}", file=sys.stderr)
    return 0 if not failures else 1
