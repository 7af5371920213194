#!/usr/bin/env python3
"""Regenerate ``bags/``: the sample drive of the demo route and the references of its bridges.

    python bags/make_sample.py            # (in the project venv)

* ``bags/sample_drive/``   rosbag2 MCAP (zstd chunks) of ``vbi_ros/config/demo_route.yaml``:
  two bridges (B1 0-30 m, B2 140-160 m) on an ISO class A road, 14 m/s, MEMS-class IMU, GPS -7 m;
* ``bags/references/``     ``B1.npz``, ``B2.npz`` built from a simulated reference pass
  (``vbi_ros/config/demo_reference.yaml``: same road, 10 m/s) with the surveyed ends;
* ``bags/sample_drive.truth.json``  true chainage of every bridge end.

Check: ``vbi-ros detect bags/sample_drive --references bags/references``.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_ros.ros.sample import make_sample  # noqa: E402


def main() -> int:
    out = make_sample(Path(__file__).resolve().parent)
    print(f"wrote {out['bag']}")
    for r in out["references"]:
        print(f"wrote {r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
