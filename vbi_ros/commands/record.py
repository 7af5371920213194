"""``vbi-ros record -o BAG [--topics ...]``: record topics from a live ROS 2 graph to MCAP.

Any topic (the contract topics by default; ``bridge_events``, ``/diagnostics``, ``/tf_static``...
by the type the graph advertises), with its publishers' QoS profiles, chunk CRCs and
``ros_distro: jazzy`` (:mod:`vbi_ros.ros.recorder`).

Stops on SIGINT/SIGTERM, after ``--duration`` seconds, or ``--idle-stop`` seconds after the last
message; the bag is closed properly in every case. Uses the current ROS_DOMAIN_ID.
"""
from __future__ import annotations

import argparse
import shutil
import signal
import sys
import threading
import time

from vbi_ros.errors import UserError



def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", required=True, help="bag directory to create (rosbag2 MCAP)")
    parser.add_argument("--topics", nargs="+", default=None,
                        help="topics to record, any type (default: all contract topics, ground truth included)")
    parser.add_argument("--namespace", default="", help="vehicle namespace, e.g. /bus042")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = no limit)")
    parser.add_argument("--idle-stop", type=float, default=0.0,
                        help="stop this many seconds after the last message (0 = never)")
    parser.add_argument("--compression", choices=["none", "zstd"], default="none", help="MCAP chunk compression")
    parser.add_argument("--quiet", action="store_true", help="no summary on stdout")


def record(output: str, topics: list[str] | None = None, namespace: str = "", duration_s: float = 0.0,
           idle_stop_s: float = 0.0, compression: str = "none", stop_event: threading.Event | None = None,
           ready_event: threading.Event | None = None) -> dict[str, int]:
    """Record until stopped; returns message counts per topic."""
    from vbi_ros.ros.env import ensure_ament_prefix
    ensure_ament_prefix()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from vbi_ros.ros.recorder import Recorder
    from vbi_ros.ros.runtime import shutdown, spin_in_thread

    stop = stop_event or threading.Event()
    own_signals = threading.current_thread() is threading.main_thread()
    previous = {}
    if own_signals:
        previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=["--ros-args"], signal_handler_options=SignalHandlerOptions.NO)
    node = executor = spinner = None
    try:
        node = Recorder(output, topics, None if compression == "none" else compression,
                        namespace=namespace or "")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = spin_in_thread(executor)
        if ready_event is not None:
            ready_event.set()
        t0 = time.monotonic()
        last_total, last_change = 0, t0
        next_discovery = t0
        while not stop.is_set() and spinner.is_alive():
            stop.wait(0.1)
            now = time.monotonic()
            if now >= next_discovery:      # topics whose publisher appears later are picked up
                node.discover()
                next_discovery = now + 0.5
            total = sum(node.counts.values())
            if total != last_total:
                last_total, last_change = total, now
            if duration_s > 0 and now - t0 >= duration_s:
                break
            if idle_stop_s > 0 and total > 0 and now - last_change >= idle_stop_s:
                break
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=2.0)
        missing = node.missing
        counts = node.close()
        if not counts:
            shutil.rmtree(output, ignore_errors=True)      # no empty bag left behind
            raise UserError(f"nothing recorded: no publisher appeared on {', '.join(missing)}")
        for topic in missing:
            print(f"vbi-ros record: warning: no publisher appeared on {topic}: not recorded", file=sys.stderr)
        return counts
    finally:
        if node is not None:
            node.close()
        shutdown(executor, spinner, [node])
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(args: argparse.Namespace) -> int:
    counts = record(args.output, args.topics, args.namespace, args.duration, args.idle_stop, args.compression)
    if not args.quiet:
        for topic, n in counts.items():
            print(f"{topic}\t{n}")
        print(f"wrote {args.output} ({sum(counts.values())} messages)", file=sys.stderr)
    return 0
