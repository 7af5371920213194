"""numba's ``njit`` for the simulator's kernels, loaded without two optional probes they never need.

When its typing context is first built (the first call of a kernel) numba probes

* cffi (``numba.core.typing.cffi_utils``: ``import cffi; cffi.FFI()``, which parses pycparser's C
  grammar), for calling cffi functions from jitted code;
* SciPy's Cython BLAS (``numba.np.arraymath``: ``import scipy.linalg.cython_blas``, which imports
  all of ``scipy.linalg`` and SciPy's array-API layer), for ``np.dot`` and ``@`` in jitted code;

together about 0.25 s of CPU of every ``vbi-ros simulate`` (a quarter of it), which needs nothing
else from either. No kernel of this package calls cffi or BLAS (coupled.py's kernels are explicit
loops; dsp/sync.py and dsp/odometry.py likewise), and numba supports running without both (they
are optional dependencies). So, when an entry point asked for it
(:func:`vbi_ros._numba_startup.lean_numba`: the CLI, sim_node), the two are hidden while numba
and those two probe modules are first imported: the probes' verdicts stay for the process
(jitted code cannot use ``np.dot``/``@`` there, which no kernel here does; a test guards it),
and cffi and ``scipy.linalg`` import as usual afterwards. A plain library import hides nothing,
nor is anything loaded already hidden (or probed again).
"""
from __future__ import annotations

import sys

from vbi_ros._numba_startup import _PROBES, requested

_OPTIONAL = ("cffi", "scipy.linalg")


def _import_numba():
    lean = requested() and not any(p in sys.modules for p in _PROBES)
    hidden = [m for m in _OPTIONAL if m not in sys.modules] if lean else []
    for name in hidden:
        sys.modules[name] = None          # ``import name`` raises ImportError: the probe says "absent"
    try:
        import numba
        for probe in _PROBES if hidden else ():
            __import__(probe)
    finally:
        for name in hidden:
            if name in sys.modules and sys.modules[name] is None:
                del sys.modules[name]
    return numba


njit = _import_numba().njit

__all__ = ["njit"]
