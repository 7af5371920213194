"""`vbi-ros demo` end to end, twice at once (each leases its own ROS domain), in fast mode."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest

from ros_helpers import REPO, ros_available

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.skipif(not ros_available(), reason="rclpy not installed")
def test_two_demos_at_once_both_detect_every_bridge_end():
    pytest.importorskip("vbi_ros.detector.core")
    # two live systems on a machine of about one core, possibly loaded by other jobs: lossless
    # playback (reliable keep-all topics), so a starved detector makes its sim_node wait instead of
    # losing samples (which the detector would rightly refuse as data gaps); the timeouts only
    # bound a hung run, the pace is whatever the machine sustains
    cmd = [sys.executable, "-m", "vbi_ros.cli", "demo", "--fast", "--rate", "2", "--lossless", "--timeout", "400"]
    procs = [subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=500)[0] for p in procs]
    domains = []
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out[-3000:]
        domains.append(int(re.search(r"ROS_DOMAIN_ID=(\d+)", out).group(1)))
        assert "detected 4/4 bridge ends" in out, out[-3000:]
        errors = [float(x) for x in re.findall(r"error vs truth ([+-][0-9.]+) m", out)]
        assert len(errors) == 4 and max(abs(e) for e in errors) < 0.3, out
    assert domains[0] != domains[1]
