"""Start-up work of the entry points (issue 12): SciPy's import-time docstring rewrite is skipped
by the CLI and the nodes, never by ``import vbi_ros``, and changes no result."""
from __future__ import annotations

import os

from fresh_python import fresh_json, fresh_python, modules_after_command

NOTE = "Array API Standard Support"

PROBE = """
import json, sys
import numpy as np
{pre}
import scipy.signal
from scipy._lib._array_api import xp_capabilities_table
sos = scipy.signal.butter(4, [0.05, 0.3], btype="band", output="sos")
y = scipy.signal.sosfiltfilt(sos, np.sin(np.arange(500) * 0.3))
print(json.dumps({{"note": "{note}" in (scipy.signal.butter.__doc__ or ""),
                  "doc": "Butterworth digital and analog filter design" in (scipy.signal.butter.__doc__ or ""),
                  "table": len(xp_capabilities_table), "y": y.tolist()}}))
"""


def _probe(pre: str, **env: str) -> dict:
    return fresh_json(PROBE.format(pre=pre, note=NOTE), {**os.environ, **env})


def test_the_entry_points_skip_scipys_docstring_rewrite_and_change_no_result():
    plain = _probe("import vbi_ros, vbi_ros.detector.core")        # the library alone: SciPy untouched
    quick = _probe("from vbi_ros.cli import main; from vbi_ros._scipy_startup import skip_docstring_notes; "
                   "assert skip_docstring_notes()")
    kept = _probe("from vbi_ros._scipy_startup import skip_docstring_notes; assert not skip_docstring_notes()",
                  VBI_ROS_SCIPY_DOC_NOTES="1")
    if not plain["note"]:
        import pytest
        pytest.skip("this SciPy adds no array-API notes to its docstrings (nothing to skip)")
    assert not quick["note"] and quick["doc"]            # the note is not built, the docstring stays
    assert kept["note"]
    assert quick["table"] == plain["table"] > 100        # every function's capabilities still registered
    assert quick["y"] == plain["y"]                      # bit for bit


def test_the_cli_applies_it_before_any_command_imports_scipy():
    code = ("import sys; from vbi_ros import cli; cli.main(['--version']); "
            "from scipy._lib import _array_api; print(_array_api.FunctionDoc.__name__)")
    assert fresh_python(code).split()[-1] == "_KeepDoc"


def test_only_a_checked_scipy_release_is_patched():
    from vbi_ros._scipy_startup import tested_release

    assert tested_release("1.17.1") and tested_release("1.16.0")
    assert not tested_release("1.18.0") and not tested_release("2.0.0") and not tested_release("1.15.3")
    assert not tested_release("") and not tested_release("dev")


def test_too_late_is_a_no_op():
    code = ("import scipy.signal; from vbi_ros._scipy_startup import skip_docstring_notes; "
            "print(skip_docstring_notes())")
    assert fresh_python(code).strip() == "False"


def test_a_command_that_needs_no_scipy_does_not_import_it():
    code = ("import sys; from vbi_ros import cli; cli.main(['--version']); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'numba')))")
    assert fresh_python(code).split("\n")[-2] == "[]"


def test_reading_an_mcap_bag_does_not_import_the_bag_writer():
    """``detect`` reads bags with the project's MCAP reader: rosbags' rosbag2 Writer (and its
    sqlite3 storage, ~50 ms) is the writer's, not the reader's, and must not come with it."""
    code = ("import sys; from vbi_ros.bag.reader import read_bag; "
            "b = read_bag('bags/sample_drive'); assert b.info.vbi_ros and b.topics; "
            "print(sorted(m for m in sys.modules if m.startswith('rosbags.rosbag2') or m == 'vbi_ros.bag.writer'))")
    assert fresh_python(code).split("\n")[-2] == "[]"


def test_detect_needs_no_scipy_signal():
    """``vbi-ros detect`` on the sample drive runs without importing scipy.signal (and with it
    scipy.stats), scipy.interpolate or scipy.ndimage: its band-pass, FFT convolution, zoom DFT,
    cubic spline and running maximum come from vbi_ros.dsp.iir / fftconv / spline / indicators."""
    out, loaded = modules_after_command(["detect", "bags/sample_drive", "--references", "bags/references"],
                                        "m in ('scipy.signal', 'scipy.stats', 'scipy.interpolate', "
                                        "'scipy.ndimage', 'scipy.optimize')")
    assert out.count('"event"') == 4, out[:300]
    assert loaded == []


def _blas_probe(pre: str, **env: str) -> list[str]:
    """``OPENBLAS_NUM_THREADS`` and the OS thread count after ``pre`` and ``import numpy``."""
    code = (f"import os, sys\n{pre}\nimport numpy\n"
            "print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')))")
    clean = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS",
                                                                "OMP_NUM_THREADS")}
    return fresh_python(code, {**clean, **env}).split()[-2:]


def test_the_entry_points_run_openblas_on_one_thread_unless_told_otherwise():
    """OpenBLAS's spinning pool is the entry points' to leave out (the CLI, the node entries), before
    numpy loads; a count the user set wins, and a plain ``import vbi_ros`` changes nothing."""
    cli = _blas_probe("from vbi_ros.cli import main; main(['--version'])")
    node = _blas_probe("import types; m = types.ModuleType('fake_node'); m.main = lambda: 0; "
                       "sys.modules['fake_node'] = m\nfrom vbi_ros.entry import _run; _run('fake_node', 'fake_node')")
    told = _blas_probe("from vbi_ros.cli import main; main(['--version'])", OMP_NUM_THREADS="2")
    plain = _blas_probe("import vbi_ros, vbi_ros.cli")
    assert cli[0] == node[0] == "1"
    assert told[0] == plain[0] == "None"
    assert cli[1] == "1"                              # numpy loaded without a BLAS thread pool
    if (os.cpu_count() or 1) > 1:
        assert int(plain[1]) > 1                      # ... which it has otherwise, on this machine


def test_simulate_does_not_load_the_rosbags_typestore(tmp_path):
    """The writer's message templates are written from the CDR layouts (vbi_ros.bag.cdr), so
    ``vbi-ros simulate`` loads none of rosbags' message stores (~0.1 s)."""
    _, loaded = modules_after_command(["simulate", "-o", str(tmp_path / "d")],
                                      "m.startswith('rosbags.typesys.stores.ros2')")
    assert loaded == []
