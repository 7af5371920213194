"""Closed-form results for a simply supported Euler-Bernoulli beam (Eq. 7), used by the tests."""
from __future__ import annotations

import numpy as np


def ss_beam_frequency_hz(n: int | np.ndarray, span_m: float, ei_nm2: float, rho_a_kgpm: float) -> np.ndarray:
    """f_n = n^2 pi / (2 L^2) sqrt(EI / rho A) (Hz)."""
    n = np.asarray(n, dtype=float)
    return n**2 * np.pi / (2.0 * span_m**2) * np.sqrt(ei_nm2 / rho_a_kgpm)


def ss_beam_static_deflection_m(x_m: float, span_m: float, ei_nm2: float,
                                loads_n, positions_m) -> float:
    """Static deflection (m, positive downward) at x under downward point loads at given positions."""
    L = span_m
    total = 0.0
    for p, a in zip(np.atleast_1d(loads_n), np.atleast_1d(positions_m)):
        b = L - a
        if x_m <= a:
            total += p * b * x_m * (L**2 - b**2 - x_m**2) / (6.0 * L * ei_nm2)
        else:
            xr = L - x_m  # mirror: load at distance b from the other support
            total += p * a * xr * (L**2 - a**2 - xr**2) / (6.0 * L * ei_nm2)
    return float(total)


def moving_force_deflection_m(x_m: float, t_s: np.ndarray, span_m: float, ei_nm2: float,
                              rho_a_kgpm: float, speed_mps: float, force_n: float,
                              n_modes: int = 200) -> np.ndarray:
    """Modal series deflection (m, positive downward) at x of an undamped SS beam under a constant
    downward force entering at t = 0 and moving at constant speed (Fryba's solution); after the
    force leaves (t > L/v) each mode vibrates freely from its state at exit.

    Mode n: q_n'' + w_n^2 q_n = (2P/(rho A L)) sin(n w t), w = pi v / L, y = sum q_n sin(n pi x / L).
    """
    L, v, P = span_m, speed_mps, force_n
    t = np.asarray(t_s, dtype=float)
    t_exit = L / v
    om = np.pi * v / L
    y = np.zeros_like(t)
    for n in range(1, n_modes + 1):
        wn = (n * np.pi / L) ** 2 * np.sqrt(ei_nm2 / rho_a_kgpm)
        f = 2.0 * P / (rho_a_kgpm * L)
        nw = n * om
        amp = f / (wn**2 - nw**2)

        def q(tt):
            return amp * (np.sin(nw * tt) - nw / wn * np.sin(wn * tt))

        def dq(tt):
            return amp * nw * (np.cos(nw * tt) - np.cos(wn * tt))

        during = np.clip(t, 0.0, t_exit)
        qn = np.where(t <= t_exit, q(during), 0.0)
        tau = t - t_exit
        after = t > t_exit
        qe, dqe = q(t_exit), dq(t_exit)
        qn = np.where(after, qe * np.cos(wn * tau) + dqe / wn * np.sin(wn * tau), qn)
        qn = np.where(t < 0.0, 0.0, qn)
        y += qn * np.sin(n * np.pi * x_m / L)
    return y


def moving_force_midspan_daf(span_m: float, ei_nm2: float, rho_a_kgpm: float, speed_mps: float,
                             n_modes: int = 200, n_samples: int = 20001) -> float:
    """Midspan dynamic amplification of a constant force crossing the beam: max dynamic midspan
    deflection while the force is on the beam / static midspan deflection under the force at midspan."""
    t = np.linspace(0.0, span_m / speed_mps, n_samples)
    y = moving_force_deflection_m(0.5 * span_m, t, span_m, ei_nm2, rho_a_kgpm, speed_mps, 1.0, n_modes)
    static = span_m**3 / (48.0 * ei_nm2)
    return float(np.max(y) / static)
