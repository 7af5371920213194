"""The vehicle file: the half-car a user sets the detector up with (issue 14).

A YAML mapping with exactly the keys of the scenario file's ``vehicle:`` section
(``vbi_ros/config/paper.yaml``; :class:`vbi_ros.params.VehicleParams`, Eqs. 1-4 / Table I)::

    body_mass_kg: 18000.0
    pitch_inertia_kgm2: 65000.0
    suspension_damping_front_nspm: 1.0e+4
    suspension_damping_rear_nspm: 1.0e+4
    suspension_stiffness_front_npm: 1.0e+6
    suspension_stiffness_rear_npm: 1.0e+6
    axle_mass_front_kg: 1100.0
    axle_mass_rear_kg: 1100.0
    tyre_stiffness_front_npm: 3.5e+6
    tyre_stiffness_rear_npm: 3.5e+6
    d1_m: 1.875                 # CG to front axle; wheelbase = d1_m + d2_m
    d2_m: 1.875

``tyre_damping_front_nspm``, ``tyre_damping_rear_nspm`` (default 0) and ``gravity_mps2``
(default 9.81) may be added, as in the scenario file. Unknown keys, missing keys, non-numbers,
non-positive masses / stiffnesses / lengths and negative dampings are refused with one line
naming the field (:class:`VehicleFileError`, exit 2 on the CLI). ``vbi-ros vehicle identify``
writes such a file, with each estimate's 1-sigma in a comment.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
from pathlib import Path

from vbi_ros.errors import UserError
from vbi_ros.params import VehicleParams

REQUIRED_KEYS = ("body_mass_kg", "pitch_inertia_kgm2", "suspension_damping_front_nspm",
                 "suspension_damping_rear_nspm", "suspension_stiffness_front_npm",
                 "suspension_stiffness_rear_npm", "axle_mass_front_kg", "axle_mass_rear_kg",
                 "tyre_stiffness_front_npm", "tyre_stiffness_rear_npm", "d1_m", "d2_m")
OPTIONAL_KEYS = ("tyre_damping_front_nspm", "tyre_damping_rear_nspm", "gravity_mps2")


class VehicleFileError(UserError):
    """A vehicle file that cannot be used (the message names the file and the field)."""


def vehicle_from_mapping(data, where: str = "vehicle") -> VehicleParams:
    """Validated :class:`VehicleParams` from a parsed mapping; ``VehicleFileError`` naming the field."""
    if not isinstance(data, dict):
        raise VehicleFileError(f"{where}: must be a mapping of the vehicle keys "
                               f"({', '.join(REQUIRED_KEYS)}), got {type(data).__name__}")
    unknown = [k for k in data if k not in REQUIRED_KEYS + OPTIONAL_KEYS]
    if unknown:
        raise VehicleFileError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)})")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise VehicleFileError(f"{where}: missing key {missing[0]!r}")
    kw = {}
    for k, v in data.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise VehicleFileError(f"{where}: {k} must be a finite number, got {v!r}")
        kw[k] = float(v)
    veh = VehicleParams(**kw)
    try:
        veh.validate()
    except ValueError as exc:
        raise VehicleFileError(f"{where}: {exc}") from None
    if not veh.gravity_mps2 > 0:
        raise VehicleFileError(f"{where}: gravity_mps2 must be > 0, got {veh.gravity_mps2!r}")
    return veh


def load_vehicle_file(path: str | Path) -> VehicleParams:
    """Read and validate a vehicle file (YAML, safe loader)."""
    import yaml
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise VehicleFileError(f"vehicle file {path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise VehicleFileError(f"vehicle file {path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    return vehicle_from_mapping(data, f"vehicle file {path}")


def vehicle_to_mapping(vehicle: VehicleParams) -> dict:
    """The file's mapping (required keys, then the optional ones that differ from the defaults)."""
    d = dataclasses.asdict(vehicle)
    out = {k: float(d[k]) for k in REQUIRED_KEYS}
    default = VehicleParams()
    for k in OPTIONAL_KEYS:
        if d[k] != getattr(default, k):
            out[k] = float(d[k])
    return out


def save_vehicle_file(vehicle: VehicleParams, path: str | Path, comments: dict[str, str] | None = None,
                      header: str = "") -> Path:
    """Write the vehicle file atomically (a temporary file renamed into place); ``comments``: an
    end-of-line comment per key (e.g. the estimate's 1-sigma)."""
    path = Path(path)
    comments = comments or {}
    lines = [f"# {ln}" for ln in header.splitlines()] if header else []
    for k, v in vehicle_to_mapping(vehicle).items():
        c = comments.get(k)
        lines.append(f"{k}: {v!r}" + (f"   # {c}" if c else ""))
    tmp = path.with_name(f".{path.name}.partial")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


# ------------------------------------------------------------------------------------------
# CLI: --vehicle FILE.yaml beside --wheelbase-m
# ------------------------------------------------------------------------------------------
def add_vehicle_argument(p: argparse.ArgumentParser) -> None:
    """``--vehicle FILE.yaml`` and ``--wheelbase-m`` (which, with a vehicle file, must agree)."""
    p.add_argument("--vehicle", default=None, metavar="FILE.yaml",
                   help="the vehicle's half-car parameters (vehicle file; wheelbase = d1_m + d2_m); "
                        "default: the paper's half-car (Table I)")
    p.add_argument("--wheelbase-m", type=float, default=None,
                   help="front-to-rear axle distance (m); default: the vehicle file's d1_m + d2_m, else 3.75")


def vehicle_settings(args: argparse.Namespace) -> dict:
    """DetectorConfig keyword arguments from ``--vehicle`` / ``--wheelbase-m``: {"vehicle":
    VehicleParams, "wheelbase_m": float} (only the keys that were set)."""
    wb = getattr(args, "wheelbase_m", None)
    path = getattr(args, "vehicle", None)
    if path is None:
        return {} if wb is None else {"wheelbase_m": float(wb)}
    veh = load_vehicle_file(path)
    if wb is not None and abs(float(wb) - veh.wheelbase_m) > 1e-6:
        raise VehicleFileError(f"--wheelbase-m {wb:g} contradicts vehicle file {path} (d1_m + d2_m = "
                               f"{veh.wheelbase_m:g} m): give one of them")
    return {"vehicle": veh, "wheelbase_m": veh.wheelbase_m}


def with_vehicle_file(config, path: str, where: str = "vehicle_file"):
    """``config`` (a DetectorConfig) set up for the vehicle file at ``path`` ("" = unchanged).
    A ``wheelbase_m`` other than the default that contradicts the file is refused."""
    if not path:
        return config
    veh = load_vehicle_file(path)
    default_wb = type(config)().wheelbase_m
    if abs(config.wheelbase_m - default_wb) > 1e-9 and abs(config.wheelbase_m - veh.wheelbase_m) > 1e-6:
        raise VehicleFileError(f"{where}: wheelbase_m {config.wheelbase_m:g} contradicts {path} "
                               f"(d1_m + d2_m = {veh.wheelbase_m:g} m)")
    return dataclasses.replace(config, vehicle=veh, wheelbase_m=veh.wheelbase_m)
