"""Another vehicle on the bridge at the same time (issue 14): its axles as constant moving loads.

The beam is linear, so its deflection is the sum of the response to the instrumented vehicle
(solved coupled, :mod:`.coupled`) and the response to the other vehicle's axle loads. The other
vehicle is taken as constant downward forces P_j moving at constant speed (no dynamics of its
own, and the instrumented vehicle does not change its forces): in the beam's mass-normalised
modes (Phi^T M Phi = I, Rayleigh damping -> zeta_n = a0 / (2 w_n) + a1 w_n / 2)

    q_n'' + 2 zeta_n w_n q_n' + w_n^2 q_n = -sum_j P_j Phi_n^T N(x_j(t))        (Eqs. 7-9)

integrated exactly for a piecewise-linear force (first-order hold), from rest. Its deflection at
the instrumented vehicle's wheels is added to the road under each wheel (u_i = R(x_i) + y(x_i, t),
Eqs. 8-9), which is exact for the beam; the other vehicle should start off the deck.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import cont2discrete, lfilter

from vbi_ros.params import TrafficVehicle
from vbi_ros.physics.beam import BeamModel, beam_modes, shape_vectors

__all__ = ["axle_positions_m", "traffic_deflection_m", "traffic_modal_response"]


def axle_positions_m(v: TrafficVehicle, t_s: np.ndarray) -> np.ndarray:
    """Chainage of each axle of ``v`` at ``t_s``: shape (len(t), n_axles)."""
    front = v.front_start_m + v.speed_mps * np.asarray(t_s, float)
    back = np.concatenate([[0.0], np.cumsum(v.axle_spacing_m)])
    return front[:, None] - back[None, :]


def _project(model: BeamModel, phi: np.ndarray, x_local_m: np.ndarray) -> np.ndarray:
    """N(x)^T Phi for every x (rows): shape (len(x), n_modes); 0 off the deck."""
    idx, val = shape_vectors(model, x_local_m)
    rows = np.where(idx >= 0, idx, 0)
    return np.einsum("kj,kjm->km", val, phi[rows])


def traffic_modal_response(model: BeamModel, vehicles, t_s: np.ndarray, start_chainage_m: float):
    """Modal coordinates q (len(t), n_modes) and the modes Phi of the deck under ``vehicles``."""
    t = np.asarray(t_s, float)
    w, phi = beam_modes(model)
    force = np.zeros((t.size, w.size))
    for v in vehicles:
        xs = axle_positions_m(v, t) - start_chainage_m
        for j, p in enumerate(v.axle_loads_n):
            force -= p * _project(model, phi, xs[:, j])
    if t.size < 2 or not np.any(force):
        return np.zeros_like(force), phi
    dt = float(t[1] - t[0])
    q = np.zeros_like(force)
    for n, wn in enumerate(w):
        zeta = model.rayleigh_a0 / (2.0 * wn) + model.rayleigh_a1 * wn / 2.0
        num, den, _ = cont2discrete(([1.0], [1.0, 2.0 * zeta * wn, wn * wn]), dt, method="foh")
        q[:, n] = lfilter(np.ravel(num), den, force[:, n])
    return q, phi


def traffic_deflection_m(model: BeamModel, vehicles, t_s: np.ndarray, x_query_m: np.ndarray,
                         start_chainage_m: float) -> np.ndarray:
    """Deck deflection (m, up positive) caused by ``vehicles`` at chainage ``x_query_m[k]`` at
    time ``t_s[k]`` (0 off the deck)."""
    q, phi = traffic_modal_response(model, vehicles, t_s, start_chainage_m)
    proj = _project(model, phi, np.asarray(x_query_m, float) - start_chainage_m)
    return np.einsum("km,km->k", proj, q)
