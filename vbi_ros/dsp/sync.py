"""Spatial synchronisation (pipeline step 2): one axle's samples onto a uniform distance grid.

Each IMU sample carries the odometer distance of the FRONT axle at its stamp; the rear axle
stream is fed ``distance - wheelbase_m`` so that its grid value at x is the rear axle's
acceleration when the REAR axle was at x. The grid is global, ``x_k = k * step_m``, so
output never depends on chunking.

Three streaming stages, all chunk-invariant:

1. *Collapse*: of consecutive samples whose distance falls in the same cell of width
   ``merge_m`` (default step/4) only the first is kept. At normal speeds (> merge_m * fs,
   2.5 m/s at 1 kHz) nothing is dropped; a vehicle standing still keeps one sample, so memory
   stays bounded and no distance difference is ever zero.
2. *Breaks*: a stamp gap larger than ``max(max_gap_s, 3.5 x the nominal sample interval)``
   (IMU drop-out, NaN samples removed; the nominal interval is the median of the stream's
   first 16 intervals, so 100 Hz sensors work as well as 1 kHz ones) splits the stream; grid points between two segments are NaN, never interpolated.
3. *Resampling*: grid points inside interval [d_j, d_{j+1}) are the cubic Lagrange interpolant
   through samples j-1..j+2 (local cubic, the paper's spline need at 20 m/s), falling back to
   linear next to a break. Output for an interval is final once sample j+2 (or a break) is
   known.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np


@dataclass
class GridChunk:
    """Consecutive grid samples ``k0 .. k0+len-1`` (x = k * step_m)."""

    k0: int
    value: np.ndarray
    stamp_ns: np.ndarray
    speed_mps: np.ndarray

    def __len__(self) -> int:
        return int(self.value.size)


def empty_chunk(k0: int = 0) -> GridChunk:
    return GridChunk(k0, np.zeros(0), np.zeros(0, np.int64), np.zeros(0))


def cubic4(x, x0, x1, x2, x3, y0, y1, y2, y3) -> np.ndarray:
    """Cubic through (x0..x3, y0..y3) at x, elementwise (Lagrange form, 1-D arrays)."""
    d0, d1, d2, d3 = x - x0, x - x1, x - x2, x - x3
    x01, x02, x03 = x0 - x1, x0 - x2, x0 - x3
    x12, x13, x23 = x1 - x2, x1 - x3, x2 - x3
    d23 = d2 * d3
    d01 = d0 * d1
    return (y0 * (d1 * d23) / (x01 * x02 * x03) - y1 * (d0 * d23) / (x01 * x12 * x13)
            + y2 * (d01 * d3) / (x02 * x12 * x23) - y3 * (d01 * d2) / (x03 * x13 * x23))


def lagrange4(x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Cubic through 4 points per row: xs, ys of shape (n, 4), x of shape (n,)."""
    return cubic4(x, xs[:, 0], xs[:, 1], xs[:, 2], xs[:, 3], ys[:, 0], ys[:, 1], ys[:, 2], ys[:, 3])


def grid_values_numpy(D, A, V, T, B, k0: int, k_end: int, step: float):
    """Grid values k0..k_end-1 from the collapsed samples (D distance, A accel, V speed, T stamp,
    B break before the sample): local cubic through j-1..j+2 inside a segment, linear next to a
    break, NaN across one. Reference implementation of the compiled ``_grid_kernel``."""
    n = D.size
    x = np.arange(k0, k_end) * step
    if n >= 2:
        j = np.searchsorted(D, x, side="right") - 1   # D[j] <= x < D[j+1]
        np.clip(j, 0, n - 2, out=j)
        j1 = j + 1
        Dj, Dj1, Aj, Aj1 = D[j], D[j1], A[j], A[j1]
        dd = Dj1 - Dj
        frac = (x - Dj) / np.where(dd > 0, dd, 1.0)
        np.clip(frac, 0.0, 1.0, out=frac)
        seg_ok = ~B[j1]                                # no break between j and j+1
        if x[0] < D[0]:
            seg_ok &= x >= D[0]
        # local cubic through j-1 .. j+2 where all four are in one segment, else linear
        jm, jp = np.maximum(j - 1, 0), np.minimum(j + 2, n - 1)
        cubic_ok = seg_ok & (j >= 1) & (j <= n - 3) & ~B[j] & ~B[jp]
        with np.errstate(divide="ignore", invalid="ignore"):
            cub = cubic4(x, D[jm], Dj, Dj1, D[jp], A[jm], Aj, Aj1, A[jp])
        lin = Aj + frac * (Aj1 - Aj)
        val = np.where(cubic_ok, cub, np.where(seg_ok, lin, np.nan))
        Vj = V[j]
        spd = np.where(seg_ok, Vj + frac * (V[j1] - Vj), np.nan)
        Tj = T[j]
        stp = np.where(seg_ok, Tj + np.round(frac * (T[j1] - Tj).astype(float)).astype(np.int64), Tj)
    else:
        val = np.full(x.size, np.nan)
        spd = np.full(x.size, np.nan)
        stp = np.zeros(x.size, np.int64)
        on = np.abs(x - D[0]) < 1e-9
        val[on], spd[on], stp[on] = A[0], V[0], T[0]
    return val, spd, stp


def _grid_kernel_py(D, A, V, T, B, k0, k_end, step):
    """Sample-by-sample version of :func:`grid_values_numpy` (same operations in the same
    order, so bit-identical results); compiled with numba when available. Requires n >= 2."""
    n = D.size
    m = k_end - k0
    val = np.empty(m)
    spd = np.empty(m)
    stp = np.empty(m, np.int64)
    j = 0
    d_first = D[0]
    for i in range(m):
        x = (k0 + i) * step
        while j < n - 2 and D[j + 1] <= x:          # D[j] <= x < D[j+1], j in [0, n-2]
            j += 1
        j1 = j + 1
        Dj = D[j]
        Dj1 = D[j1]
        Tj = T[j]
        if B[j1] or x < d_first:                    # across a break / before the first sample
            val[i] = np.nan
            spd[i] = np.nan
            stp[i] = Tj
            continue
        dd = Dj1 - Dj
        frac = (x - Dj) / (dd if dd > 0 else 1.0)
        frac = min(max(frac, 0.0), 1.0)
        if j >= 1 and j <= n - 3 and not B[j] and not B[j + 2]:
            x0 = D[j - 1]
            x3 = D[j + 2]
            d0 = x - x0
            d1 = x - Dj
            d2 = x - Dj1
            d3 = x - x3
            x01 = x0 - Dj
            x02 = x0 - Dj1
            x03 = x0 - x3
            x12 = Dj - Dj1
            x13 = Dj - x3
            x23 = Dj1 - x3
            d23 = d2 * d3
            d01 = d0 * d1
            val[i] = (A[j - 1] * (d1 * d23) / (x01 * x02 * x03) - A[j] * (d0 * d23) / (x01 * x12 * x13)
                      + A[j1] * (d01 * d3) / (x02 * x12 * x23) - A[j + 2] * (d01 * d2) / (x03 * x13 * x23))
        else:
            val[i] = A[j] + frac * (A[j1] - A[j])
        spd[i] = V[j] + frac * (V[j1] - V[j])
        stp[i] = Tj + np.int64(np.round(frac * float(T[j1] - Tj)))
    return val, spd, stp


def _collapse_kernel_py(t, d, a, v, ok, last_t, gap_s, pending, last_cell, merge_m):
    """Sample-by-sample collapse (see ``AxleResampler._collapse_numpy``): keep a usable sample
    when its distance cell differs from the previous kept cell's or a break (stamp gap >
    ``gap_s`` or unusable sample) precedes it. Returns the kept (d, a, v, t, brk), the new
    pending-break flag and last cell, the gap count, the longest gap and the collapsed count."""
    n = t.size
    od = np.empty(n)
    oa = np.empty(n)
    ov = np.empty(n)
    ot = np.empty(n, np.int64)
    ob = np.empty(n, np.bool_)
    k = 0
    prev_t = last_t
    n_gaps = 0
    longest = 0.0
    n_usable = 0
    for i in range(n):
        g = (t[i] - prev_t) * 1e-9
        prev_t = t[i]
        if g > gap_s:
            n_gaps += 1
            if g > longest:
                longest = g
            pending = True
        if not ok[i]:
            pending = True
            continue
        n_usable += 1
        cell = np.int64(np.floor(d[i] / merge_m))
        if cell != last_cell or pending:
            od[k] = d[i]
            oa[k] = a[i]
            ov[k] = v[i]
            ot[k] = t[i]
            ob[k] = pending
            k += 1
        last_cell = cell
        pending = False
    if n_usable == 0:
        pending = True
    return od[:k], oa[:k], ov[:k], ot[:k], ob[:k], pending, last_cell, n_gaps, longest, n_usable - k


_grid_kernel = _collapse_kernel = None


def compile_kernels() -> bool:
    """Use the numba-compiled grid and collapse kernels from now on (bit-identical to the numpy
    references, faster per sample). Long-running processes (detector_node, the simulator) call
    this; a one-shot command keeps the numpy path and does not pay numba's import (about half a
    second of start-up). Returns False without numba."""
    global _grid_kernel, _collapse_kernel
    if _grid_kernel is None:
        try:
            from numba import njit
        except ImportError:  # pragma: no cover - numba is a dependency (physics); numpy fallback
            return False
        _grid_kernel = njit(cache=True)(_grid_kernel_py)
        _collapse_kernel = njit(cache=True)(_collapse_kernel_py)
    return True


if "numba" in sys.modules:     # loaded anyway (the simulator): compile
    compile_kernels()


@dataclass
class AxleResampler:
    """Streaming resampler of one axle onto the distance grid."""

    step_m: float = 0.01
    merge_m: float | None = None
    max_gap_s: float = 0.005
    counters: dict = field(default_factory=lambda: {"gaps": 0, "longest_gap_s": 0.0, "collapsed": 0})

    def __post_init__(self) -> None:
        if not (self.step_m > 0):
            raise ValueError(f"step_m must be > 0, got {self.step_m!r}")
        if self.merge_m is None:
            self.merge_m = self.step_m / 4.0
        self._last_t: int | None = None
        self._last_cell = np.iinfo(np.int64).min
        self._pending_break = True      # the very first sample starts a segment
        # tail of closed (merged) samples: d, a, v, t, brk (break BEFORE the sample)
        self._d = np.zeros(0)
        self._a = np.zeros(0)
        self._v = np.zeros(0)
        self._t = np.zeros(0, np.int64)
        self._b = np.zeros(0, bool)
        self._next_k: int | None = None   # first grid index not yet emitted
        self._hold: list[tuple] = []      # samples held until the nominal rate is known
        self.gap_s: float | None = None   # the break threshold in use

    # -- stage 1 and 2 ------------------------------------------------------------------------
    def _collapse(self, t: np.ndarray, d: np.ndarray, a: np.ndarray, v: np.ndarray,
                  ok: np.ndarray) -> tuple[np.ndarray, ...]:
        """Keep the first sample of each distance cell; flag breaks (gap or unusable sample)."""
        if _collapse_kernel is None or t.size == 0:
            return self._collapse_numpy(t, d, a, v, ok)
        last_t = self._last_t if self._last_t is not None else int(t[0])
        (d, a, v, t_out, brk, self._pending_break, self._last_cell, n_gaps, longest,
         n_collapsed) = _collapse_kernel(t, d, a, v, ok, last_t, float(self.gap_s), bool(self._pending_break),
                                         int(self._last_cell), float(self.merge_m))
        if n_gaps:
            self.counters["gaps"] += int(n_gaps)
            self.counters["longest_gap_s"] = max(self.counters["longest_gap_s"], float(longest))
        self.counters["collapsed"] += int(n_collapsed)
        self._last_t = int(t[-1])
        return d, a, v, t_out, brk

    def _collapse_numpy(self, t: np.ndarray, d: np.ndarray, a: np.ndarray, v: np.ndarray,
                        ok: np.ndarray) -> tuple[np.ndarray, ...]:
        """Vectorised reference of :meth:`_collapse` (same results as the compiled kernel)."""
        empty = (np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, bool))
        n = t.size
        if n == 0:
            return empty
        prev_t = np.concatenate(([self._last_t if self._last_t is not None else t[0]], t[:-1]))
        gap_s = (t - prev_t) * 1e-9
        brk = gap_s > self.gap_s
        if brk.any():
            self.counters["gaps"] += int(np.count_nonzero(brk))
            self.counters["longest_gap_s"] = max(self.counters["longest_gap_s"], float(gap_s[brk].max()))
        self._last_t = int(t[-1])
        # a break before a usable sample: a stamp gap or an unusable sample since the last usable
        ev = brk | ~ok
        ev[0] |= self._pending_break
        cum = np.cumsum(ev)
        okidx = np.flatnonzero(ok)
        if okidx.size == 0:
            self._pending_break = True
            return empty
        prev = np.concatenate(([-1], okidx[:-1]))
        cum_prev = np.where(prev >= 0, cum[np.maximum(prev, 0)], 0)
        brk = (cum[okidx] - cum_prev) > 0
        self._pending_break = bool(cum[-1] - cum[okidx[-1]] > 0)
        t, d, a, v = t[okidx], d[okidx], a[okidx], v[okidx]
        cell = np.floor(d / self.merge_m).astype(np.int64)
        prev_cell = np.concatenate(([self._last_cell], cell[:-1]))
        keep = (cell != prev_cell) | brk
        self._last_cell = int(cell[-1])
        self.counters["collapsed"] += int(keep.size - np.count_nonzero(keep))
        return d[keep], a[keep], v[keep], t[keep], brk[keep]

    # -- stage 3 ------------------------------------------------------------------------------
    def feed(self, stamp_ns: np.ndarray, distance_m: np.ndarray, acc_mps2: np.ndarray,
             speed_mps: np.ndarray, ok: np.ndarray | None = None, final: bool = False) -> GridChunk:
        """Add time-ordered samples (distance non-decreasing); return newly final grid samples."""
        t = np.asarray(stamp_ns, dtype=np.int64)
        d = np.asarray(distance_m, dtype=float)
        a = np.asarray(acc_mps2, dtype=float)
        v = np.asarray(speed_mps, dtype=float)
        ok = np.ones(t.size, bool) if ok is None else np.asarray(ok, bool)
        if self.gap_s is None:
            self._hold.append((t, d, a, v, ok))
            held = sum(x[0].size for x in self._hold)
            if held < 17 and not final:
                return empty_chunk(0)
            t, d, a, v, ok = (np.concatenate([x[i] for x in self._hold]) for i in range(5))
            self._hold = []
            nominal_s = float(np.median(np.diff(t[:17]))) * 1e-9 if t.size >= 2 else 0.0
            self.gap_s = max(self.max_gap_s, 3.5 * nominal_s)
            self.counters["gap_threshold_s"] = self.gap_s
        nd, na, nv, nt, nb = self._collapse(t, d, a, v, ok)
        D = np.concatenate((self._d, nd))
        A = np.concatenate((self._a, na))
        V = np.concatenate((self._v, nv))
        T = np.concatenate((self._t, nt))
        B = np.concatenate((self._b, nb))
        return self._emit(D, A, V, T, B, final)

    def flush(self) -> GridChunk:
        z = np.zeros(0)
        return self.feed(np.zeros(0, np.int64), z, z, z, np.zeros(0, bool), final=True)

    def _emit(self, D, A, V, T, B, final: bool) -> GridChunk:
        n = D.size
        step = self.step_m
        if n == 0:
            self._d, self._a, self._v, self._t, self._b = D, A, V, T, B
            return empty_chunk(self._next_k or 0)
        if self._next_k is None:
            k = int(np.ceil(D[0] / step))
            while (k - 1) * step >= D[0]:
                k -= 1
            while k * step < D[0]:
                k += 1
            self._next_k = k
        # intervals j (between j and j+1) that are final: need j+2 known, or a break at j+2
        # (or final input). Interval j is "last emit-able" index m = n-3 normally.
        if final:
            jmax = n - 2
        else:
            jmax = n - 3
            if n >= 2 and B[n - 1]:
                jmax = n - 2  # a break after j+1 means j+2 is in another segment
        if jmax < 0:
            self._d, self._a, self._v, self._t, self._b = D, A, V, T, B
            return empty_chunk(self._next_k)
        # Grid points from next_k to the last one < D[jmax+1] (final: <= D[-1]).
        x_hi = D[jmax + 1]
        k_end = int(np.ceil(x_hi / step))  # exclusive: first k with k*step >= x_hi (exactly)
        while k_end > -(2**62) and (k_end - 1) * step >= x_hi:
            k_end -= 1
        while k_end * step < x_hi:
            k_end += 1
        if final and k_end * step == x_hi:
            k_end += 1
        k0 = self._next_k
        if k_end <= k0:
            chunk = empty_chunk(k0)
        else:
            if n >= 2 and _grid_kernel is not None:
                val, spd, stp = _grid_kernel(D, A, V, T, B, k0, k_end, step)
            else:
                val, spd, stp = grid_values_numpy(D, A, V, T, B, k0, k_end, step)
            chunk = GridChunk(k0, val, stp, spd)
            self._next_k = k_end
        # keep the tail needed for later intervals: samples jmax .. n-1 plus one before
        keep_from = max(0, jmax - 1)
        self._d, self._a, self._v, self._t, self._b = (D[keep_from:], A[keep_from:], V[keep_from:],
                                                       T[keep_from:], B[keep_from:])
        return chunk
