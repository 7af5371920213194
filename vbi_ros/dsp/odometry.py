"""Odometer distance at arbitrary stamps (pipeline step 1).

Wheel odometry (``/vehicle/odom``: pose.x = distance, twist.x = speed, typically 100 Hz) is
interpolated linearly at every IMU / GPS stamp. When a message carries no finite distance, the
distance is the speed integrated by the trapezoidal rule from the previous sample. Only stamps
bracketed by two odometry samples are resolved; later stamps wait for the next odometry message,
so the result never depends on how the input was chunked.
"""
from __future__ import annotations

import sys

from dataclasses import dataclass, field

import numpy as np


@dataclass
class OdomCounters:
    samples_in: int = 0
    nonfinite_dropped: int = 0
    out_of_order_dropped: int = 0
    duplicate_dropped: int = 0
    backwards_clamped: int = 0
    integrated_from_speed: int = 0
    gaps: int = 0
    longest_gap_s: float = 0.0


@dataclass
class Resolved:
    """Distance and speed at the first ``n`` queried stamps (those bracketed by odometry)."""

    n: int
    distance_m: np.ndarray
    speed_mps: np.ndarray
    ok: np.ndarray          # False where the bracketing odometry gap exceeded ``max_gap_s`` or
                            # the stamp precedes the first odometry sample


def monotonic_keep(stamp_ns: np.ndarray, last_ns: int) -> tuple[np.ndarray, int, int]:
    """Mask of samples whose stamp exceeds every earlier stamp (and ``last_ns``).

    Returns (keep, n_duplicates, n_out_of_order). Chunk-invariant: the same samples are kept
    whatever the chunking, because the running maximum carries over in ``last_ns``.
    """
    s = np.asarray(stamp_ns, dtype=np.int64)
    if s.size == 0:
        return np.zeros(0, bool), 0, 0
    prev_max = np.maximum.accumulate(np.concatenate(([np.int64(last_ns)], s[:-1])))
    keep = s > prev_max
    dup = int(np.count_nonzero(s == prev_max))
    return keep, dup, int(s.size - np.count_nonzero(keep) - dup)


def screen_stamps(stamp_ns: np.ndarray, last_ns: int, counters) -> tuple[np.ndarray, int]:
    """Count a chunk into ``counters`` (``samples_in``, ``duplicate_dropped``,
    ``out_of_order_dropped``) and return (keep mask, new running-maximum stamp) from
    :func:`monotonic_keep`: the first step every input stream takes."""
    counters.samples_in += int(stamp_ns.size)
    keep, dup, ooo = monotonic_keep(stamp_ns, last_ns)
    counters.duplicate_dropped += dup
    counters.out_of_order_dropped += ooo
    if stamp_ns.size:
        last_ns = max(last_ns, int(stamp_ns.max()))
    return keep, last_ns


@dataclass
class OdometerInterpolator:
    """Streaming odometry buffer; ``resolve(stamps)`` interpolates distance and speed.

    ``max_gap_s``: two odometry samples further apart than this do not bracket anything
    (samples in between come back with ``ok=False``). ``keep_s``: odometry older than the
    newest sample by more than this is discarded even if a consumer still lags (bounded memory).
    """

    max_gap_s: float = 0.5
    keep_s: float = 120.0
    counters: OdomCounters = field(default_factory=OdomCounters)

    def __post_init__(self) -> None:
        self._t = np.zeros(0, np.int64)
        self._d = np.zeros(0)
        self._v = np.zeros(0)
        self._last_ns = np.iinfo(np.int64).min

    @property
    def last_stamp_ns(self) -> int | None:
        return int(self._t[-1]) if self._t.size else None

    def __len__(self) -> int:
        return int(self._t.size)

    def add(self, stamp_ns, distance_m, speed_mps) -> None:
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        d = np.atleast_1d(np.asarray(distance_m, dtype=float))
        v = np.atleast_1d(np.asarray(speed_mps, dtype=float))
        if not (t.shape == d.shape == v.shape):
            raise ValueError(f"odometry arrays differ in length: stamp {t.shape}, distance {d.shape}, "
                             f"speed {v.shape}")
        c = self.counters
        keep, self._last_ns = screen_stamps(t, self._last_ns, c)
        t, d, v = t[keep], d[keep], v[keep]
        usable = np.isfinite(d) | np.isfinite(v)
        c.nonfinite_dropped += int(np.count_nonzero(~usable))
        t, d, v = t[usable], d[usable], v[usable]
        if t.size == 0:
            return
        # Distance: given, or speed integrated from the previous sample (sequential, rare path).
        missing = ~np.isfinite(d)
        if missing.any():
            c.integrated_from_speed += int(np.count_nonzero(missing))
            prev_t = int(self._t[-1]) if self._t.size else None
            prev_d = float(self._d[-1]) if self._d.size else 0.0
            prev_v = float(self._v[-1]) if self._v.size else 0.0
            for i in range(t.size):
                vi = v[i] if np.isfinite(v[i]) else prev_v
                if missing[i]:
                    dt = 0.0 if prev_t is None else (int(t[i]) - prev_t) * 1e-9
                    d[i] = prev_d + 0.5 * (vi + prev_v) * dt if prev_t is not None else 0.0
                prev_t, prev_d, prev_v = int(t[i]), float(d[i]), float(vi)
        # Speed missing: finite difference of distance (else 0).
        badv = ~np.isfinite(v)
        if badv.any():
            v[badv] = 0.0
        # An odometer never runs backwards: clamp to the running maximum.
        start = self._d[-1] if self._d.size else -np.inf
        dmax = np.maximum.accumulate(np.concatenate(([start], d)))[1:]
        c.backwards_clamped += int(np.count_nonzero(dmax > d))
        d = dmax
        if self._t.size:
            dt_s = np.diff(np.concatenate(([self._t[-1]], t))) * 1e-9
        else:
            dt_s = np.diff(t) * 1e-9
        big = dt_s > self.max_gap_s
        c.gaps += int(np.count_nonzero(big))
        if big.any():
            c.longest_gap_s = max(c.longest_gap_s, float(dt_s[big].max()))
        self._t = np.concatenate((self._t, t))
        self._d = np.concatenate((self._d, d))
        self._v = np.concatenate((self._v, np.abs(v)))
        # Bounded memory whatever the consumers do.
        cut = np.searchsorted(self._t, self._t[-1] - int(self.keep_s * 1e9), side="left")
        if cut > 1:
            self.trim_before(int(self._t[cut - 1]))

    def resolve(self, stamp_ns: np.ndarray) -> Resolved:
        """Interpolate at the leading stamps that are <= the newest odometry stamp.

        ``stamp_ns`` must be increasing. Stamps before the first odometry sample are resolved
        with ``ok=False`` (they can never be bracketed).
        """
        s = np.asarray(stamp_ns, dtype=np.int64)
        if self._t.size == 0:
            return Resolved(0, np.zeros(0), np.zeros(0), np.zeros(0, bool))
        n = int(np.searchsorted(s, self._t[-1], side="right"))
        s = s[:n]
        kernel = _compiled_kernel()
        if kernel is not None:
            d, v, ok = kernel(s, self._t, self._d, self._v, float(self.max_gap_s))
            return Resolved(n, d, v, ok)
        return Resolved(n, *resolve_numpy(s, self._t, self._d, self._v, self.max_gap_s))

    def trim_before(self, stamp_ns: int) -> None:
        """Drop odometry not needed to resolve stamps >= ``stamp_ns`` (keeps one sample before)."""
        if self._t.size < 2:
            return
        i = int(np.searchsorted(self._t, stamp_ns, side="right")) - 1
        if i > 0:
            self._t, self._d, self._v = self._t[i:], self._d[i:], self._v[i:]


def resolve_numpy(s: np.ndarray, t: np.ndarray, d_: np.ndarray, v_: np.ndarray, max_gap_s: float):
    """Linear interpolation of odometry (t, d_, v_) at stamps s (all <= t[-1]): (d, v, ok).
    Vectorised reference of the compiled ``_resolve_kernel`` (bit-identical results)."""
    n = s.size
    j = np.searchsorted(t, s, side="right")  # t[j-1] <= s < t[j]
    before = j == 0
    if t.size == 1:
        return np.full(n, d_[0]), np.full(n, v_[0]), s == t[0]
    jj = np.clip(j, 1, t.size - 1)
    t0, t1 = t[jj - 1], t[jj]
    frac = np.clip((s - t0) / np.maximum(t1 - t0, 1).astype(float), 0.0, 1.0)
    d = d_[jj - 1] + frac * (d_[jj] - d_[jj - 1])
    v = v_[jj - 1] + frac * (v_[jj] - v_[jj - 1])
    ok = (~before) & ((t1 - t0) * 1e-9 <= max_gap_s)
    ok |= s == t[jj]  # exactly on a sample
    return d, v, ok


def _resolve_kernel_py(s, t, d_, v_, max_gap_s):
    """Sample-by-sample :func:`resolve_numpy` (a moving bracket; same arithmetic)."""
    n = s.size
    m = t.size
    d = np.empty(n)
    v = np.empty(n)
    ok = np.empty(n, np.bool_)
    if m == 1:
        for i in range(n):
            d[i] = d_[0]
            v[i] = v_[0]
            ok[i] = s[i] == t[0]
        return d, v, ok
    j = 0
    for i in range(n):
        if i > 0 and s[i] < s[i - 1]:
            j = 0
        while j < m and t[j] <= s[i]:
            j += 1
        jj = min(max(j, 1), m - 1)
        t0 = t[jj - 1]
        t1 = t[jj]
        frac = (s[i] - t0) / float(max(t1 - t0, 1))
        frac = min(max(frac, 0.0), 1.0)
        d[i] = d_[jj - 1] + frac * (d_[jj] - d_[jj - 1])
        v[i] = v_[jj - 1] + frac * (v_[jj] - v_[jj - 1])
        ok[i] = (j != 0 and (t1 - t0) * 1e-9 <= max_gap_s) or s[i] == t[jj]
    return d, v, ok


_resolve_kernel = None      # compiled on first use, see _compiled_kernel


def _compiled_kernel():
    """The numba-compiled :func:`_resolve_kernel_py` when numba is loaded already (the simulator
    loads it), else None: :func:`resolve_numpy` gives bit-identical results, and importing numba
    only for this would cost about half a second of every command's start-up."""
    global _resolve_kernel
    if _resolve_kernel is None and "numba" in sys.modules:
        try:
            from numba import njit
            _resolve_kernel = njit(cache=True)(_resolve_kernel_py)
        except ImportError:  # pragma: no cover
            _resolve_kernel = False
    return _resolve_kernel or None
