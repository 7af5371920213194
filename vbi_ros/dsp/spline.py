"""Not-a-knot cubic spline of 1-D data without importing ``scipy.interpolate`` (~0.2 s of CPU per
``vbi-ros detect``): the steps of ``scipy.interpolate.CubicSpline(x, y)`` (the banded slope
system solved by ``scipy.linalg.solve_banded``, Hermite coefficients) and of its evaluation
(interval search, powers of the local coordinate summed as SciPy's PPoly sums them), so values are
bit-identical (test_spline checks them against SciPy). Fewer than 4 points: SciPy's own.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _slopes(x: np.ndarray, dx: np.ndarray, slope: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_banded

    n = len(x)
    A = np.zeros((3, n))
    b = np.empty((n,))
    A[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    A[0, 2:] = dx[:-1]
    A[-1, :-2] = dx[1:]
    b[1:-1] = 3 * (dx[1:] * slope[:-1] + dx[:-1] * slope[1:])
    A[1, 0] = dx[1]
    A[0, 1] = x[2] - x[0]
    d = x[2] - x[0]
    b[0] = ((dx[0] + 2 * d) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d
    A[1, -1] = dx[-2]
    A[-1, -2] = x[-1] - x[-3]
    d = x[-1] - x[-3]
    b[-1] = (dx[-1] ** 2 * slope[-2] + (2 * d + dx[-1]) * dx[-2] * slope[-1]) / d
    return solve_banded((1, 1), A, b.reshape(n, -1), overwrite_ab=True, overwrite_b=True,
                        check_finite=False).reshape(n)


def cubic_spline(x_in, y_in) -> Callable[[np.ndarray], np.ndarray]:
    """The not-a-knot cubic spline through (x, y) (x strictly increasing, finite), as a function
    of the evaluation points (extrapolated by the end pieces outside [x[0], x[-1]], NaN at NaN)."""
    x = np.asarray(x_in, dtype=np.float64)
    y = np.asarray(y_in)
    if x.ndim != 1 or y.shape != x.shape or x.shape[0] < 4 or np.iscomplexobj(y):
        from scipy.interpolate import CubicSpline
        return CubicSpline(x_in, y_in)
    y = y.astype(np.float64, copy=False)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("cubic spline: x and y must contain only finite values")
    dx = np.diff(x)
    if np.any(dx <= 0):
        raise ValueError("cubic spline: x must be strictly increasing")
    slope = np.diff(y) / dx
    s = _slopes(x, dx, slope)
    t = (s[:-1] + s[1:] - 2 * slope) / dx
    c = (t / dx, (slope - s[:-1]) / dx - t, s[:-1], y[:-1])

    def evaluate(xv) -> np.ndarray:
        xv = np.asarray(xv, dtype=np.float64)
        i = np.clip(np.searchsorted(x, xv, side="right") - 1, 0, len(x) - 2)
        u = xv - x[i]
        out = c[3][i] + c[2][i] * u
        z = u * u
        out = out + c[1][i] * z
        z = z * u
        out = out + c[0][i] * z
        return np.where(np.isnan(xv), np.nan, out)

    return evaluate
