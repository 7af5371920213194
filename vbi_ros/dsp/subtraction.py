"""Rolling subtraction D(x) = S1(x) - S2(x) (Eq. 12, pipeline step 3) and the streaming chain.

:class:`SpatialPipeline` chains the steps for a live or offline feed: IMU samples wait until
odometry brackets them (step 1, :mod:`vbi_ros.dsp.odometry`), each axle is resampled onto the
global distance grid (step 2, :mod:`vbi_ros.dsp.sync`; the rear with ``distance - wheelbase``),
and :class:`GridJoiner` releases grid sample x as soon as both axles have it, i.e. once the rear
axle has passed x. :class:`DistanceRing` keeps the last ``capacity`` grid samples (bounded
memory over distance; a standing vehicle does not advance the grid).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vbi_ros.dsp.odometry import OdometerInterpolator, screen_stamps
from vbi_ros.dsp.sync import AxleResampler, GridChunk
from vbi_ros.dsp.window import DistanceWindow


@dataclass
class JoinedChunk:
    """Grid samples k0..k0+n-1 with both axles: S1, S2 (rear already shifted), speed, stamp."""

    k0: int
    front_mps2: np.ndarray
    rear_mps2: np.ndarray
    speed_mps: np.ndarray
    stamp_ns: np.ndarray

    def __len__(self) -> int:
        return int(self.front_mps2.size)

    @property
    def subtraction(self) -> np.ndarray:
        """D = S1 - S2 (Eq. 12)."""
        return self.front_mps2 - self.rear_mps2

    def slice(self, i0: int, i1: int) -> "JoinedChunk":
        return JoinedChunk(self.k0 + i0, self.front_mps2[i0:i1], self.rear_mps2[i0:i1],
                           self.speed_mps[i0:i1], self.stamp_ns[i0:i1])

    @staticmethod
    def concat(chunks: list["JoinedChunk"]) -> "JoinedChunk":
        chunks = [c for c in chunks if len(c)]
        if not chunks:
            return JoinedChunk(0, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, np.int64))
        return JoinedChunk(chunks[0].k0, *(np.concatenate([getattr(c, f) for c in chunks]) for f in
                                           ("front_mps2", "rear_mps2", "speed_mps", "stamp_ns")))


class GridJoiner:
    """Pairs the front and rear grid streams by grid index (both contiguous once started)."""

    def __init__(self, max_pending: int) -> None:
        self.max_pending = int(max_pending)
        self._f = GridChunk(0, np.zeros(0), np.zeros(0, np.int64), np.zeros(0))
        self._r = np.zeros(0)
        self._r_k0: int | None = None
        self.rear_missing = 0
        self.front_missing = 0

    def push(self, front: GridChunk | None, rear: GridChunk | None) -> JoinedChunk:
        """Add newly final grid samples of either axle; return the newly paired ones."""
        if front is not None and len(front):
            if not len(self._f):
                self._f = front
            else:
                self._f = _cat_grid(self._f, front)
        if rear is not None and len(rear):
            if self._r.size == 0:
                self._r_k0 = rear.k0
                self._r = rear.value
            else:
                self._r = np.concatenate((self._r, rear.value))
        return self._join()

    def _join(self) -> JoinedChunk:
        out: list[JoinedChunk] = []
        f = self._f
        if len(f) and self._r_k0 is not None:
            # front samples before the rear stream's start can never be paired
            if f.k0 < self._r_k0:
                n = min(len(f), self._r_k0 - f.k0)
                self.rear_missing += n
                out.append(JoinedChunk(f.k0, f.value[:n], np.full(n, np.nan), f.speed_mps[:n],
                                       f.stamp_ns[:n]))
                f = GridChunk(f.k0 + n, f.value[n:], f.stamp_ns[n:], f.speed_mps[n:])
            # rear samples before the front's current start are dropped
            if self._r_k0 < f.k0 and len(f):
                drop = min(self._r.size, f.k0 - self._r_k0)
                self._r = self._r[drop:]
                self._r_k0 += drop
            if len(f) and self._r_k0 == f.k0:
                n = min(len(f), self._r.size)
                if n:
                    out.append(JoinedChunk(f.k0, f.value[:n], self._r[:n], f.speed_mps[:n],
                                           f.stamp_ns[:n]))
                    f = GridChunk(f.k0 + n, f.value[n:], f.stamp_ns[n:], f.speed_mps[n:])
                    self._r = self._r[n:]
                    self._r_k0 += n
        # bounded memory if the rear stream never comes
        if len(f) > self.max_pending:
            n = len(f) - self.max_pending
            self.rear_missing += n
            out.append(JoinedChunk(f.k0, f.value[:n], np.full(n, np.nan), f.speed_mps[:n], f.stamp_ns[:n]))
            f = GridChunk(f.k0 + n, f.value[n:], f.stamp_ns[n:], f.speed_mps[n:])
        if self._r.size > self.max_pending:
            n = self._r.size - self.max_pending
            self.front_missing += n
            self._r = self._r[n:]
            self._r_k0 += n
        self._f = f
        return JoinedChunk.concat(out)

    @property
    def pending(self) -> int:
        return len(self._f) + int(self._r.size)


class DistanceRing:
    """Ring buffer of the last ``capacity`` joined grid samples."""

    def __init__(self, capacity: int, step_m: float) -> None:
        self.capacity = int(capacity)
        self.step_m = step_m
        self._f = np.full(self.capacity, np.nan)
        self._r = np.full(self.capacity, np.nan)
        self._v = np.full(self.capacity, np.nan)
        self._t = np.zeros(self.capacity, np.int64)
        self.k_first: int | None = None   # oldest k held
        self.k_next: int | None = None    # one past the newest k

    def __len__(self) -> int:
        return 0 if self.k_next is None else self.k_next - self.k_first

    def push(self, c: JoinedChunk) -> None:
        if not len(c):
            return
        if self.k_next is not None and c.k0 != self.k_next:
            # a hole in the grid (should not happen: the joiner is contiguous); fill with NaN
            if c.k0 > self.k_next:
                n = c.k0 - self.k_next
                gap = JoinedChunk(self.k_next, np.full(n, np.nan), np.full(n, np.nan),
                                  np.full(n, np.nan), np.zeros(n, np.int64))
                self.push(gap if n <= self.capacity else gap.slice(n - self.capacity, n))
            else:
                c = c.slice(self.k_next - c.k0, len(c))
                if not len(c):
                    return
        if len(c) > self.capacity:
            c = c.slice(len(c) - self.capacity, len(c))
        if self.k_next is None:
            self.k_first = self.k_next = c.k0
        idx = np.arange(c.k0, c.k0 + len(c)) % self.capacity
        self._f[idx] = c.front_mps2
        self._r[idx] = c.rear_mps2
        self._v[idx] = c.speed_mps
        self._t[idx] = c.stamp_ns
        self.k_next = c.k0 + len(c)
        self.k_first = max(self.k_first, self.k_next - self.capacity)

    def window(self, k_start: int, k_stop: int) -> DistanceWindow | None:
        """Samples k_start..k_stop-1 clipped to what is held (None if nothing)."""
        if self.k_next is None:
            return None
        a, b = max(k_start, self.k_first), min(k_stop, self.k_next)
        if b <= a:
            return None
        idx = np.arange(a, b) % self.capacity
        return DistanceWindow(a * self.step_m, self.step_m, self._f[idx].copy(), self._r[idx].copy(),
                              self._v[idx].copy(), self._t[idx].copy())


@dataclass
class StreamCounters:
    samples_in: int = 0
    nonfinite_dropped: int = 0
    out_of_order_dropped: int = 0
    duplicate_dropped: int = 0
    no_odometry_dropped: int = 0
    stuck_dropped: int = 0
    saturated_dropped: int = 0
    missing_samples: int = 0      # holes in the stamp sequence, in nominal sample periods


@dataclass
class MissingCounter:
    """Samples missing from a stream (lost messages): stamp intervals of k nominal periods count
    k - 1. The nominal period is the median of the first 16 intervals (chunk-invariant)."""

    nominal_ns: float | None = None
    last_ns: int | None = None
    _first: list = field(default_factory=list)

    def add(self, t: np.ndarray) -> int:
        """Stamps (increasing) after the previous ones; returns the newly missing count."""
        if t.size == 0:
            return 0
        if self.nominal_ns is None:
            self._first.append(t)
            seq = np.concatenate(self._first)
            if seq.size < 17:
                return 0
            self._first = []
            self.nominal_ns = float(np.median(np.diff(seq[:17])))
            t = seq
        seq = t if self.last_ns is None else np.concatenate(([self.last_ns], t))
        self.last_ns = int(t[-1])
        if self.nominal_ns <= 0 or seq.size < 2:
            return 0
        k = np.rint(np.diff(seq) / self.nominal_ns) - 1.0
        return int(k[k > 0].sum())


@dataclass
class _AxleQueue:
    """IMU samples of one axle waiting for odometry."""

    resampler: AxleResampler
    offset_m: float                       # subtracted from the front-axle odometer distance
    counters: StreamCounters = field(default_factory=StreamCounters)

    def __post_init__(self) -> None:
        self.t = np.zeros(0, np.int64)
        self.a = np.zeros(0)
        self.last_in_ns = np.iinfo(np.int64).min
        self.last_resolved_ns: int | None = None
        self.seen = False
        self.last_value = np.nan
        self.run_len = 0
        self.missing = MissingCounter()


class SpatialPipeline:
    """IMU + odometry (+ GPS stamps) in, joined distance-grid samples out; chunk-invariant."""

    def __init__(self, *, step_m: float = 0.01, wheelbase_m: float = 3.75,
                 gravity_mps2: float = 9.81, max_imu_gap_s: float = 0.005,
                 max_odom_gap_s: float = 0.5, max_pending_samples: int = 600_000,
                 max_join_pending_m: float = 500.0, stuck_samples: int = 0,
                 saturation_mps2: float = 0.0) -> None:
        """``stuck_samples`` > 0: the samples of a run of bit-identical readings beyond that
        many are dropped (stuck sensor; off by default since noise-free simulations repeat
        values). ``saturation_mps2`` > 0: readings with |specific force| >= it are dropped."""
        if not (wheelbase_m > 0):
            raise ValueError(f"wheelbase_m must be > 0, got {wheelbase_m!r}")
        self.step_m = step_m
        self.wheelbase_m = wheelbase_m
        self.gravity_mps2 = gravity_mps2
        self.max_pending_samples = int(max_pending_samples)
        self.stuck_samples = int(stuck_samples)
        self.saturation_mps2 = float(saturation_mps2)
        self.odometer = OdometerInterpolator(max_gap_s=max_odom_gap_s)
        self.axles = {
            "front": _AxleQueue(AxleResampler(step_m, max_gap_s=max_imu_gap_s), 0.0),
            "rear": _AxleQueue(AxleResampler(step_m, max_gap_s=max_imu_gap_s), wheelbase_m),
        }
        self.joiner = GridJoiner(int(round(max_join_pending_m / step_m)))
        self._gps_t = np.zeros(0, np.int64)
        self._gps_vals = np.zeros((0, 2))
        self._gps_last_in = np.iinfo(np.int64).min
        self._gps_seen = False
        self._gps_last_resolved: int | None = None
        self.gps_counters = StreamCounters()
        self._gps_missing = MissingCounter()
        self.gps_resolved: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    # -- inputs ---------------------------------------------------------------------------------
    def add_imu(self, axle: str, stamp_ns, acc_z_mps2) -> None:
        if axle not in self.axles:
            raise ValueError(f"axle must be 'front' or 'rear', got {axle!r}")
        q = self.axles[axle]
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        a = np.atleast_1d(np.asarray(acc_z_mps2, dtype=float))
        if t.shape != a.shape:
            raise ValueError(f"{axle} IMU: {t.size} stamps but {a.size} accelerations")
        q.seen = True
        c = q.counters
        keep, q.last_in_ns = screen_stamps(t, q.last_in_ns, c)
        t, a = t[keep], a[keep]
        c.missing_samples += q.missing.add(t)
        fin = np.isfinite(a)
        c.nonfinite_dropped += int(np.count_nonzero(~fin))
        t, a = t[fin], a[fin]
        if self.saturation_mps2 > 0 and a.size:
            sat = np.abs(a) >= self.saturation_mps2
            c.saturated_dropped += int(np.count_nonzero(sat))
            t, a = t[~sat], a[~sat]
        if self.stuck_samples > 0 and a.size:
            stuck = self._stuck(q, a)
            c.stuck_dropped += int(np.count_nonzero(stuck))
            t, a = t[~stuck], a[~stuck]
        a = a - self.gravity_mps2
        q.t = np.concatenate((q.t, t))
        q.a = np.concatenate((q.a, a))
        if q.t.size > self.max_pending_samples:
            n = q.t.size - self.max_pending_samples
            c.no_odometry_dropped += n
            q.t, q.a = q.t[n:], q.a[n:]

    def _stuck(self, q: _AxleQueue, a: np.ndarray) -> np.ndarray:
        """Samples beyond ``stuck_samples`` in a run of identical values (run carried over)."""
        n = a.size
        same = np.empty(n, bool)
        same[0] = a[0] == q.last_value
        same[1:] = a[1:] == a[:-1]
        idx = np.arange(n)
        last_start = np.maximum.accumulate(np.where(~same, idx, -1))
        run = np.where(last_start >= 0, idx - last_start + 1, idx + 1 + q.run_len)
        q.last_value, q.run_len = float(a[-1]), int(run[-1])
        return run > self.stuck_samples

    def add_odom(self, stamp_ns, distance_m, speed_mps) -> None:
        self.odometer.add(stamp_ns, distance_m, speed_mps)

    def add_gps(self, stamp_ns, latitude_deg, longitude_deg) -> None:
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        lat = np.atleast_1d(np.asarray(latitude_deg, dtype=float))
        lon = np.atleast_1d(np.asarray(longitude_deg, dtype=float))
        if not (t.shape == lat.shape == lon.shape):
            raise ValueError("GPS arrays differ in length")
        self._gps_seen = True
        c = self.gps_counters
        keep, self._gps_last_in = screen_stamps(t, self._gps_last_in, c)
        t, lat, lon = t[keep], lat[keep], lon[keep]
        c.missing_samples += self._gps_missing.add(t)
        bad = ~(np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180))
        c.nonfinite_dropped += int(np.count_nonzero(bad))
        lat = np.where(bad, np.nan, lat)   # kept as "no fix" markers: they advance the GPS horizon
        lon = np.where(bad, np.nan, lon)
        self._gps_t = np.concatenate((self._gps_t, t))
        self._gps_vals = np.concatenate((self._gps_vals, np.stack([lat, lon], axis=1)))
        if self._gps_t.size > 100_000:
            n = self._gps_t.size - 100_000
            c.no_odometry_dropped += n
            self._gps_t, self._gps_vals = self._gps_t[n:], self._gps_vals[n:]

    def hand_over(self, other: SpatialPipeline, from_ns: int) -> int:
        """Move the IMU samples and GPS fixes stamped at or after ``from_ns`` that are still
        waiting for odometry into ``other`` (a fresh pipeline after a stream break forward in
        time at ``from_ns``: they arrived ahead of the break and belong to the new stream).
        Already screened, they are not counted again. Returns the number moved."""
        moved = 0
        for name, q in self.axles.items():
            k = int(np.searchsorted(q.t, from_ns, side="left"))
            if k < q.t.size:
                dst = other.axles[name]
                dst.t, dst.a = np.concatenate((dst.t, q.t[k:])), np.concatenate((dst.a, q.a[k:]))
                dst.seen, dst.last_in_ns = True, max(dst.last_in_ns, int(q.t[-1]))
                moved += q.t.size - k
                q.t, q.a = q.t[:k], q.a[:k]
        k = int(np.searchsorted(self._gps_t, from_ns, side="left"))
        if k < self._gps_t.size:
            other._gps_t = np.concatenate((other._gps_t, self._gps_t[k:]))
            other._gps_vals = np.concatenate((other._gps_vals, self._gps_vals[k:]))
            other._gps_seen, other._gps_last_in = True, max(other._gps_last_in, int(self._gps_t[-1]))
            moved += self._gps_t.size - k
            self._gps_t, self._gps_vals = self._gps_t[:k], self._gps_vals[:k]
        return moved

    # -- processing -----------------------------------------------------------------------------
    def process(self, final: bool = False) -> JoinedChunk:
        """Resolve what odometry brackets; return newly joined grid samples."""
        chunks: dict[str, GridChunk | None] = {}
        for name, q in self.axles.items():
            res = self.odometer.resolve(q.t) if q.t.size else None
            if res is not None and res.n:
                out = q.resampler.feed(q.t[:res.n], res.distance_m - q.offset_m, q.a[:res.n],
                                       res.speed_mps, res.ok)
                q.counters.no_odometry_dropped += int(np.count_nonzero(~res.ok))
                q.last_resolved_ns = int(q.t[res.n - 1])
                q.t, q.a = q.t[res.n:], q.a[res.n:]
            else:
                out = None
            if final:
                q.counters.no_odometry_dropped += int(q.t.size)
                q.t, q.a = q.t[:0], q.a[:0]
                tail = q.resampler.flush()
                out = tail if out is None else _cat_grid(out, tail)
            chunks[name] = out
        res = self.odometer.resolve(self._gps_t) if self._gps_t.size else None
        if res is not None and res.n:
            good = res.ok
            self.gps_counters.no_odometry_dropped += int(np.count_nonzero(~good))
            self.gps_resolved.append((self._gps_t[:res.n], res.distance_m, self._gps_vals[:res.n, 0],
                                      self._gps_vals[:res.n, 1]))
            self._gps_last_resolved = int(self._gps_t[res.n - 1])
            self._gps_t, self._gps_vals = self._gps_t[res.n:], self._gps_vals[res.n:]
        if final and self._gps_t.size:
            self.gps_counters.no_odometry_dropped += int(self._gps_t.size)
            self._gps_t, self._gps_vals = self._gps_t[:0], self._gps_vals[:0]
        self._trim_odometry()
        return self.joiner.push(chunks["front"], chunks["rear"])

    def take_gps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """GPS fixes resolved since the last call: (stamp_ns, odom_m, lat, lon); NaN = no fix."""
        if not self.gps_resolved:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
        parts = self.gps_resolved
        self.gps_resolved = []
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(4))  # type: ignore

    @property
    def gps_resolved_until_ns(self) -> int | None:
        return self._gps_last_resolved

    @property
    def newest_input_ns(self) -> int | None:
        """Newest stamp of any IMU or odometry input (for GPS dropout timing)."""
        c = [q.last_in_ns for q in self.axles.values() if q.seen]
        if self.odometer.last_stamp_ns is not None:
            c.append(self.odometer.last_stamp_ns)
        return max(c) if c else None

    def _trim_odometry(self) -> None:
        # keep odometry until every stream that exists has resolved past it; until all three
        # streams have been seen, keep it (the odometer's own keep_s bounds memory).
        if not (all(q.seen for q in self.axles.values()) and self._gps_seen):
            return
        lims = []
        for q in self.axles.values():
            lims.append(q.t[0] if q.t.size else (q.last_resolved_ns if q.last_resolved_ns is not None else None))
        lims.append(self._gps_t[0] if self._gps_t.size else self._gps_last_resolved)
        if any(v is None for v in lims):
            return
        self.odometer.trim_before(int(min(lims)))

    @property
    def pending_samples(self) -> int:
        return sum(int(q.t.size) for q in self.axles.values()) + self.joiner.pending


def _cat_grid(a: GridChunk, b: GridChunk) -> GridChunk:
    if not len(a):
        return b
    if not len(b):
        return a
    return GridChunk(a.k0, np.concatenate((a.value, b.value)), np.concatenate((a.stamp_ns, b.stamp_ns)),
                     np.concatenate((a.speed_mps, b.speed_mps)))


def wheelbase_residual_m(front_mps2: np.ndarray, rear_mps2: np.ndarray, step_m: float,
                         max_lag_m: float = 0.15, min_corr: float = 0.5) -> tuple[float, float]:
    """Residual lag of the wheelbase shift, from the front/rear correlation off the bridge.

    ``rear_mps2`` is already shifted by the nominal wheelbase; on a road both axles see, S2(x)
    ~ S1(x + r) with r the residual (odometer scale error x wheelbase, or a wrong wheelbase).
    Returns (r in odometer metres, peak correlation); (nan, peak) when the road gives no clear
    peak (smooth road) or the data are too short. An odometer reading (1 + e) times the true
    distance gives r = -e * wheelbase.
    """
    f = np.asarray(front_mps2, float)
    r = np.asarray(rear_mps2, float)
    ok = np.isfinite(f) & np.isfinite(r)
    m = int(round(max_lag_m / step_m))
    if np.count_nonzero(ok) < 20 * m or not ok.all():
        return float("nan"), 0.0
    f = f - f.mean()
    r = r - r.mean()
    n = f.size
    lags = np.arange(-m, m + 1)
    c = np.empty(lags.size)
    for i, k in enumerate(lags):
        a = f[max(0, k):n + min(0, k)]
        b = r[max(0, -k):n - max(0, k)]
        den = np.sqrt(np.dot(a, a) * np.dot(b, b))
        c[i] = np.dot(a, b) / den if den > 0 else 0.0
    j = int(np.argmax(c))
    peak = float(c[j])
    if peak < min_corr or j in (0, lags.size - 1):
        return float("nan"), peak
    y0, y1, y2 = c[j - 1], c[j], c[j + 1]
    den = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    # S2(x) = S1(x + r): the rear matches the front shifted forward by r
    return float((lags[j] + frac) * step_m), peak
