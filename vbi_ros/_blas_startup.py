"""Start-up request of the entry points: numpy's OpenBLAS with one thread.

On import, numpy's OpenBLAS starts a pool of worker threads (one per core), and after each BLAS or
LAPACK call they spin-wait for more work. Nothing in vbi_ros is large enough for them to help (the
FEM bridge has about a hundred degrees of freedom; the time stepping, the filters and the
correlations are numba loops and FFTs), so on a shared machine the pool only burns CPU: about
0.1 s of every command's import alone, and more in ``vbi-ros simulate``'s matrix set-up
(``bench/bench_startup.py`` measures both ways). Dask's nanny does the same for its workers
(``distributed.nanny.pre-spawn-environ``).

:func:`single_thread_blas` is called by the entry points (the CLI, the nodes) before numpy is
imported. It only fills in a default: a thread count the user set (``OPENBLAS_NUM_THREADS``,
``GOTO_NUM_THREADS`` or ``OMP_NUM_THREADS``, the variables OpenBLAS reads) wins, and a plain
``import vbi_ros`` changes nothing. This module imports nothing heavy.
"""
from __future__ import annotations

import os
import sys

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def single_thread_blas() -> bool:
    """Default OpenBLAS to one thread; True when that takes effect (no count set, numpy not loaded)."""
    if "numpy" in sys.modules or any(os.environ.get(v) for v in THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return True
