"""The detector node's health for ``/diagnostics`` (no ROS import): a level that means something.

* ERROR: an input that was flowing is silent for ``silent_error_s`` while another input still
  flows (a dead sensor or link: no detection is possible), or no IMU ever arrived although
  odometry does.
* WARN: since the previous report, samples were lost (holes in the stamps, full queues,
  undecodable or NaN messages), an IMU/odometry gap split the signal or broke the stream, GPS
  was lost (no fix, dropout, silent) or a reference did not fit a pass (rejected alignment);
  also when no reference is loaded (no events possible), and for as long as the vehicle check
  finds the configured vehicle not the one the axles show (``core.vehicle_mismatch``: a
  set-up to correct, even where the detector synchronises with the measured wheelbase).
* OK otherwise (also when every input is silent: the vehicle is off, the drive ended).

Counters are cumulative; a WARN lasts for the report in which its counter grew.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

OK, WARN, ERROR = 0, 1, 2      # diagnostic_msgs/DiagnosticStatus levels

# (diagnostics key, what its growth means); keys missing from a report are skipped
LOSS_KEYS = (("front.dropped", "front IMU samples dropped"), ("rear.dropped", "rear IMU samples dropped"),
             ("odom.dropped", "odometry samples dropped"), ("front.nan", "front IMU NaN samples"),
             ("rear.nan", "rear IMU NaN samples"), ("overflow_dropped", "messages dropped (worker queue full)"),
             ("decode_rejected", "undecodable messages"))
GAP_KEYS = (("core.front_gaps", "front IMU gaps"), ("core.rear_gaps", "rear IMU gaps"),
            ("core.odom_gaps", "odometry gaps"), ("core.stream_breaks", "stream breaks"))
GPS_KEYS = (("core.gps_no_fix", "GPS without fix"), ("core.gps_dropouts", "GPS dropouts"))
FIT_KEYS = (("core.passes_rejected", "reference did not fit a pass"),
            ("core.alignment_errors", "alignment errors"))
REQUIRED_INPUTS = ("front", "rear", "odom")


@dataclass
class Health:
    """Turns successive diagnostics dictionaries into (level, message)."""

    silent_error_s: float = 1.0
    _previous: dict[str, float] = field(default_factory=dict)

    def assess(self, values: dict[str, Any], silent_s: dict[str, float | None], references_loaded: int
               ) -> tuple[int, str]:
        """``silent_s``: per input (front, rear, odom, gps) seconds since its last message (None =
        never received). Returns the level and a one-line message naming every reason."""
        errors, warns = [], []
        flowing = [k for k, s in silent_s.items() if s is not None and s < self.silent_error_s]
        if flowing:
            for name in REQUIRED_INPUTS:
                s = silent_s.get(name)
                if s is None:
                    errors.append(f"no {name} input")
                elif s >= self.silent_error_s:
                    errors.append(f"{name} input silent for {s:.1f} s")
            gps = silent_s.get("gps")
            if gps is not None and gps >= self.silent_error_s:
                warns.append(f"GPS silent for {gps:.1f} s")
        grown = self._grown(values)
        for keys in (LOSS_KEYS, GAP_KEYS, GPS_KEYS, FIT_KEYS):
            warns += [f"{text} (+{grown[key]:g})" for key, text in keys if key in grown]
        if references_loaded == 0:
            warns.append("no references loaded")
        mismatch = values.get("core.vehicle_mismatch")
        if isinstance(mismatch, str) and mismatch:
            warns.append(f"vehicle mismatch: {mismatch}")
        if errors:
            return ERROR, "; ".join(errors + warns)
        if warns:
            return WARN, "; ".join(warns)
        return OK, "running" if flowing else "idle: no input"

    def _grown(self, values: dict[str, Any]) -> dict[str, float]:
        grown: dict[str, float] = {}
        for keys in (LOSS_KEYS, GAP_KEYS, GPS_KEYS, FIT_KEYS):
            for key, _ in keys:
                try:
                    v = float(values[key])
                except (KeyError, TypeError, ValueError):
                    continue
                if v > self._previous.get(key, 0.0):
                    grown[key] = v - self._previous.get(key, 0.0)
                self._previous[key] = v
        return grown
