"""Console entry points of the ROS nodes: a missing ``ros`` extra is one line and exit 2.

The node modules import rclpy at the top (they are ROS adapters); importing them here, inside a
function, lets a plain ``pip install vbi_ros`` say what is missing instead of a traceback.
"""
from __future__ import annotations

import importlib
import sys

from vbi_ros._blas_startup import single_thread_blas
from vbi_ros.extras import extra_for, missing_extra_line


def _run(program: str, module: str) -> int:
    single_thread_blas()            # before the node module imports numpy
    try:
        main = importlib.import_module(module).main
    except ImportError as exc:
        extra = extra_for(exc)
        if extra is None:
            raise
        print(missing_extra_line(program, extra, exc), file=sys.stderr)
        return 2
    return int(main() or 0)


def detector_node() -> int:
    return _run("detector_node", "vbi_ros.ros.detector_node")


def sim_node() -> int:
    return _run("sim_node", "sim_node.sim_node")
