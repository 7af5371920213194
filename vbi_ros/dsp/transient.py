"""Bridge-transient onset fit: locate a bridge end as the kink of the wheel-input difference.

With both wheel inputs recovered (:func:`vbi_ros.dsp.fingerprint.wheel_inputs_multi`), the
road cancels in du(x) = u_1(x) - u_2(x) (Eqs. 8-9 at the same position x), leaving

    du(x) = y(x, t_1(x)) - y(x, t_2(x)),

the beam deflection under the front axle minus that under the rear axle at the same point. It is
exactly zero off the bridge. Near a support the deflection of a simply supported beam is
theta_support(t) * (distance to the support), so du has a slope discontinuity (kink) at each
end: at the entry because the rear wheel meets a support already rotated by the front axle's
load, at the exit because the front wheel leaves it while the rear still loads the span. In the
accelerations this is the ramp the wheel "rings" from (a jerk step (k_u/m_u) v theta).

du is only available high-passed (the inversion amplifies low frequencies, and the half-car's
unsprung response has a near-zero at the body frequency, so errors there ring for seconds).
The fit therefore models the *filtered* kink: with F the same high-pass and s = x - x_k
(s = x_k - x at the exit),

    du_F(x) ~ sum_p b_p s^p  +  sum_q c_q (F * [H(s) s^q])(x),   p = 0..degree, q = 1..order

on one fixed interval around the guess; the residual is profiled over x_k on every grid
sample and refined by a parabola through the three best. The smooth nuisance polynomial
absorbs what the filter leaves of everything else.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vbi_ros.dsp.fingerprint import highpass_gain


@dataclass(frozen=True)
class OnsetFit:
    """One end located by the kink fit.

    ``position_m`` on the du grid; ``slope_jump`` c_1 (the support rotation seen by the wheel,
    rad); ``sharpness`` = relative residual rise 5 cm
    from the optimum (a flat profile means the kink is not resolved); ``sigma_m`` a 1-sigma
    position uncertainty from the curvature of the residual profile; ``rms`` the fit residual.
    """

    position_m: float
    slope_jump: float
    sharpness: float
    sigma_m: float
    rms: float


@lru_cache(maxsize=64)
def _templates(side: str, order: int, half_n: int, step_m: float, cutoff_cpm: float | None,
               kind: str = "zero") -> np.ndarray:
    """Filtered one-sided powers, shape (order, 2*half_n+1), kink at index half_n."""
    s = (np.arange(-half_n, half_n + 1) * step_m)
    ss = s if side == "entry" else -s
    span = half_n * step_m
    # taper the growing one-sided powers to zero in the outer 30 % (far from the fit interval)
    w = np.clip((span - np.abs(ss)) / (0.3 * span), 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * w)
    out = np.empty((order, len(s)))
    for q in range(1, order + 1):
        t = np.where(ss > 0, ss ** q, 0.0) * w
        if cutoff_cpm is not None and cutoff_cpm > 0:
            nfft = 4 * len(t)
            spec = np.fft.rfft(t, nfft)
            spec *= highpass_gain(np.fft.rfftfreq(nfft, d=step_m), cutoff_cpm, kind)
            t = np.fft.irfft(spec, nfft)[:len(s)]
        out[q - 1] = t
    return out


@dataclass(frozen=True)
class KinkProfile:
    """Residual profile of the kink fit over candidate positions (one fixed data interval).

    ``x_m`` candidates, ``rss`` residual sum of squares, ``slope`` the fitted c_1 at each,
    ``dof`` residual degrees of freedom (so ``rss / (min(rss)/dof)`` is chi-square like).
    """

    x_m: np.ndarray
    rss: np.ndarray
    slope: np.ndarray
    dof: int
    step_m: float

    def best(self, admissible: np.ndarray | None = None) -> int:
        r = self.rss if admissible is None else np.where(admissible, self.rss, np.inf)
        return int(np.argmin(r))

    def refine(self, j: int) -> float:
        """Sub-sample position by a parabola through the three points around index j."""
        r = self.rss
        frac = 0.0
        if 0 < j < len(r) - 1:
            den = r[j - 1] - 2 * r[j] + r[j + 1]
            if den > 0:
                frac = float(np.clip(0.5 * (r[j - 1] - r[j + 1]) / den, -0.5, 0.5))
        return float(self.x_m[j] + frac * self.step_m)

    def sharpness_all(self, dist_m: float = 0.05) -> np.ndarray:
        """:meth:`sharpness` of every candidate (vectorised)."""
        r = np.maximum(self.rss, 1e-300)
        n = len(r)
        d = max(1, int(round(dist_m / self.step_m)))
        near = np.full(n, np.inf)
        near[d:] = np.minimum(near[d:], r[:n - d])
        near[:n - d] = np.minimum(near[:n - d], r[d:])
        out = np.where(np.isfinite(near), near / r - 1.0, 0.0)
        out[[0, n - 1]] = 0.0
        return out

    def sharpness(self, j: int, dist_m: float = 0.05) -> float:
        """Relative residual rise ``dist_m`` away from candidate j (0 at the search edge)."""
        if j in (0, len(self.rss) - 1):
            return 0.0
        d = max(1, int(round(dist_m / self.step_m)))
        near = [self.rss[i] for i in (j - d, j + d) if 0 <= i < len(self.rss)]
        return float(min(near) / max(self.rss[j], 1e-300) - 1.0) if near else 0.0


def kink_profile(du: np.ndarray, x0_m: float, step_m: float, guess_m: float, side: str = "entry", *,
                 highpass_cpm: float | None = None, highpass_kind: str = "zero",
                 search_m: float = 0.6, before_m: float = 1.5, after_m: float = 1.0, order: int = 3,
                 degree: int = 2) -> KinkProfile | None:
    """Residual of the filtered-kink model for every candidate within ``guess_m +- search_m``
    on one fixed interval: ``before_m`` beyond the search range on the off-bridge side,
    ``after_m`` on the bridge side. None when the interval leaves the data."""
    if side not in ("entry", "exit"):
        raise ValueError(f"kink_profile: side must be 'entry' or 'exit', got {side!r}")
    du = np.asarray(du, float)
    n = len(du)
    ks = int(round(search_m / step_m))
    kg = int(round((guess_m - x0_m) / step_m))
    nb = int(round(before_m / step_m))
    na = int(round(after_m / step_m))
    lo_ext, hi_ext = (nb, na) if side == "entry" else (na, nb)
    i0, i1 = kg - ks - lo_ext, kg + ks + hi_ext
    if i0 < 0 or i1 >= n or ks < 2:
        return None
    idx = np.arange(i0, i1 + 1)
    y = du[idx]
    half_n = (i1 - i0) + 1 + int(round(4.0 / step_m))
    tmpl = _templates(side, order, half_n, float(step_m), highpass_cpm, highpass_kind)
    sc = (idx - kg) * step_m / max(search_m + max(before_m, after_m), 1e-9)
    P = np.column_stack([sc ** p for p in range(degree + 1)])
    cands = np.arange(kg - ks, kg + ks + 1)
    rss = np.empty(len(cands))
    slope = np.empty(len(cands))
    for j, k in enumerate(cands):
        A = np.hstack([P, tmpl[:, half_n + (idx - k)].T])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = y - A @ coef
        rss[j] = float(r @ r)
        slope[j] = float(coef[degree + 1])
    return KinkProfile(x0_m + cands * step_m, rss, slope, max(len(y) - P.shape[1] - order, 1), step_m)


def onset_fit(du: np.ndarray, x0_m: float, step_m: float, guess_m: float, side: str = "entry", *,
              highpass_cpm: float | None = None, highpass_kind: str = "zero",
              search_m: float = 0.6, before_m: float = 1.5, after_m: float = 1.0, order: int = 3,
              degree: int = 2) -> OnsetFit | None:
    """Best kink of ``du`` within ``guess_m +- search_m`` (see :func:`kink_profile`)."""
    prof = kink_profile(du, x0_m, step_m, guess_m, side, highpass_cpm=highpass_cpm,
                        highpass_kind=highpass_kind, search_m=search_m, before_m=before_m,
                        after_m=after_m, order=order, degree=degree)
    if prof is None:
        return None
    return fit_from_profile(prof, int(prof.best()))


def fit_from_profile(prof: KinkProfile, j: int) -> OnsetFit:
    """The :class:`OnsetFit` at candidate j of a profile."""
    sig2 = float(prof.rss[j]) / prof.dof
    r = prof.rss
    curv = 0.0
    if 0 < j < len(r) - 1:
        curv = (r[j - 1] - 2 * r[j] + r[j + 1]) / (prof.step_m ** 2) / max(sig2, 1e-300)
    sigma = float(np.sqrt(2.0 / curv)) if curv > 0 else float("inf")
    # the resolution measure is the residual rise 5 cm away (no t-statistic from a profile)
    return OnsetFit(prof.refine(j), float(prof.slope[j]), prof.sharpness(j), sigma, float(np.sqrt(sig2)))
