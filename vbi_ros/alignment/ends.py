"""Bridge ends from one pass without a survey (for ``vbi-ros reference build`` without
``--entry-odom/--exit-odom``), on the alignment package's public building blocks.

``paper_maxmin_ends``: the paper's rule (Section III-C): on D = S1 - S2 (Eq. 12), the maximum is
the entrance and the minimum the exit. Its features trail the true ends by a speed-dependent
distance (about 0.2-0.3 m at 10 m/s) and on a rough road D is large all over the span, so it is
kept only as the baseline.

``estimate_ends`` (method ``"transient"``): the wheel inputs are recovered through the half-car
transfer function (:mod:`vbi_ros.alignment.wheel_inputs`); their difference du = u_1 - u_2 is
zero off the bridge and active on it. (1) The stretch where du's energy switches on and off
locates the bridge to a metre; (2) each end is then the kink of du where the wheel meets the
support (:mod:`vbi_ros.alignment.kinks`; entry kinks rise, exit kinks fall), with the bridge side
active and the road side quiet; (3) with a known span the two kinks are chosen as a pair spaced
by it.
"""
from __future__ import annotations

import numpy as np

from vbi_ros.alignment.checks import activity_ratio, road_side_uniformity
from vbi_ros.alignment.envelope import log_envelope
from vbi_ros.alignment.kinks import kink_fit
from vbi_ros.alignment.params import AlignParams, EndsParams
from vbi_ros.alignment.types import AlignConfig, EndEstimate
from vbi_ros.alignment.wheel_inputs import window_signals
from vbi_ros.dsp.fingerprint import bandpass
from vbi_ros.dsp.transient import OnsetFit, fit_from_profile
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

__all__ = ["active_stretches", "ends_from_signals", "estimate_ends", "paper_maxmin_ends"]

_DEFAULT = AlignConfig()


def paper_maxmin_ends(window: DistanceWindow, lo_m: float | None = None,
                      hi_m: float | None = None) -> tuple[float, float]:
    """(entry, exit) odometer metres: argmax / argmin of D within [lo_m, hi_m] (paper's rule)."""
    x = window.x_m
    d = np.asarray(window.subtraction, float)
    m = np.isfinite(d)
    if lo_m is not None:
        m &= x >= lo_m
    if hi_m is not None:
        m &= x <= hi_m
    if np.count_nonzero(m) < 2:
        raise ValueError("paper_maxmin_ends: no finite samples in the range")
    xm, dm = x[m], d[m]
    return float(xm[int(np.argmax(dm))]), float(xm[int(np.argmin(dm))])


def active_stretches(sig, p, q: EndsParams) -> list[tuple[float, float, float]]:
    """(start, stop, excess) of stretches where du's log-energy exceeds the road floor."""
    le = log_envelope(sig.du_env, sig.step_m, sig.speed_mps, p)
    x = sig.x
    edge = int(round(p.fp_edge_m / sig.step_m))
    core = np.zeros(len(x), bool)
    core[edge:len(x) - edge] = True
    floor = float(np.percentile(le[core], 25)) if core.any() else float(np.median(le))
    thr = floor + q.threshold_db / 10.0 * np.log(10.0)
    act = (le > thr) & core
    if not act.any():
        return []
    edges = np.diff(np.concatenate(([0], act.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    merged: list[list] = []
    gap = int(round(q.close_gap_m / sig.step_m))
    for a, b in zip(starts, stops):
        if merged and a - merged[-1][1] <= gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = []
    for a, b in merged:
        if (b - a) * sig.step_m >= q.min_length_m:
            out.append((float(x[a]), float(x[b]), float(np.sum(le[a:b + 1] - thr) * sig.step_m)))
    return out


def rolling_ratio(du: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean of du^2 over the k samples after / before each sample (nan near the edges)."""
    e = np.concatenate(([0.0], np.cumsum(np.asarray(du, float) ** 2)))
    n = len(du)
    ahead = np.full(n, np.nan)
    behind = np.full(n, np.nan)
    i = np.arange(k, n - k)
    ahead[i] = (e[i + 1 + k] - e[i + 1]) / k
    behind[i] = (e[i] - e[i - k]) / k
    return ahead, behind


def activity_ends(sig, p, q: EndsParams, span_m: float | None) -> tuple[float, float, str]:
    """Coarse ends: where du energy switches on (entry: quiet before, active after; causal du)
    and off (exit: anti-causal du), the exit at least ``min_length_m`` (or ~span) later."""
    k = max(10, int(round(q.activity_m / sig.step_m)))
    edge = int(round(p.fp_edge_m / sig.step_m)) + k
    n = len(sig.x)
    if n <= 2 * edge + 10:
        return np.nan, np.nan, "window too short to look for a bridge"
    ah, bh = rolling_ratio(sig.du_entry, k)
    re = ah / np.maximum(bh, 1e-300)
    ah2, bh2 = rolling_ratio(sig.du_exit, k)
    rx = bh2 / np.maximum(ah2, 1e-300)
    # an entry has quiet ROAD behind it (energy near the window's floor), an exit ahead of it
    fe = np.nanpercentile(bh[edge:n - edge], 25)
    fx = np.nanpercentile(ah2[edge:n - edge], 25)
    re[~(bh <= q.quiet_factor * fe)] = np.nan
    rx[~(ah2 <= q.quiet_factor * fx)] = np.nan
    re[:edge] = np.nan
    re[n - edge:] = np.nan
    rx[:edge] = np.nan
    rx[n - edge:] = np.nan
    x = sig.x
    best = (-np.inf, -1, -1)
    ie_order = np.argsort(np.nan_to_num(-re, nan=np.inf))[:50]
    for i in ie_order:
        if not np.isfinite(re[i]):
            continue
        if span_m is None:
            m = x > x[i] + q.min_length_m
        else:
            m = np.abs(x - (x[i] + span_m)) <= max(1.0, 0.05 * span_m)
        m &= np.isfinite(rx)
        if not m.any():
            continue
        j = int(np.flatnonzero(m)[np.argmax(rx[m])])
        tot = np.log(re[i]) + np.log(rx[j])
        if tot > best[0]:
            best = (tot, int(i), j)
    if best[1] < 0:
        return np.nan, np.nan, "no stretch where the subtraction says 'bridge'"
    _, i, j = best
    if not (re[i] >= q.min_activity and rx[j] >= q.min_activity):
        return np.nan, np.nan, (f"no clear bridge: du energy rises x{re[i]:.1f} at {x[i]:.1f} m and "
                                f"falls x{rx[j]:.1f} at {x[j]:.1f} m (needs x{q.min_activity})")
    return float(x[i]), float(x[j]), ""


def _refine_locally(sig, fe: OnsetFit, fx: OnsetFit, p: AlignParams) -> tuple[OnsetFit, OnsetFit]:
    """Each end refit locally (the wide interval reaches far into the bridge)."""
    for side in ("entry", "exit"):
        f0 = fe if side == "entry" else fx
        pr = kink_fit(sig, side, f0.position_m, p.tr_refine_m, p, profile=True)
        if pr is None:
            continue
        ok = pr.slope * (1.0 if side == "entry" else -1.0) > 0
        k = pr.best(ok) if ok.any() else -1
        if 0 < k < len(pr.rss) - 1:
            f1 = fit_from_profile(pr, k)
            if side == "entry":
                fe = f1
            else:
                fx = f1
    return fe, fx


def _check_ends(sig, fe: OnsetFit, fx: OnsetFit, entry: tuple, exit_: tuple, p: AlignParams,
                q: EndsParams) -> tuple[list[str], tuple[float, float]]:
    """Why the fitted ends are not trusted (resolution, bridge activity; on a rough road a
    clearly active bridge side and a quiet road side), and the two activity ratios."""
    (i, pe), (j, px) = entry, exit_
    acts = (activity_ratio(sig, fe.position_m, "entry", p), activity_ratio(sig, fx.position_m, "exit", p))
    why = []
    for side, f, k, pr, act in (("entry", fe, i, pe, acts[0]), ("exit", fx, j, px, acts[1])):
        if k in (0, len(pr.rss) - 1):
            why.append(f"{side} kink at the edge of the search")
        elif not (f.sharpness >= p.tr_min_sharpness):
            why.append(f"{side} kink not resolved (sharpness {f.sharpness:.3f})")
        if not (act >= p.act_min_ratio):
            why.append(f"{side}: no bridge activity on the bridge side (ratio {act:.2f})")
    # on a rough road the road side of a true end is uniformly quiet (no bridge on it)
    x = sig.x
    core = (x > x[0] + p.fp_edge_m) & (x < x[-1] - p.fp_edge_m) & ((x < fe.position_m - 5.0) | (x > fx.position_m + 5.0))
    rough = bool(core.any()) and float(np.sqrt(np.mean(
        bandpass(sig.profile, sig.step_m, p.fp_lo_cpm, p.fp_hi_cpm)[core] ** 2))) >= p.fp_min_road_rms_m
    if rough:
        # no reference to compare with: on a rough road ask for a clearly active bridge side
        for side, act in (("entry", acts[0]), ("exit", acts[1])):
            if act < q.rough_min_activity:
                why.append(f"{side}: bridge side only x{act:.1f} above the road (rough road needs x{q.rough_min_activity})")
        for side, f in (("entry", fe), ("exit", fx)):
            u = road_side_uniformity(sig, f.position_m, side, p)
            if u > p.road_side_max_ratio:
                why.append(f"{side}: the road side is not quiet (ratio {u:.2f})")
    return why, acts


def estimate_ends(window: DistanceWindow, config: AlignConfig = _DEFAULT,
                  span_m: float | None = None) -> EndEstimate:
    """Bridge entry/exit (front-axle odometer metres) from one pass (see module docstring)."""
    p = config.params
    vehicle = config.vehicle if isinstance(config.vehicle, VehicleParams) else VehicleParams()
    if span_m is not None and not (np.isfinite(span_m) and span_m > 0):
        return EndEstimate(False, method="transient", reason=f"span_m must be > 0, got {span_m!r}")
    nbad = int(np.count_nonzero(~window.valid))
    if nbad > 0.02 * len(window):
        return EndEstimate(False, method="transient", reason=f"{nbad} of {len(window)} samples missing")
    try:
        sig = window_signals(window, float(config.wheelbase_m), vehicle, p)
    except ValueError as exc:
        return EndEstimate(False, method="transient", reason=str(exc))
    return ends_from_signals(sig, config, span_m)


def ends_from_signals(sig, config: AlignConfig = _DEFAULT, span_m: float | None = None) -> EndEstimate:
    """:func:`estimate_ends` on a window's wheel-input signals (also a stack of aligned passes'
    signals, :mod:`vbi_ros.bootstrap.stack`)."""
    p = config.params
    q = config.ends
    a, b, why0 = activity_ends(sig, p, q, span_m)
    if why0:
        return EndEstimate(False, method="transient", reason=why0)
    prof = {}
    for side, guess in (("entry", a), ("exit", b)):
        pr = kink_fit(sig, side, guess, q.search_m, p, profile=True)
        if pr is None:
            return EndEstimate(False, method="transient",
                               reason=f"{side}: the active stretch {a:.1f}-{b:.1f} m is too close to the window edge")
        sign = 1.0 if side == "entry" else -1.0
        prof[side] = (pr, pr.slope * sign > 0)
    (pe, ae), (px, ax) = prof["entry"], prof["exit"]
    if not ae.any() or not ax.any():
        return EndEstimate(False, method="transient", reason="no kink of a bridge's sign at the stretch ends")
    ce = np.where(ae, pe.rss / (pe.rss.min() / pe.dof), np.inf)
    cx = np.where(ax, px.rss / (px.rss.min() / px.dof), np.inf)
    if span_m is None:
        i, j = int(np.argmin(ce)), int(np.argmin(cx))
    else:
        best = (np.inf, -1, -1)
        for i in np.flatnonzero(np.isfinite(ce)).tolist():
            lo = np.searchsorted(px.x_m, pe.x_m[i] + span_m - q.span_tol_m)
            hi = np.searchsorted(px.x_m, pe.x_m[i] + span_m + q.span_tol_m)
            if hi > lo:
                j = lo + int(np.argmin(cx[lo:hi]))
                if ce[i] + cx[j] < best[0]:
                    best = (ce[i] + cx[j], i, j)
        if not np.isfinite(best[0]):
            return EndEstimate(False, method="transient",
                               reason=f"no entry/exit kink pair {span_m:.2f} m apart near {a:.1f}-{b:.1f} m")
        _, i, j = best
    fe, fx = fit_from_profile(pe, i), fit_from_profile(px, j)
    fe, fx = _refine_locally(sig, fe, fx, p)
    if span_m is not None and abs((fx.position_m - fe.position_m) - span_m) > q.span_tol_m:
        fe, fx = fit_from_profile(pe, i), fit_from_profile(px, j)
    why, acts = _check_ends(sig, fe, fx, (i, pe), (j, px), p, q)
    if why:
        return EndEstimate(False, fe.position_m, fx.position_m, "transient", 0.0, "; ".join(why))
    score = float(np.clip(0.5 + 0.05 * min(acts) + 2.0 * min(fe.sharpness, fx.sharpness), 0.0, 1.0))
    return EndEstimate(True, fe.position_m, fx.position_m, "transient", score, "")
