"""Road-fingerprint evidence (pipeline step 2).

p(x) = (u_1 + u_2)/2 band-passed to 0.1-1 cycles/m (wavelengths that survive 0.2 m of lateral
wander) and high-passed at 3 Hz (the inversion is least exact near the body anti-resonance) is
correlated with the reference's (normalised per lag; bridge span and window edges masked):
accepted when rho >= 0.5, rho / best rival > 1.5 m away >= 1.4 and the road has texture;
"strong" at rho >= 0.65 and x1.7.
"""
from __future__ import annotations

import math

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import WindowSignals
from vbi_ros.dsp.fingerprint import bandpass, fingerprint_shift

__all__ = ["edge_weight", "fingerprint_reason", "fingerprint_score", "road_fingerprint", "road_texture_rms",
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


def road_fingerprint(test: WindowSignals, ref: WindowSignals, reference, prior: float, search: float,
                 p: AlignParams):
    """Two passes: mask the reference span, then also the test span at the first shift."""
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
                                min_overlap_m=30.0)
        if not math.isfinite(res.shift_m):
            return res
        tmask = edge_weight(len(tx), edge) * span_mask(
            tx, reference.entry_m + res.shift_m, reference.exit_m + res.shift_m, mg)
    return res


def road_texture_rms(sig: WindowSignals, reference, shift: float, p: AlignParams) -> float:
    """RMS of the band-passed road profile away from the bridge and the window edges."""
    x = sig.x
    edge = p.fp_edge_m
    m = (span_mask(x, reference.entry_m + shift, reference.exit_m + shift, p.fp_span_margin_m + 10.0)
         & (x > x[0] + edge) & (x < x[-1] - edge))
    if np.count_nonzero(m) < 100:
        return 0.0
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
