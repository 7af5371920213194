"""``vbi-ros demo``: the live system over ROS 2 on an isolated domain, in under a minute.

Starts sim_node and detector_node as two processes (own ROS_DOMAIN_ID, localhost discovery),
drives the packaged two-bridge route, prints each bridge event as it arrives with its error
against the simulation's truth, and ends with one summary table.
"""
from __future__ import annotations

import argparse

from vbi_ros.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None, help="route scenario YAML (default: the packaged demo route)")
    parser.add_argument("--references", nargs="+", default=None,
                        help="reference files/directories (default: bags/references, or built once into a cache)")
    parser.add_argument("--fast", action="store_true", help="fast mode (sim time on /clock) instead of real time")
    parser.add_argument("--rate", type=float, default=None,
                        help="simulated seconds per wall second (default 1 in real time, 4 in fast mode)")
    parser.add_argument("--lossless", action="store_true",
                        help="reliable keep-all topics: sim_node waits when the detector lags instead of the "
                             "detector losing samples (for a loaded machine; real sensors never wait)")
    parser.add_argument("--namespace", default="", help="run the vehicle in a namespace, e.g. /bus042")
    parser.add_argument("--timeout", type=float, default=55.0, help="give up after this many seconds")
    parser.add_argument("--keep-logs", action="store_true", help="keep the node logs (printed path)")


def run(args: argparse.Namespace) -> int:
    from vbi_ros.ros.demo import run_demo      # the 'ros' extra: the CLI names it when missing
    rate = args.rate if args.rate is not None else (4.0 if args.fast else 1.0)
    if rate <= 0:
        raise UserError(f"--rate must be > 0, got {rate}")
    return run_demo(scenario=args.scenario, references=args.references, mode="fast" if args.fast else "realtime",
                    rate=rate, timeout_s=args.timeout, namespace=args.namespace, keep_logs=args.keep_logs,
                    lossless=args.lossless)
