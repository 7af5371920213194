"""The node processes on their own: SIGINT exits 0, bad parameters exit 2 naming the parameter."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from ros_helpers import REF_DRIVE, ros_session, wait_until  # noqa: F401

pytestmark = pytest.mark.ros


def _run(session, cmd, timeout=120):
    return subprocess.run(cmd, env=session.env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(not REF_DRIVE.is_dir(), reason="shared reference drive missing")
def test_sim_node_sigint_mid_drive_exits_0(ros_session, tmp_path):
    from vbi_ros.ros import procs
    log = tmp_path / "sim.log"
    p = procs.start(procs.node_command("sim_node", params={"bag": str(REF_DRIVE), "mode": "realtime"}),
                    ros_session.env, log)
    assert wait_until(lambda: "drive ready" in log.read_text(), 90.0), log.read_text()
    time.sleep(1.0)
    # SIGINT mid-drive ends it cleanly (exit 0); how fast is not asserted (a loaded machine)
    assert procs.stop(p, timeout_s=60.0) == 0, log.read_text()
    assert "Traceback" not in log.read_text()


def test_detector_node_sigint_exits_0_and_bad_parameters_exit_2(ros_session, tmp_path):
    pytest.importorskip("vbi_ros.detector.core")
    from vbi_ros.ros import procs
    log = tmp_path / "det.log"
    p = procs.start(procs.node_command("detector_node"), ros_session.env, log)
    assert wait_until(lambda: "listening on" in log.read_text(), 90.0), log.read_text()
    assert procs.stop(p) == 0, log.read_text()
    assert "no references loaded" in log.read_text()
    bad = _run(ros_session, procs.node_command("detector_node", params={"step_m": 0.5}))
    assert bad.returncode == 2 and "step_m" in bad.stderr, bad.stderr[-1500:]
    missing = _run(ros_session, procs.node_command("detector_node", params={"references": [str(tmp_path / "none")]}))
    assert missing.returncode == 2 and "none" in missing.stderr, missing.stderr[-1500:]


def test_sim_node_and_record_reject_bad_input_with_exit_2(ros_session, tmp_path):
    from vbi_ros.ros import procs
    r = _run(ros_session, procs.node_command("sim_node", params={"bag": str(REF_DRIVE), "mode": "warp"}))
    assert r.returncode == 2 and "mode" in r.stderr
    r = _run(ros_session, procs.node_command("sim_node", params={"bag": str(tmp_path / "nope")}))
    assert r.returncode == 2 and "nope" in r.stderr
    r = _run(ros_session, [sys.executable, "-m", "vbi_ros.cli", "record", "-o", str(tmp_path / "b"),
                           "--topics", "/not/a/topic", "--duration", "1"])
    assert r.returncode == 2 and "/not/a/topic" in r.stderr and not (tmp_path / "b").exists()
