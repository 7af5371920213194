"""Bridge discovery without a reference: flag stretches where the subtraction's energy says "bridge".

Off a bridge both axles ride the same road, so D = S1 - S2 (Eq. 12; or the equalised
D = S1 - H S2 of :mod:`vbi_ros.dsp.equalise` on mismatched axles) is close to the sensor noise;
on a bridge the deck deflects differently under the two axles and D carries the bridge
response (Sec. II-C). The discovery statistic is the short-term energy of D low-passed to
``band_hi_cpm`` (above that, D is sensor noise), averaged over ``window_m``, relative to a
robust floor (the median of the energy over a long running window ``floor_m``):

    r(x) = 10 log10( E_W[D_lp^2](x) / median_{floor}(E_W) )

Stretches with r > ``threshold_db`` for at least ``min_length_m`` are candidates (merged
across gaps shorter than ``merge_m``); each gives an approximate entry/exit (the stretch
widened while r > ``edge_db``, then narrowed by half the averaging window) to seed a reference (``vbi-ros reference
build --near-odom``). Potholes and joints are seen by both axles and cancel in D; what remains
of them is a short (< 1 m) burst that ``min_length_m`` rejects.

Speed changes: the axles' responses to the road are temporal (wheel hop ~10 Hz, lightly
damped), so when the front and rear axle pass the same point at different speeds (braking,
accelerating) D no longer cancels: noise-free, 55-65 dB of cancellation at a constant 12 m/s
fall to 0-8 dB while braking at 2 m/s^2 (5 % speed difference across the wheelbase). Such
stretches (relative speed change > ``max_speed_change``) carry no statistic and cannot seed a
candidate, nor can a stretch whose rise is hidden in one (it cannot be located): a bridge
crossed while braking is left to another pass (a false seed costs a
reference build; a missed one is found on the next constant-speed pass).

Public API: :class:`DiscoveryConfig`, :class:`Candidate`, :func:`energy_ratio_db`,
:func:`discover`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.validation import require_non_negative, require_positive


@dataclass(frozen=True)
class DiscoveryConfig:
    band_hi_cpm: float = 2.0       # D low-passed to this (cycles/m)
    highpass_hz: float = 0.0       # and high-passed at this temporal frequency (x median speed ->
                                   #   cycles/m): removes the body bounce/pitch (1-2 Hz) that long
                                   #   road waves leave in D; 0 = off
    window_m: float = 4.0          # energy averaging length
    floor_m: float = 400.0         # running-median floor length
    threshold_db: float = 16.0     # r above this ...
    edge_db: float = 6.0           # (a candidate's ends: where r falls back below this)
    min_length_m: float = 6.0      # ... for at least this long
    merge_m: float = 6.0           # candidates closer than this are one
    decimate_m: float = 0.1        # statistic computed on this grid
    road_normalise: bool = False   # divide by the local road (S1) energy (see energy_ratio_db)
    wheelbase_m: float = 3.75
    max_speed_change: float = 0.02 # |v(front at x) - v(rear at x)| / v above this: no statistic
                                   #   there (the distance-domain cancellation breaks down when the
                                   #   axles pass a point at different speeds; see module docstring)
    min_speed_mps: float = 1.0     # and none below this speed
    max_lag_m: float = 0.25        # re-align S2 by the front/rear lag residual within +- this
                                   #   (odometer scale error x wheelbase; 0 = off)

    def validate(self) -> None:
        require_positive(self, "discovery", ("band_hi_cpm", "window_m", "floor_m", "min_length_m",
                                             "decimate_m", "wheelbase_m", "max_speed_change", "min_speed_mps"))
        require_non_negative(self, "discovery", ("merge_m",))


@dataclass(frozen=True)
class Candidate:
    """A stretch that looks like a bridge (odometer metres of the gridded pass)."""

    start_m: float
    end_m: float
    peak_db: float
    mean_db: float

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m


def _energy(a: np.ndarray, bad: np.ndarray, step_m: float, q: int, config: DiscoveryConfig,
            lo_cpm: float = 0.0) -> np.ndarray:
    """Band-passed energy averaged over ``window_m`` on the decimated grid (NaN where unknown)."""
    x = np.where(bad, 0.0, a)
    fs = 1.0 / step_m
    hi = min(config.band_hi_cpm, 0.45 * fs / q)
    if 0.0 < lo_cpm < 0.8 * hi:
        sos = signal.butter(4, [lo_cpm, hi], btype="band", fs=fs, output="sos")
    else:
        sos = signal.butter(4, hi, btype="low", fs=fs, output="sos")
    lp = signal.sosfiltfilt(sos, x) if x.size > 30 else x
    e = lp[::q] ** 2
    valid = ~bad[::q]
    w = max(1, int(round(config.window_m / (step_m * q))))
    num = ndimage.uniform_filter1d(np.where(valid, e, 0.0), w, mode="nearest")
    den = ndimage.uniform_filter1d(valid.astype(float), w, mode="nearest")
    return np.where(den > 0.5, num / np.maximum(den, 1e-12), np.nan)


def energy_ratio_db(d: np.ndarray, step_m: float, config: DiscoveryConfig = DiscoveryConfig(),
                    front: np.ndarray | None = None, speed_mps: float | None = None
                    ) -> tuple[np.ndarray, float]:
    """r(x) on a grid of ``config.decimate_m`` (and that step). NaN in ``d`` count as no energy
    and are excluded from the floor. With ``front`` (S1), the energy of D is first divided by
    ``1 + E[S1]/median E[S1]`` so that a rough stretch of road (a patch, where the imperfect
    cancellation leaves more D) does not look like a bridge."""
    config.validate()
    d = np.asarray(d, float)
    q = max(1, int(round(config.decimate_m / step_m)))
    bad = ~np.isfinite(d)
    step_q = step_m * q
    lo = config.highpass_hz / speed_mps if (config.highpass_hz > 0 and speed_mps) else 0.0
    ew = _energy(d, bad, step_m, q, config, lo)
    if front is not None:
        es = _energy(np.asarray(front, float), bad | ~np.isfinite(front), step_m, q, config, lo)
        ref = np.nanmedian(es) if np.isfinite(es).any() else 1.0
        ew = ew / (1.0 + np.nan_to_num(es, nan=ref) / max(ref, 1e-300))
    nf = max(3, int(round(config.floor_m / step_q)) | 1)
    filled = np.where(np.isfinite(ew), ew, np.nanmedian(ew) if np.isfinite(ew).any() else 1.0)
    floor = ndimage.median_filter(filled, size=nf, mode="nearest") if filled.size > nf else \
        np.full(filled.size, np.median(filled))
    r = 10.0 * np.log10(np.maximum(ew, 1e-300) / np.maximum(floor, 1e-300))
    return r, step_q


def lag_residual_m(front_mps2: np.ndarray, rear_mps2: np.ndarray, step_m: float, max_m: float,
                   mask: np.ndarray | None = None) -> float:
    """Shift r (m; parabolic sub-sample peak) maximising the correlation of S1(x) with S2(x + r).

    The grid puts S2 one odometer wheelbase behind S1; with an odometer scale error e the true
    lag differs by e x wheelbase, which the road alone reveals (the road dominates S1 and S2)."""
    f = np.asarray(front_mps2, float)
    r = np.asarray(rear_mps2, float)
    ok = np.isfinite(f) & np.isfinite(r)
    if mask is not None:
        ok &= ~mask
    f = np.where(ok, f, 0.0)
    r = np.where(ok, r, 0.0)
    k = int(round(max_m / step_m))
    if k < 1 or ok.sum() < 20 * k:
        return 0.0
    n = f.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    c = np.fft.irfft(np.fft.rfft(f, nfft) * np.conj(np.fft.rfft(r, nfft)), nfft)
    lags = np.arange(-k, k + 1)
    vals = c[lags % nfft]          # c[l] = sum_i f[i + l] r[i]  ->  S1(x) ~ S2(x - l)
    i = int(np.argmax(vals))
    frac = 0.0
    if 0 < i < vals.size - 1:
        a, b, cc = vals[i - 1], vals[i], vals[i + 1]
        den = a - 2 * b + cc
        if den < 0:
            frac = float(np.clip(0.5 * (a - cc) / den, -0.5, 0.5))
    return float(-(lags[i] + frac) * step_m)


def _shifted(a: np.ndarray, s: float) -> np.ndarray:
    """out[i] = a[i + s] (linear interpolation; NaN outside)."""
    idx = np.arange(a.size, dtype=float)
    return np.interp(idx + s, idx, a, left=np.nan, right=np.nan)


def speed_unreliable(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig()) -> np.ndarray:
    """True where the axles passed x at speeds differing by more than ``max_speed_change``
    (relative) or slower than ``min_speed_mps`` (the rear passes x when the front is at x + L)."""
    v = np.asarray(window.speed_mps, float)
    k = int(round(config.wheelbase_m / window.step_m))
    vr = np.full(v.size, np.nan)
    if 0 < k < v.size:
        vr[:-k] = v[k:]
    elif k == 0:
        vr = v.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(v - vr) / np.maximum(v, config.min_speed_mps)
    bad = ~(rel <= config.max_speed_change) | ~(v >= config.min_speed_mps)
    # the statistic's averaging window must not reach into such a stretch either
    w = max(1, int(round(config.window_m / window.step_m)))
    return ndimage.maximum_filter1d(bad.astype(np.uint8), w, mode="nearest").astype(bool)


def discover(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig(),
             subtraction: np.ndarray | None = None) -> list[Candidate]:
    """Candidates along a gridded pass (``subtraction``: an equalised D instead of S1 - S2)."""
    unreliable = speed_unreliable(window, config)
    if subtraction is None:
        rear = np.asarray(window.rear_mps2, float)
        if config.max_lag_m > 0:
            lag = lag_residual_m(window.front_mps2, rear, window.step_m, config.max_lag_m, unreliable)
            if lag != 0.0:
                rear = _shifted(rear, lag / window.step_m)
        d = np.asarray(window.front_mps2, float) - rear
    else:
        d = np.asarray(subtraction, float)
    if d.size != len(window):
        raise ValueError(f"subtraction has {d.size} samples, the window {len(window)}")
    d = np.where(unreliable, np.nan, d)
    sp = np.asarray(window.speed_mps, float)
    sp = sp[np.isfinite(sp) & (sp > 0.5)]
    speed = float(np.median(sp)) if sp.size else None
    r, sq = energy_ratio_db(d, window.step_m, config, front=window.front_mps2 if config.road_normalise else None,
                            speed_mps=speed)
    q = max(1, int(round(config.decimate_m / window.step_m)))
    on = np.nan_to_num(r, nan=-np.inf) > config.threshold_db
    edges = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: list[list[int]] = []
    gap = int(round(config.merge_m / sq))
    for a, b in zip(starts, stops):
        if runs and a - runs[-1][1] <= gap:
            runs[-1][1] = b
        else:
            runs.append([a, b])
    half = 0.5 * config.window_m
    low = np.nan_to_num(r, nan=-np.inf) > min(config.edge_db, config.threshold_db)
    wide: list[list[int]] = []
    for a, b in runs:
        if (b - a) * sq < config.min_length_m:
            continue
        while a > 0 and low[a - 1]:          # hysteresis: widen to the lower edge level
            a -= 1
        while b < low.size and low[b]:
            b += 1
        if wide and a <= wide[-1][1]:
            wide[-1][1] = max(wide[-1][1], b)
        else:
            wide.append([a, b])
    out = []
    bad_q = unreliable[::q][:r.size]
    ctx = max(1, int(round(config.window_m / sq)))
    for a, b in wide:
        if bad_q[max(0, a - ctx):a + 1].any():
            continue        # its rise is hidden in a masked (speed-change) stretch: unlocatable
        seg = r[a:b]
        seg = seg[np.isfinite(seg)]
        x0 = window.x0_m + a * sq + half
        x1 = window.x0_m + (b - 1) * sq - half
        if x1 <= x0:
            x0 = x1 = window.x0_m + 0.5 * (a + b - 1) * sq
        out.append(Candidate(float(x0), float(x1), float(seg.max()), float(seg.mean())))
    return out
