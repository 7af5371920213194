"""Half-car model (Eqs. 1-6): frequencies, static state, pitch sign, energy, contact-force identity."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vbi_ros.errors import ScenarioError
from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.physics.coupled import simulate_coupled
from vbi_ros.physics.vehicle import static_state, vehicle_frequencies_hz, vehicle_matrices


def undamped(v: VehicleParams) -> VehicleParams:
    return dataclasses.replace(v, suspension_damping_front_nspm=0.0, suspension_damping_rear_nspm=0.0)


def test_matrices_symmetric_positive():
    M, C, K = vehicle_matrices(VehicleParams())
    for A in (M, C, K):
        np.testing.assert_allclose(A, A.T, rtol=0, atol=0)
    assert np.all(np.linalg.eigvalsh(K) > 0)
    assert np.all(np.linalg.eigvalsh(C) >= -1e-9)


def test_undamped_frequencies_issue_values():
    f = vehicle_frequencies_hz(VehicleParams())
    np.testing.assert_allclose(f, [1.4555, 1.4750, 10.2101, 10.2109], atol=6e-5)


def test_frequencies_uncoupled_limits():
    # Rigid tyres: body bounce sqrt(2ks/ms), pitch sqrt(ks (d1^2 + d2^2)/Is) (d1 = d2).
    v = dataclasses.replace(VehicleParams(), tyre_stiffness_front_npm=1e14, tyre_stiffness_rear_npm=1e14)
    f = vehicle_frequencies_hz(v)[:2]
    bounce = np.sqrt(2 * v.suspension_stiffness_front_npm / v.body_mass_kg) / (2 * np.pi)
    pitch = np.sqrt(v.suspension_stiffness_front_npm * (v.d1_m**2 + v.d2_m**2) / v.pitch_inertia_kgm2) / (2 * np.pi)
    np.testing.assert_allclose(sorted(f), sorted([bounce, pitch]), rtol=1e-6)


def test_static_state_and_pitch_sign():
    v = VehicleParams(d1_m=1.5, d2_m=2.5)
    u1, u2 = -0.002, 0.003
    q = static_state(v, u1, u2)
    L = v.wheelbase_m
    # positive pitch lifts the rear (VBI-2D's body_pitch_rad convention): z_front = zs - d1 th
    np.testing.assert_allclose(q, [(v.d2_m * u1 + v.d1_m * u2) / L, (u2 - u1) / L, u1, u2], rtol=1e-12, atol=1e-15)


def _road_step_run(v, n=4000, dt=1e-3, step_m=(0.01, -0.004)):
    x = np.linspace(-200.0, -180.0, n)  # off any bridge
    rf = np.full(n, step_m[0]); rr = np.full(n, step_m[1])
    rf[0] = rr[0] = 0.0
    return simulate_coupled(v, [BridgeParams()], x, rf, rr, dt), rf[1], rr[1]


def test_vehicle_alone_energy_conserved():
    v = undamped(VehicleParams())
    res, r1, r2 = _road_step_run(v)
    M, _, K = vehicle_matrices(v)
    qs = static_state(v, r1, r2)
    dq = res.vehicle_disp[1:] - qs
    vel = res.vehicle_vel[1:]
    E = 0.5 * np.einsum("ki,ij,kj->k", vel, M, vel) + 0.5 * np.einsum("ki,ij,kj->k", dq, K, dq)
    assert E[0] > 1.0  # the step does excite the vehicle
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-10
    assert np.all(np.isnan(res.contact_force_n))  # no bridge under the axles
    np.testing.assert_array_equal(res.bridge_midspan_disp_m, 0.0)


def test_damped_vehicle_settles_to_static_state():
    v = VehicleParams()
    res, r1, r2 = _road_step_run(v, n=30000)
    np.testing.assert_allclose(res.vehicle_disp[-1], static_state(v, r1, r2), atol=1e-6)


def test_contact_force_equals_eqs_5_6_when_is_equals_ms_d1_d2():
    base = VehicleParams()
    v = dataclasses.replace(base, pitch_inertia_kgm2=base.body_mass_kg * base.d1_m * base.d2_m)
    dt, speed = 1e-3, 12.0
    x = -5.0 + speed * dt * np.arange(4000)
    road = 0.002 * np.sin(2 * np.pi * x / 3.1)
    road_r = 0.002 * np.sin(2 * np.pi * (x - v.wheelbase_m) / 3.1)
    res = simulate_coupled(v, [BridgeParams()], x, road, road_r, dt)
    # Eqs. 5-6 are written with z positive downward: P_i = m (g - z''); up positive it is m (g + z'').
    g, L = v.gravity_mps2, v.wheelbase_m
    zs, th = res.vehicle_acc[:, 0], res.vehicle_acc[:, 1]
    p1 = v.d2_m * v.body_mass_kg / L * (g + (zs - v.d1_m * th)) + v.axle_mass_front_kg * (g + res.vehicle_acc[:, 2])
    p2 = v.d1_m * v.body_mass_kg / L * (g + (zs + v.d2_m * th)) + v.axle_mass_rear_kg * (g + res.vehicle_acc[:, 3])
    on = np.isfinite(res.contact_force_n)
    assert on[:, 0].sum() > 1000 and on[:, 1].sum() > 1000
    np.testing.assert_allclose(-res.contact_force_n[on[:, 0], 0], p1[on[:, 0]], rtol=1e-9)
    np.testing.assert_allclose(-res.contact_force_n[on[:, 1], 1], p2[on[:, 1]], rtol=1e-9)


@pytest.mark.parametrize("field,value", [("body_mass_kg", 0.0), ("tyre_stiffness_rear_npm", -1.0),
                                         ("suspension_damping_front_nspm", -5.0)])
def test_bad_vehicle_is_user_error(field, value):
    v = dataclasses.replace(VehicleParams(), **{field: value})
    with pytest.raises(ScenarioError, match=field):
        simulate_coupled(v, [], np.zeros(3), np.zeros(3), np.zeros(3), 1e-3)
