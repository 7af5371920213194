"""Wheel inputs of a window (pipeline step 1): both axles inverted through the half-car.

Both axle accelerations, put on a uniform TIME grid (the half-car is time-invariant, so any
speed profile works), are inverted through the 2x2 transfer matrix of Eqs. 1-4,
H(w) = -w^2 [(K + iwC - w^2 M)^-1 B]_axles, to the wheel inputs u_1, u_2 (Eqs. 8-9) and mapped
back to each axle's own position (:func:`vbi_ros.dsp.fingerprint.wheel_inputs_multi`). With
the same wheel path u_1(x) - u_2(x) = du(x) is identically zero off the bridge.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.dsp.fingerprint import wheel_inputs_multi
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

__all__ = ["WindowSignals", "clean_window", "strictly_increasing", "window_signals"]


@dataclass
class WindowSignals:
    """Derived signals of one window on the subtraction grid."""

    x0_m: float
    step_m: float
    profile: np.ndarray     # (u1 + u2) / 2, fingerprint high-pass
    du_env: np.ndarray      # u1 - u2, zero-phase high-pass (coarse envelope)
    u1_env: np.ndarray      # u1, the same high-pass (road cancellation reference)
    du_entry: np.ndarray    # u1 - u2, causal high-pass (the road before the entry stays clean)
    du_exit: np.ndarray     # u1 - u2, anti-causal high-pass (clean after the exit)
    speed_x: np.ndarray     # speed when the front axle was at each grid point
    speed_mps: float
    tr_highpass_cpm: float

    @property
    def x(self) -> np.ndarray:
        return self.x0_m + self.step_m * np.arange(len(self.profile))


def clean_window(window: DistanceWindow) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Finite copies of S1, S2 and stamps (s); short NaN runs filled linearly."""
    f = np.array(window.front_mps2, float)
    r = np.array(window.rear_mps2, float)
    bad = ~(np.isfinite(f) & np.isfinite(r))
    nbad = int(np.count_nonzero(bad))
    if nbad:
        good = np.flatnonzero(~bad)
        if good.size < 2:
            raise ValueError("window has no finite samples")
        idx = np.arange(f.size)
        f[bad] = np.interp(idx[bad], good, f[good])
        r[bad] = np.interp(idx[bad], good, r[good])
    ts = (np.asarray(window.stamp_ns, np.int64) - int(window.stamp_ns[0])).astype(float) * 1e-9
    return f, r, ts, nbad


def strictly_increasing(ts: np.ndarray) -> np.ndarray:
    dts = np.diff(ts)
    if np.all(dts > 0):
        return ts
    ts = ts.copy()
    for i in np.flatnonzero(dts <= 0):
        ts[i + 1] = ts[i] + 1e-6
    return ts


def window_signals(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
             p: AlignParams) -> WindowSignals:
    f, r, ts, _ = clean_window(window)
    # stamps must increase strictly: a standing vehicle repeats a grid point's time at most
    dts = np.diff(ts)
    if not np.all(dts > 0):
        ts = ts.copy()
        for i in np.flatnonzero(dts <= 0):
            ts[i + 1] = ts[i] + 1e-6
    filters = ((p.fp_highpass_hz, "zero"), (p.tr_highpass_hz, "zero"),
               (p.tr_highpass_hz, "causal"), (p.tr_highpass_hz, "anticausal"))
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, ts, wheelbase_m, vehicle, filters)
    (u1, u2), (z1, z2), (c1, c2), (a1, a2) = out
    sp = np.asarray(window.speed_mps, float)
    sp = sp[np.isfinite(sp)]
    v = float(np.median(sp)) if sp.size else float(window.step_m * (len(window) - 1) / max(ts[-1], 1e-9))
    xs = x0 + window.step_m * np.arange(len(u1))
    spx = np.asarray(window.speed_mps, float)
    okv = np.isfinite(spx)
    speed_x = (np.interp(xs, window.x_m[okv], spx[okv]) if okv.sum() >= 2 else np.full(len(xs), v))
    return WindowSignals(x0, window.step_m, 0.5 * (u1 + u2), z1 - z2, z1, c1 - c2, a1 - a2, speed_x, v,
                    p.tr_highpass_hz / max(v, 0.1))
