"""The envelope suite of issue 14: any vehicle, any bridge, any recording, scored against truth.

Every condition draws, per seed, a vehicle (the paper's half-car, the light truck and the light
car of issue 14, or a vehicle between two of them), a bridge (span 10-60 m, first frequency
about 100/L Hz, damping 0-5 %, EI x 0.5-1.5, mass x 0.7-1.3, optionally a two-span continuous
deck, a second heavy vehicle on it), a speed (5-25 m/s, constant, braking or accelerating over the bridge), a road (smooth or
ISO A-C, 0-0.4 m wander, resurfaced since the reference pass), an IMU (100 Hz-1 kHz, sigma
0.005-0.03 m/s^2), a GPS offset (up to +-40 m) and a recording (a snippet of [entry - 10..15 m,
exit + 10..20 m] cut out of a continuous drive, the usual 230 m, a long drive, or reference and
test passes both recorded from 40-46 m before the bridge to 30 m after it). Each
condition stretches one axis to its extreme and draws the others from moderate ranges; "mixed"
draws everything from the whole envelope.

A case is a reference pass (the same vehicle and sensors, 8-12 m/s, same road) and a test pass;
the detector is set up for the vehicle (``told``, as a user does with a vehicle file) unless the
condition says otherwise. Scoring per emitted event: error = true front-axle chainage at the
event stamp - true end; wrong = |error| > :data:`WRONG_M`. A pass is found when both ends are
emitted and neither is wrong.

Public API: :data:`VEHICLES`, :data:`CONDITIONS`, :func:`run_case`, :func:`run_envelope`,
:func:`summarise`, :func:`markdown_table`, :func:`reliability_table`.
"""
from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import detect_batches
from vbi_ros.drive import Drive
from vbi_ros.params import VehicleParams
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites import real_world as rw
from vbi_ros.suites.runner import run_conditions

WRONG_M = 0.5          # an emitted event further than this from the true end is wrong
WITHIN_M = 0.3         # the score's meaning: probability that the end is within this distance

VEHICLES: dict[str, VehicleParams] = {
    "paper": VehicleParams(),
    "light_truck": VehicleParams(
        body_mass_kg=8000.0, pitch_inertia_kgm2=20000.0, axle_mass_front_kg=700.0,
        axle_mass_rear_kg=900.0, tyre_stiffness_front_npm=2.0e6, tyre_stiffness_rear_npm=2.5e6,
        suspension_stiffness_front_npm=0.4e6, suspension_stiffness_rear_npm=0.6e6,
        suspension_damping_front_nspm=8000.0, suspension_damping_rear_nspm=8000.0, d1_m=2.0, d2_m=2.5),
    "light_car": VehicleParams(
        body_mass_kg=1040.0, pitch_inertia_kgm2=790.0, axle_mass_front_kg=53.0, axle_mass_rear_kg=76.0,
        tyre_stiffness_front_npm=200e3, tyre_stiffness_rear_npm=200e3,
        suspension_stiffness_front_npm=10e3, suspension_stiffness_rear_npm=13e3,
        suspension_damping_front_nspm=2000.0, suspension_damping_rear_nspm=2000.0, d1_m=1.5, d2_m=1.5),
}


# vehicles outside the three, drawn only by name (never by "any" / "between", whose
# draws stay those of the three): a two-axle city bus, 6 m wheelbase, with tyre damping
OTHER_VEHICLES: dict[str, VehicleParams] = {
    "bus": VehicleParams(
        body_mass_kg=13000.0, pitch_inertia_kgm2=1.1e5, axle_mass_front_kg=800.0, axle_mass_rear_kg=1200.0,
        tyre_stiffness_front_npm=1.8e6, tyre_stiffness_rear_npm=3.5e6,
        suspension_stiffness_front_npm=0.35e6, suspension_stiffness_rear_npm=0.7e6,
        suspension_damping_front_nspm=15e3, suspension_damping_rear_nspm=25e3,
        tyre_damping_front_nspm=2000.0, tyre_damping_rear_nspm=3000.0, d1_m=3.6, d2_m=2.4),
}


def vehicle_between(a: VehicleParams, b: VehicleParams, w: float) -> VehicleParams:
    """A vehicle between ``a`` (w = 0) and ``b`` (w = 1): masses, stiffnesses and dampings
    geometrically, lengths linearly."""
    da, db = dataclasses.asdict(a), dataclasses.asdict(b)
    out = {}
    for k, va in da.items():
        vb = db[k]
        if k in ("d1_m", "d2_m", "gravity_mps2") or va <= 0 or vb <= 0:
            out[k] = (1 - w) * va + w * vb
        else:
            out[k] = float(np.exp((1 - w) * np.log(va) + w * np.log(vb)))
    return VehicleParams(**out)


def draw_vehicle(rng: np.random.Generator, kind: str | None = None) -> tuple[str, VehicleParams]:
    kind = kind or str(rng.choice(["paper", "light_truck", "light_car", "between"]))
    if kind != "between":
        return kind, VEHICLES[kind] if kind in VEHICLES else OTHER_VEHICLES[kind]
    a, b = rng.choice(list(VEHICLES), 2, replace=False)
    return f"{a}~{b}", vehicle_between(VEHICLES[a], VEHICLES[b], float(rng.uniform(0.2, 0.8)))


# ------------------------------------------------------------------------------------------
# one draw of the envelope
# ------------------------------------------------------------------------------------------
@dataclass
class Draw:
    """The parameters of one case (defaults: the moderate middle of the envelope)."""

    vehicle: str | None = None               # VEHICLES key, "between", or None = any
    told: bool = True                        # the detector is set up for the vehicle
    span_m: tuple = (15.0, 45.0)
    damping: tuple = (0.0, 0.03)
    ei_factor: tuple = (0.7, 1.3)
    mass_factor: tuple = (0.8, 1.2)
    two_span: bool = False
    speed_mps: tuple = (8.0, 18.0)
    speed_kind: str = "constant"             # constant | braking | accelerating | any
    road: tuple = ("A", "B")                 # smooth, A, B, C
    wander_m: tuple = (0.0, 0.2)
    resurfaced: bool = False
    fs_hz: tuple = (200.0, 500.0, 1000.0)
    sigma_mps2: tuple = (0.005, 0.02)
    gps_offset_m: tuple = (-30.0, 30.0)
    recording: str = "usual"                 # usual | snippet | snippet_self | long | drive_like
    bridge_free: bool = False
    traffic: bool = False                    # a second heavy vehicle on the deck during the test pass


def _u(rng, lo_hi) -> float:
    return float(rng.uniform(*lo_hi))


def _bridge(rng, d: Draw) -> dict:
    span = _u(rng, d.span_m)
    lm = span / 2.0 if d.two_span else span                  # the length of one span
    f1 = float(np.clip(100.0 / lm * rng.uniform(0.85, 1.15), 1.2, 14.0))
    m0 = 2500.0 + 50.0 * lm
    ei0 = m0 * (2.0 * f1 * lm * lm / math.pi) ** 2           # simply supported: f1 = pi/(2L^2) sqrt(EI/m)
    b = rw._bridge("B1", span, 0.0, _u(rng, d.damping), m=m0 * _u(rng, d.mass_factor),
                   ei=ei0 * _u(rng, d.ei_factor))
    b["n_elements"] = int(np.clip(round(span / 2.0), 6, 30))
    if d.two_span:
        # two equal spans continuous over a middle support (first frequency that of one span)
        b["n_elements"] += b["n_elements"] % 2
        b["interior_supports_m"] = [span / 2.0]
    return b


def _f1_hz(b: dict) -> float:
    lm = b["span_m"] / (1 + len(b.get("interior_supports_m", ())))
    return math.pi / (2 * lm * lm) * math.sqrt(b["flexural_rigidity_nm2"] / b["mass_per_length_kgpm"])


def _speed(rng, d: Draw, span_m: float):
    kind = d.speed_kind if d.speed_kind != "any" else str(rng.choice(["constant", "braking", "accelerating"]))
    if kind == "braking":
        v0 = float(rng.uniform(max(12.0, d.speed_mps[0]), 25.0))
        a = -float(rng.uniform(1.5, 4.0))
        return {"initial_mps": v0, "segments": [{"until_m": float(rng.uniform(-15.0, 0.3 * span_m))},
                                                {"accel_mps2": a, "until_speed_mps": float(rng.uniform(5.0, 8.0))}]}
    if kind == "accelerating":
        v0 = float(rng.uniform(5.0, 9.0))
        return {"initial_mps": v0, "segments": [{"until_m": float(rng.uniform(-15.0, 0.3 * span_m))},
                                                {"accel_mps2": float(rng.uniform(1.0, 3.0)),
                                                 "until_speed_mps": float(rng.uniform(16.0, 25.0))}]}
    return _u(rng, d.speed_mps)


def _road(cls: str, seed: int) -> dict:
    return {"type": "smooth"} if cls == "smooth" else {"type": "iso", "class": cls, "seed": int(seed)}


def _truck_ahead(rng, speed, span_m: float, start_m: float) -> dict:
    """A two-axle truck (150-220 kN) ahead in the lane, slower, so that it is still on the deck
    while the instrumented vehicle's front axle reaches midspan (physics.traffic: moving loads)."""
    v1 = speed if isinstance(speed, float) else float(speed["initial_mps"])
    v2 = v1 * float(rng.uniform(0.6, 0.95))
    t_mid = (0.5 * span_m - start_m) / v1
    x_mid = 0.5 * span_m + float(rng.uniform(6.0, 0.5 * span_m + 6.0))   # its front then
    return {"axle_loads_n": [float(rng.uniform(60e3, 90e3)), float(rng.uniform(90e3, 130e3))],
            "axle_spacing_m": [float(rng.uniform(4.0, 6.0))], "speed_mps": v2,
            "front_start_m": x_mid - v2 * t_mid}


@dataclass(frozen=True)
class EnvCase:
    label: dict                       # what was drawn (for the per-case line)
    reference: dict | list            # scenario dict(s)
    test: dict
    detector: dict                    # DetectorConfig overrides (vehicle set separately)
    told_vehicle: VehicleParams | None
    cut_m: tuple | None = None        # keep the test (and snippet_self reference) recording here
    self_reference: bool = False


def build_case(d: Draw, rng: np.random.Generator, seed: int) -> EnvCase:
    vname, veh = draw_vehicle(rng, d.vehicle)
    vdict = dataclasses.asdict(veh)
    fs = float(rng.choice(d.fs_hz))
    sigma = _u(rng, d.sigma_mps2)
    road_cls = str(rng.choice(d.road))
    road_seed = 1000 + seed
    sensors = lambda off: {"imu": {"fs_hz": fs, "noise_pct": None, "sigma_mps2": sigma},
                           "gps": {"sigma_m": 0.5, "offset_m": off}, "odom": {"rate_hz": 100.0}}
    det = {"search_m": 45.0}
    told = veh if d.told else None
    if d.bridge_free:
        c = rw._bridge_free(rng, seed, length_km=2.0, n_sites=4)
        test = dict(c.test, vehicle=vdict, speed=_u(rng, d.speed_mps))
        test["sensors"] = dict(test["sensors"], imu={"fs_hz": fs, "noise_pct": None, "sigma_mps2": sigma})
        refs = [dict(r, vehicle=vdict, sensors=dict(r["sensors"], imu=test["sensors"]["imu"])) for r in c.reference]
        return EnvCase({"vehicle": vname, "fs": fs, "sigma": sigma, "road": "A+features"}, refs, test, det, told)
    b = _bridge(rng, d)
    span = b["span_m"]
    wander = _u(rng, d.wander_m)
    off = _u(rng, d.gps_offset_m)
    speed = _speed(rng, d, span)
    start, end = -140.0, span + 110.0
    ref_start, ref_end = -140.0, span + 110.0
    if d.recording == "long":
        start, end = -float(rng.uniform(800.0, 1500.0)), span + float(rng.uniform(500.0, 1000.0))
    if d.recording == "drive_like":
        # shaped like the independent simulator's sample drives (../shared/reference-data/drives):
        # reference and test passes each 40-46 m before the bridge to 30 m after it
        start, end = -float(rng.uniform(40.0, 46.0)), span + 30.0
        ref_start, ref_end = -float(rng.uniform(40.0, 46.0)), span + 30.0
    ref_road = _road(road_cls, road_seed)
    test_road = _road(road_cls, road_seed + 50_000) if d.resurfaced and road_cls != "smooth" else ref_road
    ref = {"name": "envelope-ref", "seed": 2 * seed, "start_m": ref_start, "end_m": ref_end,
           "vehicle": vdict, "bridges": [b], "road": ref_road, "speed": float(rng.uniform(8.0, 12.0)),
           "sensors": sensors(0.0)}
    test = {"name": "envelope-test", "seed": 2 * seed + 1, "start_m": start, "end_m": end,
            "wander_m": wander, "vehicle": vdict, "bridges": [b], "road": test_road, "speed": speed,
            "sensors": sensors(off)}
    if d.traffic:
        test["traffic"] = [_truck_ahead(rng, speed, span, start)]
    cut = None
    if d.recording in ("snippet", "snippet_self"):
        cut = (-float(rng.uniform(10.0, 15.0)), span + float(rng.uniform(10.0, 20.0)))
    label = {"vehicle": vname, "span": round(span, 1), "zeta": round(b["damping_ratio"], 3),
             "f1": round(_f1_hz(b), 2),
             "speed": speed if isinstance(speed, float) else f"{speed['initial_mps']:.0f}->"
             f"{speed['segments'][1]['until_speed_mps']:.0f}",
             "road": road_cls + ("/new" if test_road is not ref_road else ""), "wander": round(wander, 2),
             "fs": fs, "sigma": round(sigma, 4), "gps": round(off, 1), "rec": d.recording}
    if d.traffic:
        label["truck_kn"] = round(sum(test["traffic"][0]["axle_loads_n"]) / 1e3)
    if d.recording == "snippet_self":
        # the reference IS the snippet: the detector must find it in itself
        return EnvCase(label, test, test, det, told, cut, self_reference=True)
    return EnvCase(label, ref, test, det, told, cut)


# ------------------------------------------------------------------------------------------
# conditions
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Condition:
    name: str
    description: str
    draw: Draw
    quick: bool = False
    targeted: bool = True        # counted in the envelope totals (the "not told" rows are not)


def _c(name, desc, quick=False, targeted=True, **kw) -> tuple[str, Condition]:
    return name, Condition(name, desc, Draw(**kw), quick, targeted)


_ANY = {"vehicle": None, "span_m": (10.0, 60.0), "damping": (0.0, 0.05), "ei_factor": (0.5, 1.5),
        "mass_factor": (0.7, 1.3), "speed_mps": (5.0, 25.0), "speed_kind": "any",
        "road": ("smooth", "A", "B", "C"), "wander_m": (0.0, 0.4), "fs_hz": (100.0, 200.0, 500.0, 1000.0),
        "sigma_mps2": (0.005, 0.03), "gps_offset_m": (-40.0, 40.0)}

CONDITIONS: dict[str, Condition] = dict([
    _c("mixed", "everything drawn from the whole envelope", quick=True, **_ANY),
    _c("paper_halfcar", "the paper's half-car (Table I)", vehicle="paper"),
    _c("light_truck", "light truck (8 t body, wheelbase 4.5 m), detector told", quick=True,
       vehicle="light_truck"),
    _c("light_car", "light car (1 t body, 53/76 kg axles), detector told", vehicle="light_car"),
    _c("between", "vehicles between two of the three", vehicle="between"),
    _c("damped", "bridge damping 2-5 %", quick=True, damping=(0.02, 0.05)),
    _c("soft_heavy", "EI x 0.5-0.7, mass x 1.1-1.3 (low f1)", ei_factor=(0.5, 0.7), mass_factor=(1.1, 1.3)),
    _c("stiff_light", "EI x 1.3-1.5, mass x 0.7-0.9", ei_factor=(1.3, 1.5), mass_factor=(0.7, 0.9)),
    _c("short_fast", "spans 10-20 m at 20-25 m/s", quick=True, span_m=(10.0, 20.0), speed_mps=(20.0, 25.0)),
    _c("slow", "5-8 m/s", speed_mps=(5.0, 8.0)),
    _c("long_span", "spans 40-60 m", span_m=(40.0, 60.0)),
    _c("two_span", "two-span continuous deck (2 x 10-30 m)", two_span=True, span_m=(20.0, 60.0)),
    _c("braking", "braking 12-25 -> 5-8 m/s from before or on the bridge", speed_kind="braking"),
    _c("accelerating", "accelerating 5-9 -> 16-25 m/s", speed_kind="accelerating"),
    _c("rough_wander", "class C road, 0.2-0.4 m wander", road=("C",), wander_m=(0.2, 0.4)),
    _c("resurfaced", "road resurfaced since the reference (class A/B)", resurfaced=True),
    _c("imu_poor", "100 Hz IMU, sigma 0.02-0.03 m/s^2", fs_hz=(100.0,), sigma_mps2=(0.02, 0.03)),
    _c("gps_40", "GPS offset 30-40 m either way", gps_offset_m=(30.0, 40.0)),
    _c("second_vehicle", "a 150-220 kN two-axle truck ahead on the deck at the same time (slower)",
       traffic=True),
    _c("snippet", "recording [entry - 10..15 m, exit + 10..20 m], reference from a full pass",
       quick=True, recording="snippet"),
    _c("snippet_self", "the snippet is its own reference (must find itself within 0.05 m)",
       recording="snippet_self"),
    _c("snippet_short_span", "a snippet over a 10-20 m span: any vehicle, IMU 100 Hz-1 kHz, 5-25 m/s",
       recording="snippet", span_m=(10.0, 20.0), fs_hz=(100.0, 200.0, 500.0, 1000.0),
       sigma_mps2=(0.005, 0.03), speed_mps=(5.0, 25.0)),
    _c("snippet_resurfaced", "a snippet of a road resurfaced since the reference pass: no road to match, "
       "a stress row for chance fingerprints", targeted=False, recording="snippet", resurfaced=True),
    _c("smooth_varying", "a smooth road, any of the vehicles, 5-25 m/s steady, braking or accelerating: kinks "
       "alone, a stress row for confident wrong events (a corner of mixed)", targeted=False,
       road=("smooth",), speed_kind="any", speed_mps=(5.0, 25.0)),
    _c("long_drive", "1.3-2.5 km drive with the bridge in it", recording="long"),
    _c("drive_like", "reference and test recorded from 40-46 m before the bridge to 30 m after it (the "
       "shape of the independent simulator's sample drives), GPS +-40 m", recording="drive_like",
       gps_offset_m=(-40.0, 40.0)),
    _c("bridge_free", "2 km bridge-free road, potholes/joints/patches, 4 referenced sites on it",
       quick=True, bridge_free=True, speed_mps=(8.0, 20.0)),
    _c("truck_not_told", "light truck, detector left at the paper's half-car", targeted=False,
       vehicle="light_truck", told=False),
    _c("car_not_told", "light car, detector left at the paper's half-car", targeted=False,
       vehicle="light_car", told=False),
    _c("bus_told", "a city bus (13 t body, wheelbase 6.0 m, tyre damping), detector told", targeted=False,
       vehicle="bus"),
    _c("bus_not_told", "the city bus, detector left at the paper's half-car (wheelbase 3.75 m)",
       targeted=False, vehicle="bus", told=False),
    _c("bus_snippet_not_told", "snippets of the city bus, the detector left at the half-car (its wheelbase "
       "measured on the reference pass's road)", targeted=False, vehicle="bus", told=False, recording="snippet"),
])


# ------------------------------------------------------------------------------------------
# running and scoring
# ------------------------------------------------------------------------------------------
@dataclass
class EventRecord:
    condition: str
    seed: int
    bridge_id: str
    end: str
    error_m: float          # nan for an event with no bridge
    score: float
    uncertainty_m: float
    method: str


@dataclass
class CaseOutcome:
    condition: str
    seed: int
    label: dict
    passes: int
    found: int
    events: list[EventRecord]
    false_events: int            # events with no bridge (bridge-free road)
    abstentions: int
    reasons: list[str]
    diagnostics: dict
    seconds: float
    alignments: list[dict] = field(default_factory=list)   # (details of every alignment, for calibration)


def cut_drive(drive: Drive, from_m: float, to_m: float) -> Drive:
    """The part of a drive while the front axle is in [from_m, to_m] (a telematics snippet)."""
    tt, xt = np.asarray(drive.truth.t_s), np.asarray(drive.truth.chainage_m)
    ta, tb = float(np.interp(from_m, xt, tt)), float(np.interp(to_m, xt, tt))

    def keep(t):
        t = np.asarray(t)
        return (t >= ta) & (t <= tb)

    imu, odo, gps, tr = drive.imu, drive.odom, drive.gps, drive.truth
    ki, ko, kg = keep(imu.t_s), keep(odo.t_s), keep(gps.t_s)
    return dataclasses.replace(
        drive,
        imu=dataclasses.replace(imu, t_s=imu.t_s[ki], acc_front_mps2=imu.acc_front_mps2[ki],
                                acc_rear_mps2=imu.acc_rear_mps2[ki]),
        odom=dataclasses.replace(odo, t_s=odo.t_s[ko], distance_m=odo.distance_m[ko], speed_mps=odo.speed_mps[ko]),
        gps=dataclasses.replace(gps, t_s=gps.t_s[kg], latitude_deg=gps.latitude_deg[kg],
                                longitude_deg=gps.longitude_deg[kg], altitude_m=gps.altitude_m[kg]),
        truth=dataclasses.replace(tr, t_s=tr.t_s[ko], chainage_m=tr.chainage_m[ko], speed_mps=tr.speed_mps[ko]))


def case_for(cond: Condition, seed: int) -> EnvCase:
    rng = np.random.default_rng([zlib.crc32(cond.name.encode()), 14, int(seed)])
    return build_case(cond.draw, rng, int(seed))


def detector_config(case: EnvCase) -> DetectorConfig:
    """What the user sets up: the vehicle when told (wheelbase from it), else the defaults."""
    kw = dict(case.detector)
    if case.told_vehicle is not None:
        kw.update(vehicle=case.told_vehicle, wheelbase_m=case.told_vehicle.wheelbase_m)
    return DetectorConfig(**kw)


def _recording_align(log: list, drive: Drive | None = None, detector_box: list | None = None):
    """The default alignment, recording each result's details, its confidence parts and (given
    the test drive) the errors its ends would have (for the calibration fit)."""
    from vbi_ros import alignment

    cache = alignment.shared_cache()

    def align(reference, window, config):
        return alignment.align_window(reference, window, config, cache)

    from vbi_ros.detector.confidence import ConfidenceConfig, assess

    def wrapped(reference, window, config):
        al = align(reference, window, config)
        det = detector_box[0] if detector_box else None
        dw = det.wheelbase_mismatch_m() if det is not None else 0.0   # as the decision asks it
        adopted = det is not None and det.adopted_wheelbase_m() is not None
        constants = det.config.confidence if det is not None else ConfidenceConfig()
        conf = (assess(al, reference, window, constants, wheelbase_mismatch_m=dw, wheelbase_adopted=adopted)
                if al.ok else None)
        parts = dict(conf.parts or {}, sigma_entry_m=conf.entry_sigma_m, sigma_exit_m=conf.exit_sigma_m,
                     p_gross=conf.p_gross) if conf is not None else {}
        if conf is not None and drive is not None:
            site = next((b for b in drive.bridges if b.bridge_id == reference.bridge_id), None)
            if site is not None:
                for end, x, true in (("entry", al.entry_m, site.entry_chainage_m), ("exit", al.exit_m, site.exit_chainage_m)):
                    try:
                        parts[f"err_{end}_m"] = float(rw.true_chainage_at(drive, window.stamp_at(float(x)))) - true
                    except ValueError:        # an end outside the window
                        parts[f"err_{end}_m"] = float("nan")
        entry = {"bridge_id": reference.bridge_id, "ok": bool(al.ok), "entry_m": float(al.entry_m),
                 "exit_m": float(al.exit_m), "score": float(al.score), "method": al.method,
                 "window": [float(window.x0_m), len(window)],
                 "parts": {k: float(v) for k, v in (parts or {}).items()},
                 "details": {k: v for k, v in (al.details or {}).items()
                             if isinstance(v, (bool, int, float, str))}}
        # an attempt computed ahead (detector/lookahead.py) and redone at the decision on the same
        # window (the vehicle check's mismatch changed meanwhile): the decision's counts
        same = [i for i, a in enumerate(log) if a["bridge_id"] == entry["bridge_id"] and a["window"] == entry["window"]]
        if same:
            log[same[-1]] = entry
        else:
            log.append(entry)
        return al
    return wrapped


def run_case(cond: Condition | str, seed: int, *, record_alignments: bool = False) -> CaseOutcome:
    """Simulate the reference and test passes, detect on the test pass, score against truth."""
    cond = CONDITIONS[cond] if isinstance(cond, str) else cond
    t0 = time.perf_counter()
    case = case_for(cond, seed)
    cfg = detector_config(case)
    test_drive = simulate(scenario_from_dict(case.test))
    if case.cut_m is not None:
        test_drive = cut_drive(test_drive, *case.cut_m)
    refs = []
    if case.self_reference:
        refs = rw.build_references(test_drive, cfg)
    else:
        for rd in (case.reference if isinstance(case.reference, list) else [case.reference]):
            refs += rw.build_references(simulate(scenario_from_dict(rd)), cfg)
    for r in refs:       # built by the same (possibly untold) set-up as the detector
        r.meta["wheelbase_m"] = cfg.wheelbase_m
    log = logging.getLogger(f"vbi_ros.envelope.{cond.name}.{seed}")
    log.propagate = False
    log.setLevel(logging.INFO)
    handler = rw._ListHandler()
    log.handlers[:] = [handler]
    aligns: list = []
    box: list = []
    det = Detector(refs, cfg, logger=log,
                   align=_recording_align(aligns, test_drive, box) if record_alignments else None)
    box.append(det)
    events = detect_batches(rw.drive_batches(test_drive), refs, detector=det)
    sites = {b.bridge_id: b for b in test_drive.bridges}
    recs: list[EventRecord] = []
    got: dict = {}
    false_events = 0
    for e in events:
        unc = float(getattr(e, "uncertainty_m", float("nan")) or float("nan"))
        site = sites.get(e.bridge_id)
        if site is None:
            false_events += 1
            recs.append(EventRecord(cond.name, seed, e.bridge_id, e.event, float("nan"), e.score, unc, e.method))
            continue
        end = site.entry_chainage_m if e.event == "entry" else site.exit_chainage_m
        err = float(rw.true_chainage_at(test_drive, e.stamp_ns)) - end
        recs.append(EventRecord(cond.name, seed, e.bridge_id, e.event, err, e.score, unc, e.method))
        got.setdefault(e.bridge_id, {})[e.event] = err
    found = sum(1 for b in test_drive.bridges
                if all(k in got.get(b.bridge_id, {}) and abs(got[b.bridge_id][k]) <= WRONG_M
                       for k in ("entry", "exit")))
    diag = det.diagnostics()
    reasons = [m for m in handler.messages if "no event" in m]
    return CaseOutcome(cond.name, int(seed), case.label, len(test_drive.bridges), found, recs,
                       false_events, len(reasons), reasons, diag, time.perf_counter() - t0, aligns)


@dataclass
class EnvSummary:
    condition: str
    description: str
    targeted: bool
    seeds: int
    passes: int
    found: int
    events: int
    wrong: int                    # emitted events more than WRONG_M off (or with no bridge)
    false_free: int               # events on bridge-free road
    p95_m: float
    max_m: float
    within_frac: float            # observed fraction of events within WITHIN_M
    mean_score: float
    unc_covered: str              # events > 0.3 m off carrying uncertainty >= 0.15 m, "k/n"
    abstained: int
    seconds: float
    top_reasons: list

    @property
    def detection_rate(self) -> float:
        return self.found / self.passes if self.passes else float("nan")


def summarise(cond: Condition, outs: list[CaseOutcome]) -> EnvSummary:
    evs = [e for o in outs for e in o.events]
    err = np.array([abs(e.error_m) for e in evs if math.isfinite(e.error_m)])
    nofix = sum(1 for e in evs if not math.isfinite(e.error_m))
    wrong = int(np.sum(err > WRONG_M)) + nofix
    big = [e for e in evs if math.isfinite(e.error_m) and abs(e.error_m) > WITHIN_M]
    cov = sum(1 for e in big if math.isfinite(e.uncertainty_m) and e.uncertainty_m >= 0.15)
    reasons: dict = {}
    for o in outs:
        for m in o.reasons:
            k = m.split("no event: ")[-1][:80]
            reasons[k] = reasons.get(k, 0) + 1
    return EnvSummary(cond.name, cond.description, cond.targeted, len(outs), sum(o.passes for o in outs),
                      sum(o.found for o in outs), len(evs), wrong, sum(o.false_events for o in outs if o.passes == 0),
                      float(np.percentile(err, 95)) if err.size else float("nan"),
                      float(err.max()) if err.size else float("nan"),
                      float(np.mean(err <= WITHIN_M)) if err.size else float("nan"),
                      float(np.mean([e.score for e in evs])) if evs else float("nan"),
                      f"{cov}/{len(big)}", sum(o.abstentions for o in outs), sum(o.seconds for o in outs),
                      sorted(reasons.items(), key=lambda kv: -kv[1])[:3])


def run_envelope(names: Iterable[str] | None = None, seeds: int = 10, *, quick: bool = False,
                 first_seed: int = 0, record_alignments: bool = False,
                 progress: Callable[[str], None] | None = None) -> list[tuple[EnvSummary, list[CaseOutcome]]]:
    def describe(name: str, seed: int, o: CaseOutcome) -> str:
        errs = " ".join(f"{e.end[:2]}{e.error_m:+.3f}(s{e.score:.2f},u{e.uncertainty_m:.2f})" for e in o.events)
        return (f"{name} {seed}: {o.found}/{o.passes} {errs} {o.label} "
                f"{[r.split('no event: ')[-1][:70] for r in o.reasons]} ({o.seconds:.1f} s)")

    return run_conditions(CONDITIONS, names, seeds, first_seed, quick,
                          lambda cond, seed: run_case(cond, seed, record_alignments=record_alignments),
                          summarise, describe=describe, progress=progress)


def _f(x, nd=3) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def totals(summaries: list[EnvSummary]) -> dict:
    t = [s for s in summaries if s.targeted]
    passes = sum(s.passes for s in t)
    return {"passes": passes, "found": sum(s.found for s in t), "wrong": sum(s.wrong for s in t),
            "false_free": sum(s.false_free for s in t),
            "detection": sum(s.found for s in t) / passes if passes else float("nan")}


def markdown_table(summaries: list[EnvSummary], outs: list[CaseOutcome] | None = None) -> str:
    head = ("| condition | seeds | passes | found | events | wrong > 0.5 m | P95 / max abs error (m) | "
            "within 0.3 m / mean score | > 0.3 m off with uncertainty >= 0.15 m | abstained |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for s in summaries:
        found = f"{s.found} ({100 * s.detection_rate:.0f} %)" if s.passes else "–"
        name = s.condition if s.targeted else f"{s.condition} (not in totals)"
        rows.append(f"| {name} | {s.seeds} | {s.passes} | {found} | {s.events} | {s.wrong} | "
                    f"{_f(s.p95_m)} / {_f(s.max_m)} | {_f(s.within_frac, 2)} / {_f(s.mean_score, 2)} | "
                    f"{s.unc_covered} | {s.abstained} |")
    t = totals(summaries)
    rows.append(f"| **targeted total** | | {t['passes']} | {t['found']} ({100 * t['detection']:.1f} %) | | "
                f"{t['wrong']} | | | | |")
    if outs is not None:
        err = np.array([abs(e.error_m) for o in outs for e in o.events
                        if math.isfinite(e.error_m) and CONDITIONS[o.condition].targeted])
        if err.size:
            rows[-1] = rows[-1].replace("| | | | |", f"| {_f(float(np.percentile(err, 95)))} / "
                                        f"{_f(float(err.max()))} (all targeted events) | | | |", 1)
    return head + "\n".join(rows) + "\n"


def decided_ends(outs: list[CaseOutcome]) -> list[EventRecord]:
    """Both ends of every decided pass (the first convincing alignment of each bridge pass, run
    with ``record_alignments``), scored BEFORE abstention: score = erf(0.3 / (sqrt(2) sigma)) x
    (1 - p_gross) of :mod:`vbi_ros.detector.confidence`, error against truth. Abstained passes
    take part, so the score's calibration is measured where it spreads."""
    out = []
    for o in outs:
        seen = set()
        for a in o.alignments:
            pa = a.get("parts") or {}
            if not a.get("ok") or a["bridge_id"] in seen or "sigma_entry_m" not in pa:
                continue
            seen.add(a["bridge_id"])
            for end in ("entry", "exit"):
                sig, err = pa[f"sigma_{end}_m"], pa.get(f"err_{end}_m", float("nan"))
                sc = math.erf(WITHIN_M / (math.sqrt(2.0) * max(sig, 1e-6))) * (1.0 - pa.get("p_gross", 0.0))
                out.append(EventRecord(o.condition, o.seed, a["bridge_id"], end, err, sc, sig, a["method"]))
    return out


def reliability_table(events: list[EventRecord], edges=(0.0, 0.5, 0.7, 0.8, 0.9, 0.95, 1.0001)) -> str:
    """Score bins against the observed fraction of events within WITHIN_M of the true end."""
    ev = [e for e in events if math.isfinite(e.error_m)]
    rows = []
    for lo, hi in itertools.pairwise(edges):
        sel = [e for e in ev if lo <= e.score < hi]
        if not sel:
            rows.append(f"| {lo:.2f}-{min(hi, 1.0):.2f} | 0 | – | – | – |")
            continue
        frac = np.mean([abs(e.error_m) <= WITHIN_M for e in sel])
        ms = np.mean([e.score for e in sel])
        mu = np.nanmedian([e.uncertainty_m for e in sel]) if any(math.isfinite(e.uncertainty_m) for e in sel) else float("nan")
        rows.append(f"| {lo:.2f}-{min(hi, 1.0):.2f} | {len(sel)} | {ms:.3f} | {frac:.3f} | {_f(float(mu))} |")
    return ("| score bin | events | mean score | observed fraction within 0.3 m | median uncertainty_m |\n"
            "|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
