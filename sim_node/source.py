"""Where sim_node's drive comes from: a scenario file (simulated at start-up) or a recorded drive bag."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from vbi_ros.errors import UserError

from .playlist import Playlist, TopicTrack, load_bag, merge_tracks


@dataclasses.dataclass(frozen=True)
class Overrides:
    """Scenario overrides from node parameters; NaN / negative = keep the scenario's value."""

    noise_pct: float = math.nan
    noise_sigma_mps2: float = math.nan
    gps_offset_m: float = math.nan
    gps_sigma_m: float = math.nan
    seed: int = -1

    def any(self) -> bool:
        return bool(self.nested())

    def nested(self) -> dict[str, Any]:
        """As nested scenario keys for :func:`vbi_ros.scenario.load_scenario` ``overrides``."""
        imu: dict[str, Any] = {}
        gps: dict[str, Any] = {}
        out: dict[str, Any] = {}
        if not math.isnan(self.noise_pct) and not math.isnan(self.noise_sigma_mps2):
            raise UserError("give noise_pct or noise_sigma_mps2, not both")
        if not math.isnan(self.noise_pct):
            imu = {"noise_pct": float(self.noise_pct), "sigma_mps2": None}
        if not math.isnan(self.noise_sigma_mps2):
            imu = {"noise_pct": None, "sigma_mps2": float(self.noise_sigma_mps2)}
        if not math.isnan(self.gps_offset_m):
            gps["offset_m"] = float(self.gps_offset_m)
        if not math.isnan(self.gps_sigma_m):
            gps["sigma_m"] = float(self.gps_sigma_m)
        if imu or gps:
            out["sensors"] = {k: v for k, v in (("imu", imu), ("gps", gps)) if v}
        if self.seed >= 0:
            out["seed"] = int(self.seed)
        return out


def simulate_drive(scenario_path: str | Path, overrides: Overrides):
    """The issue-2 simulator on a scenario file with the overrides applied."""
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate

    return simulate(load_scenario(scenario_path, overrides=overrides.nested()))


class LazyRows:
    """Serialized messages of one topic, encoded chunk by chunk on demand (sequential playback)."""

    def __init__(self, rows, n: int, chunk: int = 4096) -> None:
        self._rows, self._n, self._chunk = rows, int(n), int(chunk)
        self._k0, self._cache = -1, None

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i: int) -> bytes:
        k0 = (int(i) // self._chunk) * self._chunk
        if k0 != self._k0:
            self._cache = np.ascontiguousarray(self._rows(k0, min(k0 + self._chunk, self._n)))
            self._k0 = k0
        return self._cache[int(i) - k0].tobytes()


def playlist_from_drive(drive) -> Playlist:
    """Serialize a ``Drive`` with the bag writer's numpy CDR encoder (no bag file needed)."""
    from vbi_ros.bag.writer import CONTRACT_TOPICS, ODOM_TOPIC, encode_drive

    from .covariance import with_covariances

    tracks = []
    for topic, (stamps, rows) in encode_drive(drive).items():
        stamps = np.asarray(stamps, np.int64)
        if topic == ODOM_TOPIC:     # non-zero, documented odometry covariances (sim_node.covariance)
            rows = with_covariances(rows if callable(rows) else (lambda i0, i1, a=rows: a[i0:i1]))
        if callable(rows):          # lazy encoder rows(i0, i1) -> uint8[n, size]
            payloads = LazyRows(rows, stamps.size)
        else:
            payloads = [r.tobytes() for r in np.ascontiguousarray(rows)]
        tracks.append(TopicTrack(topic, CONTRACT_TOPICS[topic], stamps, payloads))
    return merge_tracks(tracks)


def load_source(scenario: str, bag: str, overrides: Overrides, save_bag: str = "") -> Playlist:
    """The playlist for sim_node: ``bag`` if given, else the simulated ``scenario``."""
    if bag and scenario:
        raise UserError("give either the 'scenario' or the 'bag' parameter, not both")
    if bag:
        if overrides.any():
            raise UserError("noise/GPS/seed overrides need a scenario; a bag is played as recorded")
        return load_bag(bag)
    if not scenario:
        raise UserError("sim_node needs a 'scenario' (YAML) or a 'bag' parameter")
    drive = simulate_drive(scenario, overrides)
    if save_bag:
        from vbi_ros.bag.writer import write_drive_bag
        write_drive_bag(drive, Path(save_bag), compression="zstd")
    return playlist_from_drive(drive)
