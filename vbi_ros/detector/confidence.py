"""Calibrated confidence of an aligned pass: each end's 1-sigma, its score, or abstention.

Fed by the :class:`vbi_ros.dsp.window.Alignment` (its ``details``) and the live window.

* ``uncertainty_m`` (1-sigma of that end's position, metres) adds in quadrature
  - the end's own fit: the kink fit's curvature sigma (``tr_<end>_sigma_m``) when the kink was
    resolved; the other end's plus the span's sigma (:func:`span_sigma_m`: the odometer scale
    uncertainty over the span and the reference's span sigma, in quadrature) when that end came
    from the reference span (:func:`vbi_ros.alignment.kinks.single_end`) or its kink does not
    place it (:func:`_resolved`: no finite sigma, a slope jump outside
    ``min/max_slope_ratio`` x the reference's, or -- kinks alone on a textured road -- weaker than
    ``min_kink_sharpness``); the one end left must then be as sharp as a single end
    (``min_kink_sharpness``, :func:`vbi_ros.alignment.kinks.single_end`), else 0.5 m (no event);
    the signature correlation's (``sig_sigma_m``) when it decided;
    the fingerprint's (``fp_sigma_base_m`` + ``fp_sigma_slope_m`` (1 - peak correlation)) when
    the fingerprint alone decided, or placed the ends the kinks confirmed
    (``tr_ends_from_fingerprint``, :func:`vbi_ros.alignment.hybrid._transient_result`);
  - the sampling resolution: the distance between two IMU samples, v / fs, over sqrt(12);
  - the span disagreement: the fitted span minus the reference's (split over both ends);
  - the disagreement of independent evidence: the kinks' shift minus the accepted fingerprint's
    (or minus a clear fingerprint the kinks overruled: the alignment then trusts the kinks, but
    the two still disagree by that much).
    (The bridge envelope's coarse shift is recorded in the parts but not used: on the envelope
    suite it was metres off on correct passes under braking, acceleration and soft bridges,
    while every wrong pass it flagged also had unresolved kinks, which the fit term catches);
  - a vehicle mismatch the detector measured but was not told (:mod:`.vehicle_check`): a
    wheelbase W measured where W0 is configured leaves the rear axle's grid |W - W0| off, and
    the kinks of both axles take part in each end, so the end is biased by up to that much:
    |W - W0| / sqrt(12) (uniform over the misregistration); when the detector synchronised
    with the measured W instead (``adopt_measured_wheelbase``), the wheelbase is right to
    centimetres but the half-car model the wheel inputs are computed with is still not this
    vehicle's: its axle response leads or lags the real one, which moves the end by the speed
    on the bridge times that delay, max(``adopted_wheelbase_sigma_m``, v x
    ``adopted_model_sigma_s``) (on the envelope's untold car, truck and bus the error grew with
    speed: P90 0.06-0.08 m below 10 m/s, 0.16-0.19 m at 14-18 m/s);
  - a floor ``floor_m``;
  multiplied by ``sigma_scale`` (fitted on the envelope suite: |error| / sigma ~ N(0, 1)).
* ``score`` = P(|error| <= 0.3 m) = erf(0.3 / (sqrt(2) sigma)) x (1 - ``p_gross``), ``p_gross``
  the probability of a gross mismatch (a wrong lock) given how the evidence agrees: the
  calibration on the envelope suite (README: reliability table) holds the constants.
* **Abstention**: a pass whose larger end uncertainty exceeds ``max_uncertainty_m`` or whose
  score falls below ``min_event_score`` yields no event, with a reason (the detector counts it
  as ``passes_abstained``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vbi_ros.validation import require_non_negative, require_positive

WITHIN_M = 0.3


@dataclass(frozen=True)
class ConfidenceConfig:
    """Constants of :func:`assess` (the module docstring gives each rule); calibrated on the
    envelope suite (bench/bench_envelope.py). The detector's ``confidence`` section (config file
    ``confidence:``, ROS parameters ``confidence.<name>``)."""

    floor_m: float = 0.015
    sigma_scale: float = 1.0
    fp_sigma_base_m: float = 0.02        # fingerprint alone: base + slope x (1 - peak correlation)
    fp_sigma_slope_m: float = 0.25
    span_weight: float = 1.0
    p_gross_base: float = 0.01
    p_gross_single_end: float = 0.05     # one kink vanished: the other end from the span
    max_uncertainty_m: float = 0.25
    min_kink_sharpness: float = 0.02     # textured road, kinks alone: a resolved kink (the single end's rule)
    min_smooth_kink_sharpness: float = 0.002  # smooth road, kinks alone: below this a kink is flat
    textured_road_rms_m: float = 5e-5    # road texture above this (AlignParams.fp_min_road_rms_m)
    min_slope_ratio: float = 0.2         # a kink's slope jump over the reference's (AlignParams.tr_slope_ratio_min/max)
    max_slope_ratio: float = 4.0
    min_event_score: float = 0.5
    odometer_scale_sigma: float = 0.003  # one end carried by the span: the odometer scale's 1-sigma over it
    reference_span_sigma_m: float = 0.005  # ... and the reference span's (surveyed: a few mm)
    adopted_wheelbase_sigma_m: float = 0.08  # synchronised with a measured wheelbase (vehicle not told) ...
    adopted_model_sigma_s: float = 0.008     # ... at least the speed x this delay of the untold half-car

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid field."""
        where = "detector.confidence"
        require_positive(self, where, ("sigma_scale", "max_uncertainty_m"))
        require_non_negative(self, where, ("floor_m", "fp_sigma_base_m", "fp_sigma_slope_m", "span_weight",
                                           "min_kink_sharpness", "min_smooth_kink_sharpness",
                                           "textured_road_rms_m", "min_slope_ratio",
                                           "odometer_scale_sigma", "reference_span_sigma_m",
                                           "adopted_wheelbase_sigma_m", "adopted_model_sigma_s"))
        for name in ("p_gross_base", "p_gross_single_end", "min_event_score"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"{where}.{name} must be in [0, 1], got {value!r}")
        if not self.max_slope_ratio > self.min_slope_ratio:
            raise ValueError(f"{where}.max_slope_ratio must be > min_slope_ratio ({self.min_slope_ratio!r}), "
                             f"got {self.max_slope_ratio!r}")


@dataclass(frozen=True)
class Confidence:
    entry_sigma_m: float
    exit_sigma_m: float
    entry_score: float
    exit_score: float
    p_gross: float
    abstain_reason: str = ""           # non-empty: no event
    parts: dict | None = None          # the contributions (for logs and calibration)


def _num(d: dict, key: str, default: float = float("nan")) -> float:
    v = d.get(key, default)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return default
    return v


def _resolved(d: dict, end: str, sigma_m: float, method: str, c: ConfidenceConfig) -> bool:
    """Whether an end's kink places it. The curvature sigma is local: it says how well a minimum
    is placed, not whether it is the bridge's kink. On a road with texture the road cancellation
    leaves a residual in du whose wiggles make weak kinks anywhere (envelope suite, seeds 10-14:
    four false pairs on bridge-free road and two pairs 1.1 m off, every kink sharpness <= 0.017),
    so there, with kinks alone (no fingerprint), a kink must be as sharp as a single end needs
    (``min_kink_sharpness``); a weaker one is carried by the other end and the span. On a smooth
    road du is sensor noise only and a weak kink still places its end, down to
    ``min_smooth_kink_sharpness``: a residual rising less than that 5 cm off its optimum is flat,
    not a kink (envelope suite seed 27, mixed: a smooth-road pair 0.77 m off at score 0.99 had
    an entry kink of 0.0014; the weakest correct smooth-road kink seen, the bootstrap bench's
    BR3, 0.004)."""
    if not (math.isfinite(sigma_m) and sigma_m < 1.0):
        return False
    ratio = _num(d, f"tr_{end}_slope_ratio")
    if math.isfinite(ratio) and not (c.min_slope_ratio <= ratio <= c.max_slope_ratio):
        return False        # the refined kink is not of the bridge's sign and size (the reference's)
    sharp = _num(d, f"tr_{end}_sharpness")
    textured = _num(d, "road_rms_m", 0.0) >= c.textured_road_rms_m
    if method != "transient" or not math.isfinite(sharp):
        return True
    return not sharp < (c.min_kink_sharpness if textured else c.min_smooth_kink_sharpness)


def span_sigma_m(span_ref_m: float, reference, c: ConfidenceConfig) -> float:
    """1-sigma of the reference span carried into a pass: the odometer's scale uncertainty over
    the span (``odometer_scale_sigma``) and the reference's own span sigma (``meta``
    ``span_sigma_m`` when the reference has one, else ``reference_span_sigma_m``), in quadrature."""
    meta = getattr(reference, "meta", None)
    ref_sig = _num(meta, "span_sigma_m") if isinstance(meta, dict) else float("nan")
    ref_sig = ref_sig if math.isfinite(ref_sig) and ref_sig >= 0 else c.reference_span_sigma_m
    return math.hypot(abs(span_ref_m) * c.odometer_scale_sigma, ref_sig)


def _carried(kink_sigma_m: float, entry_carried: bool, span_ref_m: float, reference, d: dict,
             c: ConfidenceConfig, parts: dict) -> tuple[float, float]:
    """(entry, exit) fit sigmas when one kink places its end and the other end is carried by the
    span: the kink's sigma, and for the carried end that plus the span's in quadrature. The one
    end left must be as sharp as a single end (``min_kink_sharpness``,
    :func:`vbi_ros.alignment.kinks.single_end`), else 0.5 m (no event)."""
    kept = "exit" if entry_carried else "entry"
    if not _num(d, f"tr_{kept}_sharpness", 1.0) >= c.min_kink_sharpness:
        return 0.5, 0.5
    s_span = span_sigma_m(span_ref_m, reference, c)
    parts["span_sigma_m"] = s_span
    carried = math.hypot(kink_sigma_m, s_span)
    return (carried, kink_sigma_m) if entry_carried else (kink_sigma_m, carried)


def _fp_sigma(d: dict, c: ConfidenceConfig) -> float:
    """1-sigma of the fingerprint's ends: ``fp_sigma_base_m`` + ``fp_sigma_slope_m`` (1 - peak)."""
    return c.fp_sigma_base_m + c.fp_sigma_slope_m * (1.0 - float(np.clip(_num(d, "fp_peak", 0.5), 0.0, 1.0)))


def _fp_clear(d: dict) -> bool:
    """A fingerprint peak that would be accepted on its own (vbi_ros.alignment's thresholds)."""
    peak, rival = _num(d, "fp_peak", 0.0), _num(d, "fp_rival", 1.0)
    return peak >= 0.5 and (rival <= 0 or peak / rival >= 1.4)


def _frame(d: dict, window) -> tuple[float, float]:
    """(k, x0): the alignment resampled the window by k (odometer scale, ``scale_correction``)
    and mapped its ends back by x0 + (w - x0) k; the fingerprint's shift and the reference's
    span are in the resampled metres."""
    k = _num(d, "scale_correction", 1.0)
    k = k if math.isfinite(k) and k > 0 and abs(k - 1.0) > 2e-4 else 1.0
    try:
        x0 = float(window.x0_m)
    except (AttributeError, TypeError, ValueError):
        x0, k = 0.0, 1.0
    return k, x0


def _bridge_speed_and_resolution(window, entry_m: float, exit_m: float) -> tuple[float, float]:
    """(Median speed on the bridge, 0 when unknown; the distance travelled at it between two IMU
    samples there, over sqrt(12), 0 when unknown)."""
    try:                                   # the window is only a helper here
        x = window.x_m
        sel = (x >= entry_m) & (x <= exit_m)
    except (ValueError, IndexError, TypeError, AttributeError):
        return 0.0, 0.0
    try:
        v = float(np.nanmedian(np.asarray(window.speed_mps)[sel])) if np.any(sel) else float("nan")
    except (ValueError, IndexError, TypeError, AttributeError):
        v = float("nan")
    v = max(v, 0.0) if math.isfinite(v) else 0.0
    try:
        st = np.unique(np.asarray(window.stamp_ns[sel], np.int64))
        res = v * float(np.median(np.diff(st))) * 1e-9 / math.sqrt(12.0) if st.size >= 3 else 0.0
    except (ValueError, IndexError, TypeError, AttributeError):
        res = 0.0
    return v, res


def assess(alignment, reference, window, config: ConfidenceConfig = ConfidenceConfig(),
           wheelbase_mismatch_m: float = 0.0, wheelbase_adopted: bool = False) -> Confidence:
    """Per-end sigma, score and the abstention verdict of an accepted alignment
    (``wheelbase_mismatch_m``: measured minus configured wheelbase, when the detector measured
    one that does not match; ``wheelbase_adopted``: the alignment synchronised with the
    measured one)."""
    c = config
    d = alignment.details if isinstance(alignment.details, dict) else {}
    method = str(alignment.method)
    span_ref = float(reference.exit_m - reference.entry_m)
    shift = float(alignment.shift_m)
    parts: dict = {}
    single = False
    k, x0 = _frame(d, window)
    if "transient" in method:
        se, sx = _num(d, "tr_entry_sigma_m"), _num(d, "tr_exit_sigma_m")
        span_fit = float(alignment.exit_m - alignment.entry_m)
        dspan = abs(span_fit - span_ref * k)             # the reference's span in the window's metres
        ok_e, ok_x = _resolved(d, "entry", se, method, c), _resolved(d, "exit", sx, method, c)
        from_fp = d.get("tr_ends_from_fingerprint") or ()
        if from_fp:
            se = sx = _fp_sigma(d, c)    # the ends of the accepted fingerprint the kinks confirmed
        elif not (ok_e or ok_x):
            se = sx = 0.5
        elif not (ok_e and ok_x):
            single = True
            se, sx = _carried(se if ok_e else sx, not ok_e, span_ref, reference, d, c, parts)
        span_term = c.span_weight * dspan / 2.0
        parts.update(fit_entry_m=se, fit_exit_m=sx, span_dev_m=dspan)
    elif method == "signature":             # vbi_ros.detector.signature: the paper's xcorr of D
        se = sx = _num(d, "sig_sigma_m", 0.5)
        span_term = 0.0
        parts.update(fit_entry_m=se, fit_exit_m=sx)
    else:                                   # the fingerprint alone
        se = sx = _fp_sigma(d, c)
        span_term = 0.0
        parts.update(fit_entry_m=se, fit_exit_m=sx)
    dis = 0.0
    if d.get("fp_ok") and "transient" in method and math.isfinite(_num(d, "fp_shift_m")):
        # two independent fine estimates, the fingerprint's ends mapped to the window's metres
        fp_sh = _num(d, "fp_shift_m")
        fe, fx = (x0 + (reference.entry_m + fp_sh - x0) * k, x0 + (reference.exit_m + fp_sh - x0) * k)
        dis = max(abs(float(alignment.entry_m) - fe), abs(float(alignment.exit_m) - fx))
        parts["fp_dev_m"] = dis
    elif "transient" in method and math.isfinite(_num(d, "tr_fp_dev_m")) and _fp_clear(d):
        # the kinks overruled a clear fingerprint: the two still disagree by that much
        dis = _num(d, "tr_fp_dev_m")
        parts["fp_overruled_dev_m"] = dis
    if math.isfinite(_num(d, "env_shift_m")):
        parts["env_dev_m"] = abs(shift - _num(d, "env_shift_m"))   # recorded, not used (see above)
    v, res = _bridge_speed_and_resolution(window, float(alignment.entry_m), float(alignment.exit_m))
    parts["resolution_m"] = res
    if wheelbase_adopted:
        veh = max(c.adopted_wheelbase_sigma_m, v * c.adopted_model_sigma_s)
    else:
        veh = abs(float(wheelbase_mismatch_m)) / math.sqrt(12.0) if math.isfinite(wheelbase_mismatch_m) else 0.0
    if veh > 0.0:
        parts["vehicle_mismatch_m"] = veh
    common = span_term ** 2 + dis ** 2 + res ** 2 + veh ** 2 + c.floor_m ** 2
    sig_e = c.sigma_scale * math.sqrt(se ** 2 + common)
    sig_x = c.sigma_scale * math.sqrt(sx ** 2 + common)
    if "fingerprint+" in method and "fp_dev_m" in parts:
        # an accepted fingerprint bounds the ends: its own sigma plus how far they lie from its
        # ends (0 where it placed them; the better of the two bounds)
        s_fp = c.sigma_scale * math.hypot(_fp_sigma(d, c), parts["fp_dev_m"], res, veh, c.floor_m)
        parts["fp_bound_m"] = s_fp
        sig_e, sig_x = min(sig_e, s_fp), min(sig_x, s_fp)
        if s_fp <= max(sig_e, sig_x):
            single = False               # the fingerprint places both ends: no span assumption
    p_gross = c.p_gross_base + (c.p_gross_single_end if single else 0.0)
    p_gross = min(p_gross, 1.0)

    def score(sig: float) -> float:
        return float(math.erf(WITHIN_M / (math.sqrt(2.0) * max(sig, 1e-6))) * (1.0 - p_gross))

    s_e, s_x = score(sig_e), score(sig_x)
    why = ""
    worst = max(sig_e, sig_x)
    if not math.isfinite(worst) or worst > c.max_uncertainty_m:
        why = f"end uncertainty {worst:.2f} m > {c.max_uncertainty_m:g} m ({method})"
    elif min(s_e, s_x) < c.min_event_score:
        why = f"confidence {min(s_e, s_x):.2f} < {c.min_event_score:g} ({method}, gross-mismatch risk {p_gross:.2f})"
    return Confidence(sig_e, sig_x, s_e, s_x, p_gross, why, parts)
