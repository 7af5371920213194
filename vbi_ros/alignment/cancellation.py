"""Road cancellation figures of an aligned window (diagnostics, dB)."""
from __future__ import annotations

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.types import Alignment
from vbi_ros.alignment.wheel_inputs import WindowSignals, clean_window
from vbi_ros.dsp.fingerprint import bandpass
from vbi_ros.dsp.window import DistanceWindow

__all__ = ["road_cancellation"]


def road_cancellation(awin: DistanceWindow, test: WindowSignals, reference, al: Alignment, prior: float,
                       p: AlignParams, details: dict) -> None:
    """``road_cancellation_db``: -10 log10 of the du / u_1 power (the wheel inputs with the
    identified rear axle, i.e. the equalisation the alignment uses) and
    ``road_cancellation_plain_db``: 10 log10 P(S1) / P(S1 - S2) of the plain subtraction, both
    in the axle-hop band 5-40 Hz over the window off the bridge (|x - end| > ``cancel_margin_m``
    around the aligned ends, else the best guess) and away from the window edges (dB)."""
    if al.ok:
        e, src = al.entry_m, "aligned"
    elif details.get("fp_ok"):
        e, src = reference.entry_m + details["fp_shift_m"], "fingerprint"
    elif details.get("env_ok"):
        e, src = reference.entry_m + details["env_shift_m"], "envelope"
    else:
        e, src = reference.entry_m + prior, "prior"
    x_ = e + reference.span_m
    mg = p.cancel_margin_m
    v = max(test.speed_mps, 0.5)
    lo, hi = 5.0 / v, min(40.0 / v, 0.4 / test.step_m)
    x = test.x
    m = ((x < e - mg) | (x > x_ + mg)) & (x > x[0] + p.fp_edge_m) & (x < x[-1] - p.fp_edge_m)
    details["road_cancellation_ends"] = src
    if np.count_nonzero(m) * test.step_m < 10.0:
        details.update(road_cancellation_db=float("nan"), road_cancellation_plain_db=float("nan"))
        return
    b1 = bandpass(test.u1_env, test.step_m, lo, hi)
    bd = bandpass(test.du_env, test.step_m, lo, hi)
    res = float(np.mean(bd[m] ** 2) / max(np.mean(b1[m] ** 2), 1e-300))
    f, r, _, _ = clean_window(awin)
    xw = awin.x_m
    mw = np.interp(xw, x, m.astype(float), left=0.0, right=0.0) > 0.5
    s1 = bandpass(f, awin.step_m, lo, hi)
    sd = bandpass(f - r, awin.step_m, lo, hi)
    plain = float(np.mean(s1[mw] ** 2) / max(np.mean(sd[mw] ** 2), 1e-300))
    details.update(road_cancellation_db=float(-10.0 * np.log10(max(res, 1e-30))),
                   road_cancellation_plain_db=float(10.0 * np.log10(max(plain, 1e-30))))
