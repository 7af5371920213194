"""The rear axle as it really is: road residual of du and the fit of the rear unsprung mass
and tyre when the road does not cancel with the nominal vehicle (real axles differ)."""
from __future__ import annotations

import dataclasses

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import clean_window, strictly_increasing
from vbi_ros.dsp.fingerprint import bandpass, wheel_inputs_multi
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

__all__ = ["identify_rear_axle", "road_residual"]


def road_residual(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
                  p: AlignParams, bridge: tuple[float, float], margin_m: float = 5.0) -> float:
    """Power of du relative to u_1 off the bridge, in the axle-hop band (5-40 Hz): how well the
    road cancels with these vehicle parameters (1e-3 = 30 dB)."""
    f, r, ts, _ = clean_window(window)
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, strictly_increasing(ts), wheelbase_m,
                                 vehicle, ((p.tr_highpass_hz, "zero"),))
    u1, u2 = out[0]
    x = x0 + window.step_m * np.arange(len(u1))
    m = ((x < bridge[0] - margin_m) | (x > bridge[1] + margin_m)) & (x > x[0] + p.fp_edge_m) \
        & (x < x[-1] - p.fp_edge_m)
    if np.count_nonzero(m) < 500:
        return float("nan")
    sp = np.asarray(window.speed_mps, float)
    v = float(np.nanmedian(sp)) if np.isfinite(sp).any() else 10.0
    hi = min(40.0 / v, 0.4 / window.step_m)
    b1 = bandpass(u1, window.step_m, 5.0 / v, hi)
    bd = bandpass(u1 - u2, window.step_m, 5.0 / v, hi)
    return float(np.mean(bd[m] ** 2) / max(np.mean(b1[m] ** 2), 1e-300))


def identify_rear_axle(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
                       p: AlignParams, bridge: tuple[float, float]) -> tuple[VehicleParams, float]:
    """Real axles differ: when the road does not cancel off the bridge with the nominal
    parameters (residual above ``p.eq_max_residual``), fit the rear unsprung mass and tyre
    stiffness (log-scale factors, Nelder-Mead) that minimise the road residual of du off the
    bridge. Returns (parameters, residual)."""
    res0 = road_residual(window, wheelbase_m, vehicle, p, bridge)
    if not (res0 > p.eq_max_residual):
        return vehicle, res0
    from scipy.optimize import minimize

    def make(z):
        fm, fk = np.exp(np.clip(z, -1.0, 1.0))
        return dataclasses.replace(vehicle, axle_mass_rear_kg=vehicle.axle_mass_rear_kg * fm,
                                   tyre_stiffness_rear_npm=vehicle.tyre_stiffness_rear_npm * fk)

    def cost(z):
        r = road_residual(window, wheelbase_m, make(z), p, bridge)
        return np.log(r) if np.isfinite(r) and r > 0 else 50.0

    best = minimize(cost, np.zeros(2), method="Nelder-Mead",
                    options={"maxfev": p.eq_max_evals, "xatol": 0.01, "fatol": 0.01,
                             "initial_simplex": np.array([[0, 0], [0.3, 0], [0, 0.3]])})
    veh = make(best.x)
    res = float(np.exp(best.fun))
    return (veh, res) if res < res0 else (vehicle, res0)
