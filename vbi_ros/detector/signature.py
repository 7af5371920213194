"""Signature fallback: the paper's cross-correlation of D with the reference (Sec. III-C,
Fig. 11), taken only when it is unambiguous.

When the hybrid alignment (road fingerprint + bridge kinks) is not convincing — a short
recording with no road for a fingerprint and too little for the kink filters, say — the
subtraction D = S1 - S2 of the window is correlated with the reference's D over
[entry - 5 m, exit + 5 m] (Eq. 12: D is zero off the bridge, so only the bridge's own response
takes part), normalised PER LAG (rho in [-1, 1], independent of how much energy the window holds
there). D depends on speed and on the road, so a high, unrivalled peak only occurs when the
pass repeats the reference's response: then the shift is as good as the peak is sharp. Accepted
when rho >= ``MIN_RHO`` and every lag beyond the main lobe (and more than ``RIVAL_M`` away) stays
below rho - max(``MIN_GAP``, 2 (1 - rho)) (a periodic D has rival lobes: the gap must exceed the
mismatch);
``method`` "signature", ``details["sig_rho"]``, ``details["sig_sigma_m"]`` (1-sigma of the shift
from the peak's curvature and rho).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from vbi_ros.alignment import Alignment
from vbi_ros.alignment.cache import synchronised_reference

MIN_RHO = 0.9
MIN_GAP = 0.15        # the best rival lobe stays this far (and 2 x (1 - rho)) below the peak
RIVAL_M = 1.0


def signature_align(reference, window, config, previous: Alignment | None = None) -> Alignment:
    """The signature correlation, or ``previous`` (the hybrid's verdict) when not unambiguous."""
    prev = previous if previous is not None else Alignment(False, method="signature", reason="not tried")
    # the reference's D synchronised like the window's (an adopted wheelbase re-shifts both rears)
    rw = synchronised_reference(reference, float(config.wheelbase_m))
    if abs(rw.step_m - window.step_m) > 1e-12:
        return prev
    rx = rw.x_m
    core = (rx >= reference.entry_m - 5.0) & (rx <= reference.exit_m + 5.0)
    r = np.asarray(rw.subtraction, float)[core]
    t = np.asarray(window.subtraction, float)
    if r.size < 50 or t.size < r.size or np.mean(np.isfinite(r)) < 0.9:
        return prev
    from scipy.signal import fftconvolve   # late: only when the hybrid alignment gave up

    t = np.nan_to_num(t)
    r = np.nan_to_num(r - np.nanmean(r))
    num = fftconvolve(t, r[::-1], mode="valid")             # lag k: t[k:k+n] . r
    ones = np.ones(r.size)
    s1 = fftconvolve(t, ones, mode="valid")
    s2 = fftconvolve(t * t, ones, mode="valid")
    var_t = np.maximum(s2 - s1 * s1 / r.size, 0.0)
    den = np.sqrt(var_t * float(np.sum(r * r)))
    rho = np.where(den > 1e-30, num / np.where(den > 0, den, 1.0), 0.0)
    shifts = window.x0_m + np.arange(rho.size) * window.step_m - rx[core][0]
    prior, search = float(config.prior_shift_m), float(config.search_m)
    ok = (shifts >= prior - search) & (shifts <= prior + search)
    if not ok.any():
        return prev
    rho = np.where(ok, rho, -1.0)
    k = int(np.argmax(rho))
    peak = float(rho[k])
    lo_k, hi_k = k, k                  # the main lobe: down to its first minimum on each side
    while lo_k > 0 and rho[lo_k - 1] <= rho[lo_k]:
        lo_k -= 1
    while hi_k < rho.size - 1 and rho[hi_k + 1] <= rho[hi_k]:
        hi_k += 1
    far = (np.abs(shifts - shifts[k]) > RIVAL_M) & ((np.arange(rho.size) < lo_k) | (np.arange(rho.size) > hi_k))
    rival = float(rho[far & ok].max()) if (far & ok).any() else 0.0
    details = dict(prev.details or {}, sig_rho=peak, sig_rival=rival,
                   hybrid_reason=prev.reason)
    if not (peak >= MIN_RHO and rival <= peak - max(MIN_GAP, 2.0 * (1.0 - peak))) or k in (0, rho.size - 1):
        return dataclasses.replace(prev, details=details)
    y0, y1, y2 = rho[k - 1], rho[k], rho[k + 1]
    curv = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / curv if curv < 0 else 0.0
    shift = float(shifts[k] + frac * window.step_m)
    # 1-sigma: where the peak falls by (1 - rho) (the mismatch level) on its parabola
    drop = max(1.0 - peak, 1e-4)
    sig = math.sqrt(2.0 * drop / max(-curv, 1e-12)) * window.step_m if curv < 0 else float("inf")
    details.update(sig_shift_m=shift, sig_sigma_m=sig)
    return Alignment(True, reference.entry_m + shift, reference.exit_m + shift, shift, peak,
                     "signature", "", details)
