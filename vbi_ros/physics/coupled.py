"""Coupled vehicle-bridge solve (paper Eqs. 1-9): Newmark-beta average acceleration every step.

The system couples the half-car (vehicle.py) with every bridge of the route (beam.py) through
the tyre springs. With the input profile ``u_i = R(x_i) + N_i(x_i) . y`` (Eqs. 8-9), the tyre of
axle i stores ``k_ui/2 (z_ui - N_i . y - R_i)^2``: with ``g_i = [e_ui; -N_i]`` the coupled matrices are

    K(t) = blockdiag(K_susp, K_b...) + sum_i k_ui g_i g_i^T,   C(t) likewise with c_ui,
    F(t) = sum_i g_i (k_ui R_i + c_ui dR_i/dt) - sum_i [0; N_i] W_i,

and ``M q'' + C q' + K q = F`` is advanced in total form with beta = 1/4, gamma = 1/2 (the scheme
of VBI-2D), matrices and loads evaluated at t_{n+1}. The contact force on the bridge is the
tyre-spring force ``P_i = W_i + k_ui (u_i - z_ui) + c_ui (du_i - dz_ui)`` (downward positive;
du_i omits the convective term v dN/dx . y). Results report it as VBI-2D does: the force of the
axle on the bridge, up positive (so about -99 kN at rest), NaN while that axle is on no bridge.

Fast path: bridges are stepped in their (complete, mass-normalised) modal coordinates, where
M, C and K are diagonal; the vehicle-bridge coupling is then a rank-2 update (one g_i per axle)
of a constant, pre-inverted effective stiffness, solved with the Woodbury identity: O(n) per step
per bridge in a numba kernel. Bridges not yet reached are at rest and skipped; bridges behind the
vehicle vibrate freely in modal coordinates. This is algebraically identical to the dense solve
``simulate_coupled_dense`` (kept as the reference; tests compare them to round-off).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from vbi_ros.physics.jit import njit

from vbi_ros.errors import ScenarioError
from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.physics.beam import BeamModel, assemble_beam, beam_modes, midspan_shape_vector, shape_vectors
from vbi_ros.physics.vehicle import AXLE_DOFS, suspension_matrices, tyre_properties

NEWMARK_BETA = 0.25
NEWMARK_GAMMA = 0.5
FLUSH = 1e-200  # modal amplitudes below this are set to zero (see _kernel)


@dataclass
class CoupledResult:
    """Per-step arrays of one coupled run (row k = time k dt). Up positive, SI units.

    ``vehicle_*`` columns are the DOFs [zs (m), theta (rad), z_u1 (m), z_u2 (m)] from static
    equilibrium on a flat road; accelerations are absolute (gravity excluded). Axle columns are
    [front, rear].
    """

    t_s: np.ndarray                      # (n,)
    x_axle_m: np.ndarray                 # (n, 2) chainage of the front and rear axle
    vehicle_disp: np.ndarray             # (n, 4)
    vehicle_vel: np.ndarray              # (n, 4)
    vehicle_acc: np.ndarray              # (n, 4)
    profile_under_axle_m: np.ndarray     # (n, 2) u_i = R(x_i) + y(x_i, t)
    contact_force_n: np.ndarray          # (n, 2) force of the axle on the bridge, up positive (= -P_i); NaN off bridges
    axle_bridge_index: np.ndarray        # (n, 2) int, index into bridge_ids of the bridge under each axle, -1 if none
    bridge_midspan_disp_m: np.ndarray    # (n, n_bridges) midspan deflection from the unloaded beam
    bridge_ids: list[str]
    bridge_states: list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None  # per bridge (y, y', y'') on free DOFs, if recorded

    @property
    def acc_front_axle_mps2(self) -> np.ndarray:
        return self.vehicle_acc[:, AXLE_DOFS[0]]

    @property
    def acc_rear_axle_mps2(self) -> np.ndarray:
        return self.vehicle_acc[:, AXLE_DOFS[1]]


def newmark_constants(dt_s: float, beta: float = NEWMARK_BETA, gamma: float = NEWMARK_GAMMA) -> np.ndarray:
    """Newmark integration constants a0..a5 (total form): a = a0 dq - a2 v - a3 a, v = a1 dq - a4 v - a5 a."""
    return np.array([
        1.0 / (beta * dt_s**2), gamma / (beta * dt_s), 1.0 / (beta * dt_s),
        1.0 / (2.0 * beta) - 1.0, gamma / beta - 1.0, dt_s / 2.0 * (gamma / beta - 2.0),
    ])


# --------------------------------------------------------------------------------------------
# input checking and per-step geometry (shared by the fast and the reference solver)
# --------------------------------------------------------------------------------------------

def _check_inputs(vehicle, bridges, x_front_m, road_front_m, road_rear_m, dt_s):
    if not isinstance(vehicle, VehicleParams):
        raise ScenarioError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    try:
        vehicle.validate()
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    bridges = list(bridges)
    for j, b in enumerate(bridges):
        if not isinstance(b, BridgeParams):
            raise ScenarioError(f"bridges[{j}] must be a BridgeParams, got {type(b).__name__}")
        try:
            b.validate(where=f"bridges[{j}]")
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    order = sorted(range(len(bridges)), key=lambda j: bridges[j].start_chainage_m)
    for a, b in zip(order[:-1], order[1:]):
        if bridges[b].start_chainage_m < bridges[a].end_chainage_m:
            raise ScenarioError(f"bridges[{a}] ({bridges[a].bridge_id}) and bridges[{b}] "
                                f"({bridges[b].bridge_id}) overlap")
    if not (np.isfinite(dt_s) and dt_s > 0.0):
        raise ScenarioError(f"dt_s must be a finite positive time step, got {dt_s!r}")
    arrays = {}
    for name, arr in (("x_front_m", x_front_m), ("road_front_m", road_front_m), ("road_rear_m", road_rear_m)):
        a = np.asarray(arr, dtype=float)
        if a.ndim != 1 or a.size < 1:
            raise ScenarioError(f"{name} must be a non-empty 1-D array, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ScenarioError(f"{name} contains non-finite values (first at index {int(np.argmin(np.isfinite(a)))})")
        arrays[name] = a
    n = arrays["x_front_m"].size
    for name in ("road_front_m", "road_rear_m"):
        if arrays[name].size != n:
            raise ScenarioError(f"{name} has {arrays[name].size} samples, x_front_m has {n}")
    return bridges, arrays["x_front_m"], arrays["road_front_m"], arrays["road_rear_m"]


def _axle_bridge_index(models: Sequence[BeamModel], x_axle: np.ndarray) -> np.ndarray:
    """Index of the bridge under each axle (n, 2), -1 if none (start <= x <= end)."""
    ab = -np.ones(x_axle.shape, dtype=np.int64)
    for j, m in enumerate(models):
        x_local = x_axle - m.params.start_chainage_m
        ab[(x_local >= 0.0) & (x_local <= m.span_m) & (ab < 0)] = j
    return ab


def _axle_shape(models: Sequence[BeamModel], ab: np.ndarray, x_axle: np.ndarray, k: int, i: int):
    """Shape-function (idx, val) of axle i at step k (free DOFs of its bridge), or None off bridges."""
    b = ab[k, i]
    if b < 0:
        return None
    idx, val = shape_vectors(models[b], np.array([x_axle[k, i] - models[b].params.start_chainage_m]))
    return idx[0], val[0]


def _road_velocity(road: np.ndarray, dt_s: float, needed: bool) -> np.ndarray:
    if not needed or road.size < 2:
        return np.zeros_like(road)
    return np.gradient(road, dt_s)


# --------------------------------------------------------------------------------------------
# fast solver: modal bridges + Woodbury rank-2 coupling, numba kernel
# --------------------------------------------------------------------------------------------

@njit(cache=True)
def _modal_shape(out, x_local, le, ne, g2f, phi, nb):
    """out[:nb] = Phi^T N(x_local): the Hermite shape vector (beam.shape_vectors) in modal coordinates."""
    for j in range(out.shape[0]):
        out[j] = 0.0
    e = np.floor(x_local / le)
    if e < 0.0:
        e = 0.0
    if e > ne - 1:
        e = ne - 1.0
    xi = x_local / le - e
    if xi < 0.0:
        xi = 0.0
    if xi > 1.0:
        xi = 1.0
    ie = int(e)
    n4 = (1.0 - 3.0 * xi**2 + 2.0 * xi**3, le * (xi - 2.0 * xi**2 + xi**3),
          3.0 * xi**2 - 2.0 * xi**3, le * (xi**3 - xi**2))
    for m in range(4):
        d = g2f[2 * ie + m]
        if d >= 0:
            c = n4[m]
            for j in range(nb):
                out[j] += c * phi[d, j]


@njit(cache=True)
def _kernel(dyn, nm, Mv, Cs, Ks, Avinv, kt, ct, W, R, Rd, ab, x_axle, bstart, ble, bne, g2f,
            off, nb_dof, phi_pad, om2, cm, dinv, mid, started,
            qv, vv, av, eta, deta, ddeta,
            out_q, out_v, out_a, out_u, out_p, out_mid, rec, out_eta, out_deta, out_ddeta):
    n_steps = R.shape[0]
    n_br = off.shape[0]
    n_tot = eta.shape[0]
    nmax = phi_pad.shape[2]
    a0, a1, a2, a3, a4, a5 = nm[0], nm[1], nm[2], nm[3], nm[4], nm[5]
    phin = np.zeros((2, nmax))
    ub = np.zeros((2, nmax))            # A0^{-1} applied to the beam part of g_i (= -phin dinv)
    wq = np.zeros(4)
    rv = np.zeros(4)
    r = np.zeros(n_tot)
    y = np.zeros(n_tot)
    yv = np.zeros(4)
    weta = np.zeros(n_tot)
    gy = np.zeros(2)
    gw = np.zeros(2)
    H = np.zeros((2, 2))
    s = np.zeros(2)
    for i in range(2):
        s[i] = kt[i] + a1 * ct[i]

    # outputs at step 0
    _outputs(0, dyn, ab, x_axle, bstart, ble, bne, g2f, off, nb_dof, phi_pad, mid, started, kt, ct, W, R, Rd,
             qv, vv, av, eta, deta, phin, out_q, out_v, out_a, out_u, out_p, out_mid)
    if rec:
        out_eta[0, :] = eta
        out_deta[0, :] = deta
        out_ddeta[0, :] = ddeta

    for k in range(1, n_steps):
        # shape vectors in modal coordinates, phin_i = Phi_b^T N_i(x_i(t_{k}))
        for i in range(2):
            b = ab[k, i]
            if b >= 0:
                started[b] = True
                _modal_shape(phin[i], x_axle[k, i] - bstart[b], ble[b], bne[b], g2f[b], phi_pad[b], nb_dof[b])
        # right-hand side r = F + M(a0 q + a2 v + a3 a) + C(a1 q + a4 v + a5 a)
        for j in range(n_tot):
            weta[j] = a1 * eta[j] + a4 * deta[j] + a5 * ddeta[j]
            r[j] = 0.0
        for bb in range(n_br):
            if started[bb]:
                o = off[bb]
                for j in range(o, o + nb_dof[bb]):
                    r[j] = (a0 * eta[j] + a2 * deta[j] + a3 * ddeta[j]) + cm[j] * weta[j]
        if dyn:
            for p in range(4):
                wq[p] = a1 * qv[p] + a4 * vv[p] + a5 * av[p]
            for p in range(4):
                acc = 0.0
                for q in range(4):
                    acc += Mv[p, q] * (a0 * qv[q] + a2 * vv[q] + a3 * av[q]) + Cs[p, q] * wq[q]
                rv[p] = acc
        for i in range(2):
            b = ab[k, i]
            # g_i . w (tyre damping term of C(t) w)
            gwi = 0.0
            if dyn:
                gwi = wq[2 + i]
                if b >= 0:
                    o = off[b]
                    for j in range(nb_dof[b]):
                        gwi -= phin[i, j] * weta[o + j]
            gw[i] = gwi
            fi = kt[i] * R[k, i] + ct[i] * Rd[k, i] + ct[i] * gwi if dyn else 0.0
            if dyn:
                rv[2 + i] += fi
            if b >= 0:
                o = off[b]
                load = fi + W[i]
                for j in range(nb_dof[b]):
                    r[o + j] -= phin[i, j] * load
        # y = A0^{-1} r
        for bb in range(n_br):
            if started[bb]:
                o = off[bb]
                for j in range(o, o + nb_dof[bb]):
                    y[j] = r[j] * dinv[j]
        if dyn:
            for p in range(4):
                acc = 0.0
                for q in range(4):
                    acc += Avinv[p, q] * rv[q]
                yv[p] = acc
            # Woodbury: x = y - U H^{-1} G^T y, U = A0^{-1} G, H = S^{-1} + G^T U
            for i in range(2):
                b = ab[k, i]
                gyi = yv[2 + i]
                if b >= 0:
                    o = off[b]
                    for j in range(nb_dof[b]):
                        ub[i, j] = -phin[i, j] * dinv[o + j]
                        gyi -= phin[i, j] * y[o + j]
                gy[i] = gyi
            for i in range(2):
                for l in range(2):
                    h = Avinv[2 + i, 2 + l]
                    bi = ab[k, i]
                    if bi >= 0 and bi == ab[k, l]:
                        for j in range(nb_dof[bi]):
                            h -= phin[i, j] * ub[l, j]
                    H[i, l] = h
                H[i, i] += 1.0 / s[i]
            det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
            z0 = (H[1, 1] * gy[0] - H[0, 1] * gy[1]) / det
            z1 = (H[0, 0] * gy[1] - H[1, 0] * gy[0]) / det
            for p in range(4):
                yv[p] -= Avinv[p, 2] * z0 + Avinv[p, 3] * z1
            for i in range(2):
                b = ab[k, i]
                if b >= 0:
                    zi = z0 if i == 0 else z1
                    o = off[b]
                    for j in range(nb_dof[b]):
                        y[o + j] -= ub[i, j] * zi
            # Newmark update, vehicle
            for p in range(4):
                an = a0 * (yv[p] - qv[p]) - a2 * vv[p] - a3 * av[p]
                vv[p] = a1 * (yv[p] - qv[p]) - a4 * vv[p] - a5 * av[p]
                av[p] = an
                qv[p] = yv[p]
        # Newmark update, bridges
        for bb in range(n_br):
            if started[bb]:
                o = off[bb]
                for j in range(o, o + nb_dof[bb]):
                    an = a0 * (y[j] - eta[j]) - a2 * deta[j] - a3 * ddeta[j]
                    vn = a1 * (y[j] - eta[j]) - a4 * deta[j] - a5 * ddeta[j]
                    qn = y[j]
                    # flush decayed (strongly damped) modes to zero before they turn subnormal,
                    # which would slow the arithmetic ~100x; changes results by < 1e-200
                    if abs(qn) < FLUSH and abs(vn) < FLUSH and abs(an) < FLUSH:
                        qn = 0.0
                        vn = 0.0
                        an = 0.0
                    eta[j] = qn
                    deta[j] = vn
                    ddeta[j] = an
        _outputs(k, dyn, ab, x_axle, bstart, ble, bne, g2f, off, nb_dof, phi_pad, mid, started, kt, ct, W, R, Rd,
                 qv, vv, av, eta, deta, phin, out_q, out_v, out_a, out_u, out_p, out_mid)
        if rec:
            out_eta[k, :] = eta
            out_deta[k, :] = deta
            out_ddeta[k, :] = ddeta


@njit(cache=True)
def _outputs(k, dyn, ab, x_axle, bstart, ble, bne, g2f, off, nb_dof, phi_pad, mid, started, kt, ct, W, R, Rd,
             qv, vv, av, eta, deta, phin, out_q, out_v, out_a, out_u, out_p, out_mid):
    """Write step k's outputs; ``phin`` must hold Phi^T N_i at step k (recomputed here at k = 0)."""
    n_br = off.shape[0]
    for p in range(4):
        out_q[k, p] = qv[p]
        out_v[k, p] = vv[p]
        out_a[k, p] = av[p]
    for bb in range(n_br):
        acc = 0.0
        if started[bb]:
            o = off[bb]
            for j in range(nb_dof[bb]):
                acc += mid[o + j] * eta[o + j]
        out_mid[k, bb] = acc
    for i in range(2):
        b = ab[k, i]
        if b < 0:
            out_u[k, i] = R[k, i]
            out_p[k, i] = np.nan
            continue
        if k == 0:
            _modal_shape(phin[i], x_axle[k, i] - bstart[b], ble[b], bne[b], g2f[b], phi_pad[b], nb_dof[b])
        o = off[b]
        yb = 0.0
        dyb = 0.0
        for j in range(nb_dof[b]):
            yb += phin[i, j] * eta[o + j]
            dyb += phin[i, j] * deta[o + j]
        out_u[k, i] = R[k, i] + yb
        if dyn:
            p_down = W[i] + kt[i] * (R[k, i] + yb - qv[2 + i]) + ct[i] * (Rd[k, i] + dyb - vv[2 + i])
        else:
            p_down = W[i]
        out_p[k, i] = -p_down


def _initial_state(dyn, Mv, Cs, Ks, kt, ct, W, R0, Rd0, ab0, phin0, off, om2, cm, n_tot):
    """Static equilibrium K(0) q = F(0) (coupled if an axle is on a bridge), zero velocity, and the
    consistent initial acceleration M^{-1}(F - K q) (zero unless tyre damping meets a moving road)."""
    nv = 4 if dyn else 0
    N = nv + n_tot
    K = np.zeros((N, N))
    Cm = np.zeros((N, N))
    Mm = np.zeros((N, N))
    F = np.zeros(N)
    if dyn:
        K[:4, :4] = Ks
        Cm[:4, :4] = Cs
        Mm[:4, :4] = Mv
    K[nv:, nv:] = np.diag(om2)
    Cm[nv:, nv:] = np.diag(cm)
    Mm[nv:, nv:] = np.eye(n_tot)
    for i in range(2):
        g = np.zeros(N)
        if dyn:
            g[AXLE_DOFS[i]] = 1.0
        if ab0[i] >= 0:
            g[nv:] = -phin0[i]
            F[nv:] -= phin0[i] * W[i]
        if dyn:
            K += kt[i] * np.outer(g, g)
            Cm += ct[i] * np.outer(g, g)
            F += g * (kt[i] * R0[i])
    q = np.linalg.solve(K, F)
    F_damp = np.zeros(N)
    if dyn:
        for i in range(2):
            g = np.zeros(N)
            g[AXLE_DOFS[i]] = 1.0
            if ab0[i] >= 0:
                g[nv:] = -phin0[i]
            F_damp += g * (ct[i] * Rd0[i])
    a = np.linalg.solve(Mm, F + F_damp - K @ q)
    return q[:nv], a[:nv], q[nv:], a[nv:]


def _prepare(vehicle: VehicleParams, bridges, x_front_m, road_front_m, road_rear_m, dt_s: float):
    """Checked inputs and the pieces both solvers share: axle positions (n, 2), road elevation and
    velocity under each axle (n, 2), vehicle suspension and tyre matrices, static loads, beam models."""
    bridges, x_front, road_f, road_r = _check_inputs(vehicle, bridges, x_front_m, road_front_m, road_rear_m, dt_s)
    x_axle = np.column_stack([x_front, x_front - vehicle.wheelbase_m])
    R = np.column_stack([road_f, road_r])
    suspension = suspension_matrices(vehicle)
    kt, ct = tyre_properties(vehicle)
    Rd = np.column_stack([_road_velocity(road_f, dt_s, ct[0] > 0), _road_velocity(road_r, dt_s, ct[1] > 0)])
    W = np.array(vehicle.static_axle_loads_n)
    models = [assemble_beam(b) for b in bridges]
    return bridges, x_axle, R, Rd, suspension, (kt, ct), W, models


def simulate_coupled(vehicle: VehicleParams, bridges: Sequence[BridgeParams], x_front_m, road_front_m,
                     road_rear_m, dt_s: float, *, vehicle_dynamics: bool = True,
                     record_bridge_states: bool = False) -> CoupledResult:
    """Coupled vehicle-bridge time history (Eqs. 1-9), Newmark average acceleration at ``dt_s``.

    ``x_front_m[k]``: front-axle chainage at step k (any speed profile); the rear axle is
    ``wheelbase`` behind. ``road_*_m[k]``: road elevation R(x) under each axle at step k.
    The run starts in static equilibrium on the road under the wheels (coupled with the bridge if
    an axle starts on one); bridges not under the vehicle start undeformed and at rest.
    ``vehicle_dynamics=False`` replaces the vehicle by its constant static axle loads W_i (moving
    forces; vehicle arrays are zero). ``record_bridge_states`` adds each bridge's free-DOF
    displacement, velocity and acceleration history (memory n_steps x n_dof x 3).
    """
    bridges, x_axle, R, Rd, (Mv, Cs, Ks), (kt, ct), W, models = _prepare(
        vehicle, bridges, x_front_m, road_front_m, road_rear_m, dt_s)
    dyn = bool(vehicle_dynamics)
    n = x_axle.shape[0]
    n_br = len(models)
    nb_dof = np.array([m.n_dof for m in models], dtype=np.int64)
    off = np.concatenate([[0], np.cumsum(nb_dof)[:-1]]).astype(np.int64) if n_br else np.zeros(0, np.int64)
    n_tot = int(nb_dof.sum()) if n_br else 0
    nmax = int(nb_dof.max()) if n_br else 1
    phi_pad = np.zeros((max(n_br, 1), nmax, nmax))
    om2 = np.zeros(n_tot)
    cm = np.zeros(n_tot)
    mid = np.zeros(n_tot)
    phis = []
    for j, m in enumerate(models):
        w, phi = beam_modes(m)
        phis.append(phi)
        s = slice(off[j], off[j] + nb_dof[j])
        phi_pad[j, :nb_dof[j], :nb_dof[j]] = phi
        om2[s] = w**2
        cm[s] = m.rayleigh_a0 + m.rayleigh_a1 * w**2
        mid[s] = midspan_shape_vector(m) @ phi
    nm = newmark_constants(dt_s)
    dinv = 1.0 / (om2 + nm[0] + nm[1] * cm)
    Avinv = np.linalg.inv(Ks + nm[0] * Mv + nm[1] * Cs)
    ab = _axle_bridge_index(models, x_axle)
    bstart = np.array([m.params.start_chainage_m for m in models], dtype=float)
    ble = np.array([m.element_length_m for m in models], dtype=float)
    bne = np.array([m.params.n_elements for m in models], dtype=np.int64)
    g2f = -np.ones((max(n_br, 1), 2 * (int(bne.max()) if n_br else 0) + 2), dtype=np.int64)
    for j, m in enumerate(models):
        g2f[j, :m.global_to_free.size] = m.global_to_free

    phin0 = np.zeros((2, n_tot))
    for i in range(2):
        sv = _axle_shape(models, ab, x_axle, 0, i)
        if sv is not None:
            b = ab[0, i]
            v = np.zeros(nb_dof[b])
            for m in range(4):
                if sv[0][m] >= 0:
                    v += sv[1][m] * phis[b][sv[0][m]]
            phin0[i, off[b]:off[b] + nb_dof[b]] = v
    qv, av, eta, ddeta = _initial_state(dyn, Mv, Cs, Ks, kt, ct, W, R[0], Rd[0], ab[0], phin0, off, om2, cm, n_tot)
    if not dyn:
        qv, av = np.zeros(4), np.zeros(4)
    vv = np.zeros(4)
    deta = np.zeros(n_tot)
    started = np.zeros(max(n_br, 1), dtype=np.bool_)[:n_br]
    for i in range(2):
        if ab[0, i] >= 0:
            started[ab[0, i]] = True

    out_q = np.zeros((n, 4))
    out_v = np.zeros((n, 4))
    out_a = np.zeros((n, 4))
    out_u = np.zeros((n, 2))
    out_p = np.zeros((n, 2))
    out_mid = np.zeros((n, n_br))
    rows = n if record_bridge_states else 1
    out_eta = np.zeros((rows, n_tot))
    out_deta = np.zeros((rows, n_tot))
    out_ddeta = np.zeros((rows, n_tot))
    _kernel(dyn, nm, Mv, Cs, Ks, Avinv, kt, ct, W, R, Rd, ab, x_axle, bstart, ble, bne, g2f, off, nb_dof, phi_pad, om2, cm,
            dinv, mid, started, qv.copy(), vv, av.copy(), eta.copy(), deta, ddeta.copy(),
            out_q, out_v, out_a, out_u, out_p, out_mid, bool(record_bridge_states), out_eta, out_deta, out_ddeta)
    states = None
    if record_bridge_states:
        states = []
        for j in range(n_br):
            s = slice(off[j], off[j] + nb_dof[j])
            states.append((out_eta[:, s] @ phis[j].T, out_deta[:, s] @ phis[j].T, out_ddeta[:, s] @ phis[j].T))
    return CoupledResult(t_s=np.arange(n) * dt_s, x_axle_m=x_axle, vehicle_disp=out_q, vehicle_vel=out_v,
                         vehicle_acc=out_a, profile_under_axle_m=out_u, contact_force_n=out_p,
                         axle_bridge_index=ab, bridge_midspan_disp_m=out_mid,
                         bridge_ids=[b.bridge_id for b in bridges], bridge_states=states)


# --------------------------------------------------------------------------------------------
# reference: the straightforward dense coupled solve, physical coordinates, pure numpy
# --------------------------------------------------------------------------------------------

def simulate_coupled_dense(vehicle: VehicleParams, bridges: Sequence[BridgeParams], x_front_m, road_front_m,
                           road_rear_m, dt_s: float, *, vehicle_dynamics: bool = True) -> CoupledResult:
    """Reference implementation of :func:`simulate_coupled`: assembles M, C(t), K(t), F(t) of the
    whole system (vehicle + every bridge, physical DOFs) and solves it densely every step.
    Slow (O(N^3) per step); used by tests and the benchmark baseline. Always records bridge states."""
    bridges, x_axle, R, Rd, (Mv, Cs, Ks), (kt, ct), W, models = _prepare(
        vehicle, bridges, x_front_m, road_front_m, road_rear_m, dt_s)
    dyn = bool(vehicle_dynamics)
    n = x_axle.shape[0]
    nv = 4
    offs = np.cumsum([nv] + [m.n_dof for m in models])
    N = int(offs[-1])
    M0 = np.zeros((N, N))
    C0 = np.zeros((N, N))
    K0 = np.zeros((N, N))
    M0[:nv, :nv], C0[:nv, :nv], K0[:nv, :nv] = Mv, Cs, Ks
    if not dyn:
        M0[:nv, :nv] = np.eye(nv)  # frozen dummy vehicle DOFs (stay zero)
        C0[:nv, :nv] = 0.0
        K0[:nv, :nv] = np.eye(nv)
    mids = []
    for j, m in enumerate(models):
        s = slice(offs[j], offs[j + 1])
        M0[s, s], C0[s, s], K0[s, s] = m.M, m.C, m.K
        mids.append((s, midspan_shape_vector(m)))
    ab = _axle_bridge_index(models, x_axle)

    def system(k):
        K, C = K0.copy(), C0.copy()
        F = np.zeros(N)
        gs = []
        for i in range(2):
            g = np.zeros(N)
            if dyn:
                g[AXLE_DOFS[i]] = 1.0
            b = ab[k, i]
            sv = _axle_shape(models, ab, x_axle, k, i)
            if sv is not None:
                for mm in range(4):
                    if sv[0][mm] >= 0:
                        g[offs[b] + sv[0][mm]] -= sv[1][mm]
                F[offs[b]:offs[b + 1]] += g[offs[b]:offs[b + 1]] * W[i]
            if dyn:
                K += kt[i] * np.outer(g, g)
                C += ct[i] * np.outer(g, g)
                F += g * (kt[i] * R[k, i] + ct[i] * Rd[k, i])
            gs.append(g)
        return K, C, F, gs

    K, C, F, gs = system(0)
    F_static = F.copy()
    if dyn:
        for i in range(2):
            F_static -= gs[i] * ct[i] * Rd[0, i]
    q = np.linalg.solve(K, F_static)
    v = np.zeros(N)
    a = np.linalg.solve(M0, F - K @ q)
    nm = newmark_constants(dt_s)
    Q, V, A = np.zeros((n, N)), np.zeros((n, N)), np.zeros((n, N))
    U, P = np.zeros((n, 2)), np.zeros((n, 2))

    def record(k, gs):
        Q[k], V[k], A[k] = q, v, a
        for i in range(2):
            gq, gv = gs[i] @ q, gs[i] @ v
            if dyn:
                U[k, i] = R[k, i] + q[AXLE_DOFS[i]] - gq
                p_down = W[i] - kt[i] * (gq - R[k, i]) - ct[i] * (gv - Rd[k, i])
            else:
                U[k, i] = R[k, i] - gq
                p_down = W[i]
            P[k, i] = -p_down if ab[k, i] >= 0 else np.nan

    record(0, gs)
    for k in range(1, n):
        K, C, F, gs = system(k)
        rhs = F + M0 @ (nm[0] * q + nm[2] * v + nm[3] * a) + C @ (nm[1] * q + nm[4] * v + nm[5] * a)
        q_new = np.linalg.solve(K + nm[0] * M0 + nm[1] * C, rhs)
        a_new = nm[0] * (q_new - q) - nm[2] * v - nm[3] * a
        v = nm[1] * (q_new - q) - nm[4] * v - nm[5] * a
        q, a = q_new, a_new
        record(k, gs)
    mid = np.column_stack([Q[:, s] @ nvec for s, nvec in mids]) if mids else np.zeros((n, 0))
    states = [(Q[:, offs[j]:offs[j + 1]], V[:, offs[j]:offs[j + 1]], A[:, offs[j]:offs[j + 1]])
              for j in range(len(models))]
    return CoupledResult(t_s=np.arange(n) * dt_s, x_axle_m=x_axle, vehicle_disp=Q[:, :nv], vehicle_vel=V[:, :nv],
                         vehicle_acc=A[:, :nv], profile_under_axle_m=U, contact_force_n=P,
                         axle_bridge_index=ab, bridge_midspan_disp_m=mid,
                         bridge_ids=[b.bridge_id for b in bridges], bridge_states=states)
