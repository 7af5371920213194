"""Gaps in a raw window: short NaN runs filled, long ones refused near the bridge or trimmed."""
from __future__ import annotations

import numpy as np

from vbi_ros.dsp.window import DistanceWindow

__all__ = ["fill_or_trim_gaps", "fill_short_gaps"]


def fill_short_gaps(values: np.ndarray, max_samples: int) -> tuple[np.ndarray, int]:
    """Linearly fill NaN runs of at most ``max_samples``; return (filled, longest remaining run)."""
    v = np.array(values, dtype=float)
    bad = ~np.isfinite(v)
    if not bad.any():
        return v, 0
    edges = np.diff(np.concatenate(([0], bad.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    longest = 0
    good = np.flatnonzero(~bad)
    for a, b in zip(starts, stops):
        if b - a <= max_samples and a > 0 and b < v.size:
            v[a:b] = np.interp(np.arange(a, b), good, v[good])
        else:
            longest = max(longest, int(b - a))
    return v, longest


def fill_or_trim_gaps(win: DistanceWindow, core_m: tuple[float, float],
                      max_gap_m: float) -> DistanceWindow | str:
    """Fill NaN runs <= ``max_gap_m``; a longer one inside ``core_m`` (the signature window
    [predicted entry - search, predicted exit + search]) -> the rejection reason (str); further
    out -> the window is trimmed to the finite stretch around the core."""
    step = win.step_m
    max_fill = max(1, int(round(max_gap_m / step)))
    front, lf = fill_short_gaps(win.front_mps2, max_fill)
    rear, lr = fill_short_gaps(win.rear_mps2, max_fill)
    speed, _ = fill_short_gaps(win.speed_mps, max_fill)
    if not (lf or lr):
        return DistanceWindow(win.x0_m, step, front, rear, speed, win.stamp_ns)
    finite = np.isfinite(front) & np.isfinite(rear)
    x = win.x_m
    core = (x >= core_m[0]) & (x <= core_m[1])
    if not finite[core].all():
        bad_x = x[core & ~finite]
        return (f"data gap of {max(lf, lr) * step:.2f} m near x={bad_x[0]:.2f} m inside the "
                f"signature window")
    ic = np.flatnonzero(core)
    a, b = ic[0], ic[-1]
    while a > 0 and finite[a - 1]:
        a -= 1
    while b < finite.size - 1 and finite[b + 1]:
        b += 1
    return DistanceWindow(win.x0_m + a * step, step, front[a:b + 1], rear[a:b + 1],
                          speed[a:b + 1], win.stamp_ns[a:b + 1])
