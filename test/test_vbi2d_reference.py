"""Sample-by-sample match against VBI-2D (D. Cantero, run under Octave) on the paper's model."""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.physics.coupled import simulate_coupled

REL_TOL = 1e-7  # of each signal's peak; the README reports ~1e-9 agreement between codes

COLUMNS = {
    "acc_front_axle_m_s2": lambda r: r.vehicle_acc[:, 2],
    "acc_rear_axle_m_s2": lambda r: r.vehicle_acc[:, 3],
    "bridge_midspan_disp_m": lambda r: r.bridge_midspan_disp_m[:, 0],
    "body_bounce_disp_m": lambda r: r.vehicle_disp[:, 0],
    "body_pitch_rad": lambda r: r.vehicle_disp[:, 1],
    "front_axle_disp_m": lambda r: r.vehicle_disp[:, 2],
    "rear_axle_disp_m": lambda r: r.vehicle_disp[:, 3],
    "body_bounce_acc_m_s2": lambda r: r.vehicle_acc[:, 0],
    "body_pitch_acc_rad_s2": lambda r: r.vehicle_acc[:, 1],
    "contact_force_front_N": lambda r: r.contact_force_n[:, 0],
    "contact_force_rear_N": lambda r: r.contact_force_n[:, 1],
}


def _load(reference_data, case):
    d = reference_data / "vbi2d"
    path = d / f"{case}.csv"
    if not path.is_file():
        pytest.skip(f"{path} missing")
    data = np.genfromtxt(path, delimiter=",", names=True)
    v = VehicleParams()
    x = data["x_front_m"]
    if case.startswith("isoA"):
        prof = np.loadtxt(d / "isoA_seed1_profile.csv", delimiter=",", skiprows=1)
        rf = np.interp(x, prof[:, 0], prof[:, 1])
        rr = np.interp(x - v.wheelbase_m, prof[:, 0], prof[:, 1])
    else:
        rf = rr = np.zeros_like(x)
    dt = float(data["t_s"][1] - data["t_s"][0])
    res = simulate_coupled(v, [BridgeParams()], x, rf, rr, dt)
    return data, res, rf, rr


@pytest.mark.parametrize("case", ["smooth_v15", "isoA_seed1_v10"])
def test_matches_vbi2d(reference_data, case):
    data, res, rf, rr = _load(reference_data, case)
    np.testing.assert_allclose(res.x_axle_m[:, 1], data["x_rear_m"], atol=1e-9)
    # VBI-2D's profile_under_* columns hold the road R(x_i) alone (no bridge deflection): check
    # that we feed the same road, and that our u_i = R + y differs from it only on the bridge.
    np.testing.assert_allclose(rf, data["profile_under_front_m"], atol=1e-11)
    np.testing.assert_allclose(rr, data["profile_under_rear_m"], atol=1e-11)
    off = res.axle_bridge_index < 0
    np.testing.assert_array_equal(res.profile_under_axle_m[off[:, 0], 0], rf[off[:, 0]])
    for col, get in COLUMNS.items():
        ref, ours = data[col], get(res)
        both = np.isfinite(ref) & np.isfinite(ours)
        if col.startswith("contact_force"):
            # ours is NaN exactly where the axle is off the bridge; VBI-2D reports the tyre force
            # from one step before entry to the end of the run, so it is finite wherever ours is
            assert np.all(np.isfinite(ref[np.isfinite(ours)])), col
            assert both.sum() > 1000, col
        else:
            assert both.all(), col
        peak = np.max(np.abs(ref[both]))
        assert peak > 0, col
        err = np.max(np.abs(ours[both] - ref[both]))
        assert err <= REL_TOL * peak, f"{col}: max error {err:.3e} vs peak {peak:.3e}"
