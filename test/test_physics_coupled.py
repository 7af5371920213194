"""Coupled vehicle-bridge Newmark solve (Eqs. 1-9): fast kernel vs dense reference, moving-force
DAF vs the analytical series, energy conservation, second-order convergence, static start."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vbi_ros.errors import ScenarioError
from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.physics import analytical
from vbi_ros.physics.beam import assemble_beam, midspan_shape_vector, shape_vector_dense
from vbi_ros.physics.coupled import simulate_coupled, simulate_coupled_dense
from vbi_ros.physics.vehicle import suspension_matrices, tyre_properties

V = VehicleParams()
B = BridgeParams()


def undamped(v: VehicleParams) -> VehicleParams:
    return dataclasses.replace(v, suspension_damping_front_nspm=0.0, suspension_damping_rear_nspm=0.0)


def road(x):
    return 0.003 * np.sin(2 * np.pi * x / 2.3) + 0.002 * np.sin(2 * np.pi * x / 7.9 + 1.0)


def assert_same(fast, ref, rel=1e-9):
    for name in ("vehicle_disp", "vehicle_vel", "vehicle_acc", "profile_under_axle_m", "contact_force_n",
                 "bridge_midspan_disp_m"):
        a, b = getattr(fast, name), getattr(ref, name)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
        m = np.isfinite(b)
        scale = max(np.max(np.abs(b[m])), 1e-300) if m.any() else 1.0
        assert np.max(np.abs(a[m] - b[m]), initial=0.0) <= rel * scale, name
    np.testing.assert_array_equal(fast.axle_bridge_index, ref.axle_bridge_index)


CASES = {
    # two short bridges closer than the wheelbase: the axles are on different bridges at once
    "two_bridges_rough_braking": dict(
        vehicle=V,
        bridges=[BridgeParams("A", span_m=8.0, n_elements=4, start_chainage_m=0.0, damping_ratio=0.02),
                 BridgeParams("B", span_m=10.0, n_elements=5, start_chainage_m=10.0, mass_per_length_kgpm=2500.0,
                              flexural_rigidity_nm2=5e9)],
        x=lambda t: -4.0 + 14.0 * t - 2.0 * t**2, dynamics=True),
    "starts_on_bridge_tyre_damping": dict(
        vehicle=dataclasses.replace(V, tyre_damping_front_nspm=2e3, tyre_damping_rear_nspm=3e3, d1_m=1.5),
        bridges=[BridgeParams("C", span_m=12.0, n_elements=6, start_chainage_m=-10.0, damping_ratio=0.01)],
        x=lambda t: -5.0 + 9.0 * t, dynamics=True),
    "moving_forces": dict(
        vehicle=V, bridges=[BridgeParams("D", span_m=12.0, n_elements=6, start_chainage_m=0.0)],
        x=lambda t: -2.0 + 15.0 * t, dynamics=False),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fast_kernel_equals_dense_reference(case):
    c = CASES[case]
    dt = 1e-3
    t = np.arange(1600) * dt
    x = c["x"](t)
    wb = c["vehicle"].wheelbase_m
    fast = simulate_coupled(c["vehicle"], c["bridges"], x, road(x), road(x - wb), dt, vehicle_dynamics=c["dynamics"])
    ref = simulate_coupled_dense(c["vehicle"], c["bridges"], x, road(x), road(x - wb), dt, vehicle_dynamics=c["dynamics"])
    assert np.any(fast.axle_bridge_index >= 0)
    assert_same(fast, ref)
    if case == "two_bridges_rough_braking":
        both = (fast.axle_bridge_index[:, 0] == 1) & (fast.axle_bridge_index[:, 1] == 0)
        assert both.any()


@pytest.mark.parametrize("speed,daf_issue", [(10.0, 1.0410), (15.0, 1.0613), (20.0, 1.0817)])
def test_moving_force_daf_matches_series(speed, daf_issue):
    # One constant force: the rear axle is so far behind that it is still off the beam when the
    # front one leaves (the DAF is the maximum while the force is on the beam).
    v = dataclasses.replace(V, d2_m=60.0)
    dt = 1e-3
    n = int(round(B.span_m / (speed * dt))) + 1
    x = speed * dt * np.arange(n)
    res = simulate_coupled(v, [B], x, np.zeros(n), np.zeros(n), dt, vehicle_dynamics=False)
    assert np.all(res.axle_bridge_index[:, 1] == -1)
    P = v.static_axle_loads_n[0]
    np.testing.assert_allclose(res.contact_force_n[:, 0], -P)
    static = analytical.ss_beam_static_deflection_m(15.0, B.span_m, B.flexural_rigidity_nm2, [P], [15.0])
    daf_fem = np.max(-res.bridge_midspan_disp_m[:, 0]) / static
    daf_series = analytical.moving_force_midspan_daf(B.span_m, B.flexural_rigidity_nm2, B.mass_per_length_kgpm, speed)
    assert daf_series == pytest.approx(daf_issue, abs=6e-5)
    assert daf_fem == pytest.approx(daf_series, abs=1e-3)
    # whole history, not just the peak
    y_series = analytical.moving_force_deflection_m(15.0, res.t_s, B.span_m, B.flexural_rigidity_nm2,
                                                    B.mass_per_length_kgpm, speed, P)
    assert np.max(np.abs(-res.bridge_midspan_disp_m[:, 0] - y_series)) < 2e-3 * static


def _full_energy(res, vehicle, bridge, x_front, forces_const):
    """Total energy 1/2 v'Mv + 1/2 q'Kq - F'q of vehicle + beam (constant K, F: speed 0)."""
    model = assemble_beam(bridge)
    Mv, _, Ks = suspension_matrices(vehicle)
    kt, _ = tyre_properties(vehicle)
    N = 4 + model.n_dof
    M = np.zeros((N, N)); K = np.zeros((N, N))
    M[:4, :4], K[:4, :4] = Mv, Ks
    M[4:, 4:], K[4:, 4:] = model.M, model.K
    F = np.zeros(N)
    for i, x in enumerate([x_front, x_front - vehicle.wheelbase_m]):
        g = np.zeros(N); g[2 + i] = 1.0
        nvec = shape_vector_dense(model, x - bridge.start_chainage_m)
        g[4:] = -nvec
        K += kt[i] * np.outer(g, g)
        F += g * kt[i] * forces_const[i]
        F[4:] -= nvec * vehicle.static_axle_loads_n[i]
    y, dy, _ = res.bridge_states[0]
    q = np.hstack([res.vehicle_disp, y]); v = np.hstack([res.vehicle_vel, dy])
    return 0.5 * np.einsum("ki,ij,kj->k", v, M, v) + 0.5 * np.einsum("ki,ij,kj->k", q, K, q) - q @ F


def test_undamped_coupled_energy_conserved():
    v = undamped(V)
    n, dt, x0 = 3000, 1e-3, 17.3
    x = np.full(n, x0)  # standing on the bridge (speed 0)
    rf = np.full(n, 0.01); rr = np.full(n, -0.005)
    rf[0] = rr[0] = 0.0  # static on a flat road at t = 0, then a step of the wheel heights
    res = simulate_coupled(v, [B], x, rf, rr, dt, record_bridge_states=True)
    E = _full_energy(res, v, B, x0, (rf[1], rr[1]))[1:]
    np.testing.assert_allclose(res.bridge_states[0][0] @ midspan_shape_vector(assemble_beam(B)),
                               res.bridge_midspan_disp_m[:, 0], rtol=1e-9, atol=1e-15)
    swing = np.ptp(res.bridge_midspan_disp_m[1:, 0])
    assert swing > 1e-4  # the bridge does vibrate
    e_scale = np.max(np.abs(0.5 * np.einsum("ki,ij,kj->k", res.vehicle_vel, suspension_matrices(v)[0], res.vehicle_vel)))
    assert np.max(np.abs(E - E[0])) < 1e-9 * e_scale


def test_static_start_on_bridge_stays_static():
    n, dt = 200, 1e-3
    xc = 15.0 + V.wheelbase_m / 2  # axles symmetric about midspan
    res = simulate_coupled(V, [B], np.full(n, xc), np.zeros(n), np.zeros(n), dt)
    mid = res.bridge_midspan_disp_m[:, 0]
    assert -mid[0] == pytest.approx(6.9848e-3, abs=1e-7)  # issue value, via the coupled static solve
    np.testing.assert_allclose(mid, mid[0], rtol=1e-10)
    np.testing.assert_allclose(res.vehicle_acc, 0.0, atol=1e-9)
    np.testing.assert_allclose(res.contact_force_n, -np.array(V.static_axle_loads_n)[None, :].repeat(n, 0), rtol=1e-10)
    # vehicle sits lower by the bridge deflection under its wheels; u_i includes y(x_i)
    np.testing.assert_allclose(res.profile_under_axle_m[0], res.vehicle_disp[0, 2:], rtol=1e-9)
    assert np.all(res.profile_under_axle_m[0] < -6e-3)


def _halving_errors(bridge, dts, rough, columns):
    vals = []
    for dt in dts:
        t = np.arange(0.0, 2.4 + dt / 2, dt)
        x = -4.0 + 15.0 * t
        r = road if rough else np.zeros_like
        res = simulate_coupled(V, [bridge], x, r(x), r(x - V.wheelbase_m), dt)
        step = int(round(8e-3 / dt))  # common instants every 8 ms
        vals.append(np.column_stack([f(res)[::step] for f in columns]))
    e = [np.nanmax(np.abs(vals[i] - vals[i + 1]), axis=0) for i in range(len(dts) - 1)]
    return e[0] / e[1]


MIDSPAN = lambda r: r.bridge_midspan_disp_m[:, 0]  # noqa: E731
AXLE_DISP = lambda r: r.vehicle_disp[:, 2]  # noqa: E731
AXLE_ACC = lambda r: r.vehicle_acc[:, 2]  # noqa: E731
FORCE = lambda r: r.contact_force_n[:, 0]  # noqa: E731


def test_second_order_convergence_all_modes_resolved():
    # Average-acceleration Newmark is second order once dt resolves every mode: a 3-element beam
    # (highest FEM mode 182 Hz) at dt <= 62.5 us; error ratio 4 per halving for every output.
    ratio = _halving_errors(BridgeParams(n_elements=3), (6.25e-5, 3.125e-5, 1.5625e-5), False,
                            [MIDSPAN, AXLE_DISP, AXLE_ACC, FORCE])
    assert np.all((ratio > 3.6) & (ratio < 4.4)), ratio


def test_second_order_convergence_paper_model_vehicle():
    # The paper's 15-element beam (modes up to 4.6 kHz, unresolved at 1 ms and never damped by
    # this scheme): the vehicle displacement still converges at second order on a rough road.
    ratio = _halving_errors(B, (1e-3, 5e-4, 2.5e-4), True, [AXLE_DISP])
    assert np.all((ratio > 3.8) & (ratio < 4.2)), ratio


def test_contact_force_nan_off_bridge_and_sign():
    dt, speed = 1e-3, 20.0
    x = -10.0 + speed * dt * np.arange(2800)
    res = simulate_coupled(V, [B], x, np.zeros_like(x), np.zeros_like(x), dt)
    on = np.column_stack([(x >= 0) & (x <= 30), (x - V.wheelbase_m >= 0) & (x - V.wheelbase_m <= 30)])
    np.testing.assert_array_equal(np.isfinite(res.contact_force_n), on)
    assert np.all(res.contact_force_n[on] < 0)  # pressing down on the bridge
    # after the vehicle has left, the undamped bridge vibrates freely, on the bridge it deflects down
    assert res.bridge_midspan_disp_m[np.argmin(np.abs(x - 16.9)), 0] < -6e-3
    free = x - V.wheelbase_m > 30.5
    assert np.ptp(res.bridge_midspan_disp_m[free, 0]) > 1e-5


def test_bridges_not_reached_stay_at_rest():
    dt = 1e-3
    x = -5.0 + 10.0 * dt * np.arange(1500)  # reaches 10 m: first bridge only
    bridges = [B, BridgeParams("far", start_chainage_m=200.0)]
    res = simulate_coupled(V, bridges, x, road(x), road(x - V.wheelbase_m), dt)
    np.testing.assert_array_equal(res.bridge_midspan_disp_m[:, 1], 0.0)
    assert res.bridge_ids == ["P30", "far"]


@pytest.mark.parametrize("kwargs,match", [
    (dict(bridges=[BridgeParams("a"), BridgeParams("b", start_chainage_m=29.0)]), "overlap"),
    (dict(road_rear_m=np.zeros(5)), "road_rear_m"),
    (dict(road_front_m=np.array([0.0, np.nan, 0, 0, 0, 0])), "road_front_m"),
    (dict(dt_s=0.0), "dt_s"),
    (dict(bridges=[BridgeParams(span_m=-1.0)]), "span_m"),
    (dict(x_front_m=np.zeros((2, 3))), "x_front_m"),
])
def test_bad_input_is_user_error(kwargs, match):
    args = dict(vehicle=V, bridges=[B], x_front_m=np.zeros(6), road_front_m=np.zeros(6), road_rear_m=np.zeros(6),
                dt_s=1e-3)
    args.update(kwargs)
    with pytest.raises(ScenarioError, match=match):
        simulate_coupled(**args)
