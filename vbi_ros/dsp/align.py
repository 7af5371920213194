"""Align a live distance window with a bridge's reference signature (pipeline step 5).

``align_window(reference, window, config) -> Alignment`` (contract: :mod:`vbi_ros.dsp.window`).

Method ("auto", the hybrid of issue 3):

1. **Wheel inputs** (:mod:`vbi_ros.dsp.fingerprint`). Both axle accelerations, put on a uniform
   TIME grid (the half-car is time-invariant, so any speed profile works), are inverted through
   the 2x2 transfer matrix of Eqs. 1-4, H(w) = -w^2 [(K + iwC - w^2 M)^-1 B]_axles, to the
   wheel inputs u_1, u_2 (Eqs. 8-9) and mapped back to each axle's own position. With the same
   wheel path, u_1(x) - u_2(x) = y(x, t_1(x)) - y(x, t_2(x)) = du(x): the road cancels
   exactly and du is identically zero off the bridge. Real axles differ: when du does not
   cancel the road off the bridge of the REFERENCE pass (residual > ``eq_max_residual``), the
   rear unsprung mass and tyre stiffness are fitted there (Nelder-Mead on the du residual) and
   used for both passes.
   **Wheelbase lag.** The detector re-shifts the rear and resamples the window by a lag it
   measures on the ACCELERATIONS, which differing axles bias (their responses differ in phase;
   up to 7 cm seen). The lag is measured again on the wheel inputs (:func:`wheel_input_lag_m`,
   u_1/u_2 correlation in 5-40 Hz off the search region; unbiased, ~1 mm), on the reference
   (rear corrected and the axle re-identified when > ``lag_min_m``) and on the live window:
   its rear is re-shifted and the window resampled by the remaining odometer-scale factor k
   (live scale (1 - r_live/L) / (1 - r_ref/L), r_live = the detector's applied shift + its
   scale x the lag left; the applied shift is ``extra["wheelbase_residual_applied_m"]`` when
   given, else inferred from the detector's rule, see :func:`_applied_residual_m`); the ends are mapped back to the window's metres. Only when the
   correlation peak is >= ``lag_min_peak`` (a smooth road keeps the detector's values).
   ``details``: ``lag_live_m``, ``lag_ref_m``, ``scale_correction``, ``road_cancellation_db``
   (-10 log10 P(du)/P(u_1), the cancellation with the identified axle) and
   ``road_cancellation_plain_db`` (10 log10 P(S1)/P(S1 - S2)), both in 5-40 Hz off the bridge
   (|x - end| > 5 m around the aligned ends, else the best guess: ``road_cancellation_ends``).
2. **Road fingerprint.** p(x) = (u_1 + u_2)/2 band-passed to 0.1-1 cycles/m (wavelengths that
   survive 0.2 m of lateral wander) and high-passed at 3 Hz (the inversion is least exact near
   the body anti-resonance) is correlated with the reference's (normalised per lag; bridge
   span and window edges masked): accepted when rho >= 0.5, rho / best rival > 1.5 m away
   >= 1.4 and the road has texture; "clear" at rho >= 0.65 and x1.7.
3. **Bridge signal, coarse.** The smoothed log-energy of du in 6-40 Hz (temporal, so the
   response scales with speed; the bridge's own band: at 20-100 Hz most of its signal is
   missed and the locator was metres off on a new surface) is correlated with the
   reference's over its span +- 8 m. (Clipping it to a box, so that the span's edges rather
   than the speed-dependent humps on the deck count, fixed one wander pass but on near
   noise-free smooth roads the vehicle's ringing after the exit, decades above the floor,
   widened the box: 23 of the paper's 121 smooth passes lost, 8 wrong events. Not used.)
4. **Kinks** (:mod:`vbi_ros.dsp.transient`). A simply supported beam deflects as
   theta(t) * (distance to the support) near each support, so du has a slope discontinuity at
   both ends (the jerk step (k_u/m_u) v theta of the accelerations). du is high-passed at 6 Hz
   CAUSALLY for the entry (the road before it stays free of bridge signal) and ANTI-causally
   for the exit; the filtered kink model (nuisance polynomial + filtered one-sided powers of
   s = x - x_k) is profiled over x_k around the fingerprint shift (+-0.4 m) or the envelope
   shift (+-1 m, then 1 and 2 m either side; up to 4 m when the envelope peak is below 0.7).
   Every guess is tried and the accepted candidates compared (within one cluster of agreeing
   shifts the best-resolved one gives the ends): a pair outranks a single end;
   pairs at shifts more than 0.25 m apart contradict each other and give ``ok=False`` unless
   one agrees with an accepted fingerprint or is the only resolved one (each end a residual
   minimum, sharpness >= 0.01 and >= 3x every rival's); a single end counts only when an accepted
   fingerprint or a strong envelope (>= 0.7) confirms its shift. Entry and exit are chosen as a PAIR spaced by the
   reference span (+- 0.08 m + 0.3 %), among kinks of the physical sign and the reference's
   size (x0.2-4), ends that are each a minimum of their own residual paired first, refined
   locally (+-0.2 m); a vanished exit kink (free vibration can cancel
   it) leaves the other end from the span. Accepted when each kink is a residual minimum, the
   bridge side is active (du rms >= 1.5x the road side over 4 m) and, on a rough road, the
   road side is uniformly quiet (no bridge on it).
5. **Decision.** Kinks when accepted (the bridge itself overrules a non-clear fingerprint more
   than 0.3 m away); otherwise the accepted fingerprint alone (when not clear, only with
   bridge energy on the predicted span, du rms ratio >= 1.25); otherwise ``ok=False`` with the
   reason. A non-clear fingerprint 1.5 m from a strong (>= 0.7) envelope is rejected.
   ``method``: "fingerprint+transient", "transient", "fingerprint"; ``score`` 0.5-1 from the
   deciding evidence; ``details`` holds every intermediate figure.

Needs from the reference (``ReferenceLike``): ``window`` — the reference pass's S1/S2 on the
same grid step with stamps, covering at least 20 m of road beyond each end (the fingerprint
context; the detector stores entry - search - context .. exit + search + context) — and its
``entry_m``/``exit_m`` on that grid. Derived signals of the reference (its wheel inputs, its
own kink fits, the identified rear axle, its wheel-input lag) are computed once and cached per
reference object.

Assumptions: the vehicle is the half-car of ``config.vehicle`` up to the rear axle's mass and
tyre; after the lag refinement the odometer scale agrees between passes to ~0.3 % for the span
pairing (on a smooth road, where the lag cannot be measured, the single-end and fingerprint
paths remain).
"""
from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from vbi_ros.dsp.fingerprint import bandpass, fingerprint_shift, wheel_inputs_multi
from vbi_ros.dsp.transient import OnsetFit, fit_from_profile, kink_profile
from vbi_ros.dsp.window import AlignConfig, Alignment, DistanceWindow
from vbi_ros.params import VehicleParams

METHODS = ("auto", "transient", "fingerprint", "paper")


@dataclass(frozen=True)
class AlignParams:
    """Tuning of the hybrid (override any field through ``AlignConfig.extra``)."""

    fp_highpass_hz: float = 3.0          # wheel-input high-pass for the road fingerprint (above the
                                         # body anti-resonance, where the inversion is least exact)
    fp_lo_cpm: float = 0.1               # fingerprint band (cycles/m)
    fp_hi_cpm: float = 1.0
    fp_min_peak: float = 0.5             # accepted fingerprint: normalised peak ...
    fp_min_clarity: float = 1.4          # ... and peak / best rival beyond 1.5 m
    fp_env_tol_m: float = 1.5            # ... and within this of the bridge-signal coarse shift
    env_veto_peak: float = 0.7           # ... when that envelope correlation is at least this
    fp_strong_peak: float = 0.65         # a strong fingerprint (same road, same path) is never
    fp_strong_clarity: float = 1.7       # overruled by the bridge signal, only refined by it
    fp_edge_m: float = 8.0               # window edges down-weighted (deconvolution start-up)
    fp_span_margin_m: float = 3.0        # bridge span +- this masked out of the road fingerprint
    fp_min_span_energy: float = 1.25     # fingerprint alone: du on the span / du on the road
    fp_min_road_rms_m: float = 5e-5      # road texture in the band needed (smooth road: ~0)
    eq_max_residual: float = 3e-3        # road residual (du/u1 power off the bridge) that triggers
    eq_max_evals: int = 40               # ... fitting the rear axle's mass and tyre (Nelder-Mead)
    tr_highpass_hz: float = 6.0          # du high-pass for the kink fit (suppresses the body band)
    tr_before_m: float = 1.5             # kink-fit interval beyond the search range, off-bridge side
    tr_after_m: float = 0.5              # ... on-bridge side
    tr_degree: int = 2                   # smooth nuisance polynomial degree
    tr_order: int = 3                    # one-sided (filtered) powers s^1..s^order
    tr_search_fp_m: float = 0.4          # kink search half-width around a fingerprint guess
    tr_search_coarse_m: float = 1.0      # ... around a bridge-signal (du correlation) guess
    tr_min_sharpness: float = 0.005
    tr_refine_m: float = 0.2             # second, local kink search around the chosen pair
    tr_pair_min_sharpness: float = -0.01  # each kink of a pair near a minimum of its own residual
    tr_single_min_sharpness: float = 0.02  # one end only: its kink must be this well resolved
    act_gap_m: float = 0.05              # activity test: du rms over [gap, len] m each side of an end
    act_len_m: float = 4.0
    act_min_ratio: float = 1.5           # bridge side / road side
    road_side_max_ratio: float = 1.6     # road side next to the end / further out
    tr_single_min_env_peak: float = 0.7  # one end only: the coarse shift must be corroborated
                                         # (this envelope peak, or an accepted fingerprint)
    tr_coarse_steps: int = 2             # kink searches either side of the envelope shift, in
    tr_coarse_steps_weak: int = 4        # tr_search_coarse_m steps (weak envelope: further)
    tr_resolved_sharpness: float = 0.01  # rival candidates: a resolved one (this) beats ones at
    tr_dominance_ratio: float = 3.0      # most 1/this as sharp (ends barely residual minima)
    tr_rival_m: float = 0.25             # a rival kink pair is one farther than this
    tr_pair_minima_first: bool = True    # pair kinks that are each a residual minimum first
    tr_min_margin: float = float("-inf")  # (rival - best) joint residual, % of best (off: not discriminating)      # residual rise 5 cm off the optimum
    tr_slope_ratio: tuple[float, float] = (0.2, 4.0)    # |c1 / c1_ref| admissible
    span_tol_m: float = 0.08             # |fitted span - reference span| (plus 0.3 % of span)
    fp_transient_tol_m: float = 0.3      # transient must agree with an accepted fingerprint
    env_lo_hz: float = 20.0              # coarse alignment: log-energy envelope of du in this band
    env_hi_hz: float = 100.0             # (temporal: the bridge and axle responses scale with speed)
    env_smooth_m: float = 1.0
    env_margin_m: float = 8.0            # reference envelope used over the span +- this
    env_min_peak: float = 0.4
    co_lo_hz: float = 6.0                # coarse bridge locator: log-energy envelope of du in this
    co_hi_hz: float = 40.0               # band (the bridge's own band; 20-100 Hz misses most of it)
    lag_refine: bool = True              # re-measure the wheelbase lag on the WHEEL INPUTS (below)
    lag_min_peak: float = 0.9            # u_1/u_2 correlation needed to trust the lag
    lag_max_m: float = 0.25              # lag search range
    lag_min_m: float = 0.002             # smaller lags are left alone
    cancel_margin_m: float = 5.0         # road cancellation measured |x - end| > this off the bridge


def _params(config: AlignConfig) -> AlignParams:
    extra = dict(getattr(config, "extra", {}) or {})
    known = {f.name for f in dataclasses.fields(AlignParams)}
    kw = {k: v for k, v in extra.items() if k in known}
    return dataclasses.replace(AlignParams(), **kw) if kw else AlignParams()


@dataclass
class _Signals:
    """Derived signals of one window on the subtraction grid."""

    x0_m: float
    step_m: float
    profile: np.ndarray     # (u1 + u2) / 2, fingerprint high-pass
    du_env: np.ndarray      # u1 - u2, zero-phase high-pass (coarse envelope)
    u1_env: np.ndarray      # u1, the same high-pass (road cancellation reference)
    du_entry: np.ndarray    # u1 - u2, causal high-pass (the road before the entry stays clean)
    du_exit: np.ndarray     # u1 - u2, anti-causal high-pass (clean after the exit)
    speed_x: np.ndarray     # speed when the front axle was at each grid point
    speed_mps: float
    tr_highpass_cpm: float

    @property
    def x(self) -> np.ndarray:
        return self.x0_m + self.step_m * np.arange(len(self.profile))


def _clean(window: DistanceWindow) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Finite copies of S1, S2 and stamps (s); short NaN runs filled linearly."""
    f = np.array(window.front_mps2, float)
    r = np.array(window.rear_mps2, float)
    bad = ~(np.isfinite(f) & np.isfinite(r))
    nbad = int(np.count_nonzero(bad))
    if nbad:
        good = np.flatnonzero(~bad)
        if good.size < 2:
            raise ValueError("window has no finite samples")
        idx = np.arange(f.size)
        f[bad] = np.interp(idx[bad], good, f[good])
        r[bad] = np.interp(idx[bad], good, r[good])
    ts = (np.asarray(window.stamp_ns, np.int64) - int(window.stamp_ns[0])).astype(float) * 1e-9
    return f, r, ts, nbad


def _signals(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
             p: AlignParams) -> _Signals:
    f, r, ts, _ = _clean(window)
    # stamps must increase strictly: a standing vehicle repeats a grid point's time at most
    dts = np.diff(ts)
    if not np.all(dts > 0):
        ts = ts.copy()
        for i in np.flatnonzero(dts <= 0):
            ts[i + 1] = ts[i] + 1e-6
    filters = ((p.fp_highpass_hz, "zero"), (p.tr_highpass_hz, "zero"),
               (p.tr_highpass_hz, "causal"), (p.tr_highpass_hz, "anticausal"))
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, ts, wheelbase_m, vehicle, filters)
    (u1, u2), (z1, z2), (c1, c2), (a1, a2) = out
    sp = np.asarray(window.speed_mps, float)
    sp = sp[np.isfinite(sp)]
    v = float(np.median(sp)) if sp.size else float(window.step_m * (len(window) - 1) / max(ts[-1], 1e-9))
    xs = x0 + window.step_m * np.arange(len(u1))
    spx = np.asarray(window.speed_mps, float)
    okv = np.isfinite(spx)
    speed_x = (np.interp(xs, window.x_m[okv], spx[okv]) if okv.sum() >= 2 else np.full(len(xs), v))
    return _Signals(x0, window.step_m, 0.5 * (u1 + u2), z1 - z2, z1, c1 - c2, a1 - a2, speed_x, v,
                    p.tr_highpass_hz / max(v, 0.1))


CACHE_REFERENCES = 64     # derived signals of this many references are kept (LRU)
_CACHE: "OrderedDict[tuple, tuple[object, _Signals, dict]]" = OrderedDict()
_CACHE_LOCK = threading.Lock()


def _reference_signals(reference, wheelbase_m: float, vehicle: VehicleParams,
                       p: AlignParams) -> tuple[_Signals, dict]:
    """Signals and own kink fits of a reference (cached per reference object).

    The rear axle is identified (:func:`identify_rear_axle`) and the wheelbase lag of the pass
    measured on its wheel inputs (:func:`wheel_input_lag_m`); a lag above ``lag_min_m`` is
    removed from the rear channel and the axle identified again on the corrected pass."""
    key = (id(reference), wheelbase_m, dataclasses.astuple(vehicle), dataclasses.astuple(p))
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None and hit[0] is reference:
            _CACHE.move_to_end(key)
            return hit[1], hit[2]
    bridge = (reference.entry_m, reference.exit_m)
    rwin = reference.window
    veh, cancel = identify_rear_axle(rwin, wheelbase_m, vehicle, p, bridge)
    lag, peak = (wheel_input_lag_m(rwin, wheelbase_m, veh, p, (bridge[0] - 5.0, bridge[1] + 5.0))
                 if p.lag_refine else (float("nan"), 0.0))
    lag_ok = bool(math.isfinite(lag) and peak >= p.lag_min_peak)
    if lag_ok and abs(lag) > p.lag_min_m:
        rwin = shift_rear(rwin, lag)
        veh, cancel = identify_rear_axle(rwin, wheelbase_m, vehicle, p, bridge)
    sig = _signals(rwin, wheelbase_m, veh, p)
    fits = {"vehicle": veh, "cancellation": cancel, "lag_m": lag if lag_ok else float("nan"),
            "lag_peak": peak}
    for side, x in (("entry", reference.entry_m), ("exit", reference.exit_m)):
        fits[side] = _kink(sig, side, x, 0.1, p)
    with _CACHE_LOCK:
        _CACHE[key] = (reference, sig, fits)
        while len(_CACHE) > CACHE_REFERENCES:
            _CACHE.popitem(last=False)
    return sig, fits


def shift_rear(window: DistanceWindow, lag_m: float) -> DistanceWindow:
    """The window with its rear channel moved by ``lag_m`` (S2'(x) = S2(x - lag), cubic), so that
    a rear measured as S2(x) = S1(x + lag) lines up with the front."""
    from scipy.interpolate import CubicSpline

    x = window.x_m
    r = np.asarray(window.rear_mps2, float)
    ok = np.isfinite(r)
    rs = CubicSpline(x[ok], r[ok])(np.clip(x - lag_m, x[ok][0], x[ok][-1]))
    rs[~ok] = np.nan
    return DistanceWindow(window.x0_m, window.step_m, window.front_mps2, rs, window.speed_mps,
                          window.stamp_ns)


def rescale_window(window: DistanceWindow, k: float) -> DistanceWindow:
    """The window resampled so that new metres w relate to its own u by u = x0 + (w - x0) k
    (anchored at the window start; speeds / k)."""
    step = window.step_m
    n = int(np.floor((window.x_end_m - window.x0_m) / k / step)) + 1
    u = window.x0_m + (step * np.arange(n)) * k
    xs = window.x_m
    return DistanceWindow(window.x0_m, step, np.interp(u, xs, window.front_mps2),
                          np.interp(u, xs, window.rear_mps2), np.interp(u, xs, window.speed_mps) / k,
                          np.round(np.interp(u, xs, window.stamp_ns.astype(float))).astype(np.int64))


def wheel_input_lag_m(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
                      p: AlignParams, exclude: tuple[float, float] | None = None) -> tuple[float, float]:
    """Residual wheelbase lag r (u_2(x) = u_1(x + r)) from the correlation of the two WHEEL
    INPUTS (Eqs. 8-9 inverted through Eqs. 1-4) in the axle-hop band (5-40 Hz), off
    ``exclude`` and the window edges. Unlike the front/rear correlation of the accelerations it
    is not biased by axles that differ (their transfer functions are inverted, not compared).
    An odometer reading (1 + e) x the true distance gives r = -e * wheelbase. Returns
    (r in metres, peak correlation); (nan, peak) when no clear peak."""
    f, r, ts, _ = _clean(window)
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, _strict(ts), wheelbase_m,
                                 vehicle, ((p.fp_highpass_hz, "zero"),))
    u1, u2 = out[0]
    x = x0 + window.step_m * np.arange(len(u1))
    m = (x > x[0] + p.fp_edge_m) & (x < x[-1] - p.fp_edge_m)
    if exclude is not None:
        m2 = m & ((x < exclude[0]) | (x > exclude[1]))
        m = m2 if np.count_nonzero(m2) * window.step_m >= 15.0 else m
    if np.count_nonzero(m) * window.step_m < 15.0:
        return float("nan"), 0.0
    sp = np.asarray(window.speed_mps, float)
    v = float(np.nanmedian(sp)) if np.isfinite(sp).any() else 10.0
    hi = min(40.0 / max(v, 0.5), 0.4 / window.step_m)
    b1 = bandpass(u1, window.step_m, 5.0 / max(v, 0.5), hi)
    b2 = bandpass(u2, window.step_m, 5.0 / max(v, 0.5), hi)
    w = m.astype(float)
    k = int(round(p.lag_max_m / window.step_m))
    n = len(b1)
    lags = np.arange(-k, k + 1)
    c = np.zeros(len(lags))
    for i, lg in enumerate(lags):
        a = b1[max(0, lg):n + min(0, lg)]
        b = b2[max(0, -lg):n - max(0, lg)]
        ww = w[max(0, -lg):n - max(0, lg)]
        den = np.sqrt(np.sum(a * a * ww) * np.sum(b * b * ww))
        c[i] = np.sum(a * b * ww) / den if den > 0 else 0.0
    j = int(np.argmax(c))
    if j in (0, len(c) - 1):
        return float("nan"), float(c[j])
    y0, y1, y2 = c[j - 1], c[j], c[j + 1]
    den = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return float((lags[j] + frac) * window.step_m), float(y1)


def _applied_residual_m(config: AlignConfig, reference, step_m: float) -> float:
    """The rear re-shift the detector applied before the call (contract: ``config.extra``).

    ``wheelbase_residual_applied_m`` when given; otherwise inferred from the detector's rule
    (shift applied when its scale is (1 - r / L) / (1 + e_ref) and |r| >= step / 2)."""
    extra = dict(getattr(config, "extra", {}) or {})
    if "wheelbase_residual_applied_m" in extra:
        v = float(extra["wheelbase_residual_applied_m"])
        return v if math.isfinite(v) else 0.0
    resid = float(extra.get("wheelbase_residual_m", float("nan")))
    scale = float(extra.get("odometer_scale", 1.0))
    if not math.isfinite(resid):
        return 0.0
    meta = getattr(reference, "meta", None) or {}
    e_ref = meta.get("odometer_scale_error_est", 0.0)
    e_ref = float(e_ref) if isinstance(e_ref, (int, float)) and math.isfinite(e_ref) else 0.0
    clear = abs(scale * (1.0 + e_ref) - (1.0 - resid / float(config.wheelbase_m))) < 1e-9
    return resid if clear and abs(resid) >= step_m / 2 else 0.0


def _refine_lag(window: DistanceWindow, reference, ref_fits: dict, config: AlignConfig,
                vehicle: VehicleParams, p: AlignParams, details: dict):
    """Re-measure the wheelbase lag of the live window on its wheel inputs and correct the rear
    shift and the odometer scale the detector derived from the (axle-biased) acceleration lag.

    Live odometer = (1 + E_live) x true distance gives a total lag r_live = -E_live L; the
    detector re-shifted the rear by its r and resampled by its scale s; the lag left in the
    window, r_w, gives r_live = r_applied + s r_w. With E_ref from the reference's own wheel-
    input lag the right scale is (1 + E_live) / (1 + E_ref); the window is resampled by the
    remaining factor k. Returns (window, k): window metres w map back by x0 + (w - x0) k."""
    L = float(config.wheelbase_m)
    pe = reference.entry_m + float(config.prior_shift_m)
    search = float(config.search_m)
    lag, peak = wheel_input_lag_m(window, L, vehicle, p,
                                  (pe - search - 2.0, pe + reference.span_m + search + 2.0))
    details.update(lag_live_m=lag, lag_live_peak=peak, lag_ref_m=ref_fits["lag_m"])
    if not (math.isfinite(lag) and peak >= p.lag_min_peak):
        return window, 1.0
    extra = dict(getattr(config, "extra", {}) or {})
    scale = float(extra.get("odometer_scale", 1.0))
    scale = scale if math.isfinite(scale) and scale > 0 else 1.0
    applied = _applied_residual_m(config, reference, window.step_m)
    e_live = -(applied + scale * lag) / L
    if math.isfinite(ref_fits["lag_m"]):
        e_ref = -ref_fits["lag_m"] / L
    else:
        meta = getattr(reference, "meta", None) or {}
        e_ref = meta.get("odometer_scale_error_est", 0.0)
        e_ref = float(e_ref) if isinstance(e_ref, (int, float)) and math.isfinite(e_ref) else 0.0
    k = (1.0 + e_live) / (1.0 + e_ref) / scale
    details.update(odometer_scale_live_est=1.0 + e_live, scale_correction=k)
    if abs(lag) > p.lag_min_m:
        window = shift_rear(window, lag)
    if abs(k - 1.0) > 2e-4:
        window = rescale_window(window, k)
    else:
        k = 1.0
    return window, k


def road_residual(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
                  p: AlignParams, bridge: tuple[float, float], margin_m: float = 5.0) -> float:
    """Power of du relative to u_1 off the bridge, in the axle-hop band (5-40 Hz): how well the
    road cancels with these vehicle parameters (1e-3 = 30 dB)."""
    f, r, ts, _ = _clean(window)
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, _strict(ts), wheelbase_m,
                                 vehicle, ((p.tr_highpass_hz, "zero"),))
    u1, u2 = out[0]
    x = x0 + window.step_m * np.arange(len(u1))
    m = ((x < bridge[0] - margin_m) | (x > bridge[1] + margin_m)) & (x > x[0] + p.fp_edge_m) \
        & (x < x[-1] - p.fp_edge_m)
    if np.count_nonzero(m) < 500:
        return float("nan")
    sp = np.asarray(window.speed_mps, float)
    v = float(np.nanmedian(sp)) if np.isfinite(sp).any() else 10.0
    hi = min(40.0 / v, 0.4 / window.step_m)
    b1 = bandpass(u1, window.step_m, 5.0 / v, hi)
    bd = bandpass(u1 - u2, window.step_m, 5.0 / v, hi)
    return float(np.mean(bd[m] ** 2) / max(np.mean(b1[m] ** 2), 1e-300))


def identify_rear_axle(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
                       p: AlignParams, bridge: tuple[float, float]) -> tuple[VehicleParams, float]:
    """Real axles differ: when the road does not cancel off the bridge with the nominal
    parameters (residual above ``p.eq_max_residual``), fit the rear unsprung mass and tyre
    stiffness (log-scale factors, Nelder-Mead) that minimise the road residual of du off the
    bridge. Returns (parameters, residual)."""
    res0 = road_residual(window, wheelbase_m, vehicle, p, bridge)
    if not (res0 > p.eq_max_residual):
        return vehicle, res0
    from scipy.optimize import minimize

    def make(z):
        fm, fk = np.exp(np.clip(z, -1.0, 1.0))
        return dataclasses.replace(vehicle, axle_mass_rear_kg=vehicle.axle_mass_rear_kg * fm,
                                   tyre_stiffness_rear_npm=vehicle.tyre_stiffness_rear_npm * fk)

    def cost(z):
        r = road_residual(window, wheelbase_m, make(z), p, bridge)
        return np.log(r) if np.isfinite(r) and r > 0 else 50.0

    best = minimize(cost, np.zeros(2), method="Nelder-Mead",
                    options={"maxfev": p.eq_max_evals, "xatol": 0.01, "fatol": 0.01,
                             "initial_simplex": np.array([[0, 0], [0.3, 0], [0, 0.3]])})
    veh = make(best.x)
    res = float(np.exp(best.fun))
    return (veh, res) if res < res0 else (vehicle, res0)


def _strict(ts: np.ndarray) -> np.ndarray:
    dts = np.diff(ts)
    if np.all(dts > 0):
        return ts
    ts = ts.copy()
    for i in np.flatnonzero(dts <= 0):
        ts[i + 1] = ts[i] + 1e-6
    return ts


def _kink(sig: _Signals, side: str, guess_m: float, search_m: float, p: AlignParams,
          profile: bool = False):
    kind = "causal" if side == "entry" else "anticausal"
    du = sig.du_entry if side == "entry" else sig.du_exit
    # the high-pass acted in time: in distance its cutoff is f_c / (local speed)
    vloc = float(np.interp(guess_m, sig.x, sig.speed_x))
    hp_cpm = p.tr_highpass_hz / max(vloc, 0.1)
    prof = kink_profile(du, sig.x0_m, sig.step_m, guess_m, side, highpass_cpm=hp_cpm,
                        highpass_kind=kind, search_m=search_m, before_m=p.tr_before_m,
                        after_m=p.tr_after_m, order=p.tr_order, degree=p.tr_degree)
    if profile or prof is None:
        return prof
    return fit_from_profile(prof, prof.best())


def _edge_weight(n: int, edge: int) -> np.ndarray:
    w = np.ones(n)
    e = min(edge, n // 3)
    if e > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(e) / e)
        w[:e] = ramp
        w[n - e:] = ramp[::-1]
    return w


def _span_mask(x: np.ndarray, a: float, b: float, margin: float) -> np.ndarray:
    return ~((x > a - margin) & (x < b + margin))


def _fingerprint(test: _Signals, ref: _Signals, reference, prior: float, search: float,
                 p: AlignParams):
    """Two passes: mask the reference span, then also the test span at the first shift."""
    rx, tx = ref.x, test.x
    edge = int(round(p.fp_edge_m / test.step_m))
    mg = p.fp_span_margin_m
    rmask = _edge_weight(len(rx), edge) * _span_mask(rx, reference.entry_m, reference.exit_m, mg)
    tmask = _edge_weight(len(tx), edge)
    res = None
    for _ in range(2):
        res = fingerprint_shift(test.profile, test.x0_m, ref.profile, ref.x0_m, test.step_m,
                                test_mask=tmask, ref_mask=rmask, lo_cpm=p.fp_lo_cpm,
                                hi_cpm=p.fp_hi_cpm, search=(prior - search, prior + search),
                                min_overlap_m=30.0)
        if not math.isfinite(res.shift_m):
            return res
        tmask = _edge_weight(len(tx), edge) * _span_mask(
            tx, reference.entry_m + res.shift_m, reference.exit_m + res.shift_m, mg)
    return res


def _road_rms(sig: _Signals, reference, shift: float, p: AlignParams) -> float:
    """RMS of the band-passed road profile away from the bridge and the window edges."""
    x = sig.x
    edge = p.fp_edge_m
    m = (_span_mask(x, reference.entry_m + shift, reference.exit_m + shift, p.fp_span_margin_m + 10.0)
         & (x > x[0] + edge) & (x < x[-1] - edge))
    if np.count_nonzero(m) < 100:
        return 0.0
    b = bandpass(sig.profile, sig.step_m, p.fp_lo_cpm, p.fp_hi_cpm)
    return float(np.sqrt(np.mean(b[m] ** 2)))


def _log_envelope(du: np.ndarray, step_m: float, speed_mps: float, p: AlignParams,
                  band_hz: tuple[float, float] | None = None) -> np.ndarray:
    """Smoothed log-energy of band-passed du (``band_hz``, default ``p.env_lo_hz``-``env_hi_hz``):
    high on the bridge, the noise floor elsewhere."""
    v = max(speed_mps, 0.5)
    lo, hi = band_hz if band_hz is not None else (p.env_lo_hz, p.env_hi_hz)
    b = bandpass(du, step_m, lo / v, min(hi / v, 0.4 / step_m))
    k = max(1, int(round(p.env_smooth_m / step_m)))
    e = np.convolve(b * b, np.ones(k) / k, mode="same")
    floor = max(float(np.median(e)) * 1e-3, 1e-30)
    le = np.log(e + floor)
    return le - np.median(le)


def _coarse_envelope(test: _Signals, ref: _Signals, reference, prior: float, search: float,
                     p: AlignParams):
    """Coarse shift from the bridge signal alone: correlate du log-energy envelopes."""
    rx = ref.x
    rmask = (~_span_mask(rx, reference.entry_m, reference.exit_m, p.env_margin_m)).astype(float)
    edge = int(round(p.fp_edge_m / test.step_m))
    tmask = _edge_weight(len(test.x), edge)
    band = (p.co_lo_hz, p.co_hi_hz)
    te = _log_envelope(test.du_env, test.step_m, test.speed_mps, p, band)
    re_ = _log_envelope(ref.du_env, ref.step_m, ref.speed_mps, p, band)
    return fingerprint_shift(te, test.x0_m, re_, ref.x0_m, test.step_m,
                             test_mask=tmask, ref_mask=rmask, lo_cpm=0.004, hi_cpm=2.0,
                             search=(prior - search, prior + search),
                             min_overlap_m=reference.span_m, exclusion_m=10.0)


def _expected_sign(side: str, ref_fit: OnsetFit | None, p: AlignParams) -> tuple[float, float]:
    """(sign, |c1| of the reference or 0): entry kinks rise (+), exit kinks fall (-) in du."""
    sign = 1.0 if side == "entry" else -1.0
    if ref_fit is not None and ref_fit.slope_jump * sign > 0 and ref_fit.sharpness >= p.tr_min_sharpness:
        return sign, abs(ref_fit.slope_jump)
    return sign, 0.0


def _activity_ratio(sig: _Signals, end_m: float, side: str, p: AlignParams) -> float:
    """RMS of du on the bridge side of an end over that on the road side (each detrended).

    Off the bridge du is only sensor noise; on it, the bridge's deflection difference. A true
    end has an active bridge side and a quiet road side; a guess inside or beyond a bridge does
    not. The causal (entry) / anti-causal (exit) du keeps the road side free of bridge signal."""
    x = sig.x
    du = sig.du_entry if side == "entry" else sig.du_exit
    w0, w1 = p.act_gap_m, p.act_len_m
    after = (x > end_m + w0) & (x < end_m + w1)
    before = (x < end_m - w0) & (x > end_m - w1)
    inner, outer = (after, before) if side == "entry" else (before, after)
    if np.count_nonzero(inner) < 10 or np.count_nonzero(outer) < 10:
        return 0.0

    def rms(m):
        xs, ys = x[m] - end_m, du[m]
        c = np.polyfit(xs, ys, 1)
        return float(np.sqrt(np.mean((ys - np.polyval(c, xs)) ** 2)))

    return rms(inner) / max(rms(outer), 1e-300)


def span_energy_ratio(sig: _Signals, entry_m: float, exit_m: float, margin_m: float = 3.0,
                      band_hz: tuple[float, float] = (6.0, 30.0)) -> float:
    """RMS of du (zero-phase high-pass) on the span over that on the road around it: about 1
    where no bridge is, well above 1 on a bridge (the road cancels in du, the bridge does not)."""
    x = sig.x
    on = (x > entry_m + 1.0) & (x < exit_m - 1.0)
    off = ((x < entry_m - margin_m) | (x > exit_m + margin_m)) & (x > x[0] + 10.0) & (x < x[-1] - 10.0)
    if np.count_nonzero(on) < 50 or np.count_nonzero(off) < 50:
        return float("nan")
    v = max(sig.speed_mps, 0.5)
    d = bandpass(sig.du_env, sig.step_m, band_hz[0] / v, min(band_hz[1] / v, 0.4 / sig.step_m))
    return float(np.sqrt(np.mean(d[on] ** 2) / max(np.mean(d[off] ** 2), 1e-300)))


def _road_side_uniformity(sig: _Signals, end_m: float, side: str, p: AlignParams) -> float:
    """du energy just off the bridge (0.05-1.5 m from the end) over that further out
    (2.5-4 m): about 1 at a true end (both road); above 1 when the "end" lies inside the
    bridge, whose first metre then sits on the road side."""
    x = sig.x
    du = sig.du_entry if side == "entry" else sig.du_exit
    sg = -1.0 if side == "entry" else 1.0       # direction from the end towards the road
    d = (x - end_m) * sg
    near = (d > 0.05) & (d < 1.5)
    far = (d > 2.5) & (d < 4.0)
    if np.count_nonzero(near) < 10 or np.count_nonzero(far) < 10:
        return float("nan")

    def rms(m):
        xs, ys = x[m] - end_m, du[m]
        c = np.polyfit(xs, ys, 1)
        return float(np.sqrt(np.mean((ys - np.polyval(c, xs)) ** 2)))

    return rms(near) / max(rms(far), 1e-300)


def _single_end(profs: dict, adm: dict, span: float, p: AlignParams, details: dict):
    """Best-resolved single kink; the other end from the reference span."""
    best = None
    for side, prof in profs.items():
        j = prof.best(adm[side])
        f = fit_from_profile(prof, j)
        if j in (0, len(prof.rss) - 1):
            continue
        if best is None or f.sharpness > best[1].sharpness:
            best = (side, f)
    if best is None:
        return None, "best kink at the edge of the search range"
    side, f = best
    details.update({f"tr_{side}_m": f.position_m, f"tr_{side}_slope": f.slope_jump,
                    f"tr_{side}_sharpness": f.sharpness, "tr_single_end": side})
    if not (f.sharpness >= p.tr_single_min_sharpness):
        return None, f"{side}: single kink not resolved (sharpness {f.sharpness:.3f})"
    other = "exit" if side == "entry" else "entry"
    dx = span if side == "entry" else -span
    g = OnsetFit(f.position_m + dx, float("nan"), float("nan"), f.sharpness, f.sigma_m, f.rms)
    return {side: f, other: g}, ""


def _joint_kinks(test: _Signals, reference, ref_fits: dict, guess: float, search: float,
                 span: float, p: AlignParams, details: dict):
    """Entry and exit kinks chosen together: each side's residual profile (chi-square scaled)
    is summed over pairs whose spacing matches the reference span, among candidates whose
    slope jump has the physical sign (and the reference's size within ``tr_slope_ratio``)."""
    profs, adm, why = {}, {}, {}
    for side, xr in (("entry", reference.entry_m), ("exit", reference.exit_m)):
        prof = _kink(test, side, xr + guess, search, p, profile=True)
        if prof is None:
            why[side] = "kink-fit interval leaves the window"
            continue
        sign, mag = _expected_sign(side, ref_fits.get(side), p)
        ok = prof.slope * sign > 0
        if mag > 0:
            ratio = np.abs(prof.slope) / mag
            ok &= (ratio >= p.tr_slope_ratio[0]) & (ratio <= p.tr_slope_ratio[1])
        if not ok.any():
            why[side] = f"no kink of the bridge's sign and size near x={xr + guess:.2f} m"
            continue
        profs[side], adm[side] = prof, ok
    if len(profs) < 2:
        # one end only (an exit kink can vanish when the free vibration cancels it):
        # the other end follows from the reference span
        if not profs:
            return None, "; ".join(f"{k}: {v}" for k, v in why.items())
        return _single_end(profs, adm, span, p, details)
    pe, px = profs["entry"], profs["exit"]
    ce = pe.rss / (np.min(pe.rss) / pe.dof)
    cx = px.rss / (np.min(px.rss) / px.dof)
    ce = np.where(adm["entry"], ce, np.inf)
    cx = np.where(adm["exit"], cx, np.inf)
    tol = p.span_tol_m + 0.003 * span

    def pairing(ce, cx):
        joint = np.full(len(ce), np.inf)
        pair = np.full(len(ce), -1)
        for i in np.flatnonzero(np.isfinite(ce)):
            lo = np.searchsorted(px.x_m, pe.x_m[i] + span - tol - 1e-9)
            hi = np.searchsorted(px.x_m, pe.x_m[i] + span + tol + 1e-9)
            if hi <= lo or not np.any(np.isfinite(cx[lo:hi])):
                continue
            j = lo + int(np.argmin(cx[lo:hi]))
            joint[i], pair[i] = ce[i] + cx[j], j
        return joint, pair

    # pairs of kinks that are each a minimum of their own residual first (a kink forced by the
    # pairing is not the bridge's; the best joint residual may pair one with a vibration dip)
    me = pe.sharpness_all() >= p.tr_pair_min_sharpness
    mx = px.sharpness_all() >= p.tr_pair_min_sharpness
    joint, pair = pairing(np.where(me, ce, np.inf), np.where(mx, cx, np.inf)) if p.tr_pair_minima_first \
        else (np.full(len(ce), np.inf), None)
    if not np.any(np.isfinite(joint)):
        joint, pair = pairing(ce, cx)
    if not np.any(np.isfinite(joint)):
        details["tr_pair"] = "none spaced like the reference span"
        return _single_end(profs, adm, span, p, details)
    i = int(np.argmin(joint))
    j = int(pair[i])
    far = np.abs(pe.x_m - pe.x_m[i]) > p.tr_rival_m
    rival = float(np.min(joint[far])) if np.any(far) else np.inf
    # chi-square units overstate independence (du is coloured): scale by the samples per metre
    margin = (rival - joint[i]) / max(pe.dof, 1) * 100.0
    fe, fx = fit_from_profile(pe, i), fit_from_profile(px, j)
    for side, f in (("entry", fe), ("exit", fx)):
        details.update({f"tr_{side}_m": f.position_m, f"tr_{side}_slope": f.slope_jump,
                        f"tr_{side}_sharpness": f.sharpness, f"tr_{side}_sigma_m": f.sigma_m})
    details["tr_span_m"] = fx.position_m - fe.position_m
    details["tr_margin"] = margin
    at_edge = i in (0, len(joint) - 1) or j in (0, len(cx) - 1)
    if at_edge:
        return None, "best kink pair at the edge of the search range"
    # refine each end on a short interval around the pair (a wide search interval reaches far
    # into the bridge, where the one-sided polynomial fits less well)
    fe0, fx0 = fe, fx
    for side in ("entry", "exit"):
        f0 = fe if side == "entry" else fx
        pr = _kink(test, side, f0.position_m, p.tr_refine_m, p, profile=True)
        if pr is None:
            continue
        sign = 1.0 if side == "entry" else -1.0
        okr = pr.slope * sign > 0
        if not okr.any():
            continue
        k = pr.best(okr)
        if 0 < k < len(pr.rss) - 1:
            f1 = fit_from_profile(pr, k)
            f1 = dataclasses.replace(f1, sharpness=max(f1.sharpness, f0.sharpness) if f1.sharpness >= 0 else f1.sharpness)
            if side == "entry":
                fe = f1
            else:
                fx = f1
    details.update({"tr_entry_m": fe.position_m, "tr_exit_m": fx.position_m,
                    "tr_span_m": fx.position_m - fe.position_m})
    if abs((fx.position_m - fe.position_m) - span) > tol:
        fe, fx = fe0, fx0            # the refinement broke the span: keep the pair as found
        details.update({"tr_entry_m": fe.position_m, "tr_exit_m": fx.position_m,
                        "tr_span_m": fx.position_m - fe.position_m, "tr_refine": "span broken, not used"})
    worst = min(fe.sharpness, fx.sharpness)
    if not (worst >= p.tr_pair_min_sharpness):
        # a kink forced by the pairing, not a minimum of its own residual: not the bridge's
        return None, f"kink pair not resolved (sharpness {fe.sharpness:.3f} / {fx.sharpness:.3f})"
    if not (margin >= p.tr_min_margin):
        return None, f"kink pair not unique (margin {margin:.2f} < {p.tr_min_margin})"
    return {"entry": fe, "exit": fx}, ""


def _check_ends(test: _Signals, fits: dict, road_rms: float, p: AlignParams, d: dict):
    """Activity and road-side checks of fitted ends: (fits or None, reason)."""
    acts = {side: _activity_ratio(test, f.position_m, side, p) for side, f in fits.items()}
    d.update(act_entry=acts["entry"], act_exit=acts["exit"])
    weak = [f"{k} {v:.1f}" for k, v in acts.items() if not (v >= p.act_min_ratio)]
    unif = {side: _road_side_uniformity(test, f.position_m, side, p) for side, f in fits.items()}
    d.update(unif_entry=unif["entry"], unif_exit=unif["exit"])
    # (on a rough road only: on a smooth one the road side is nearly noise-free and the
    #  filtered kink's own tail dominates it)
    busy = ([f"{k} {v:.1f}" for k, v in unif.items() if v > p.road_side_max_ratio]
            if road_rms >= p.fp_min_road_rms_m else [])
    if weak:
        return None, "no bridge activity on the bridge side of the fitted end(s) (" + ", ".join(weak) + ")"
    if busy:
        return None, "the road side of the fitted end(s) is not quiet (" + ", ".join(busy) + ")"
    return fits, ""


def _min_sharpness(fits: dict) -> float:
    return min(f.sharpness for f in fits.values())


def _pick_candidate(cands: list, reference, fp_shift: float | None, env, p: AlignParams):
    """Choose among the kink candidates accepted around the different guesses.

    A pair (both kinks, spaced by the span) outranks a single end (the other end assumed). A
    single end has no span to confirm it (any kink of du within the search range, e.g. the
    inversion error at a patch edge, would do): it is kept only when its shift is corroborated
    by an accepted fingerprint or a strong bridge envelope (``tr_single_min_env_peak``). Two
    candidates of the best rank at shifts more than ``tr_rival_m`` apart contradict each other:
    ``ok=False`` unless exactly one of them agrees with an accepted fingerprint (two independent
    measurements). Returns (fits or None, reason, summary)."""
    if not cands:
        return None, "", ""

    def shift(f):
        return 0.5 * ((f["entry"].position_m - reference.entry_m) + (f["exit"].position_m - reference.exit_m))

    summary = ", ".join(f"{src}:{'single' if single else 'pair'}@{shift(f):+.2f}"
                        f"(sharpness {_min_sharpness(f):.3f})" for src, f, single, _ in cands)
    pairs = [c for c in cands if not c[2]]
    if pairs:
        pool = pairs
    else:
        def corroborated(f):
            s_ = shift(f)
            if fp_shift is not None and abs(s_ - fp_shift) <= p.fp_transient_tol_m:
                return True
            return bool(env.peak >= p.tr_single_min_env_peak and math.isfinite(env.shift_m)
                        and abs(s_ - env.shift_m) <= p.tr_search_coarse_m)
        pool = [c for c in cands if corroborated(c[1])]
        if not pool:
            return None, (f"single kink not corroborated ({summary}; envelope peak {env.peak:.2f} "
                          f"< {p.tr_single_min_env_peak}, no fingerprint within {p.fp_transient_tol_m} m)"), summary
    first = pool[0][1]
    rivals = [c for c in pool if abs(shift(c[1]) - shift(first)) > p.tr_rival_m]
    if not rivals:
        # one cluster: the guesses agree on the bridge; the best-resolved fit gives the ends
        return max(pool, key=lambda c: _min_sharpness(c[1]))[1], "", summary
    if fp_shift is not None:
        agree = [c for c in pool if abs(shift(c[1]) - fp_shift) <= p.fp_transient_tol_m]
        if agree and all(abs(shift(c[1]) - shift(agree[0][1])) <= p.tr_rival_m for c in agree):
            return agree[0][1], "", summary
    # rivals: one cluster of resolved kinks (each end a clear minimum of its own residual)
    # against only barely resolved ones (an end forced by the pairing, hardly a minimum) decides
    clusters: list[list] = []
    for c in pool:
        for cl in clusters:
            if abs(shift(c[1]) - shift(cl[0][1])) <= p.tr_rival_m:
                cl.append(c)
                break
        else:
            clusters.append([c])
    sharp = [max(_min_sharpness(c[1]) for c in cl) for cl in clusters]
    b = int(np.argmax(sharp))
    if sharp[b] >= p.tr_resolved_sharpness and all(
            v * p.tr_dominance_ratio <= sharp[b] for k, v in enumerate(sharp) if k != b):
        return max(clusters[b], key=lambda c: _min_sharpness(c[1]))[1], "", summary
    kind = "kink pairs" if pairs else "single kinks"
    return None, f"{kind} at contradicting shifts ({summary})", summary


def prepare_reference(reference, config: AlignConfig = AlignConfig()) -> None:
    """Compute and cache a reference's derived signals (wheel inputs, identified rear axle,
    wheel-input lag, own kink fits) now instead of at its first alignment: a live detector
    calls this at start-up so that no bridge's first event waits for it."""
    vehicle = config.vehicle if isinstance(config.vehicle, VehicleParams) else VehicleParams()
    _reference_signals(reference, float(config.wheelbase_m), vehicle, _params(config))


def align_window(reference, window: DistanceWindow, config: AlignConfig = AlignConfig()) -> Alignment:
    """Find the bridge ends of ``reference`` in the live ``window`` (see module docstring)."""
    method = getattr(config, "method", "auto") or "auto"
    if method not in METHODS:
        return Alignment(False, method=method, reason=f"unknown alignment method {method!r} "
                                                      f"(known: {', '.join(METHODS)})")
    if method == "paper":
        return paper_xcorr_align(reference, window, config)
    p = _params(config)
    vehicle = config.vehicle if isinstance(config.vehicle, VehicleParams) else VehicleParams()
    L = float(config.wheelbase_m)
    if abs(window.step_m - reference.window.step_m) > 1e-12:
        return Alignment(False, method=method, reason=f"grid step {window.step_m} m differs from the "
                                                      f"reference's {reference.window.step_m} m")
    nbad = int(np.count_nonzero(~window.valid))
    if nbad > 0.02 * len(window):
        return Alignment(False, method=method, reason=f"{nbad} of {len(window)} samples missing")
    details: dict = {"prior_shift_m": float(config.prior_shift_m), "missing_samples": nbad}
    try:
        ref, ref_fits = _reference_signals(reference, L, vehicle, p)
        vehicle = ref_fits["vehicle"]        # the same vehicle drove both passes
        details["road_residual_ref"] = ref_fits["cancellation"]
        awin, k = (_refine_lag(window, reference, ref_fits, config, vehicle, p, details)
                   if p.lag_refine else (window, 1.0))
        test = _signals(awin, L, vehicle, p)
    except ValueError as exc:
        return Alignment(False, method=method, reason=str(exc), details=details)
    details["speed_mps"] = test.speed_mps
    if vehicle is not config.vehicle:
        details.update(rear_axle_mass_kg=vehicle.axle_mass_rear_kg,
                       rear_tyre_stiffness_npm=vehicle.tyre_stiffness_rear_npm)
    prior = float(config.prior_shift_m)
    if k != 1.0:                      # the prior in the resampled window's metres
        prior = window.x0_m + (reference.entry_m + prior - window.x0_m) / k - reference.entry_m
    al = _align_signals(reference, test, ref, ref_fits, prior, float(config.search_m), method, p, details)
    _road_cancellation(awin, test, reference, al, prior, p, details)
    if k != 1.0 and al.ok:
        def back(w):
            return window.x0_m + (w - window.x0_m) * k
        e, x = back(al.entry_m), back(al.exit_m)
        al = dataclasses.replace(al, entry_m=float(e), exit_m=float(x), shift_m=float(e - reference.entry_m))
    return al


def _road_cancellation(awin: DistanceWindow, test: _Signals, reference, al: Alignment, prior: float,
                       p: AlignParams, details: dict) -> None:
    """``road_cancellation_db``: -10 log10 of the du / u_1 power (the wheel inputs with the
    identified rear axle, i.e. the equalisation the alignment uses) and
    ``road_cancellation_plain_db``: 10 log10 P(S1) / P(S1 - S2) of the plain subtraction, both
    in the axle-hop band 5-40 Hz over the window off the bridge (|x - end| > ``cancel_margin_m``
    around the aligned ends, else the best guess) and away from the window edges (dB)."""
    if al.ok:
        e, src = al.entry_m, "aligned"
    elif details.get("fp_ok"):
        e, src = reference.entry_m + details["fp_shift_m"], "fingerprint"
    elif details.get("env_ok"):
        e, src = reference.entry_m + details["env_shift_m"], "envelope"
    else:
        e, src = reference.entry_m + prior, "prior"
    x_ = e + reference.span_m
    mg = p.cancel_margin_m
    v = max(test.speed_mps, 0.5)
    lo, hi = 5.0 / v, min(40.0 / v, 0.4 / test.step_m)
    x = test.x
    m = ((x < e - mg) | (x > x_ + mg)) & (x > x[0] + p.fp_edge_m) & (x < x[-1] - p.fp_edge_m)
    details["road_cancellation_ends"] = src
    if np.count_nonzero(m) * test.step_m < 10.0:
        details.update(road_cancellation_db=float("nan"), road_cancellation_plain_db=float("nan"))
        return
    b1 = bandpass(test.u1_env, test.step_m, lo, hi)
    bd = bandpass(test.du_env, test.step_m, lo, hi)
    res = float(np.mean(bd[m] ** 2) / max(np.mean(b1[m] ** 2), 1e-300))
    f, r, _, _ = _clean(awin)
    xw = awin.x_m
    mw = np.interp(xw, x, m.astype(float), left=0.0, right=0.0) > 0.5
    s1 = bandpass(f, awin.step_m, lo, hi)
    sd = bandpass(f - r, awin.step_m, lo, hi)
    plain = float(np.mean(s1[mw] ** 2) / max(np.mean(sd[mw] ** 2), 1e-300))
    details.update(road_cancellation_db=float(-10.0 * np.log10(max(res, 1e-30))),
                   road_cancellation_plain_db=float(10.0 * np.log10(max(plain, 1e-30))))


def _align_signals(reference, test: _Signals, ref: _Signals, ref_fits: dict, prior: float,
                   search: float, method: str, p: AlignParams, details: dict) -> Alignment:
    """The hybrid on the derived signals (steps 2-5 of the module docstring)."""
    span = float(reference.span_m)
    fp = _fingerprint(test, ref, reference, prior, search, p) if method in ("auto", "fingerprint") else None
    road_rms = min(_road_rms(test, reference, prior, p), _road_rms(ref, reference, 0.0, p))
    details["road_rms_m"] = road_rms
    fp_ok = bool(fp is not None and math.isfinite(fp.shift_m) and fp.peak >= p.fp_min_peak
                 and fp.clarity >= p.fp_min_clarity and road_rms >= p.fp_min_road_rms_m)
    if fp is not None:
        details.update(fp_shift_m=fp.shift_m, fp_peak=fp.peak, fp_rival=fp.rival, fp_ok=fp_ok)
    co = _coarse_envelope(test, ref, reference, prior, search, p)
    co_ok = bool(math.isfinite(co.shift_m) and co.peak >= p.env_min_peak)
    details.update(env_shift_m=co.shift_m, env_peak=co.peak, env_rival=co.rival, env_ok=co_ok)
    fp_strong = bool(fp_ok and fp.peak >= p.fp_strong_peak and fp.clarity >= p.fp_strong_clarity)
    details["fp_strong"] = fp_strong
    if (fp_ok and not fp_strong and co.peak >= p.env_veto_peak
            and abs(fp.shift_m - co.shift_m) > p.fp_env_tol_m):
        fp_ok = False
        details["fp_ok"] = False
        details["fp_rejected"] = f"fingerprint shift {fp.shift_m:.2f} m disagrees with the bridge signal's {co.shift_m:.2f} m"
    if method == "fingerprint":
        if not fp_ok:
            return Alignment(False, method="fingerprint", details=details,
                             reason=_fp_reason(fp, p, road_rms))
        return _result(reference, fp.shift_m, reference.entry_m + fp.shift_m,
                       reference.exit_m + fp.shift_m, _fp_score(fp, p), "fingerprint", details)

    guesses = []
    if fp_ok:
        guesses.append(("fingerprint", fp.shift_m, p.tr_search_fp_m))
    if co_ok and not fp_strong and not (fp_ok and abs(co.shift_m - fp.shift_m) <= 0.5 * p.tr_search_coarse_m):
        guesses.append(("envelope", co.shift_m, p.tr_search_coarse_m))
        # the envelope can be off by a metre or two (speed-dependent bridge response): when the
        # kinks are not found around it, look on either side (every check still applies)
        nk = p.tr_coarse_steps if co.peak >= p.env_veto_peak else p.tr_coarse_steps_weak
        for k in [j for m in range(1, nk + 1) for j in (-m, m)]:
            guesses.append((f"envelope{k * p.tr_search_coarse_m:+.1f}",
                            co.shift_m + k * p.tr_search_coarse_m, p.tr_search_coarse_m))

    if not guesses:
        why = "no convincing alignment: " + _fp_reason(fp, p, road_rms) + "; bridge signal " + (
            f"envelope peak {co.peak:.2f} < {p.env_min_peak}")
        return Alignment(False, method=method, details=details, reason=why)

    # every guess is tried (a kink found around a far-off envelope guess must not pre-empt the
    # true pair around another one); the accepted candidates are then compared
    cands: list[tuple[str, dict, bool, dict]] = []
    reasons: list[str] = []
    failed: dict = {}                # figures of the guesses without a candidate (diagnostics)
    for source, guess, srch in guesses:
        d: dict = {}
        fits, reason = _joint_kinks(test, reference, ref_fits, guess, srch, span, p, d)
        if fits is not None:
            fits, reason = _check_ends(test, fits, road_rms, p, d)
        if fits is None:
            reasons.append(f"around the {source} shift: {reason}")
            failed.update(d)
            continue
        single = not all(math.isfinite(f.slope_jump) for f in fits.values())
        cands.append((source, fits, single, d))
    fits, pick_reason, summary = _pick_candidate(cands, reference, fp.shift_m if fp_ok else None, co, p)
    if summary:
        details["tr_candidates"] = summary
    tr_ok = fits is not None
    if tr_ok:
        source, _, _, d = next(c for c in cands if c[1] is fits)
        details.update(d)
        details["tr_guess"] = source
        if fp_ok:
            dev = max(abs(fits["entry"].position_m - (reference.entry_m + fp.shift_m)),
                      abs(fits["exit"].position_m - (reference.exit_m + fp.shift_m)))
            details["tr_fp_dev_m"] = dev
            if dev > p.fp_transient_tol_m:
                # the bridge itself contradicts the road fingerprint: the road has changed
                fp_ok = False
                details["fp_ok"] = False
                details["fp_rejected"] = f"bridge kinks {dev:.2f} m from the fingerprint's ends"
    else:
        details.update(failed)
    if not tr_ok and pick_reason:
        reasons.append(pick_reason)
        if fp_ok:
            # kinks contradicting each other: the bridge signal does not confirm the fingerprint
            details["tr_ambiguous"] = pick_reason
    reason = "; ".join(reasons)
    details["tr_ok"] = tr_ok
    if tr_ok:
        e, x = fits["entry"].position_m, fits["exit"].position_m
        shift = 0.5 * ((e - reference.entry_m) + (x - reference.exit_m))
        score = _tr_score(fits, ref_fits, span, p)
        name = "transient"
        if fp_ok:
            score = max(score, _fp_score(fp, p))
            name = "fingerprint+transient"
        elif co_ok:
            name = "transient"
        return _result(reference, shift, e, x, score, name, details)
    if fp_ok and method == "auto":
        details["transient_rejected"] = reason
        ser = span_energy_ratio(test, reference.entry_m + fp.shift_m, reference.exit_m + fp.shift_m)
        details["span_energy_ratio"] = ser
        if not fp_strong and not (ser >= p.fp_min_span_energy):
            return Alignment(False, method="fingerprint", details=details,
                             reason=f"road fingerprint matches but no bridge signal on the span "
                                    f"(du energy ratio {ser:.2f} < {p.fp_min_span_energy}); transient: {reason}")
        return _result(reference, fp.shift_m, reference.entry_m + fp.shift_m,
                       reference.exit_m + fp.shift_m, _fp_score(fp, p), "fingerprint", details)
    return Alignment(False, method="transient", details=details,
                     reason=f"bridge transient not convincing ({reason}) and " + _fp_reason(fp, p, road_rms))


def _fp_reason(fp, p: AlignParams, road_rms: float | None = None) -> str:
    if road_rms is not None and road_rms < p.fp_min_road_rms_m:
        return f"no road texture for a fingerprint (rms {road_rms * 1e3:.3f} mm)"
    if fp is None:
        return "fingerprint not tried"
    if not math.isfinite(fp.shift_m):
        return "fingerprint: no overlap"
    return f"fingerprint peak {fp.peak:.2f} / rival {fp.rival:.2f} (needs >= {p.fp_min_peak} and x{p.fp_min_clarity})"


def _fp_score(fp, p: AlignParams) -> float:
    """0.5 at the acceptance thresholds, towards 1 for a high, unrivalled peak."""
    a = np.clip((fp.peak - p.fp_min_peak) / max(1.0 - p.fp_min_peak, 1e-9), 0, 1)
    b = np.clip((fp.clarity - p.fp_min_clarity) / (2.0 * p.fp_min_clarity), 0, 1)
    return float(0.5 + 0.25 * a + 0.25 * b)


def _tr_score(fits: dict, ref_fits: dict, span: float, p: AlignParams) -> float:
    """0.5 .. 1 from the kinks' sharpness and the span agreement."""
    sh = min(fits["entry"].sharpness, fits["exit"].sharpness)
    a = float(np.clip(sh / (10 * p.tr_min_sharpness), 0, 1))
    fspan = fits["exit"].position_m - fits["entry"].position_m
    b = float(np.clip(1.0 - abs(fspan - span) / (p.span_tol_m + 0.003 * span), 0, 1))
    if not all(math.isfinite(f.slope_jump) for f in fits.values()):
        b = 0.0                      # one end only: the span was assumed, not measured
    return 0.5 + 0.25 * a + 0.25 * b


def _result(reference, shift: float, entry: float, exit_: float, score: float, method: str,
            details: dict) -> Alignment:
    return Alignment(True, float(entry), float(exit_), float(shift), float(score), method, "", details)


def paper_xcorr_align(reference, window: DistanceWindow, config: AlignConfig = AlignConfig()) -> Alignment:
    """The paper's baseline: shift = argmax of the cross-correlation of D with the reference's D
    (Section III-C, Fig. 11); ends = reference ends + shift. No acceptance test beyond a
    positive peak; kept for comparison (``method="paper"``)."""
    from scipy.signal import fftconvolve

    t = np.nan_to_num(np.asarray(window.subtraction, float))
    rw = reference.window
    rx = rw.x_m
    core = (rx >= reference.entry_m - 5.0) & (rx <= reference.exit_m + 5.0)
    r = np.nan_to_num(np.asarray(rw.subtraction, float))[core]
    rx0 = rx[core][0]
    cc = fftconvolve(t, r[::-1])
    lags = np.arange(-(len(r) - 1), len(t))
    shifts = window.x0_m - rx0 + lags * window.step_m
    prior, search = float(config.prior_shift_m), float(config.search_m)
    ok = (shifts >= prior - search) & (shifts <= prior + search)
    if not ok.any():
        return Alignment(False, method="paper", reason="no lag within the search range")
    k = int(np.argmax(np.where(ok, cc, -np.inf)))
    shift = float(shifts[k])
    denom = float(np.sqrt(np.sum(t * t) * np.sum(r * r))) or 1.0
    # the paper has no acceptance test: report every pass (score 0.5-1 from the correlation)
    rho = float(np.clip(cc[k] / denom, 0, 1))
    return Alignment(True, reference.entry_m + shift, reference.exit_m + shift, shift,
                     0.5 + 0.5 * rho, "paper", "", {"xcorr_rho": rho})


def estimate_ends(window: DistanceWindow, config: AlignConfig = AlignConfig(), span_m: float | None = None):
    """Bridge ends from one pass without a survey; see :func:`vbi_ros.dsp.ends.estimate_ends`."""
    from vbi_ros.dsp.ends import estimate_ends as _estimate

    return _estimate(window, config, span_m)
