"""Odometry covariances sim_node publishes (the bag writer leaves them 0, "perfectly known").

``vehicle/odom`` carries a 1-D wheel odometer: ``pose.pose.position.x`` = distance along the road
since the start, ``twist.twist.linear.x`` = speed. Row-major 6 x 6 covariances (x, y, z, rot x,
rot y, rot z), as REP 105 fusion tools (robot_localization) read them:

* pose x: ``(ODOM_SCALE_SIGMA * x)**2 + ODOM_SIGMA_M**2``: a wheel odometer's error grows with the
  distance (tyre radius / scale error, here 1 %, the order the detector's wheelbase-lag check
  measures), plus a 1 cm floor;
* pose y, z, roll, pitch, yaw: not measured (a 1-D odometer) -> ``UNKNOWN_VAR`` (1e6), the usual
  "ignore this" value;
* twist x: ``(ODOM_SCALE_SIGMA * v)**2 + SPEED_SIGMA_MPS**2``; twist y, z: a wheeled vehicle does
  not move sideways or vertically (non-holonomic): ``LATERAL_SIGMA_MPS**2``; angular rates: not
  measured -> ``UNKNOWN_VAR``.

Ground truth (``ground_truth/odom``) keeps zero covariances: it is the simulation's exact state.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vbi_ros.bag import cdr

ODOM_SCALE_SIGMA = 0.01     # relative scale uncertainty of the wheel odometer
ODOM_SIGMA_M = 0.01         # distance floor, m
SPEED_SIGMA_MPS = 0.02      # speed floor, m/s
LATERAL_SIGMA_MPS = 0.05    # sideways / vertical speed of a wheeled vehicle, m/s
UNKNOWN_VAR = 1e6           # variance of a quantity not measured

_POSE_COV = 56              # bytes after the pose's position, i.e. layout["pos_x"] + 56
_TWIST_COV = 344 + 48       # twist.linear at +344, covariance after linear + angular


def covariances(x_m: np.ndarray, speed_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose and twist covariances, ``[n, 36]`` each, for odometer readings ``x_m``, ``speed_mps``."""
    x = np.nan_to_num(np.asarray(x_m, float))
    v = np.nan_to_num(np.asarray(speed_mps, float))
    n = x.size
    pose = np.zeros((n, 36))
    twist = np.zeros((n, 36))
    pose[:, 0] = (ODOM_SCALE_SIGMA * x) ** 2 + ODOM_SIGMA_M ** 2
    for k in (7, 14, 21, 28, 35):
        pose[:, k] = UNKNOWN_VAR
    twist[:, 0] = (ODOM_SCALE_SIGMA * v) ** 2 + SPEED_SIGMA_MPS ** 2
    twist[:, 7] = twist[:, 14] = LATERAL_SIGMA_MPS ** 2
    for k in (21, 28, 35):
        twist[:, k] = UNKNOWN_VAR
    return pose, twist


def _offsets(first: np.ndarray) -> tuple[int, int]:
    """Offsets of pose.position.x and twist.linear.x in these (equal-layout) Odometry messages."""
    frame_len = int(first[12:16].view("<u4")[0]) - 1
    c = cdr.odometry_child_offset(frame_len)
    child_len = int(first[c:c + 4].view("<u4")[0]) - 1
    layout = cdr.odometry_layout(frame_len, child_len)
    return layout.fields["pos_x"][0], layout.fields["twist_x"][0]


def with_covariances(rows: Callable[[int, int], np.ndarray]) -> Callable[[int, int], np.ndarray]:
    """Wrap an Odometry encoder ``rows(i0, i1) -> uint8[n, size]`` (one layout) so its messages
    carry :func:`covariances`, patched in at the offsets of :func:`cdr.odometry_layout`."""
    def patched(i0: int, i1: int) -> np.ndarray:
        r = np.array(rows(i0, i1), dtype=np.uint8, copy=True)
        if r.shape[0] == 0:
            return r
        o, v_at = _offsets(r[0])
        x = r[:, o:o + 8].copy().view("<f8")[:, 0]
        v = r[:, v_at:v_at + 8].copy().view("<f8")[:, 0]
        pose, twist = covariances(x, v)
        r[:, o + _POSE_COV:o + _POSE_COV + 288] = pose.astype("<f8").view(np.uint8)
        r[:, o + _TWIST_COV:o + _TWIST_COV + 288] = twist.astype("<f8").view(np.uint8)
        return r
    return patched
