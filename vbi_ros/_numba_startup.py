"""Start-up request of the entry points: load numba without its cffi and BLAS probes.

The CLI and sim_node call :func:`lean_numba` before anything imports the simulator;
:mod:`vbi_ros.physics.jit` then hides cffi and ``scipy.linalg`` while numba's two probe modules
load (about 0.25 s of every ``vbi-ros simulate``, see there). A plain ``import vbi_ros`` never
asks for it, so a library user's own jitted code keeps numba's cffi and ``np.dot`` support;
``VBI_ROS_NUMBA_PROBES=1`` keeps them in the entry points too. This module imports nothing heavy.
"""
from __future__ import annotations

import os
import sys

_PROBES = ("numba.core.typing.cffi_utils", "numba.np.arraymath")
_requested = False


def lean_numba() -> bool:
    """Ask for the lean numba import; True when it will happen (numba's probes not loaded yet)."""
    global _requested
    if os.environ.get("VBI_ROS_NUMBA_PROBES") == "1" or any(p in sys.modules for p in _PROBES):
        return False
    _requested = True
    return True


def requested() -> bool:
    return _requested
