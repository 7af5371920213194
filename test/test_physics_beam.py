"""Hermite FEM beam (Eq. 7) against closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.physics import analytical
from vbi_ros.physics.beam import (assemble_beam, beam_frequencies_hz, beam_modes, deflection_at,
                                  midspan_shape_vector, shape_vector_dense, static_deflection)

B = BridgeParams()


def test_analytical_frequencies_issue_values():
    f = analytical.ss_beam_frequency_hz([1, 2, 3], B.span_m, B.flexural_rigidity_nm2, B.mass_per_length_kgpm)
    np.testing.assert_allclose(f, [3.97996, 15.9199, 35.8197], atol=6e-5)


def test_fem_frequencies():
    m = assemble_beam(B)
    assert m.n_dof == 2 * B.n_elements
    f = beam_frequencies_hz(m)[:3]
    np.testing.assert_allclose(f, [3.97997, 15.9202, 35.8235], atol=6e-5)  # 15-element FEM (issue 2)
    exact = analytical.ss_beam_frequency_hz([1, 2, 3], B.span_m, B.flexural_rigidity_nm2, B.mass_per_length_kgpm)
    np.testing.assert_allclose(f, exact, rtol=2e-4)
    assert np.all(f >= exact)  # consistent mass: upper bounds
    f60 = beam_frequencies_hz(assemble_beam(BridgeParams(n_elements=60)))[:3]
    assert np.all(np.abs(f60 - exact) < np.abs(f - exact) / 100)  # h^4 convergence


def test_static_midspan_two_axles_symmetric():
    m = assemble_beam(B)
    W = np.array(VehicleParams().static_axle_loads_n)
    a = 0.5 * (B.span_m - VehicleParams().wheelbase_m)
    pos = np.array([a, B.span_m - a])
    fem = -deflection_at(m, static_deflection(m, W, pos), 0.5 * B.span_m)
    closed = analytical.ss_beam_static_deflection_m(15.0, B.span_m, B.flexural_rigidity_nm2, W, pos)
    assert closed == pytest.approx(6.9848e-3, abs=1e-7)
    assert fem == pytest.approx(closed, rel=1e-9)  # loads at element interiors, midspan inside element 8


def test_static_midspan_whole_weight():
    W = sum(VehicleParams().static_axle_loads_n)
    closed = analytical.ss_beam_static_deflection_m(15.0, B.span_m, B.flexural_rigidity_nm2, [W], [15.0])
    assert closed == pytest.approx(W * B.span_m**3 / (48 * B.flexural_rigidity_nm2), rel=1e-12)
    assert closed == pytest.approx(7.1453e-3, abs=1e-7)
    # 15 elements: load and read inside element 8 (no midspan node); the cubic cannot follow the
    # slope kink under the load, so the FEM is within 1e-4 (7.1447 mm), exact with a midspan node.
    m15 = assemble_beam(B)
    fem15 = -deflection_at(m15, static_deflection(m15, [W], [15.0]), 15.0)
    assert fem15 == pytest.approx(closed, rel=1e-4)
    m16 = assemble_beam(BridgeParams(n_elements=16))
    fem16 = -deflection_at(m16, static_deflection(m16, [W], [15.0]), 15.0)
    assert fem16 == pytest.approx(closed, rel=1e-10)


def test_nodal_static_deflection_exact_for_nodal_load():
    m = assemble_beam(B)
    y = static_deflection(m, [1.0e5], [8.0])  # node 4
    for x in m.node_x_m:
        assert -deflection_at(m, y, x) == pytest.approx(
            analytical.ss_beam_static_deflection_m(x, B.span_m, B.flexural_rigidity_nm2, [1.0e5], [8.0]), rel=1e-9, abs=1e-15)


def test_shape_functions():
    m = assemble_beam(B)
    # rigid translation is not admissible (supports), but the interpolant of a mode is the FE field;
    # check interpolation of a cubic field w = x (L - x) exactly reproduced: set nodal w and slopes
    L = B.span_m
    g = np.zeros(2 * (B.n_elements + 1))
    g[0::2] = m.node_x_m * (L - m.node_x_m)
    g[1::2] = L - 2 * m.node_x_m
    y = g[m.global_to_free >= 0]
    for x in np.linspace(0, L, 37):
        assert shape_vector_dense(m, x) @ y == pytest.approx(x * (L - x), rel=1e-12, abs=1e-12)
    assert np.all(shape_vector_dense(m, 0.0) == 0) and np.all(shape_vector_dense(m, L) == 0)
    assert np.all(shape_vector_dense(m, -0.1) == 0) and np.all(shape_vector_dense(m, L + 0.1) == 0)
    # midspan: element 8 (index 7) at xi = 1/2
    n = midspan_shape_vector(m)
    free = m.global_to_free[14:18]
    np.testing.assert_allclose(n[free], [0.5, 2.0 / 8, 0.5, -2.0 / 8])
    assert np.count_nonzero(n) == 4


def test_rayleigh_damping_ratio_on_modes_1_2():
    m = assemble_beam(BridgeParams(damping_ratio=0.03))
    w, phi = beam_modes(m)
    c = np.diag(phi.T @ m.C @ phi)
    zeta = c / (2 * w)
    np.testing.assert_allclose(zeta[:2], 0.03, rtol=1e-9)
    assert zeta[2] > 0.03 and zeta[0] < zeta[2]
    np.testing.assert_allclose(phi.T @ m.M @ phi, np.eye(m.n_dof), atol=1e-9)


def test_mass_conserved():
    m = assemble_beam(BridgeParams(n_elements=8))
    # translational kinetic energy of the field w(x) = sin(pi x/L) interpolated: compare with rhoA int w^2
    L = m.span_m
    g = np.zeros(18)
    g[0::2] = np.sin(np.pi * m.node_x_m / L)
    g[1::2] = np.pi / L * np.cos(np.pi * m.node_x_m / L)
    y = g[m.global_to_free >= 0]
    assert y @ m.M @ y == pytest.approx(m.params.mass_per_length_kgpm * L / 2, rel=1e-4)
