"""Kink evidence (pipeline step 4): the bridge ends as slope discontinuities of du.

A simply supported beam deflects as theta(t) * (distance to the support) near each support, so
du has a slope discontinuity at both ends (the jerk step (k_u/m_u) v theta of the
accelerations). du is high-passed at 6 Hz CAUSALLY for the entry (the road before it stays free
of bridge signal) and ANTI-causally for the exit; the filtered kink model
(:mod:`vbi_ros.dsp.transient`) is profiled over the kink position around a guess. Entry and
exit are chosen as a PAIR spaced by the reference span, among kinks of the physical sign and
the reference's size; a vanished exit kink leaves the other end from the span.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import WindowSignals
from vbi_ros.dsp.transient import OnsetFit, fit_from_profile, kink_profile

__all__ = ["admissible_kinks", "expected_sign", "joint_kinks", "kink_fit", "min_sharpness", "single_end", "transient_score"]


def kink_fit(sig: WindowSignals, side: str, guess_m: float, search_m: float, p: AlignParams,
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


def expected_sign(side: str, ref_fit: OnsetFit | None, p: AlignParams) -> tuple[float, float]:
    """(sign, |c1| of the reference or 0): entry kinks rise (+), exit kinks fall (-) in du."""
    sign = 1.0 if side == "entry" else -1.0
    if ref_fit is not None and ref_fit.slope_jump * sign > 0 and ref_fit.sharpness >= p.tr_min_sharpness:
        return sign, abs(ref_fit.slope_jump)
    return sign, 0.0


def single_end(profs: dict, adm: dict, span: float, p: AlignParams, details: dict,
               ref_fits: dict | None = None):
    """Best-resolved single kink; the other end from the reference span. ``details`` carry the
    kink's curvature sigma (``tr_<side>_sigma_m``) and its slope jump over the reference's
    (``tr_<side>_slope_ratio``), which :mod:`vbi_ros.detector.confidence` needs to place the
    end; the carried end has no sigma of its own (the confidence adds the span's)."""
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
                    f"tr_{side}_sharpness": f.sharpness, f"tr_{side}_sigma_m": f.sigma_m,
                    "tr_single_end": side})
    if ref_fits is not None:
        sign, mag = expected_sign(side, ref_fits.get(side), p)
        if mag > 0 and math.isfinite(f.slope_jump):
            details[f"tr_{side}_slope_ratio"] = f.slope_jump * sign / mag
    if not (f.sharpness >= p.tr_single_min_sharpness):
        return None, f"{side}: single kink not resolved (sharpness {f.sharpness:.3f})"
    other = "exit" if side == "entry" else "entry"
    dx = span if side == "entry" else -span
    g = OnsetFit(f.position_m + dx, float("nan"), f.sharpness, f.sigma_m, f.rms)
    return {side: f, other: g}, ""


def admissible_kinks(test: WindowSignals, reference, ref_fits: dict, guess: float, search: float,
                     p: AlignParams) -> tuple[dict, dict, dict]:
    """Per end, the kink profile around the reference end + ``guess`` and which candidates have
    the physical sign (and the reference's size within ``tr_slope_ratio_min/max``):
    (profiles, admissible masks, why an end has none)."""
    profs, adm, why = {}, {}, {}
    for side, xr in (("entry", reference.entry_m), ("exit", reference.exit_m)):
        prof = kink_fit(test, side, xr + guess, search, p, profile=True)
        if prof is None:
            why[side] = "kink-fit interval leaves the window"
            continue
        sign, mag = expected_sign(side, ref_fits.get(side), p)
        ok = prof.slope * sign > 0
        if mag > 0:
            ratio = np.abs(prof.slope) / mag
            ok &= (ratio >= p.tr_slope_ratio_min) & (ratio <= p.tr_slope_ratio_max)
        if not ok.any():
            why[side] = f"no kink of the bridge's sign and size near x={xr + guess:.2f} m"
            continue
        profs[side], adm[side] = prof, ok
    return profs, adm, why


def _span_pairing(pe, px, ce: np.ndarray, cx: np.ndarray, span: float, tol: float):
    """Per entry candidate, the best exit candidate spaced by ``span`` +- ``tol``: (joint
    residual, exit index) (inf / -1 where none)."""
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


def _refine_ends(test: WindowSignals, fe: OnsetFit, fx: OnsetFit, p: AlignParams) -> tuple[OnsetFit, OnsetFit]:
    """Each end refit on a short interval around the pair (a wide search interval reaches far
    into the bridge, where the one-sided polynomial fits less well)."""
    for side in ("entry", "exit"):
        f0 = fe if side == "entry" else fx
        pr = kink_fit(test, side, f0.position_m, p.tr_refine_m, p, profile=True)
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
    return fe, fx


def _describe_ends(details: dict, fe: OnsetFit, fx: OnsetFit, ref_fits: dict | None = None,
                   p: AlignParams | None = None) -> None:
    """``details`` of the ends actually emitted (the confidence reads their sigma, sharpness and
    the slope jump over the reference's, ``tr_<end>_slope_ratio``, when the reference has one)."""
    for side, f in (("entry", fe), ("exit", fx)):
        details.update({f"tr_{side}_m": f.position_m, f"tr_{side}_slope": f.slope_jump,
                        f"tr_{side}_sharpness": f.sharpness, f"tr_{side}_sigma_m": f.sigma_m})
        if ref_fits is not None and p is not None:
            sign, mag = expected_sign(side, ref_fits.get(side), p)
            if mag > 0 and math.isfinite(f.slope_jump):
                details[f"tr_{side}_slope_ratio"] = f.slope_jump * sign / mag
    details["tr_span_m"] = fx.position_m - fe.position_m


def joint_kinks(test: WindowSignals, reference, ref_fits: dict, guess: float, search: float,
                span: float, p: AlignParams, details: dict):
    """Entry and exit kinks chosen together: each side's residual profile (chi-square scaled)
    is summed over pairs whose spacing matches the reference span, among candidates whose
    slope jump has the physical sign (and the reference's size within ``tr_slope_ratio``)."""
    profs, adm, why = admissible_kinks(test, reference, ref_fits, guess, search, p)
    if len(profs) < 2:
        # one end only (an exit kink can vanish when the free vibration cancels it):
        # the other end follows from the reference span
        if not profs:
            return None, "; ".join(f"{k}: {v}" for k, v in why.items())
        return single_end(profs, adm, span, p, details, ref_fits)
    pe, px = profs["entry"], profs["exit"]
    ce = pe.rss / (np.min(pe.rss) / pe.dof)
    cx = px.rss / (np.min(px.rss) / px.dof)
    ce = np.where(adm["entry"], ce, np.inf)
    cx = np.where(adm["exit"], cx, np.inf)
    tol = p.span_tol_m + 0.003 * span
    # pairs of kinks that are each a minimum of their own residual first (a kink forced by the
    # pairing is not the bridge's; the best joint residual may pair one with a vibration dip)
    me = pe.sharpness_all() >= p.tr_pair_min_sharpness
    mx = px.sharpness_all() >= p.tr_pair_min_sharpness
    joint, pair = (_span_pairing(pe, px, np.where(me, ce, np.inf), np.where(mx, cx, np.inf), span, tol)
                   if p.tr_pair_minima_first else (np.full(len(ce), np.inf), None))
    if not np.any(np.isfinite(joint)):
        joint, pair = _span_pairing(pe, px, ce, cx, span, tol)
    if not np.any(np.isfinite(joint)):
        details["tr_pair"] = "none spaced like the reference span"
        return single_end(profs, adm, span, p, details, ref_fits)
    i = int(np.argmin(joint))
    j = int(pair[i])
    far = np.abs(pe.x_m - pe.x_m[i]) > p.tr_rival_m
    rival = float(np.min(joint[far])) if np.any(far) else np.inf
    # chi-square units overstate independence (du is coloured): scale by the samples per metre
    margin = (rival - joint[i]) / max(pe.dof, 1) * 100.0
    fe, fx = fit_from_profile(pe, i), fit_from_profile(px, j)
    _describe_ends(details, fe, fx)
    details["tr_margin"] = margin
    if i in (0, len(joint) - 1) or j in (0, len(cx) - 1):
        return None, "best kink pair at the edge of the search range"
    fe0, fx0 = fe, fx
    fe, fx = _refine_ends(test, fe, fx, p)
    if abs((fx.position_m - fe.position_m) - span) > tol:
        fe, fx = fe0, fx0            # the refinement broke the span: keep the pair as found
        details["tr_refine"] = "span broken, not used"
    _describe_ends(details, fe, fx, ref_fits, p)
    if not (min(fe.sharpness, fx.sharpness) >= p.tr_pair_min_sharpness):
        # a kink forced by the pairing, not a minimum of its own residual: not the bridge's
        return None, f"kink pair not resolved (sharpness {fe.sharpness:.3f} / {fx.sharpness:.3f})"
    if not (margin >= p.tr_min_margin):
        return None, f"kink pair not unique (margin {margin:.2f} < {p.tr_min_margin})"
    return {"entry": fe, "exit": fx}, ""


def min_sharpness(fits: dict) -> float:
    return min(f.sharpness for f in fits.values())


def transient_score(fits: dict, ref_fits: dict, span: float, p: AlignParams) -> float:
    """0.5 .. 1 from the kinks' sharpness and the span agreement."""
    sh = min(fits["entry"].sharpness, fits["exit"].sharpness)
    a = float(np.clip(sh / (10 * p.tr_min_sharpness), 0, 1))
    fspan = fits["exit"].position_m - fits["entry"].position_m
    b = float(np.clip(1.0 - abs(fspan - span) / (p.span_tol_m + 0.003 * span), 0, 1))
    if not all(math.isfinite(f.slope_jump) for f in fits.values()):
        b = 0.0                      # one end only: the span was assumed, not measured
    return 0.5 + 0.25 * a + 0.25 * b
