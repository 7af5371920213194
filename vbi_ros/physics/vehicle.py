"""Half-car vehicle model (paper Eqs. 1-4): rigid sprung body and two unsprung masses.

DOFs ``[zs, theta, zu1, zu2]``: body bounce at the centre of gravity (m), body pitch (rad),
front and rear axle displacements (m); all measured from static equilibrium on a flat road,
up positive. The pitch sign is that of VBI-2D's ``body_pitch_rad``: positive pitch lifts the
rear, i.e. the body displacement above the front/rear axle is

    z_s1 = zs - d1 * theta,    z_s2 = zs + d2 * theta.

The body keeps bounce and pitch as independent DOFs with the tabulated pitch inertia
(Table I, ``I_s = 65 000 kg m^2``); see :class:`vbi_ros.params.VehicleParams`. With
``I_s = m_s d1 d2`` the model reduces exactly to Eqs. 1-4 written in ``z_s1, z_s2``.
The tyre (spring ``k_ui``, optional damper ``c_ui``) connects axle i to the input profile
``u_i`` (Eqs. 3-4, 8-9); the contact force is ``P_i = W_i + k_ui (u_i - z_ui) [+ c_ui (du_i - dz_ui)]``.
"""
from __future__ import annotations

import numpy as np

from vbi_ros.params import VehicleParams
from vbi_ros.physics.eig import generalized_eigh

N_VEHICLE_DOF = 4
AXLE_DOFS = (2, 3)  # indices of z_u1 (front) and z_u2 (rear)


def _suspension_vectors(v: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Rows b_i with ``b_i . q = z_si - z_ui`` (suspension stretch, front and rear)."""
    b1 = np.array([1.0, -v.d1_m, -1.0, 0.0])
    b2 = np.array([1.0, v.d2_m, 0.0, -1.0])
    return b1, b2


def mass_matrix(v: VehicleParams) -> np.ndarray:
    """Diagonal mass matrix diag(m_s, I_s, m_u1, m_u2)."""
    return np.diag([v.body_mass_kg, v.pitch_inertia_kgm2, v.axle_mass_front_kg, v.axle_mass_rear_kg])


def suspension_matrices(v: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C_s, K_s) of the vehicle without its tyres (Eqs. 1-4 without the k_ui terms)."""
    b1, b2 = _suspension_vectors(v)
    K = v.suspension_stiffness_front_npm * np.outer(b1, b1) + v.suspension_stiffness_rear_npm * np.outer(b2, b2)
    C = v.suspension_damping_front_nspm * np.outer(b1, b1) + v.suspension_damping_rear_nspm * np.outer(b2, b2)
    return mass_matrix(v), C, K


def tyre_properties(v: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Tyre stiffness (N/m) and damping (N s/m) of [front, rear]."""
    k = np.array([v.tyre_stiffness_front_npm, v.tyre_stiffness_rear_npm])
    c = np.array([v.tyre_damping_front_nspm, v.tyre_damping_rear_nspm])
    return k, c


def vehicle_matrices(v: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, K), 4x4, of the vehicle on a rigid road (Eqs. 1-4, tyres included).

    The input profile enters as the force ``tyre_input_matrix(v) @ [u1, u2]`` (plus the tyre
    damping term ``c_u du_i`` if any): ``M q'' + C q' + K q = Kt u + Ct u'``.
    """
    M, C, K = suspension_matrices(v)
    k, c = tyre_properties(v)
    for i, dof in enumerate(AXLE_DOFS):
        K[dof, dof] += k[i]
        C[dof, dof] += c[i]
    return M, C, K


def tyre_input_matrix(v: VehicleParams) -> np.ndarray:
    """4x2 matrix mapping the input profile [u1, u2] to generalised forces (k_ui u_i on z_ui)."""
    k, _ = tyre_properties(v)
    B = np.zeros((N_VEHICLE_DOF, 2))
    B[AXLE_DOFS[0], 0] = k[0]
    B[AXLE_DOFS[1], 1] = k[1]
    return B


def static_state(v: VehicleParams, u1_m: float, u2_m: float) -> np.ndarray:
    """Static equilibrium displacements on a rigid road with wheel heights u1, u2.

    Each suspension and tyre is unstretched relative to the flat-road equilibrium, so
    ``z_u = u``, ``zs = (d2 u1 + d1 u2)/L`` and ``theta = (u2 - u1)/L``.
    """
    _, _, K = vehicle_matrices(v)
    return np.linalg.solve(K, tyre_input_matrix(v) @ np.array([u1_m, u2_m], dtype=float))


def vehicle_frequencies_hz(v: VehicleParams) -> np.ndarray:
    """Undamped natural frequencies (Hz) of the vehicle on a rigid road, ascending."""
    M, _, K = vehicle_matrices(v)
    w2 = generalized_eigh(K, M, eigvals_only=True)
    return np.sqrt(np.clip(w2, 0.0, None)) / (2.0 * np.pi)
