"""Scenario: everything one simulated drive needs, loaded from YAML and validated.

Defaults are the paper's case (Tables I-II): the half-car at 10 m/s over one 30 m bridge from
chainage 0 to 30 m, front axle from -30 m to +60 m, smooth road, 1 kHz, noise X = 1 %.
Every key is optional; unknown keys are errors (typos!). Units are SI and named in the key.

Scenario YAML schema (``vbi_ros/config/paper.yaml`` is a complete example)::

    name: paper                   # free text, copied into the bag metadata
    seed: 0                       # sensor-noise seed (and the road seed unless road.seed is set)
    t0_ns: 1767225600000000000    # stamp of the first sample (ns since the epoch)
    start_m: -30.0                # front-axle chainage at t = 0 (rear axle wheelbase behind)
    end_m: 60.0                   # front-axle chainage at the last sample
    wander_m: 0.0                 # lateral offset of the wheel path on the 2-D road surface (m)
    vehicle_dynamics: true        # false: the vehicle is replaced by its static axle loads
    solver_rate_hz: null          # physics step rate; null = max(1000, sensors.imu.fs_hz);
                                  #   must be an integer multiple of sensors.imu.fs_hz
    vehicle:                      # half-car, Table I (vbi_ros.params.VehicleParams)
      body_mass_kg: 18000.0
      pitch_inertia_kgm2: 65000.0
      suspension_damping_front_nspm: 10000.0   # ..._rear_nspm likewise
      suspension_stiffness_front_npm: 1.0e6    # ..._rear_npm likewise
      axle_mass_front_kg: 1100.0               # axle_mass_rear_kg likewise
      tyre_stiffness_front_npm: 3.5e6          # ..._rear_npm likewise
      tyre_damping_front_nspm: 0.0             # ..._rear_nspm likewise
      d1_m: 1.875                              # CG to front axle
      d2_m: 1.875                              # CG to rear axle
      gravity_mps2: 9.81
    bridges:                      # list (may be empty); simply supported beams, Table II
      - bridge_id: P30
        span_m: 30.0
        n_elements: 15
        mass_per_length_kgpm: 3000.0
        flexural_rigidity_nm2: 1.56e10
        damping_ratio: 0.0        # Rayleigh, on modes 1 and 2
        start_chainage_m: 0.0     # entry support
    road:
      type: smooth                # smooth | iso | csv
      class: null                 # iso: A | B | C | D | E (ISO 8608 Gd(0.1) = 16 ... 4096e-6 m^3)
      gd_n0_m3: null              # iso: explicit Gd(0.1 cycles/m) instead of a class
      waviness: 2.0               # iso: w
      n_min_cpm: 0.01             # iso: band, cycles/m
      n_max_cpm: 10.0
      seed: null                  # iso: surface seed (null = the scenario seed); same seed, same surface
      period_m: 16384.0           # iso: the surface repeats after this length
      csv: null                   # csv: file x_m,elevation_m (relative to the scenario file)
      fade_in_m: 10.0             # raised-cosine fade-in from start_m (iso/csv; 0 = none)
      features: []                # added on top of any road type, e.g.
        # - {type: pothole, at_m: 120.0, length_m: 0.4, depth_m: 0.02}   # raised-cosine dip
        # - {type: joint, at_m: -0.2, length_m: 0.05, depth_m: 0.005}    # expansion joint
        # - {type: patch, from_m: 300, to_m: 420, class: C, seed: 5}     # rough patch, 1 m tapers
    speed: 10.0                   # a number = constant speed, or a profile:
    # speed:
    #   initial_mps: 20.0
    #   segments:                 # in order; after the last one the speed stays constant
    #     - {until_m: -5.0}                          # cruise (accel_mps2 defaults to 0)
    #     - {accel_mps2: -3.0, until_speed_mps: 8.0} # brake on the bridge
    #     - {accel_mps2: -2.0, until_speed_mps: 0.0} # come to rest ...
    #     - {stop_s: 60.0}                           # ... stand a minute (bus stop) ...
    #     - {accel_mps2: 1.5, duration_s: 8.0}       # ... and go
    #   each segment ends at exactly one of until_m (front-axle chainage), duration_s,
    #   until_speed_mps; stop_s only when at rest. A profile must not reverse or end at rest
    #   before end_m.
    sensors:
      imu:
        fs_hz: 1000.0             # accelerometer rate (decimated, zero-phase, from the solver rate)
        noise_pct: 1.0            # paper's rule: 3.5 sigma = X % of max |noise-free acc|, per axle
        sigma_mps2: null          # or an absolute white-noise sigma (m/s^2); give one of the two
      gps:
        rate_hz: 10.0             # fixes of the antenna above the front axle
        offset_m: 0.0             # constant along-road error (+ = ahead)
        sigma_m: 0.3              # white noise, east and north each
        lag_s: 0.0                # a fix reports where the antenna was lag_s earlier
        dropouts: []              # [[from_s, to_s], ...]: no fixes in these intervals
        jumps: []                 # [{from_s, to_s, offset_m}]: extra along-road error (multipath)
      odom:
        rate_hz: 100.0            # wheel odometry (and the ground-truth topic) rate
        scale_error: 0.0          # distance and speed multiplied by (1 + scale_error)
    route:                        # straight road, chainage 0 at the origin
      origin_lat_deg: 36.08
      origin_lon_deg: 140.11
      heading_deg: 90.0           # clockwise from north (90 = east)
      altitude_m: 0.0

Public API: :class:`Scenario` (and its parts), :func:`load_scenario`, :func:`scenario_from_dict`,
:func:`scenario_to_dict`, :func:`validate_scenario`, :func:`speed_plan` / :class:`SpeedPlan`.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vbi_ros.errors import ScenarioError
from vbi_ros.params import BridgeParams, TrafficVehicle, VehicleParams
from vbi_ros.physics.road import ISO_CLASSES_M3, read_profile_csv

MAX_SAMPLES = 5_000_000  # ~1.4 h at 1 kHz; the coupled result holds ~25 floats per step
DEFAULT_T0_NS = 1767225600000000000  # 2026-01-01T00:00:00Z


@dataclass(frozen=True)
class RoadFeature:
    """A local road feature added to the profile: ``pothole``/``joint`` (raised-cosine dip of
    ``depth_m`` over ``length_m`` starting at ``at_m``) or ``patch`` (an independent ISO surface of
    ``class``/``gd_n0_m3`` between ``from_m`` and ``to_m`` with 1 m raised-cosine tapers)."""

    type: str = "pothole"
    at_m: float | None = None
    length_m: float | None = None
    depth_m: float | None = None
    from_m: float | None = None
    to_m: float | None = None
    road_class: str | None = None
    gd_n0_m3: float | None = None
    seed: int | None = None


@dataclass(frozen=True)
class RoadSpec:
    type: str = "smooth"
    road_class: str | None = None
    gd_n0_m3: float | None = None
    waviness: float = 2.0
    n_min_cpm: float = 0.01
    n_max_cpm: float = 10.0
    seed: int | None = None
    period_m: float = 16384.0
    csv: str | None = None
    fade_in_m: float = 10.0
    features: tuple[RoadFeature, ...] = ()

    def gd(self) -> float | None:
        """Gd(n0) in m^3 of an ISO road (explicit value, else the class)."""
        if self.gd_n0_m3 is not None:
            return float(self.gd_n0_m3)
        return ISO_CLASSES_M3.get(str(self.road_class).upper()) if self.road_class else None


@dataclass(frozen=True)
class SpeedSegment:
    accel_mps2: float = 0.0
    until_m: float | None = None
    duration_s: float | None = None
    until_speed_mps: float | None = None
    stop_s: float | None = None


@dataclass(frozen=True)
class SpeedProfile:
    initial_mps: float = 10.0
    segments: tuple[SpeedSegment, ...] = ()


@dataclass(frozen=True)
class ImuSpec:
    fs_hz: float = 1000.0
    noise_pct: float | None = 1.0
    sigma_mps2: float | None = None


@dataclass(frozen=True)
class GpsJump:
    from_s: float = 0.0
    to_s: float = 0.0
    offset_m: float = 0.0


@dataclass(frozen=True)
class GpsSpec:
    rate_hz: float = 10.0
    offset_m: float = 0.0
    sigma_m: float = 0.3
    lag_s: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()
    jumps: tuple[GpsJump, ...] = ()


@dataclass(frozen=True)
class OdomSpec:
    rate_hz: float = 100.0
    scale_error: float = 0.0


@dataclass(frozen=True)
class SensorSpec:
    imu: ImuSpec = field(default_factory=ImuSpec)
    gps: GpsSpec = field(default_factory=GpsSpec)
    odom: OdomSpec = field(default_factory=OdomSpec)


@dataclass(frozen=True)
class RouteSpec:
    origin_lat_deg: float = 36.08
    origin_lon_deg: float = 140.11
    heading_deg: float = 90.0
    altitude_m: float = 0.0


@dataclass(frozen=True)
class Scenario:
    name: str = "paper"
    seed: int = 0
    t0_ns: int = DEFAULT_T0_NS
    start_m: float = -30.0
    end_m: float = 60.0
    wander_m: float = 0.0
    vehicle_dynamics: bool = True
    solver_rate_hz: float | None = None
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    bridges: tuple[BridgeParams, ...] = field(default_factory=lambda: (BridgeParams(),))
    traffic: tuple[TrafficVehicle, ...] = ()   # other vehicles (constant moving loads) on the bridges
    road: RoadSpec = field(default_factory=RoadSpec)
    speed: SpeedProfile = field(default_factory=SpeedProfile)
    sensors: SensorSpec = field(default_factory=SensorSpec)
    route: RouteSpec = field(default_factory=RouteSpec)

    @property
    def solver_hz(self) -> float:
        if self.solver_rate_hz is not None:
            return float(self.solver_rate_hz)
        return max(1000.0, float(self.sensors.imu.fs_hz))

    @property
    def road_seed(self) -> int:
        return int(self.road.seed if self.road.seed is not None else self.seed)


# YAML key -> dataclass field where Python forbids the name
_RENAMES = {"class": "road_class"}
_RENAMES_BACK = {v: k for k, v in _RENAMES.items()}


# ------------------------------------------------------------------------------------------
# dict -> dataclasses
# ------------------------------------------------------------------------------------------

def _fail(where: str, msg: str) -> typing.NoReturn:
    raise ScenarioError(f"{where} {msg}" if where else msg)


def _number(value: Any, where: str, integer: bool = False) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if isinstance(value, str):
            try:
                value = float(value) if not integer else int(value)
            except ValueError:
                _fail(where, f"must be a number, got {value!r}")
        else:
            _fail(where, f"must be a number, got {value!r}")
    if integer:
        if isinstance(value, float):
            if not value.is_integer():
                _fail(where, f"must be an integer, got {value!r}")
            value = int(value)
        return int(value)
    value = float(value)
    if not math.isfinite(value):
        _fail(where, f"must be finite, got {value!r}")
    return value


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or origin is types.UnionType:
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _convert(non_none[0], value, where)
    if origin is tuple:
        if value is None:
            value = []
        if not isinstance(value, (list, tuple)):
            _fail(where, f"must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            _fail(where, f"must be a list of {len(args)} values, got {value!r}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            _fail(where, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        return _number(value, where, integer=True)
    if tp is float:
        return _number(value, where)
    if tp is str:
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            _fail(where, f"must be a string, got {value!r}")
        return str(value)
    return value


def _build(cls: type, data: Any, where: str):
    if isinstance(data, cls):
        return data
    if data is None:
        data = {}
    if not isinstance(data, dict):
        _fail(where, f"must be a mapping of keys, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    yaml_names = [_RENAMES_BACK.get(n, n) for n in names]
    kwargs = {}
    for key, value in data.items():
        attr = _RENAMES.get(str(key), str(key))
        full = f"{where}.{key}" if where else str(key)
        if attr not in names:
            close = difflib.get_close_matches(str(key), yaml_names, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(yaml_names)})"
            _fail(full, f"is not a known key{hint}")
        kwargs[attr] = _convert(hints[attr], value, full)
    return cls(**kwargs)


def scenario_from_dict(data: dict | None, *, base_dir: str | Path | None = None,
                       validate: bool = True) -> Scenario:
    """Build (and by default validate) a :class:`Scenario` from a plain dict (parsed YAML).

    ``speed`` may be a number (constant speed). A relative ``road.csv`` is resolved against
    ``base_dir`` (the scenario file's directory).
    """
    data = dict(data or {})
    speed = data.get("speed")
    if speed is not None and not isinstance(speed, dict):
        data["speed"] = {"initial_mps": speed}
    sensors = data.get("sensors")
    if isinstance(sensors, dict) and isinstance(sensors.get("imu"), dict):
        imu = sensors["imu"]
        if imu.get("sigma_mps2") is not None and "noise_pct" not in imu:
            data["sensors"] = {**sensors, "imu": {**imu, "noise_pct": None}}
    scenario = _build(Scenario, data, "")
    if scenario.road.csv is not None and base_dir is not None and not Path(scenario.road.csv).is_absolute():
        scenario = dataclasses.replace(
            scenario, road=dataclasses.replace(scenario.road, csv=str(Path(base_dir) / scenario.road.csv)))
    if validate:
        validate_scenario(scenario)
    return scenario


def load_scenario(path: str | Path | None = None, *, overrides: dict | None = None) -> Scenario:
    """Load a scenario YAML file (None: the paper's case), apply nested ``overrides``, validate."""
    data: dict = {}
    base_dir = None
    if path is not None:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"scenario file {p}: cannot read ({exc.__class__.__name__})") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ScenarioError(f"scenario file {p}: not valid YAML ({exc})".replace("\n", " ")) from None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ScenarioError(f"scenario file {p}: the top level must be a mapping of keys")
        base_dir = p.parent
    if overrides:
        data = merge_overrides(data, overrides)
    return scenario_from_dict(data, base_dir=base_dir)


def merge_overrides(data: dict, overrides: dict) -> dict:
    """Recursively merge ``overrides`` into ``data`` (a copy); a non-dict value replaces."""
    out = dict(data)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_overrides(out[key], value)
        else:
            out[key] = value
    return out


def scenario_to_dict(scenario: Scenario) -> dict:
    """Plain-data (YAML/JSON-able) form; ``scenario_from_dict`` of it gives the scenario back."""
    def conv(obj):
        if dataclasses.is_dataclass(obj):
            return {_RENAMES_BACK.get(f.name, f.name): conv(getattr(obj, f.name))
                    for f in dataclasses.fields(obj)}
        if isinstance(obj, (tuple, list)):
            return [conv(v) for v in obj]
        return obj
    return conv(scenario)


# ------------------------------------------------------------------------------------------
# speed profile -> piecewise constant acceleration
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SpeedPlan:
    """Piecewise constant-acceleration kinematics of the front axle from t = 0 to ``end_s``."""

    t0_s: np.ndarray
    x0_m: np.ndarray
    v0_mps: np.ndarray
    a_mps2: np.ndarray
    end_s: float

    def _piece(self, t):
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.t0_s, t, side="right") - 1, 0, self.t0_s.size - 1)
        return i, t - self.t0_s[i]

    def position_m(self, t_s) -> np.ndarray:
        i, tau = self._piece(t_s)
        return self.x0_m[i] + self.v0_mps[i] * tau + 0.5 * self.a_mps2[i] * tau * tau

    def speed_mps(self, t_s) -> np.ndarray:
        i, tau = self._piece(t_s)
        return np.maximum(self.v0_mps[i] + self.a_mps2[i] * tau, 0.0)

    def sample_times_s(self, rate_hz: float) -> np.ndarray:
        """t_k = k / rate for k = 0 .. floor(end_s * rate) (both ends included when on the grid)."""
        n = int(math.floor(self.end_s * rate_hz + 1e-6)) + 1
        return np.arange(n) / float(rate_hz)


def _time_to_reach(dx: float, v: float, a: float) -> float | None:
    """Smallest t >= 0 with v t + a t^2 / 2 = dx (dx >= 0), or None if never reached moving forward."""
    if dx <= 0:
        return 0.0
    if abs(a) < 1e-15:
        return dx / v if v > 0 else None
    disc = v * v + 2 * a * dx
    if disc < 0:
        return None
    root = math.sqrt(disc)
    return 2 * dx / (v + root) if v + root > 0 else None


def speed_plan(speed: SpeedProfile, start_m: float, end_m: float) -> SpeedPlan:
    """Integrate the speed profile from ``start_m`` until the front axle reaches ``end_m``.

    Raises ScenarioError naming the segment for a profile that reverses, never arrives, or
    leaves the vehicle at rest before ``end_m``.
    """
    t, x, v = 0.0, float(start_m), float(speed.initial_mps)
    pieces: list[tuple[float, float, float, float]] = []

    def add(a: float, dur: float, where: str) -> bool:
        """Append a piece; truncate at end_m. True when end_m was reached."""
        nonlocal t, x, v
        reach = _time_to_reach(end_m - x, v, a)
        if reach is not None and reach <= dur + 1e-12:
            pieces.append((t, x, v, a))
            t += reach
            v = max(v + a * reach, 0.0)
            x = end_m
            return True
        pieces.append((t, x, v, a))
        x += v * dur + 0.5 * a * dur * dur
        v = max(v + a * dur, 0.0)
        t += dur
        return False

    for i, seg in enumerate(speed.segments):
        where = f"speed.segments[{i}]"
        if seg.stop_s is not None:
            others = [n for n in ("until_m", "duration_s", "until_speed_mps") if getattr(seg, n) is not None]
            if others or seg.accel_mps2 != 0.0:
                _fail(where, "with stop_s takes no other keys")
            if not seg.stop_s > 0:
                _fail(f"{where}.stop_s", f"must be > 0, got {seg.stop_s!r}")
            if v > 1e-9:
                _fail(f"{where}.stop_s", f"needs the vehicle at rest, but it moves at {v:.3g} m/s "
                      f"(brake first with until_speed_mps: 0)")
            v = 0.0
            add(0.0, float(seg.stop_s), where)
            continue
        ends = [n for n in ("until_m", "duration_s", "until_speed_mps") if getattr(seg, n) is not None]
        if len(ends) != 1:
            _fail(where, "needs exactly one of until_m, duration_s, until_speed_mps (or stop_s), "
                  f"got {ends or 'none'}")
        a = float(seg.accel_mps2)
        if seg.duration_s is not None:
            dur = float(seg.duration_s)
            if not dur > 0:
                _fail(f"{where}.duration_s", f"must be > 0, got {dur!r}")
            if a < 0 and v + a * dur < -1e-9:
                _fail(where, f"brakes to rest after {v / -a:.3g} s, before its duration_s = {dur:g} "
                      f"(end it with until_speed_mps: 0)")
            if v <= 0 and a <= 0:
                _fail(where, "the vehicle is at rest and accel_mps2 <= 0 (use stop_s to stand still)")
        elif seg.until_speed_mps is not None:
            target = float(seg.until_speed_mps)
            if target < 0:
                _fail(f"{where}.until_speed_mps", f"must be >= 0, got {target!r}")
            if abs(target - v) < 1e-12:
                continue
            if a == 0 or (target - v) / a < 0:
                _fail(where, f"accel_mps2 = {a:g} never takes the speed from {v:.3g} to {target:g} m/s")
            dur = (target - v) / a
        else:
            until = float(seg.until_m)
            if until < x - 1e-9:
                _fail(f"{where}.until_m", f"= {until:g} is behind the vehicle (at {x:.3f} m)")
            dur_opt = _time_to_reach(until - x, v, a)
            if dur_opt is None:
                _fail(where, f"never reaches until_m = {until:g} (at rest from "
                      f"{x + (v * v / (2 * -a) if a < 0 else 0):.3f} m)")
            dur = dur_opt
        if dur > 0 and add(a, dur, where):
            break
    else:
        if x < end_m:
            if v <= 0:
                where = "speed.initial_mps" if not speed.segments else "speed.segments"
                _fail(where, f"the vehicle is at rest at {x:.3f} m before end_m = {end_m:g} "
                      "(a constant speed must be > 0; a profile must end moving)")
            add(0.0, (end_m - x) / v, "speed")
    arr = np.asarray(pieces, dtype=float).reshape(-1, 4)
    return SpeedPlan(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], end_s=t)


# ------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------

def _positive(value, where):
    if value is None or not value > 0:
        _fail(where, f"must be > 0, got {value!r}")


def _non_negative(value, where):
    if value is None or not value >= 0:
        _fail(where, f"must be >= 0, got {value!r}")


def validate_scenario(s: Scenario) -> None:
    """Raise one ScenarioError naming the first invalid field."""
    try:
        s.vehicle.validate()
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    if not s.vehicle.gravity_mps2 > 0:
        _fail("vehicle.gravity_mps2", f"must be > 0, got {s.vehicle.gravity_mps2!r}")
    ids = set()
    for j, tv in enumerate(s.traffic):
        try:
            tv.validate(where=f"traffic[{j}]")
        except ValueError as exc:
            _fail(f"traffic[{j}]", str(exc).split(": ", 1)[-1])
    for j, b in enumerate(s.bridges):
        try:
            b.validate(where=f"bridges[{j}]")
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
        if not math.isfinite(b.start_chainage_m):
            _fail(f"bridges[{j}].start_chainage_m", "must be finite")
        if b.bridge_id in ids:
            _fail(f"bridges[{j}].bridge_id", f"{b.bridge_id!r} is used twice")
        ids.add(b.bridge_id)
    order = sorted(range(len(s.bridges)), key=lambda j: s.bridges[j].start_chainage_m)
    for ia, ib in zip(order[:-1], order[1:]):
        ba, bb = s.bridges[ia], s.bridges[ib]
        if bb.start_chainage_m < ba.end_chainage_m - 1e-9:
            _fail(f"bridges[{ib}].start_chainage_m",
                  f"= {bb.start_chainage_m:g}: bridge {bb.bridge_id!r} overlaps bridge {ba.bridge_id!r} "
                  f"(bridges[{ia}], {ba.start_chainage_m:g}..{ba.end_chainage_m:g} m)")
    for where, seed in [("seed", s.seed), ("road.seed", s.road.seed)] + [
            (f"road.features[{i}].seed", f.seed) for i, f in enumerate(s.road.features)]:
        if seed is not None and not 0 <= seed < 2**63:
            _fail(where, f"must be a non-negative integer, got {seed!r}")
    if not s.end_m > s.start_m:
        _fail("end_m", f"= {s.end_m:g} must be > start_m = {s.start_m:g}")
    if not 0 <= s.t0_ns < 2**31 * 10**9:
        _fail("t0_ns", f"must be a stamp in [0, 2**31) s, in ns, got {s.t0_ns!r}")
    _validate_road(s)
    _validate_sensors(s)
    if s.solver_rate_hz is not None:
        _positive(s.solver_rate_hz, "solver_rate_hz")
    ratio = s.solver_hz / s.sensors.imu.fs_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        _fail("solver_rate_hz", f"= {s.solver_hz:g} must be an integer multiple of sensors.imu.fs_hz "
              f"= {s.sensors.imu.fs_hz:g}")
    if s.speed.initial_mps < 0:
        _fail("speed.initial_mps", f"must be >= 0, got {s.speed.initial_mps!r}")
    if not s.speed.segments and not s.speed.initial_mps > 0:
        _fail("speed.initial_mps", f"must be > 0 without segments, got {s.speed.initial_mps!r}")
    plan = speed_plan(s.speed, s.start_m, s.end_m)
    n = plan.end_s * s.solver_hz
    if n > MAX_SAMPLES:
        _fail("end_m", f"gives a drive of {plan.end_s:.0f} s = {n:.3g} solver steps (limit {MAX_SAMPLES:.0e}); "
              "split it into several drives")


def _validate_road(s: Scenario) -> None:
    r = s.road
    kinds = ("smooth", "iso", "csv")
    if r.type not in kinds:
        _fail("road.type", f"must be one of {', '.join(kinds)}, got {r.type!r}")
    _non_negative(r.fade_in_m, "road.fade_in_m")
    if r.type == "iso":
        _validate_iso(r.road_class, r.gd_n0_m3, "road")
        _positive(r.waviness, "road.waviness")
        _positive(r.n_min_cpm, "road.n_min_cpm")
        if not r.n_max_cpm > r.n_min_cpm:
            _fail("road.n_max_cpm", f"must be > road.n_min_cpm = {r.n_min_cpm:g}, got {r.n_max_cpm!r}")
        if r.n_max_cpm > 32.0:
            _fail("road.n_max_cpm", f"must be <= 32 cycles/m (surface grid), got {r.n_max_cpm!r}")
        if not r.period_m >= 64:
            _fail("road.period_m", f"must be >= 64 m, got {r.period_m!r}")
        if r.n_min_cpm * r.period_m < 1:
            _fail("road.period_m", f"must be >= 1 / road.n_min_cpm = {1 / r.n_min_cpm:g} m")
        extent = s.end_m - s.start_m + s.vehicle.wheelbase_m
        if extent > r.period_m:
            _fail("road.period_m", f"= {r.period_m:g} m is shorter than the drive ({extent:g} m); "
                  "the surface would repeat")
    elif r.road_class is not None or r.gd_n0_m3 is not None:
        _fail("road.class", f"only applies to road.type: iso (road.type is {r.type!r})")
    if r.type == "csv":
        if not r.csv:
            _fail("road.csv", "must name a file x_m,elevation_m when road.type is csv")
        x, _ = read_profile_csv(Path(r.csv))
        lo, hi = s.start_m - s.vehicle.wheelbase_m, s.end_m
        if x[0] > lo + 1e-9 or x[-1] < hi - 1e-9:
            _fail("road.csv", f"{r.csv}: profile covers {x[0]:g}..{x[-1]:g} m but the drive needs "
                  f"{lo:g}..{hi:g} m (rear axle start to front axle end)")
    elif r.csv is not None:
        _fail("road.csv", f"only applies to road.type: csv (road.type is {r.type!r})")
    for i, f in enumerate(r.features):
        where = f"road.features[{i}]"
        if f.type in ("pothole", "joint"):
            for name in ("at_m", "length_m", "depth_m"):
                if getattr(f, name) is None:
                    _fail(f"{where}.{name}", f"is required for a {f.type}")
            _positive(f.length_m, f"{where}.length_m")
        elif f.type == "patch":
            if f.from_m is None or f.to_m is None or not f.to_m > f.from_m:
                _fail(where, "a patch needs from_m < to_m")
            _validate_iso(f.road_class, f.gd_n0_m3, where)
        else:
            _fail(f"{where}.type", f"must be pothole, joint or patch, got {f.type!r}")


def _validate_iso(road_class, gd, where):
    if gd is not None:
        _positive(gd, f"{where}.gd_n0_m3")
        if road_class is not None:
            _fail(f"{where}.class", "give either class or gd_n0_m3, not both")
    elif road_class is None:
        _fail(f"{where}.class", "is required for an ISO road (A, B, C, D or E, or gd_n0_m3)")
    elif str(road_class).upper() not in ISO_CLASSES_M3:
        _fail(f"{where}.class", f"must be one of A, B, C, D, E, got {road_class!r}")


def _validate_sensors(s: Scenario) -> None:
    imu, gps, odom = s.sensors.imu, s.sensors.gps, s.sensors.odom
    _positive(imu.fs_hz, "sensors.imu.fs_hz")
    if imu.noise_pct is not None and imu.sigma_mps2 is not None:
        _fail("sensors.imu", "give either noise_pct or sigma_mps2, not both")
    if imu.noise_pct is not None:
        _non_negative(imu.noise_pct, "sensors.imu.noise_pct")
    if imu.sigma_mps2 is not None:
        _non_negative(imu.sigma_mps2, "sensors.imu.sigma_mps2")
    _positive(gps.rate_hz, "sensors.gps.rate_hz")
    _non_negative(gps.sigma_m, "sensors.gps.sigma_m")
    _non_negative(gps.lag_s, "sensors.gps.lag_s")
    for i, (a, b) in enumerate(gps.dropouts):
        if not b > a:
            _fail(f"sensors.gps.dropouts[{i}]", f"must be [from_s, to_s] with from_s < to_s, got {[a, b]}")
    for i, j in enumerate(gps.jumps):
        if not j.to_s > j.from_s:
            _fail(f"sensors.gps.jumps[{i}]", "needs from_s < to_s")
    _positive(odom.rate_hz, "sensors.odom.rate_hz")
    if not -0.5 < odom.scale_error < 0.5:
        _fail("sensors.odom.scale_error", f"must be within (-0.5, 0.5), got {odom.scale_error!r}")
    for name in ("origin_lat_deg", "origin_lon_deg", "heading_deg", "altitude_m"):
        value = getattr(s.route, name)
        if not math.isfinite(value):
            _fail(f"route.{name}", "must be finite")
    if not -85 < s.route.origin_lat_deg < 85:
        _fail("route.origin_lat_deg", f"must be within (-85, 85), got {s.route.origin_lat_deg!r}")
