"""Simply supported Euler-Bernoulli beam (paper Eq. 7) of Hermite elements, consistent mass.

Node j carries ``[w_j, phi_j]`` (deflection, up positive; rotation dw/dx). The two support
deflections are removed; the free DOFs keep the order of the global ones. Rayleigh damping
``C = a0 M + a1 K`` gives the ratio ``damping_ratio`` on modes 1 and 2.

The deflection at a point and the equivalent nodal load of a point force use the same cubic
Hermite shape functions (Eqs. 8-9: y(x_i, t) is read and P_i applied through them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_ros.params import BridgeParams
from vbi_ros.physics.eig import generalized_eigh


@dataclass(frozen=True)
class BeamModel:
    """Assembled beam on its free DOFs. Positions are local, 0 at the entry support."""

    params: BridgeParams
    node_x_m: np.ndarray          # (n_elements + 1,)
    element_length_m: float
    global_to_free: np.ndarray    # (2 (n_elements + 1),) free index of each global DOF, -1 if removed
    M: np.ndarray                 # (n, n) consistent mass on free DOFs
    K: np.ndarray                 # (n, n)
    C: np.ndarray                 # (n, n) Rayleigh damping
    rayleigh_a0: float
    rayleigh_a1: float

    @property
    def n_dof(self) -> int:
        return self.M.shape[0]

    @property
    def span_m(self) -> float:
        return self.params.span_m


def element_matrices(length_m: float, ei_nm2: float, rho_a_kgpm: float) -> tuple[np.ndarray, np.ndarray]:
    """Hermite beam element stiffness and consistent mass, DOFs [w1, phi1, w2, phi2]."""
    L = length_m
    k = ei_nm2 / L**3 * np.array([
        [12.0, 6 * L, -12.0, 6 * L],
        [6 * L, 4 * L * L, -6 * L, 2 * L * L],
        [-12.0, -6 * L, 12.0, -6 * L],
        [6 * L, 2 * L * L, -6 * L, 4 * L * L],
    ])
    m = rho_a_kgpm * L / 420.0 * np.array([
        [156.0, 22 * L, 54.0, -13 * L],
        [22 * L, 4 * L * L, 13 * L, -3 * L * L],
        [54.0, 13 * L, 156.0, -22 * L],
        [-13 * L, -3 * L * L, -22 * L, 4 * L * L],
    ])
    return k, m


def assemble_beam(b: BridgeParams) -> BeamModel:
    """Assemble M, K, C of a simply supported beam (Table II defaults) on its free DOFs; a
    continuous deck also loses the deflection DOF at each of ``interior_supports_m``."""
    b.validate()
    ne = b.n_elements
    le = b.span_m / ne
    ke, me = element_matrices(le, b.flexural_rigidity_nm2, b.mass_per_length_kgpm)
    ng = 2 * (ne + 1)
    Kg = np.zeros((ng, ng))
    Mg = np.zeros((ng, ng))
    for e in range(ne):
        s = slice(2 * e, 2 * e + 4)
        Kg[s, s] += ke
        Mg[s, s] += me
    removed = [0, 2 * ne] + [2 * int(round(x / le)) for x in b.interior_supports_m]
    free = np.array([d for d in range(ng) if d not in removed])
    g2f = -np.ones(ng, dtype=np.int64)
    g2f[free] = np.arange(free.size)
    K = Kg[np.ix_(free, free)]
    M = Mg[np.ix_(free, free)]
    a0 = a1 = 0.0
    if b.damping_ratio > 0.0:
        w = np.sqrt(generalized_eigh(K, M, eigvals_only=True)[:2])
        w1, w2 = w[0], w[-1]
        a0 = 2.0 * b.damping_ratio * w1 * w2 / (w1 + w2)
        a1 = 2.0 * b.damping_ratio / (w1 + w2)
    C = a0 * M + a1 * K
    return BeamModel(params=b, node_x_m=np.linspace(0.0, b.span_m, ne + 1), element_length_m=le,
                     global_to_free=g2f, M=M, K=K, C=C, rayleigh_a0=a0, rayleigh_a1=a1)


def beam_modes(model: BeamModel) -> tuple[np.ndarray, np.ndarray]:
    """Circular frequencies (rad/s, ascending) and mass-normalised modes (columns, Phi^T M Phi = I)."""
    w2, phi = generalized_eigh(model.K, model.M)
    return np.sqrt(np.clip(w2, 0.0, None)), phi


def beam_frequencies_hz(model: BeamModel) -> np.ndarray:
    """Undamped natural frequencies of the FEM beam (Hz), ascending."""
    return beam_modes(model)[0] / (2.0 * np.pi)


def hermite_shape(xi: np.ndarray, length_m: float) -> np.ndarray:
    """Cubic Hermite shape functions at xi = x/L_e in [0, 1]; shape (..., 4) for [w1, phi1, w2, phi2]."""
    xi = np.asarray(xi, dtype=float)
    L = length_m
    return np.stack([
        1.0 - 3.0 * xi**2 + 2.0 * xi**3,
        L * (xi - 2.0 * xi**2 + xi**3),
        3.0 * xi**2 - 2.0 * xi**3,
        L * (xi**3 - xi**2),
    ], axis=-1)


def shape_vectors(model: BeamModel, x_local_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shape-function vectors at local positions (Eqs. 8-9), on free DOFs.

    Returns ``(idx, val)`` of shape (m, 4): free-DOF indices (-1 for a removed support DOF, whose
    value is then 0) and shape values, so that ``y(x) = sum_j val_j y[idx_j]`` and a downward
    point force P adds ``-P val_j`` to DOF ``idx_j``. Positions outside [0, span] give val = 0.
    The element of x is ``floor(x / L_e)`` (the last element for x = span); at a node both
    adjacent elements give the same vector.
    """
    x = np.atleast_1d(np.asarray(x_local_m, dtype=float))
    ne = model.params.n_elements
    le = model.element_length_m
    inside = (x >= 0.0) & (x <= model.span_m)
    e = np.clip(np.floor(np.where(inside, x, 0.0) / le).astype(np.int64), 0, ne - 1)
    xi = np.clip(np.where(inside, x, 0.0) / le - e, 0.0, 1.0)
    val = hermite_shape(xi, le)
    val[~inside] = 0.0
    gdof = 2 * e[:, None] + np.arange(4)[None, :]
    idx = model.global_to_free[gdof]
    val = np.where(idx >= 0, val, 0.0)
    return idx, val


def shape_vector_dense(model: BeamModel, x_local_m: float) -> np.ndarray:
    """The shape-function vector N(x) as a dense array on the free DOFs (y(x) = N . y)."""
    idx, val = shape_vectors(model, np.array([x_local_m]))
    n = np.zeros(model.n_dof)
    for j in range(4):
        if idx[0, j] >= 0:
            n[idx[0, j]] += val[0, j]
    return n


def midspan_shape_vector(model: BeamModel) -> np.ndarray:
    """N at midspan: with an odd number of elements (no midspan node) the middle element's shape functions."""
    return shape_vector_dense(model, 0.5 * model.span_m)


def deflection_at(model: BeamModel, y_free: np.ndarray, x_local_m: float) -> float:
    """Beam deflection y(x) (m, up positive) from the free-DOF vector."""
    return float(shape_vector_dense(model, x_local_m) @ y_free)


def static_deflection(model: BeamModel, loads_n: np.ndarray, x_local_m: np.ndarray) -> np.ndarray:
    """Static free-DOF displacements under downward point loads (N) at local positions."""
    f = np.zeros(model.n_dof)
    for p, x in zip(np.atleast_1d(loads_n), np.atleast_1d(x_local_m)):
        f -= p * shape_vector_dense(model, float(x))
    return np.linalg.solve(model.K, f)
