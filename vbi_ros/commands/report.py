"""``vbi-ros report OUT/``: per-bridge HTML report (embedded PNGs) of a fleet output directory.

Per bridge: the consensus ends, each pass's end positions as offsets from the consensus
(metres along the road, no map needed) and the bridge indicator (first frequency, band energy)
over time. Written to OUT/report.html unless ``-o``.
"""
from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("output_dir", metavar="OUT", help="a `vbi-ros fleet` output directory")
    p.add_argument("-o", "--html", default=None, metavar="FILE", help="report file (default OUT/report.html)")


def run(args: argparse.Namespace) -> int:
    from vbi_ros.fleet.report import write_report

    path = write_report(args.output_dir, args.html)
    print(path)
    return 0
