"""Road-fingerprint evidence (pipeline step 2).

p(x) = (u_1 + u_2)/2 band-passed to 0.1-1 cycles/m (wavelengths that survive 0.2 m of lateral
wander) and high-passed at 3 Hz (the inversion is least exact near the body anti-resonance) is
correlated with the reference's (normalised per lag; bridge span and window edges masked):
accepted when rho >= 0.5, rho / best rival > 1.5 m away >= 1.4 and the road has texture;
"strong" at rho >= 0.65 and x1.7.

A short recording (a telematics snippet, [entry - 10 m, exit + 10 m]) has too little road off
the span for that: when the window's road outside the span margins and edge tapers is shorter
than the 30 m overlap, the profile is correlated over the whole window, the span included (the
deck carries the same road; its deflection is a small, smooth addition), with edges tapered
over one period of the high-pass corner (v / ``fp_highpass_hz``, the deconvolution's start-up)
and the overlap required shortened to what the window holds. Such a fingerprint only places the
kink search: :mod:`.hybrid` never accepts it alone.
"""
from __future__ import annotations

import math

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import WindowSignals
from vbi_ros.dsp.fingerprint import bandpass, fingerprint_shift

__all__ = ["edge_weight", "fingerprint_reason", "is_snippet", "fingerprint_score", "road_fingerprint", "road_texture_rms", "snippet_edge_m",
           "span_mask"]


def edge_weight(n: int, edge: int) -> np.ndarray:
    w = np.ones(n)
    e = min(edge, n // 3)
    if e > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(e) / e)
        w[:e] = ramp
        w[n - e:] = ramp[::-1]
    return w


def span_mask(x: np.ndarray, a: float, b: float, margin: float) -> np.ndarray:
    return ~((x > a - margin) & (x < b + margin))


MIN_OVERLAP_M = 30.0
SNIPPET_MIN_OVERLAP_M = 10.0


def snippet_edge_m(test: WindowSignals, p: AlignParams) -> float:
    return float(np.clip(test.speed_mps / max(p.fp_highpass_hz, 1e-3), 2.0, p.fp_edge_m))


def is_snippet(test: WindowSignals, reference, p: AlignParams) -> bool:
    """Too little road off the span (and its margins and edge tapers) for the masked fingerprint."""
    length = len(test.x) * test.step_m
    road = length - 2.0 * p.fp_edge_m - (float(reference.span_m) + 2.0 * p.fp_span_margin_m)
    return road < MIN_OVERLAP_M


def _snippet_fingerprint(test: WindowSignals, ref: WindowSignals, prior: float, search: float, p: AlignParams):
    edge_m = snippet_edge_m(test, p)
    tmask = edge_weight(len(test.x), int(round(edge_m / test.step_m)))
    overlap = min(MIN_OVERLAP_M, 0.8 * float(np.sum(tmask)) * test.step_m)
    if overlap < SNIPPET_MIN_OVERLAP_M:
        return fingerprint_shift(test.profile[:0], test.x0_m, ref.profile, ref.x0_m, test.step_m)
    return fingerprint_shift(test.profile, test.x0_m, ref.profile, ref.x0_m, test.step_m,
                             test_mask=tmask, ref_mask=None, lo_cpm=p.fp_lo_cpm, hi_cpm=p.fp_hi_cpm,
                             search=(prior - search, prior + search), min_overlap_m=overlap)


def road_fingerprint(test: WindowSignals, ref: WindowSignals, reference, prior: float, search: float,
                 p: AlignParams):
    """Two passes: mask the reference span, then also the test span at the first shift (a
    snippet: one pass over the whole window, see the module docstring)."""
    if is_snippet(test, reference, p):
        return _snippet_fingerprint(test, ref, prior, search, p)
    rx, tx = ref.x, test.x
    edge = int(round(p.fp_edge_m / test.step_m))
    mg = p.fp_span_margin_m
    rmask = edge_weight(len(rx), edge) * span_mask(rx, reference.entry_m, reference.exit_m, mg)
    tmask = edge_weight(len(tx), edge)
    res = None
    for _ in range(2):
        res = fingerprint_shift(test.profile, test.x0_m, ref.profile, ref.x0_m, test.step_m,
                                test_mask=tmask, ref_mask=rmask, lo_cpm=p.fp_lo_cpm,
                                hi_cpm=p.fp_hi_cpm, search=(prior - search, prior + search),
                                min_overlap_m=MIN_OVERLAP_M)
        if not math.isfinite(res.shift_m):
            return res
        tmask = edge_weight(len(tx), edge) * span_mask(
            tx, reference.entry_m + res.shift_m, reference.exit_m + res.shift_m, mg)
    return res


def road_texture_rms(sig: WindowSignals, reference, shift: float, p: AlignParams, snippet: bool = False) -> float:
    """RMS of the band-passed road profile away from the bridge and the window edges (a
    snippet: over the whole window but its edges, the span included); NaN when fewer than 100
    samples are left to measure it on."""
    x = sig.x
    edge = snippet_edge_m(sig, p) if snippet else p.fp_edge_m
    m = (x > x[0] + edge) & (x < x[-1] - edge)
    if not snippet:
        m &= span_mask(x, reference.entry_m + shift, reference.exit_m + shift, p.fp_span_margin_m + 10.0)
    if np.count_nonzero(m) < 100:
        return float("nan")
    b = bandpass(sig.profile, sig.step_m, p.fp_lo_cpm, p.fp_hi_cpm)
    return float(np.sqrt(np.mean(b[m] ** 2)))


def fingerprint_reason(fp, p: AlignParams, road_rms: float | None = None) -> str:
    if road_rms is not None and road_rms < p.fp_min_road_rms_m:
        return f"no road texture for a fingerprint (rms {road_rms * 1e3:.3f} mm)"
    if fp is None:
        return "fingerprint not tried"
    if not math.isfinite(fp.shift_m):
        return "fingerprint: no overlap"
    return f"fingerprint peak {fp.peak:.2f} / rival {fp.rival:.2f} (needs >= {p.fp_min_peak} and x{p.fp_min_clarity})"


def fingerprint_score(fp, p: AlignParams) -> float:
    """0.5 at the acceptance thresholds, towards 1 for a high, unrivalled peak."""
    a = np.clip((fp.peak - p.fp_min_peak) / max(1.0 - p.fp_min_peak, 1e-9), 0, 1)
    b = np.clip((fp.clarity - p.fp_min_clarity) / (2.0 * p.fp_min_clarity), 0, 1)
    return float(0.5 + 0.25 * a + 0.25 * b)
