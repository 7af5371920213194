"""Lag and scale: the one mapping between live and reference odometer metres.

An odometer reading (1 + e) x the true distance shows as a residual wheelbase lag r = -e L
(S2(x) = S1(x + r)). Measured on the road before the bridge it re-shifts the rear and gives the
odometer scale of the live pass relative to the reference pass; the window is resampled to the
reference's metres and the aligned ends mapped back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import clean_window, strictly_increasing
from vbi_ros.dsp.fingerprint import bandpass, wheel_inputs_multi
from vbi_ros.dsp.subtraction import wheelbase_residual_m
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

if TYPE_CHECKING:
    from vbi_ros.alignment.types import AlignConfig

__all__ = ["LAG_MIN_PEAK", "LAG_STEADY_SPEED_FRAC", "OdometerMapping", "acceleration_lag_m", "correct_lag_and_scale",
           "odometer_scale_error",
           "reference_scale_error", "refine_lag", "rescale_window", "rescaled_to_reference", "resynchronised", "shift_rear",
           "steady_tail", "wheel_input_lag_m"]

LAG_STEADY_SPEED_FRAC = 0.05   # lag residual only over a stretch within 5 % of the last speed


def steady_tail(win: DistanceWindow) -> DistanceWindow:
    """The end of ``win`` driven at a steady speed (within LAG_STEADY_SPEED_FRAC of its last
    speed). The front/rear lag in distance measures the odometer scale only at constant speed:
    while accelerating the two axles cross each road point at different speeds (the half-car is
    time-, not distance-invariant) and the apparent lag moved by 1.2-1.8 % of the wheelbase
    (suite scenario stop_and_go), read as an odometer scale error."""
    sp = np.asarray(win.speed_mps, float)
    fin = np.flatnonzero(np.isfinite(sp))
    if fin.size == 0:
        return win
    v_end = sp[fin[-1]]
    tol = LAG_STEADY_SPEED_FRAC * max(abs(v_end), 1e-6)
    off = np.flatnonzero(np.isfinite(sp) & (np.abs(sp - v_end) > tol))
    if off.size == 0:
        return win
    return win.slice_m(win.x_m[off[-1] + 1] if off[-1] + 1 < len(win) else win.x_m[-1], win.x_m[-1])


@dataclass(frozen=True)
class OdometerMapping:
    """Live odometer metres <-> the reference pass's metres for one window, anchored at the
    window start ``x0_m``: live = x0 + (ref - x0) * ``scale`` (1.0 when the window was not
    resampled). ``rear_shift_m``: the re-shift applied to the rear channel (S2'(x) = S2(x - r));
    ``residual_m``: the wheelbase-lag residual measured on the accelerations (nan: not
    measured); ``scale_estimate``: the live/reference odometer scale that lag gives."""

    x0_m: float = 0.0
    scale: float = 1.0
    rear_shift_m: float = 0.0
    residual_m: float = float("nan")
    scale_estimate: float = 1.0
    lag_measured: bool = False

    @property
    def resampled(self) -> bool:
        return self.scale != 1.0

    def to_live_m(self, ref_m: float) -> float:
        """Reference-pass metres (the resampled window) -> live odometer metres."""
        return self.x0_m + (ref_m - self.x0_m) * self.scale if self.resampled else ref_m

    def to_reference_m(self, live_m: float) -> float:
        """Live odometer metres -> reference-pass metres."""
        return self.x0_m + (live_m - self.x0_m) / self.scale if self.resampled else live_m


def reference_scale_error(reference) -> float:
    """The reference pass's own odometer scale error (``meta["odometer_scale_error_est"]``, 0
    when unknown)."""
    meta = getattr(reference, "meta", None) or {}
    e_ref = meta.get("odometer_scale_error_est", 0.0)
    return float(e_ref) if isinstance(e_ref, (int, float)) and math.isfinite(e_ref) else 0.0


def acceleration_lag_m(win: DistanceWindow, end_m: float) -> tuple[float, float, bool]:
    """Wheelbase-lag residual r (S2(x) = S1(x + r)), its correlation peak and whether it was
    measured, on the accelerations over the steady-speed road before ``end_m`` (>= 1000
    samples)."""
    pre = steady_tail(win.slice_m(win.x0_m, end_m))
    if len(pre) >= 1000:
        return (*wheelbase_residual_m(pre.front_mps2, pre.rear_mps2, win.step_m), True)
    return float("nan"), 0.0, False


LAG_MIN_PEAK = 0.8   # front/rear correlation peak needed to trust the acceleration lag


def odometer_scale_error(win: DistanceWindow, before_m: float, wheelbase_m: float) -> float | None:
    """The pass's odometer scale error e (reading = (1 + e) x true distance) from the
    wheelbase-lag residual r = -e L on the steady-speed road before ``before_m``; None when the
    lag is not clear (not measured, or peak < LAG_MIN_PEAK)."""
    resid, peak, _ = acceleration_lag_m(win, before_m)
    return -resid / wheelbase_m if math.isfinite(resid) and peak >= LAG_MIN_PEAK else None


def correct_lag_and_scale(win: DistanceWindow, reference, before_m: float, wheelbase_m: float,
                          enabled: bool = True) -> tuple[DistanceWindow, OdometerMapping]:
    """Measure the wheelbase-lag residual r on the road before ``before_m``; when clear (peak >=
    0.8) re-shift the rear by r (linear) and resample the window to the reference pass's
    odometer scale ((1 - r / L) / (1 + e_ref), applied when it differs from 1 by > 2e-4).
    Returns (window in reference metres, the mapping back)."""
    step = win.step_m
    resid, peak, measured = acceleration_lag_m(win, before_m)
    if not enabled:
        return win, OdometerMapping(win.x0_m, residual_m=resid, lag_measured=measured)
    clear = math.isfinite(resid) and peak >= LAG_MIN_PEAK
    applied = 0.0
    if clear and abs(resid) >= step / 2:
        applied = resid
        x = win.x_m
        win = DistanceWindow(win.x0_m, step, win.front_mps2, np.interp(x - resid, x, win.rear_mps2),
                             win.speed_mps, win.stamp_ns)
    e_live = -resid / wheelbase_m if clear else 0.0
    scale = (1.0 + e_live) / (1.0 + reference_scale_error(reference))
    applied_scale = scale if abs(scale - 1.0) > 2e-4 else 1.0
    return win, OdometerMapping(win.x0_m, applied_scale, applied, resid, scale, measured)


def rescaled_to_reference(win: DistanceWindow, scale: float) -> DistanceWindow:
    """The window resampled onto the reference pass's odometer scale (live = scale x ref)."""
    step = win.step_m
    n = int(np.floor((win.x_end_m - win.x0_m) / scale / step)) + 1
    u = win.x0_m + step * np.arange(n)
    x = win.x0_m + (u - win.x0_m) * scale           # where each new sample lies on the live grid
    xs = win.x_m
    return DistanceWindow(win.x0_m, step, np.interp(x, xs, win.front_mps2), np.interp(x, xs, win.rear_mps2),
                          np.interp(x, xs, win.speed_mps) / scale,
                          np.round(np.interp(x, xs, win.stamp_ns.astype(float))).astype(np.int64))


def shift_rear(window: DistanceWindow, lag_m: float) -> DistanceWindow:
    """The window with its rear channel moved by ``lag_m`` (S2'(x) = S2(x - lag), cubic), so that
    a rear measured as S2(x) = S1(x + lag) lines up with the front.

    Where x - lag falls in a gap of the rear channel (a NaN sample on either side of it) the
    result is NaN, so the window's gap checks see the gap where it now lies; beyond the first and
    last finite samples their values are held (as :func:`~.wheel_inputs.clean_window` holds a
    window's edges). A rear channel with fewer than two finite samples gives an all-NaN rear."""
    from scipy.interpolate import CubicSpline

    x = window.x_m
    r = np.asarray(window.rear_mps2, float)
    ok = np.isfinite(r)
    if np.count_nonzero(ok) < 2:
        rs = np.full(r.shape, np.nan)
    else:
        src = np.clip(x - lag_m, x[ok][0], x[ok][-1])
        rs = CubicSpline(x[ok], r[ok])(src)
        u = (src - window.x0_m) / window.step_m
        below = np.clip(np.floor(u + 1e-9).astype(np.int64), 0, r.size - 1)
        above = np.clip(np.ceil(u - 1e-9).astype(np.int64), 0, r.size - 1)
        rs[~(ok[below] & ok[above])] = np.nan
    return DistanceWindow(window.x0_m, window.step_m, window.front_mps2, rs, window.speed_mps,
                          window.stamp_ns)


def resynchronised(window: DistanceWindow, recorded_wheelbase_m: float, wheelbase_m: float) -> DistanceWindow:
    """A window whose rear was synchronised with ``recorded_wheelbase_m`` W0 (its rear at x is
    the road at x + W0 - W), synchronised with ``wheelbase_m`` W instead: S2'(x) = S2(x + W - W0).
    The window itself when the two agree (within 1 um)."""
    if abs(float(wheelbase_m) - float(recorded_wheelbase_m)) <= 1e-6:
        return window
    return shift_rear(window, -(float(wheelbase_m) - float(recorded_wheelbase_m)))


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
    (r in metres, peak correlation); (nan, peak) when no clear peak, (nan, 0) when the road
    in that band is below ``lag_min_road_rms_m`` (a smooth road: the correlation there is the
    body's motion through a half-car that is not this vehicle's, a lag of nothing)."""
    f, r, ts, _ = clean_window(window)
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, strictly_increasing(ts), wheelbase_m,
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
    texture = min(float(np.sqrt(np.mean(b1[m] ** 2))), float(np.sqrt(np.mean(b2[m] ** 2))))
    if texture < p.lag_min_road_rms_m:    # no road to see: a lag there is the body's, not the road's
        return float("nan"), 0.0
    w = m.astype(float)
    k = int(round(p.lag_max_m / window.step_m))
    n = len(b1)
    lags = np.arange(-k, k + 1)
    c = np.zeros(len(lags))
    for i, lg in enumerate(lags.tolist()):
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


def refine_lag(window: DistanceWindow, reference, ref_fits: dict, config: AlignConfig,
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
    odo = config.odometer if config.odometer is not None else OdometerMapping(window.x0_m)
    scale = float(odo.scale_estimate)
    scale = scale if math.isfinite(scale) and scale > 0 else 1.0
    applied = float(odo.rear_shift_m) if math.isfinite(odo.rear_shift_m) else 0.0
    e_live = -(applied + scale * lag) / L
    if math.isfinite(ref_fits["lag_m"]):
        e_ref = -ref_fits["lag_m"] / L
    else:
        e_ref = reference_scale_error(reference)
    k = (1.0 + e_live) / (1.0 + e_ref) / scale
    details.update(odometer_scale_live_est=1.0 + e_live, scale_correction=k)
    if abs(lag) > p.lag_min_m:
        window = shift_rear(window, lag)
    if abs(k - 1.0) > 2e-4:
        window = rescale_window(window, k)
    else:
        k = 1.0
    return window, k
