"""The data model of one simulated drive: what the simulator produces and what bags, sim_node and
plots consume. Plain numpy arrays in SI units; stamps are seconds from ``t0_ns``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class ImuSeries:
    """Both axle accelerometers, sampled together at ``fs_hz``.

    ``acc_*_mps2`` is the measured absolute vertical acceleration of the unsprung mass (gravity
    excluded, noise included); a bag or topic carries ``acc + g`` as the specific force (REP-145).
    """

    t_s: np.ndarray
    acc_front_mps2: np.ndarray
    acc_rear_mps2: np.ndarray
    sigma_front_mps2: float
    sigma_rear_mps2: float


@dataclass
class OdomSeries:
    """Wheel odometry: distance since start (with scale error, if any) and speed."""

    t_s: np.ndarray
    distance_m: np.ndarray
    speed_mps: np.ndarray


@dataclass
class GpsSeries:
    """GNSS fixes of the antenna above the front axle."""

    t_s: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    altitude_m: np.ndarray
    sigma_m: float


@dataclass
class TruthSeries:
    """True front-axle chainage and speed (evaluation only)."""

    t_s: np.ndarray
    chainage_m: np.ndarray
    speed_mps: np.ndarray


@dataclass
class BridgeSite:
    bridge_id: str
    entry_chainage_m: float
    exit_chainage_m: float


@dataclass
class SimulationTrace:
    """Noise-free per-sample physics output (the ``--csv`` columns)."""

    t_s: np.ndarray
    x_front_m: np.ndarray
    x_rear_m: np.ndarray
    acc_front_mps2: np.ndarray
    acc_rear_mps2: np.ndarray
    midspan_disp_m: np.ndarray
    profile_under_front_m: np.ndarray
    profile_under_rear_m: np.ndarray
    contact_force_front_n: np.ndarray
    contact_force_rear_n: np.ndarray


@dataclass
class Drive:
    """Everything one simulated drive publishes, plus its ground truth."""

    t0_ns: int
    fs_hz: float
    imu: ImuSeries
    odom: OdomSeries
    gps: GpsSeries
    truth: TruthSeries
    trace: SimulationTrace
    bridges: list[BridgeSite]
    wheelbase_m: float
    metadata: dict[str, Any] = field(default_factory=dict)

    def stamp_ns(self, t_s: np.ndarray) -> np.ndarray:
        """Exact integer stamps ``t0 + t`` (ns) for sample times in seconds."""
        return self.t0_ns + np.round(np.asarray(t_s) * 1e9).astype(np.int64)
