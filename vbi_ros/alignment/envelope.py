"""Bridge-signal envelope evidence (pipeline step 3): the coarse shift of the bridge.

The smoothed log-energy of du in 6-40 Hz (temporal, so the response scales with speed; the
bridge's own band) is correlated with the reference's over its span +- 8 m.
"""
from __future__ import annotations

import numpy as np

from vbi_ros.alignment.fingerprint import edge_weight, span_mask
from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import WindowSignals
from vbi_ros.dsp.fingerprint import bandpass, fingerprint_shift

__all__ = ["coarse_envelope", "log_envelope"]


def log_envelope(du: np.ndarray, step_m: float, speed_mps: float, p: AlignParams,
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


def coarse_envelope(test: WindowSignals, ref: WindowSignals, reference, prior: float, search: float,
                     p: AlignParams):
    """Coarse shift from the bridge signal alone: correlate du log-energy envelopes."""
    rx = ref.x
    rmask = (~span_mask(rx, reference.entry_m, reference.exit_m, p.env_margin_m)).astype(float)
    edge = int(round(p.fp_edge_m / test.step_m))
    tmask = edge_weight(len(test.x), edge)
    band = (p.co_lo_hz, p.co_hi_hz)
    te = log_envelope(test.du_env, test.step_m, test.speed_mps, p, band)
    re_ = log_envelope(ref.du_env, ref.step_m, ref.speed_mps, p, band)
    return fingerprint_shift(te, test.x0_m, re_, ref.x0_m, test.step_m,
                             test_mask=tmask, ref_mask=rmask, lo_cpm=0.004, hi_cpm=2.0,
                             search=(prior - search, prior + search),
                             min_overlap_m=reference.span_m, exclusion_m=10.0)
