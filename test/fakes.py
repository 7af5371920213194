"""Shared test fakes: a simple, fast alignment callable for detector tests."""
from __future__ import annotations

import numpy as np
from scipy.signal import correlate

from vbi_ros.alignment import AlignConfig, Alignment, DistanceWindow
from vbi_ros.dsp.peaks import parabolic_offset


def ncc_align(reference, window: DistanceWindow, config: AlignConfig) -> Alignment:
    """A simple alignment for detector tests (moved from the detector's placeholder).

    The paper's method: normalised cross-correlation of the live D(x) with the reference's D
    over [entry - 5 m, exit + 5 m], shifts within ``prior_shift_m +- search_m``;
    entry = reference entry + shift (paper Sec. III-C). Score = peak correlation.
    """
    rw = reference.window
    step = window.step_m
    if abs(rw.step_m - step) > 1e-12:
        return Alignment(False, method="xcorr-placeholder", reason="reference grid step differs")
    seg = rw.slice_m(reference.entry_m - 5.0, reference.exit_m + 5.0)
    r = seg.subtraction
    d = window.subtraction
    n = r.size
    if d.size < n + 2:
        return Alignment(False, method="xcorr-placeholder", reason="window shorter than the signature")
    # live index of seg sample 0 for shift s: (seg.x0 + s - window.x0)/step
    base = (seg.x0_m + config.prior_shift_m - window.x0_m) / step
    lo = int(np.floor(base - config.search_m / step))
    hi = int(np.ceil(base + config.search_m / step))
    lo, hi = max(lo, 0), min(hi, d.size - n)
    if hi <= lo:
        return Alignment(False, method="xcorr-placeholder", reason="search range outside the window")
    rz = (r - r.mean()) / (np.linalg.norm(r - r.mean()) + 1e-30)
    num = correlate(d, rz, mode="valid", method="fft")
    cs = np.concatenate(([0.0], np.cumsum(d)))
    cs2 = np.concatenate(([0.0], np.cumsum(d * d)))
    s1 = cs[n:] - cs[:-n]
    s2 = cs2[n:] - cs2[:-n]
    var = np.maximum(s2 - s1 * s1 / n, 1e-30)
    ncc = num / np.sqrt(var)
    ncc = ncc[lo:hi + 1]
    i = int(np.argmax(ncc))
    idx = lo + i + parabolic_offset(ncc, i)
    shift = window.x0_m + idx * step - seg.x0_m
    score = float(np.clip(ncc[i], 0.0, 1.0))
    return Alignment(True, reference.entry_m + shift, reference.exit_m + shift, shift, score,
                     "xcorr-placeholder", "")
