"""The paper's method (Section III-C, Fig. 11): the shift is the peak of the cross-correlation
of the live D(x) = S1 - S2 (Eq. 12) with the reference's D; ends = reference ends + shift. The
baseline of the sweep (``method="paper"``)."""
from __future__ import annotations

import numpy as np

from vbi_ros.alignment.types import AlignConfig, Alignment
from vbi_ros.dsp.window import DistanceWindow

__all__ = ["paper_xcorr_align"]

_DEFAULT = AlignConfig()


def paper_xcorr_align(reference, window: DistanceWindow, config: AlignConfig = _DEFAULT) -> Alignment:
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
