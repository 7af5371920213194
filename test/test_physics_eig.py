"""The simulator's numpy generalized eigensolver (physics/eig.py) against scipy.linalg.eigh, and
its numba loaded without the cffi and BLAS probes (physics/jit.py) still running every kernel."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.physics.beam import assemble_beam
from vbi_ros.physics.eig import generalized_eigh
from vbi_ros.physics.vehicle import vehicle_matrices

from fresh_python import fresh_json


@pytest.mark.parametrize("n_elements", [10, 30])
def test_beam_modes_match_scipy_and_are_mass_normalised(n_elements):
    m = assemble_beam(BridgeParams(n_elements=n_elements))
    w2_ref = scipy.linalg.eigh(m.K, m.M, eigvals_only=True)
    w2, phi = generalized_eigh(m.K, m.M)
    np.testing.assert_allclose(w2, w2_ref, rtol=1e-8)
    np.testing.assert_allclose(generalized_eigh(m.K, m.M, eigvals_only=True), w2, rtol=1e-8)
    np.testing.assert_allclose(phi.T @ m.M @ phi, np.eye(len(w2)), atol=1e-10)
    np.testing.assert_allclose(phi.T @ m.K @ phi, np.diag(w2), atol=1e-8 * w2.max())


def test_half_car_frequencies_match_scipy():
    M, _, K = vehicle_matrices(VehicleParams())
    np.testing.assert_allclose(generalized_eigh(K, M, eigvals_only=True),
                               scipy.linalg.eigh(K, M, eigvals_only=True), rtol=1e-10)


def test_a_mass_matrix_that_is_not_positive_definite_is_refused():
    with pytest.raises(np.linalg.LinAlgError):
        generalized_eigh(np.eye(2), np.diag([1.0, -1.0]))


PROBE = """
import json, sys
from vbi_ros._numba_startup import lean_numba
assert lean_numba()                                  # as the CLI and sim_node ask at start
import vbi_ros.physics.coupled                      # numba through vbi_ros.physics.jit
hidden = {"cffi": "cffi" in sys.modules, "scipy.linalg": "scipy.linalg" in sys.modules}
import numba.np.arraymath, numba.core.typing.cffi_utils
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.offline import detect_batches
from vbi_ros.scenario import load_scenario
from vbi_ros.simulate import simulate
from vbi_ros.suites import real_world as rw
from vbi_ros.dsp import odometry, sync
drive = simulate(load_scenario())                    # the paper's crossing: the coupled kernels
cfg = DetectorConfig()
refs = rw.build_references(drive, cfg)
events = detect_batches(rw.drive_batches(drive), refs, config=cfg)   # the sync/odometry kernels
errors = [float(rw.true_chainage_at(drive, e.stamp_ns)) - (drive.bridges[0].entry_chainage_m
          if e.event == "entry" else drive.bridges[0].exit_chainage_m) for e in events]
import cffi, scipy.linalg                            # importable as usual afterwards
print(json.dumps({"loaded_before": hidden, "blas": numba.np.arraymath._HAVE_BLAS,
                  "cffi": numba.core.typing.cffi_utils.SUPPORTED,
                  "compiled": [sync._grid_kernel is not None, odometry._compiled_kernel() is not None],
                  "errors_m": errors}))
"""


def test_numba_without_its_cffi_and_blas_probes_runs_every_kernel():
    got = fresh_json(PROBE)
    assert got["loaded_before"] == {"cffi": False, "scipy.linalg": False}
    assert got["blas"] is False and got["cffi"] is False       # the probes' verdicts stay
    assert got["compiled"] == [True, True]
    assert len(got["errors_m"]) == 2 and max(abs(e) for e in got["errors_m"]) < 0.05


def test_a_plain_library_import_keeps_numbas_cffi_and_blas_support():
    """Only the entry points ask for the lean import: a library user's own jitted code keeps
    ``np.dot`` (and cffi, when installed)."""
    code = ("import json, importlib.util\n"
            "import vbi_ros.physics.coupled\n"
            "import numba.np.arraymath as am, numba.core.typing.cffi_utils as cu\n"
            "print(json.dumps({'blas': am._HAVE_BLAS, 'cffi': cu.SUPPORTED,\n"
            "                  'cffi_installed': importlib.util.find_spec('cffi') is not None}))")
    got = fresh_json(code)
    assert got["blas"] is True
    assert got["cffi"] is got["cffi_installed"]
