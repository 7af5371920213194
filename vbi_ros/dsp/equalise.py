"""Axle equalisation: fit the rear-to-front transfer off the bridge, apply it before subtracting.

On a real vehicle the two unsprung masses and tyres differ (20-45 %), so the plain subtraction
D = S1 - S2 (Eq. 12) no longer cancels the road: the same road point excites the two axles
through different transfer functions. Over a stretch of road *before* the bridge (distance-
synchronised S1, S2; the road is the only input there) we fit, by ridge-regularised least
squares, a short two-sided FIR in distance that maps the rear record onto the front one::

    S1(x) ~ sum_l sum_j c[l, j] (tri * S2)(x - lag_l - j k)        (H S2)(x)

with knots every ``knot_s`` x speed (``k`` grid samples; ``tri`` the linear-interpolation kernel, so the
filter is a piecewise-linear impulse response on the fine grid, without spectral images) over
``+- half_length_s`` x speed, and lags ``lag_l`` in {0, -wheelbase, +wheelbase}: S2(x) is dominated by
the rear axle's response to the road at x, and S2(x -+ L) carries the body-coupled parts
(the front axle feels the rear wheel input through the body, Eqs. 1-4). Then the equalised
subtraction is ``D_eq = S1 - H S2``.

The road cancellation off the bridge, in dB, is ``10 log10(P(S1) / P(S1 - H S2))`` (or with
``S2`` itself for the plain subtraction), measured on a stretch not used for the fit.

A fit in distance holds for the speed it was fitted at (the axle dynamics are temporal): fit
on the stretch just before the bridge (the same pass, the same speed). With the body lags the
fit has 3 (2 half_length_s / knot_s + 1) unknowns and needs 1.5 times as many knots, i.e.
about 9 half_length_s = 3.2 s of driving off the bridge (64 m at 20 m/s).

Public API: :class:`EqualiserConfig`, :class:`Equaliser`, :func:`fit_equaliser`,
:func:`cancellation_db`, :func:`equalise_window`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.validation import require_non_negative, require_positive


@dataclass(frozen=True)
class EqualiserConfig:
    knot_s: float = 0.004           # FIR knot spacing in time (x speed = metres), >= 1 grid step
    half_length_s: float = 0.35     # taps over +- this time around each lag (the wheel-hop
                                    #   response decays in ~1 / (zeta omega) ~ 0.25 s; 0.25 s gave
                                    #   min 19.8 dB over the suite's 20 mismatched pairs, 0.35 s 23.5)
    body_lags: bool = True          # also regress on S2(x -+ wheelbase) (body coupling)
    ridge: float = 1e-4             # Tikhonov weight relative to mean diagonal of A^T A
    min_fit_m: float = 15.0         # shortest usable fit stretch

    def validate(self) -> None:
        require_positive(self, "equaliser", ("knot_s", "half_length_s", "min_fit_m"))
        require_non_negative(self, "equaliser", ("ridge",))


@dataclass(frozen=True)
class Equaliser:
    """A fitted rear-to-front transfer on a grid of ``step_m``."""

    step_m: float
    knot_samples: int
    lags_samples: tuple[int, ...]
    taps_per_lag: int
    coef: np.ndarray                 # (len(lags), taps_per_lag)
    fit_cancellation_db: float       # on the fit stretch itself

    def apply(self, rear_mps2: np.ndarray) -> np.ndarray:
        """H S2 on the same grid (NaN where the filter reaches past the data or into NaN)."""
        r = np.asarray(rear_mps2, float)
        tri = _tri(self.knot_samples)
        bad = ~np.isfinite(r)
        rt = np.convolve(np.where(bad, 0.0, r), tri, mode="same")
        badt = np.convolve(bad.astype(float), np.ones(tri.size), mode="same") > 0
        rt[badt] = np.nan
        out = np.zeros(r.size)
        J = (self.taps_per_lag - 1) // 2
        for li, lag in enumerate(self.lags_samples):
            for j in range(-J, J + 1):
                c = self.coef[li, j + J]
                if c != 0.0:
                    out += c * _shift(rt, lag + j * self.knot_samples)
        return out


def _tri(k: int) -> np.ndarray:
    """Hat of half-width k samples, unit sum (a coefficient is the gain of its knot)."""
    j = np.arange(-k + 1, k)
    return (1.0 - np.abs(j) / float(k)) / float(k)


def _shift(a: np.ndarray, s: int) -> np.ndarray:
    """out[i] = a[i - s] (NaN outside)."""
    out = np.full(a.size, np.nan)
    if s >= 0:
        if s < a.size:
            out[s:] = a[:a.size - s]
    else:
        if -s < a.size:
            out[:s] = a[-s:]
    return out


def _regressors(rear: np.ndarray, k: int, lags: tuple[int, ...], J: int) -> np.ndarray:
    rt = np.convolve(np.nan_to_num(rear), _tri(k), mode="same")
    bad = np.convolve((~np.isfinite(rear)).astype(float), np.ones(2 * k - 1), mode="same") > 0
    rt[bad] = np.nan
    return np.stack([_shift(rt, lag + j * k) for lag in lags for j in range(-J, J + 1)], axis=1)


def fit_equaliser(front_mps2: np.ndarray, rear_mps2: np.ndarray, step_m: float, *,
                  wheelbase_m: float, speed_mps: float, fit: slice | np.ndarray | None = None,
                  config: EqualiserConfig = EqualiserConfig()) -> Equaliser:
    """Least-squares rear-to-front FIR from S1, S2 on one grid (off the bridge: ``fit`` selects
    the stretch, default all) at ``speed_mps`` (sets the knot spacing and length in metres).
    Raises ValueError naming the problem for unusable input."""
    config.validate()
    if not (np.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed_mps must be > 0, got {speed_mps!r}")
    f = np.asarray(front_mps2, float)
    r = np.asarray(rear_mps2, float)
    if f.shape != r.shape or f.ndim != 1:
        raise ValueError(f"front and rear must be 1-D of equal length, got {f.shape} and {r.shape}")
    if not step_m > 0:
        raise ValueError(f"step_m must be > 0, got {step_m!r}")
    k = max(1, int(round(config.knot_s * speed_mps / step_m)))
    J = int(np.ceil(config.half_length_s * speed_mps / (k * step_m)))
    Ls = int(round(wheelbase_m / step_m))
    lags = (0, Ls, -Ls) if config.body_lags else (0,)
    X = _regressors(r, k, lags, J)
    sel = np.zeros(f.size, bool)
    sel[fit if fit is not None else slice(None)] = True
    rows = np.flatnonzero(sel)[::k]
    rows = rows[np.isfinite(f[rows]) & np.all(np.isfinite(X[rows]), axis=1)]
    n_par = X.shape[1]
    if rows.size * k * step_m < config.min_fit_m or rows.size < 1.5 * n_par:
        raise ValueError(f"equaliser fit stretch too short: {rows.size * k * step_m:.1f} m usable "
                         f"(needs >= {config.min_fit_m:g} m and {int(1.5 * n_par)} knots)")
    A, y = X[rows], f[rows]
    AtA = A.T @ A
    lam = config.ridge * float(np.trace(AtA)) / n_par
    coef = np.linalg.solve(AtA + lam * np.eye(n_par), A.T @ y)
    resid = y - A @ coef
    db = 10.0 * np.log10(float(np.mean(y * y)) / max(float(np.mean(resid * resid)), 1e-300))
    return Equaliser(float(step_m), k, tuple(int(x) for x in lags), 2 * J + 1,
                     coef.reshape(len(lags), 2 * J + 1), float(db))


def cancellation_db(front_mps2: np.ndarray, rear_like_mps2: np.ndarray, where=None) -> float:
    """Road cancellation 10 log10(P(S1) / P(S1 - X)) over finite samples (``where``: a mask/slice)."""
    f = np.asarray(front_mps2, float)
    x = np.asarray(rear_like_mps2, float)
    m = np.isfinite(f) & np.isfinite(x)
    if where is not None:
        w = np.zeros(f.size, bool)
        w[where] = True
        m &= w
    if not m.any():
        return float("nan")
    p1 = float(np.mean(f[m] ** 2))
    pd = float(np.mean((f[m] - x[m]) ** 2))
    return 10.0 * np.log10(p1 / max(pd, 1e-300))


def equalise_window(window: DistanceWindow, fit_from_m: float, fit_to_m: float, *, wheelbase_m: float,
                    config: EqualiserConfig = EqualiserConfig()) -> tuple[Equaliser, DistanceWindow]:
    """Fit on [fit_from_m, fit_to_m] (off the bridge) and return the window with ``rear_mps2``
    replaced by H S2, so that ``window.subtraction`` is the equalised D."""
    x = window.x_m
    sel = (x >= fit_from_m) & (x <= fit_to_m)
    sp = np.asarray(window.speed_mps, float)[sel]
    sp = sp[np.isfinite(sp)]
    if sp.size == 0:
        raise ValueError(f"no speed on the fit stretch {fit_from_m:.1f}..{fit_to_m:.1f} m")
    eq = fit_equaliser(window.front_mps2, window.rear_mps2, window.step_m, wheelbase_m=wheelbase_m,
                       speed_mps=float(np.median(sp)), fit=sel, config=config)
    hr = eq.apply(window.rear_mps2)
    return eq, DistanceWindow(window.x0_m, window.step_m, np.asarray(window.front_mps2, float), hr,
                              window.speed_mps, window.stamp_ns)
