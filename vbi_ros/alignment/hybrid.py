"""The hybrid alignment (methods ``auto``, ``transient``, ``fingerprint``): steps 1-5 of
:mod:`vbi_ros.alignment` on a window and its reference.

Evidence (road fingerprint, bridge envelope) gives coarse guesses of the shift; kinks are
sought around every guess and the accepted candidates compared (:mod:`.decision`). Kinks when
accepted, at the ends of an accepted fingerprint they confirm (:func:`_transient_result`;
resolved kinks overrule a fingerprint that is not strong more than 0.3 m away; a
strong fingerprint stands against kinks more than 0.2 m away, and any fingerprint against
unresolved kinks more than 0.3 m away: :func:`_fingerprint_stands`); otherwise
the accepted fingerprint alone (when not strong, only with bridge energy on the predicted span,
du rms ratio >= 1.25); otherwise ``ok=False`` with the reason. ``method``:
"fingerprint+transient", "transient", "fingerprint"; ``score`` 0.5-1 from the deciding evidence;
``details`` holds every intermediate figure.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from vbi_ros.alignment.cache import ReferenceCache
from vbi_ros.alignment.cancellation import road_cancellation
from vbi_ros.alignment.checks import check_ends, span_energy_ratio
from vbi_ros.alignment.decision import accepted, pick_candidate
from vbi_ros.alignment.envelope import coarse_envelope
from vbi_ros.alignment.fingerprint import (
    fingerprint_reason,
    fingerprint_score,
    is_snippet,
    road_fingerprint,
    road_texture_rms,
    snippet_edge_m,
)
from vbi_ros.alignment.kinks import joint_kinks, min_sharpness, transient_score
from vbi_ros.alignment.odometer import refine_lag
from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.types import AlignConfig, Alignment
from vbi_ros.alignment.wheel_inputs import WindowSignals, window_signals
from vbi_ros.dsp.fingerprint import FingerprintResult
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

__all__ = ["Evidence", "align_signals", "hybrid_align"]


def hybrid_align(reference, window: DistanceWindow, config: AlignConfig,
                 cache: ReferenceCache | None = None) -> Alignment:
    """Find the bridge ends of ``reference`` in the live ``window`` (see module docstring)."""
    method = config.method
    p = config.params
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
        derived = (cache if cache is not None else ReferenceCache(0)).get(reference, L, vehicle, p)
        ref, ref_fits = derived.signals, derived.fits
        vehicle = ref_fits["vehicle"]        # the same vehicle drove both passes
        details["road_residual_ref"] = ref_fits["cancellation"]
        awin, k = (refine_lag(window, reference, ref_fits, config, vehicle, p, details)
                   if p.lag_refine else (window, 1.0))
        test = window_signals(awin, L, vehicle, p)
    except ValueError as exc:
        return Alignment(False, method=method, reason=str(exc), details=details)
    details["speed_mps"] = test.speed_mps
    if vehicle is not config.vehicle:
        details.update(rear_axle_mass_kg=vehicle.axle_mass_rear_kg,
                       rear_tyre_stiffness_npm=vehicle.tyre_stiffness_rear_npm)
    prior = float(config.prior_shift_m)
    if k != 1.0:                      # the prior in the resampled window's metres
        prior = window.x0_m + (reference.entry_m + prior - window.x0_m) / k - reference.entry_m
    al = align_signals(reference, test, ref, ref_fits, prior, float(config.search_m), method, p, details)
    road_cancellation(awin, test, reference, al, prior, p, details)
    if k != 1.0 and al.ok:
        def back(w):
            return window.x0_m + (w - window.x0_m) * k
        e, x = back(al.entry_m), back(al.exit_m)
        al = dataclasses.replace(al, entry_m=float(e), exit_m=float(x), shift_m=float(e - reference.entry_m))
    return al


@dataclass(frozen=True)
class Evidence:
    """The coarse evidence of one window: road fingerprint and bridge envelope (a later step
    that overrules the fingerprint makes a new one with ``dataclasses.replace``)."""

    fp: FingerprintResult | None
    fp_ok: bool
    fp_strong: bool
    co: FingerprintResult
    co_ok: bool
    road_rms: float
    conflict: bool = False           # an accepted fingerprint vetoed by a strong envelope elsewhere

    @property
    def fp_shift_m(self) -> float | None:
        return self.fp.shift_m if self.fp_ok else None


def gather_evidence(reference, test: WindowSignals, ref: WindowSignals, prior: float, search: float,
                    method: str, p: AlignParams, details: dict) -> Evidence:
    """Fingerprint (steps 2) and envelope (step 3); a non-strong fingerprint far from a strong
    envelope is rejected."""
    fp = road_fingerprint(test, ref, reference, prior, search, p) if method in ("auto", "fingerprint") else None
    snippet = is_snippet(test, reference, p)
    ref_rms = road_texture_rms(ref, reference, 0.0, p)
    if not math.isfinite(ref_rms):
        # a reference cut as short as a snippet (the reference pass of a snippet): no road beside
        # the bridge to measure, so over its whole window as a snippet's (else 0: "smooth")
        ref_rms = road_texture_rms(ref, reference, 0.0, p, snippet=True)
    rms = [v for v in (road_texture_rms(test, reference, prior, p, snippet), ref_rms) if math.isfinite(v)]
    road_rms = min(rms) if len(rms) == 2 else 0.0
    details["road_rms_m"] = road_rms
    details["fp_snippet"] = snippet
    fp_ok = bool(fp is not None and math.isfinite(fp.shift_m) and fp.peak >= p.fp_min_peak
                 and fp.clarity >= p.fp_min_clarity and road_rms >= p.fp_min_road_rms_m)
    if fp is not None:
        details.update(fp_shift_m=fp.shift_m, fp_peak=fp.peak, fp_rival=fp.rival, fp_ok=fp_ok)
    co = coarse_envelope(test, ref, reference, prior, search, p)
    co_ok = bool(math.isfinite(co.shift_m) and co.peak >= p.env_min_peak)
    details.update(env_shift_m=co.shift_m, env_peak=co.peak, env_rival=co.rival, env_ok=co_ok)
    if not fp_ok and _corroborated(fp, co, snippet, road_rms, p):
        fp_ok = True
        details["fp_ok"] = True
        details["fp_corroborated"] = (f"peak {fp.peak:.2f} < {p.fp_min_peak}, {abs(fp.shift_m - co.shift_m):.2f} m "
                                      f"from the bridge envelope (peak {co.peak:.2f})")
    fp_strong = bool(fp_ok and not snippet and fp.peak >= p.fp_strong_peak and fp.clarity >= p.fp_strong_clarity)
    details["fp_strong"] = fp_strong
    conflict = bool(fp_ok and not fp_strong and co.peak >= p.env_veto_peak and fp.clarity < p.env_veto_max_clarity
                    and abs(fp.shift_m - co.shift_m) > p.fp_env_tol_m)
    if conflict:
        fp_ok = False
        details["fp_ok"] = False
        details["fp_rejected"] = f"fingerprint shift {fp.shift_m:.2f} m disagrees with the bridge signal's {co.shift_m:.2f} m"
    return Evidence(fp, fp_ok, fp_strong, co, co_ok, road_rms, conflict)


def _corroborated(fp, co, snippet: bool, road_rms: float, p: AlignParams) -> bool:
    """A fingerprint just below ``fp_min_peak`` (down to ``fp_corroborated_peak``, as clear as an
    accepted one) that a strong bridge envelope (``env_veto_peak``) places within
    ``fp_corroborated_env_m``: two independent measurements agree (a class C road with 0.2-0.4 m
    of wander decorrelates the road to peaks of 0.43-0.50 on the envelope suite, every one within
    0.08 m). A chance peak of a resurfaced road as clear (2 of 371 on the bench) lies anywhere in
    the +-30 m search; a snippet's chance peaks run higher, so a snippet keeps its own rule."""
    return bool(fp is not None and not snippet and math.isfinite(fp.shift_m) and math.isfinite(co.shift_m)
                and fp.peak >= p.fp_corroborated_peak and fp.clarity >= p.fp_min_clarity
                and road_rms >= p.fp_min_road_rms_m and co.peak >= p.env_veto_peak
                and abs(fp.shift_m - co.shift_m) <= p.fp_corroborated_env_m)


def coarse_guesses(ev: Evidence, p: AlignParams) -> list[tuple[str, float, float]]:
    """(source, shift, kink search half-width) around which the kinks are sought."""
    fp, co = ev.fp, ev.co
    guesses = []
    if ev.fp_ok:
        guesses.append(("fingerprint", fp.shift_m, p.tr_search_fp_m))
    if ev.co_ok and not ev.fp_strong and not (ev.fp_ok and abs(co.shift_m - fp.shift_m) <= 0.5 * p.tr_search_coarse_m):
        guesses.append(("envelope", co.shift_m, p.tr_search_coarse_m))
        # the envelope can be off by a metre or two (speed-dependent bridge response): when the
        # kinks are not found around it, look on either side (every check still applies)
        nk = p.tr_coarse_steps if co.peak >= p.env_veto_peak else p.tr_coarse_steps_weak
        for k in [j for m in range(1, nk + 1) for j in (-m, m)]:
            guesses.append((f"envelope{k * p.tr_search_coarse_m:+.1f}",
                            co.shift_m + k * p.tr_search_coarse_m, p.tr_search_coarse_m))
    return guesses


def kink_candidates(test: WindowSignals, reference, ref_fits: dict, guesses: list, road_rms: float,
                    p: AlignParams) -> tuple[list, list[str], dict, list]:
    """Kinks around every guess (a kink found around a far-off envelope guess must not pre-empt
    the true pair around another one): (candidates, reasons of the others, their figures, the
    kink pairs refused by the activity check only, as (source, fits))."""
    span = float(reference.span_m)
    cands: list[tuple[str, dict, bool, dict]] = []
    reasons: list[str] = []
    failed: dict = {}                # figures of the guesses without a candidate (diagnostics)
    refused: list[tuple[str, dict]] = []
    for source, guess, srch in guesses:
        d: dict = {}
        fits, reason = joint_kinks(test, reference, ref_fits, guess, srch, span, p, d)
        found = fits
        if fits is not None:
            fits, reason = check_ends(test, fits, road_rms, p, d)
        if fits is None:
            if found is not None and d.get("end_check") == "activity" and _is_pair(found):
                refused.append((source, found))
            reasons.append(f"around the {source} shift: {reason}")
            failed.update(d)
            continue
        cands.append((source, fits, not _is_pair(fits), d))
    return cands, reasons, failed, refused


def _is_pair(fits: dict) -> bool:
    """Both kinks fitted (a single end carries the other from the span: no slope jump there)."""
    return all(math.isfinite(f.slope_jump) for f in fits.values())


def align_signals(reference, test: WindowSignals, ref: WindowSignals, ref_fits: dict, prior: float,
                  search: float, method: str, p: AlignParams, details: dict) -> Alignment:
    """The hybrid on the derived signals (steps 2-5 of the module docstring)."""
    span = float(reference.span_m)
    ev = gather_evidence(reference, test, ref, prior, search, method, p, details)
    fp, co = ev.fp, ev.co
    if method == "fingerprint":
        if not ev.fp_ok:
            return Alignment(False, method="fingerprint", details=details,
                             reason=fingerprint_reason(fp, p, ev.road_rms))
        return accepted(reference, fp.shift_m, reference.entry_m + fp.shift_m,
                        reference.exit_m + fp.shift_m, fingerprint_score(fp, p), "fingerprint", details)
    if ev.conflict and method == "auto":
        return _settle_conflict(reference, test, ref_fits, span, ev, p, details)
    guesses = coarse_guesses(ev, p)
    if not guesses:
        why = "no convincing alignment: " + fingerprint_reason(fp, p, ev.road_rms) + "; bridge signal " + (
            f"envelope peak {co.peak:.2f} < {p.env_min_peak}")
        return Alignment(False, method=method, details=details, reason=why)
    cands, reasons, failed, refused = kink_candidates(test, reference, ref_fits, guesses, ev.road_rms, p)
    fits, pick_reason, summary = pick_candidate(cands, reference, ev.fp_shift_m, co, p, refused)
    if summary:
        details["tr_candidates"] = summary
    tr_ok = fits is not None
    if tr_ok:
        source, _, _, d = next(c for c in cands if c[1] is fits)
        details.update(d)
        details["tr_guess"] = source
        if ev.fp_ok:
            dev = _dev_from_fingerprint(fits, reference, fp.shift_m)
            details["tr_fp_dev_m"] = dev
            kept = _fingerprint_stands(ev, fits, dev, p)
            if kept:
                details["tr_ok"] = False
                return _without_kinks(reference, test, ev, method, kept, p, details)
            if dev > p.fp_transient_tol_m:
                # the bridge itself contradicts the road fingerprint: the road has changed
                ev = dataclasses.replace(ev, fp_ok=False)
                details["fp_ok"] = False
                details["fp_rejected"] = f"bridge kinks {dev:.2f} m from the fingerprint's ends"
    else:
        details.update(failed)
    if not tr_ok and pick_reason:
        reasons.append(pick_reason)
        if ev.fp_ok:
            # kinks contradicting each other: the bridge signal does not confirm the fingerprint
            details["tr_ambiguous"] = pick_reason
    details["tr_ok"] = tr_ok
    if tr_ok:
        return _transient_result(reference, fits, ref_fits, span, ev, p, details)
    return _without_kinks(reference, test, ev, method, "; ".join(reasons), p, details)


def _settle_conflict(reference, test: WindowSignals, ref_fits: dict, span: float, ev: Evidence, p: AlignParams,
                     details: dict) -> Alignment:
    """An accepted road fingerprint and a strong bridge envelope more than ``fp_env_tol_m``
    apart: either may be off (a chance fingerprint; an envelope metres off under braking or
    acceleration), so kinks decide only around the fingerprint. Where they confirm it (within
    ``fp_transient_tol_m``), its ends; otherwise no event. Kinks sought around the envelope
    instead gave a pass 4.7 m off at score 0.81-0.94 (envelope suite seed 82, mixed: a light
    truck braking 13 -> 6 m/s over a 60 m span; the fingerprint was within 0.02 m)."""
    fp, co = ev.fp, ev.co
    cands, reasons, failed, _ = kink_candidates(test, reference, ref_fits, [("fingerprint", fp.shift_m, p.tr_search_fp_m)],
                                                ev.road_rms, p)
    fits, d = (cands[0][1], cands[0][3]) if cands else (None, failed)
    dev = _dev_from_fingerprint(fits, reference, fp.shift_m) if fits is not None else math.inf
    details.update(d)
    if fits is None or not dev <= p.fp_transient_tol_m:
        why = reasons[0] if fits is None else f"kinks {dev:.2f} m from its ends"
        details["tr_ok"] = False
        return Alignment(False, method="auto", details=details,
                         reason=(f"the road fingerprint ({fp.shift_m:+.2f} m, peak {fp.peak:.2f}) and the bridge "
                                 f"envelope ({co.shift_m:+.2f} m, peak {co.peak:.2f}) disagree and no kinks confirm "
                                 f"the fingerprint ({why})"))
    details.update(tr_guess="fingerprint", tr_ok=True, tr_fp_dev_m=dev, fp_ok=True,
                   fp_confirmed="by kinks against the bridge envelope")
    return _transient_result(reference, fits, ref_fits, span, dataclasses.replace(ev, fp_ok=True), p, details)


def _dev_from_fingerprint(fits: dict, reference, shift_m: float) -> float:
    """The larger distance of the kinks from the ends a fingerprint shift puts on the reference's."""
    return max(abs(fits["entry"].position_m - (reference.entry_m + shift_m)),
               abs(fits["exit"].position_m - (reference.exit_m + shift_m)))


def _transient_result(reference, fits: dict, ref_fits: dict, span: float, ev: Evidence, p: AlignParams,
                      details: dict) -> Alignment:
    """The kinks' ends; with an accepted fingerprint they agree with (within
    ``fp_transient_tol_m``), the fingerprint's: the kinks then confirm the bridge, the road
    places it. On the envelope suite (seeds 0-59, 778 such ends) the fingerprint's ends were
    0.009 / 0.040 / 0.120 m off (median / P95 / max), the kinks' 0.021 / 0.120 / 0.263 m."""
    score = transient_score(fits, ref_fits, span, p)
    if not ev.fp_ok:
        e, x = fits["entry"].position_m, fits["exit"].position_m
        return accepted(reference, 0.5 * ((e - reference.entry_m) + (x - reference.exit_m)), e, x, score,
                        "transient", details)
    details["tr_ends_from_fingerprint"] = ["entry", "exit"]
    shift = ev.fp.shift_m
    return accepted(reference, shift, reference.entry_m + shift, reference.exit_m + shift,
                    max(score, fingerprint_score(ev.fp, p)), "fingerprint+transient", details)


def _fingerprint_stands(ev: Evidence, fits: dict, dev: float, p: AlignParams) -> str:
    """Why an accepted fingerprint stands against kinks ``dev`` metres from its ends ("" when
    it does not). Kinks confirm a fingerprint, they overrule it only as evidence of the bridge:
    a STRONG fingerprint (same road, same path) is never overruled, kinks more than
    ``fp_strong_kink_tol_m`` from it are biased (a vehicle accelerating over the deck, a second
    vehicle's load on it); kinks further than ``fp_transient_tol_m`` that are not resolved
    (``tr_resolved_sharpness``: hardly a minimum of their own residual) are no evidence at all.
    Either way the fingerprint decides as when no kink is found (span-energy test unless strong)."""
    sharp = min_sharpness(fits)
    if ev.fp_strong and dev > p.fp_strong_kink_tol_m:
        return f"kinks {dev:.2f} m from a strong fingerprint's ends (> {p.fp_strong_kink_tol_m} m)"
    if dev > p.fp_transient_tol_m and not (sharp >= p.tr_resolved_sharpness):
        return (f"kinks {dev:.2f} m from the fingerprint's ends not resolved (sharpness {sharp:.3f} "
                f"< {p.tr_resolved_sharpness})")
    return ""


def _snippet_fingerprint_stands_alone(fp, p: AlignParams) -> bool:
    """A snippet's fingerprint decides alone at ``fp_snippet_alone_peak`` and
    ``fp_snippet_alone_clarity``, or at a lower peak (down to ``fp_snippet_min_peak``) with a
    clarity higher by ``fp_snippet_clarity_per_peak`` per unit of peak below: a snippet has few
    independent road samples, so chance peaks run high, but they have close rivals."""
    needed = p.fp_snippet_alone_clarity + p.fp_snippet_clarity_per_peak * max(0.0, p.fp_snippet_alone_peak - fp.peak)
    return bool(fp.peak >= p.fp_snippet_min_peak and fp.clarity >= needed)


def _without_kinks(reference, test: WindowSignals, ev: Evidence, method: str, reason: str, p: AlignParams,
                   details: dict) -> Alignment:
    """No kink candidate: the accepted fingerprint alone (auto), with bridge energy on the span
    unless strong; otherwise no alignment."""
    fp = ev.fp
    if ev.fp_ok and method == "auto" and details.get("fp_snippet"):
        # a snippet: fewer independent road samples, so alone only at a higher, clearer peak
        # (fp_snippet_alone_*: above the chance peaks of snippets of a resurfaced road); the
        # road then places the vehicle on the reference's deck (no span-energy test: a light
        # vehicle's du barely rises on a stiff deck, and the snippet has little road to compare)
        if not _snippet_fingerprint_stands_alone(fp, p):
            return Alignment(False, method="transient", details=details,
                             reason=f"bridge transient not convincing ({reason}); a snippet's fingerprint "
                                    f"(peak {fp.peak:.2f} / rival {fp.rival:.2f}) is not strong enough alone")
        details["transient_rejected"] = reason
        return accepted(reference, fp.shift_m, reference.entry_m + fp.shift_m,
                        reference.exit_m + fp.shift_m, fingerprint_score(fp, p), "fingerprint", details)
    if ev.fp_ok and method == "auto":
        details["transient_rejected"] = reason
        edge = snippet_edge_m(test, p) if details.get("fp_snippet") else 10.0
        ser = span_energy_ratio(test, reference.entry_m + fp.shift_m, reference.exit_m + fp.shift_m, edge_m=edge)
        details["span_energy_ratio"] = ser
        if not ev.fp_strong and not (ser >= p.fp_min_span_energy):
            return Alignment(False, method="fingerprint", details=details,
                             reason=f"road fingerprint matches but no bridge signal on the span "
                                    f"(du energy ratio {ser:.2f} < {p.fp_min_span_energy}); transient: {reason}")
        return accepted(reference, fp.shift_m, reference.entry_m + fp.shift_m,
                        reference.exit_m + fp.shift_m, fingerprint_score(fp, p), "fingerprint", details)
    return Alignment(False, method="transient", details=details,
                     reason=f"bridge transient not convincing ({reason}) and " + fingerprint_reason(fp, p, ev.road_rms))
