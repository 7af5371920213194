"""The real-world drives suite of issue 6: scenario families x seeds, scored against truth.

For every scenario and seed: simulate a *reference pass* and a *test pass*
(:func:`vbi_ros.simulate.simulate`), build a surveyed reference per bridge from the reference
pass (:func:`vbi_ros.detector.offline.gridded_batches` + :func:`make_reference`, ends taken from
the pass's truth), feed the test pass to the streaming detector exactly like a bag
(:func:`vbi_ros.detector.offline.detect_batches` over 1 s time-ordered batches with gravity
added, as the bag writer does) and score every event: error = true front-axle chainage at the
event stamp minus the true chainage of that end.

Public API: :data:`SCENARIOS` (name -> :class:`SuiteScenario`), :func:`drive_batches`,
:func:`surveyed_ends_odom`, :func:`build_references`, :func:`run_case`, :func:`run_suite`,
:func:`summarise`, :func:`markdown_table`.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
import zlib
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from vbi_ros.contract import Batch
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import (TOPIC_FRONT, TOPIC_GPS, TOPIC_ODOM, TOPIC_REAR,
                                      detect_batches, gridded_batches)
from vbi_ros.detector.reference import ReferenceSignature, make_reference
from vbi_ros.drive import Drive
from vbi_ros.params import GRAVITY_MPS2, VehicleParams
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites.runner import run_conditions

WRONG_EVENT_M = 1.0      # an event further than this from the true end is a wrong event
BASE_SIGMA_MPS2 = 0.01   # MEMS-class accelerometer noise of every scenario


# ------------------------------------------------------------------------------------------
# Drive -> bag-like batches, references from a reference pass
# ------------------------------------------------------------------------------------------
DriveBatch = Batch  # one time slice of one topic: the contract's Batch record


def drive_streams(drive: Drive) -> dict[str, tuple[np.ndarray, dict]]:
    """topic -> (stamp_ns, values) of the drive's detector topics (IMU with ``+g``, as in a bag)."""
    g = float(drive.metadata.get("gravity_mps2", GRAVITY_MPS2)) if drive.metadata else GRAVITY_MPS2
    ti = drive.stamp_ns(drive.imu.t_s)
    return {
        TOPIC_FRONT: (ti, {"acc_z_mps2": np.asarray(drive.imu.acc_front_mps2, float) + g}),
        TOPIC_REAR: (ti, {"acc_z_mps2": np.asarray(drive.imu.acc_rear_mps2, float) + g}),
        TOPIC_ODOM: (drive.stamp_ns(drive.odom.t_s), {"distance_m": np.asarray(drive.odom.distance_m, float),
                                                       "speed_mps": np.asarray(drive.odom.speed_mps, float)}),
        TOPIC_GPS: (drive.stamp_ns(drive.gps.t_s), {"latitude_deg": np.asarray(drive.gps.latitude_deg, float),
                                                     "longitude_deg": np.asarray(drive.gps.longitude_deg, float)}),
    }


_KINDS = {TOPIC_FRONT: "imu", TOPIC_REAR: "imu", TOPIC_ODOM: "odom", TOPIC_GPS: "gps"}


def stream_batches(streams: dict[str, tuple[np.ndarray, dict]], slice_s: float = 1.0,
                   t0_ns: int | None = None) -> list[DriveBatch]:
    """Cut per-topic message arrays into ``slice_s`` batches interleaved across topics, in
    ARRIVAL order (array order; stamps need not be monotonic: faults may be injected)."""
    width = int(round(slice_s * 1e9))
    firsts = [int(t[0]) for t, _ in streams.values() if len(t)]
    if not firsts:
        return []
    t0 = min(firsts) if t0_ns is None else int(t0_ns)
    # arrival slice of each message: the running maximum of its stamps (late stamps stay put)
    slot = {tp: (np.maximum.accumulate(np.asarray(t, np.int64)) - t0) // width
            for tp, (t, _) in streams.items() if len(t)}
    n = int(max(int(s[-1]) for s in slot.values())) + 1
    bounds = {tp: np.searchsorted(s, np.arange(n + 1)) for tp, s in slot.items()}
    out: list[DriveBatch] = []
    for k in range(n):
        for tp, (t, vals) in streams.items():
            if tp not in bounds:
                continue
            a, b = bounds[tp][k], bounds[tp][k + 1]
            if b > a:
                out.append(DriveBatch(tp, _KINDS.get(tp, "imu"), np.asarray(t[a:b], np.int64),
                                      {key: v[a:b] for key, v in vals.items()}))
    return out


def drive_batches(drive: Drive, slice_s: float = 1.0) -> list[DriveBatch]:
    """The drive's detector topics as time-ordered ``slice_s`` batches (IMU with ``+g``, as in a bag)."""
    return stream_batches(drive_streams(drive), slice_s, drive.t0_ns)


def surveyed_ends_odom(drive: Drive) -> dict[str, tuple[float, float]]:
    """Odometer reading when the FRONT axle was at each end of each bridge (a surveyed reference)."""
    tt, xt = np.asarray(drive.truth.t_s), np.asarray(drive.truth.chainage_m)
    to, do = np.asarray(drive.odom.t_s), np.asarray(drive.odom.distance_m)
    out = {}
    for b in drive.bridges:
        ends = [float(np.interp(float(np.interp(c, xt, tt)), to, do))
                for c in (b.entry_chainage_m, b.exit_chainage_m)]
        out[b.bridge_id] = (ends[0], ends[1])
    return out


def build_references(drive: Drive, config: DetectorConfig,
                     vehicle: VehicleParams | None = None) -> list[ReferenceSignature]:
    """Surveyed references of every bridge of a reference pass (the detector engineer's helpers).

    ``vehicle``: the parameters recorded in the reference's metadata (default the detector's
    ``config.vehicle``, i.e. what the operator believes the vehicle is, which is what a reference
    built on the vehicle records; the detector refuses a reference of another vehicle)."""
    gp = gridded_batches(drive_batches(drive), config, where="reference pass")
    meta = {"fs_hz": float(drive.fs_hz), "wheelbase_m": float(drive.wheelbase_m),
            "vehicle": dataclasses.asdict(vehicle or config.vehicle), "source_bag": "simulated"}
    return [make_reference(gp.grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id=bid,
                           entry_m=e, exit_m=x, ends_source="surveyed", search_m=config.search_m,
                           context_m=config.context_m, meta=meta)
            for bid, (e, x) in surveyed_ends_odom(drive).items()]


def true_chainage_at(drive: Drive, stamp_ns) -> np.ndarray:
    """True front-axle chainage at stamps (linear in the truth series)."""
    return np.interp(np.asarray(stamp_ns, np.int64) - drive.t0_ns,
                     np.round(np.asarray(drive.truth.t_s) * 1e9), drive.truth.chainage_m)


# ------------------------------------------------------------------------------------------
# scenario families
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One seed of a scenario: the two passes (scenario dicts) and the detector settings."""

    reference: dict | list[dict]       # one reference pass, or several (each gives references)
    test: dict
    detector: dict = field(default_factory=dict)   # DetectorConfig overrides
    min_target_span_m: float = 15.0    # ends of shorter bridges are not held to the P95 target


@dataclass(frozen=True)
class SuiteScenario:
    name: str
    description: str
    build: Callable[[np.random.Generator, int], Case]
    target_p95_m: float | None = 0.30     # None: no end-error target (bridge-free road)
    bridge_free: bool = False
    quick: bool = False                   # part of --quick
    equalise: bool = False                # also measure the axle-equalisation road cancellation


def _bridge(bid="B1", span=30.0, start=0.0, damping=0.015, f1_hz=None, m=3000.0, ei=1.56e10,
            n_el=None) -> dict:
    if f1_hz is not None:   # simply supported beam: f1 = pi / (2 L^2) sqrt(EI / m)
        ei = m * (2.0 * f1_hz * span * span / math.pi) ** 2
    n_el = n_el or int(np.clip(round(span / 2.0), 5, 30))
    return {"bridge_id": bid, "span_m": float(span), "n_elements": n_el, "mass_per_length_kgpm": float(m),
            "flexural_rigidity_nm2": float(ei), "damping_ratio": float(damping),
            "start_chainage_m": float(start)}


def _pass(seed: int, *, bridges: list[dict], road_seed: int, speed, start_m=-130.0, end_m=None,
          gps: dict | None = None, fs_hz=1000.0, wander_m=0.0, scale_error=0.0, vehicle=None,
          road: dict | None = None, name="real-world") -> dict:
    end_m = end_m if end_m is not None else max(b["start_chainage_m"] + b["span_m"] for b in bridges) + 100.0
    d = {"name": name, "seed": int(seed), "start_m": float(start_m), "end_m": float(end_m),
         "wander_m": float(wander_m), "bridges": bridges,
         "road": road or {"type": "iso", "class": "A", "seed": int(road_seed)},
         "speed": speed,
         "sensors": {"imu": {"fs_hz": float(fs_hz), "noise_pct": None, "sigma_mps2": BASE_SIGMA_MPS2},
                     "gps": {"sigma_m": 0.3, **(gps or {})},
                     "odom": {"rate_hz": 100.0, "scale_error": float(scale_error)}}}
    if vehicle is not None:
        d["vehicle"] = vehicle
    return d


def _std_pair(rng, seed, *, test_speed=None, ref_speed=10.0, bridges=None, test_bridges=None,
              gps_offset=None, detector=None, **test_kw) -> Case:
    """Reference pass at ``ref_speed`` and a test pass on the same road (class A), GPS +-15 m."""
    bridges = bridges or [_bridge(damping=rng.uniform(0.01, 0.02))]
    road_seed = 100 + seed
    ref_kw = {k: test_kw[k] for k in ("start_m", "end_m", "vehicle", "fs_hz") if k in test_kw}
    ref = _pass(2 * seed, bridges=bridges, road_seed=road_seed, speed=ref_speed, **ref_kw)
    speed = test_speed if test_speed is not None else float(rng.uniform(10.0, 16.0))
    off = gps_offset if gps_offset is not None else float(rng.uniform(-15.0, 15.0))
    gps = {"offset_m": off, **test_kw.pop("gps", {})}
    test = _pass(2 * seed + 1, bridges=test_bridges or bridges, road_seed=road_seed, speed=speed,
                 gps=gps, **test_kw)
    return Case(ref, test, detector or {})


def _baseline(rng, seed):
    return _std_pair(rng, seed)


def _braking(rng, seed):
    sp = {"initial_mps": 20.0, "segments": [{"until_m": -2.0}, {"accel_mps2": -4.5, "until_speed_mps": 8.0}]}
    return _std_pair(rng, seed, test_speed=sp)


def _accelerating(rng, seed):
    sp = {"initial_mps": 8.0, "segments": [{"until_m": -2.0}, {"accel_mps2": 3.0, "until_speed_mps": 20.0}]}
    return _std_pair(rng, seed, test_speed=sp)


def _stop_and_go(rng, seed):
    """Stop, creep, stop again and go, all inside the alignment window before the bridge."""
    sp = {"initial_mps": 12.0, "segments": [
        {"until_m": -80.0}, {"accel_mps2": -3.0, "until_speed_mps": 0.0}, {"stop_s": 3.0},
        {"accel_mps2": 2.0, "until_speed_mps": 3.0}, {"accel_mps2": -2.0, "until_speed_mps": 0.0},
        {"stop_s": 2.0}, {"accel_mps2": 2.0, "until_speed_mps": 12.0}]}
    return _std_pair(rng, seed, test_speed=sp, start_m=-160.0)


def _bus_stop(rng, seed):
    """A one-minute stop 40 m before the bridge; the bus is still accelerating on it."""
    sp = {"initial_mps": 12.0, "segments": [
        {"until_m": -76.0}, {"accel_mps2": -2.0, "until_speed_mps": 0.0}, {"stop_s": 60.0},
        {"accel_mps2": 1.5, "until_speed_mps": 12.0}]}
    return _std_pair(rng, seed, test_speed=sp)


def _odometer(rng, seed):
    return _std_pair(rng, seed, scale_error=0.02 if seed % 2 == 0 else -0.02)


def _axles(rng, seed):
    """Rear axle mass and tyre stiffness 20-45 % off the front's; the detector knows only Table I."""
    fm, fk = rng.uniform(1.20, 1.45, 2)
    if rng.uniform() < 0.5:
        fm = 1.0 / fm
    if rng.uniform() < 0.5:
        fk = 1.0 / fk
    veh = {"axle_mass_rear_kg": 1100.0 * fm, "tyre_stiffness_rear_npm": 3.5e6 * fk}
    return _std_pair(rng, seed, vehicle=veh)


def _gps_offset(rng, seed):
    return _std_pair(rng, seed, gps_offset=float(rng.uniform(-40.0, 40.0)), start_m=-150.0,
                     end_m=150.0, detector={"search_m": 45.0})


def _gps_degraded(rng, seed):
    """1 Hz fixes 1-2 s late, a 10 s dropout on the approach and a 5 s multipath jump."""
    speed = float(rng.uniform(10.0, 14.0))
    t_entry = 150.0 / speed                     # front axle starts 150 m before the bridge
    drop0 = float(rng.uniform(t_entry - 12.0, t_entry - 2.0))
    jump0 = float(rng.uniform(1.0, max(1.5, drop0 - 6.0)))
    gps = {"rate_hz": 1.0, "lag_s": float(rng.uniform(1.0, 2.0)), "dropouts": [[drop0, drop0 + 10.0]],
           "jumps": [{"from_s": jump0, "to_s": jump0 + 5.0, "offset_m": float(rng.choice([-15.0, 15.0]))}]}
    return _std_pair(rng, seed, test_speed=speed, gps_offset=float(rng.uniform(-10.0, 10.0)),
                     gps=gps, start_m=-150.0, end_m=150.0, detector={"search_m": 45.0})


def _sampling(fs_hz):
    def build(rng, seed):
        # default detector settings: the IMU break threshold follows the stream's nominal rate
        return _std_pair(rng, seed, fs_hz=fs_hz)
    return build


def _wander(rng, seed):
    return _std_pair(rng, seed, wander_m=float(rng.uniform(0.1, 0.5)))


def _resurfaced(rng, seed):
    """New surface (another ISO class A realisation) everywhere since the reference pass."""
    c = _std_pair(rng, seed)
    test = dict(c.test, road={"type": "iso", "class": "A", "seed": 5000 + seed})
    return dataclasses.replace(c, test=test)


def _patched(rng, seed):
    """Class B/C patches laid since the reference pass, one of them on the bridge approach."""
    c = _std_pair(rng, seed)
    a = float(rng.uniform(-60.0, -20.0))
    feats = [{"type": "patch", "from_m": a, "to_m": a + float(rng.uniform(10.0, 20.0)), "class": "C",
              "seed": 7000 + seed},
             {"type": "patch", "from_m": 40.0, "to_m": 70.0, "class": "B", "seed": 8000 + seed}]
    test = dict(c.test, road={"type": "iso", "class": "A", "seed": 100 + seed, "features": feats})
    return dataclasses.replace(c, test=test)


def _route_bridges(rng, n: int) -> list[dict]:
    """n bridges, spans 10-60 m, first frequency ~100/L Hz (1-16 Hz), 1-2 % damping; the first
    two 50 m apart, the rest 60-250 m apart."""
    out, x = [], 0.0
    for i in range(n):
        span = float(rng.uniform(10.0, 60.0))
        f1 = float(np.clip(100.0 / span * rng.uniform(0.8, 1.2), 1.0, 16.0))
        m = 2500.0 + 50.0 * span
        out.append(_bridge(f"B{i + 1}", span, x, rng.uniform(0.01, 0.02), f1_hz=f1, m=m))
        x += span + (50.0 if i == 0 else float(rng.uniform(60.0, 250.0)))
    return out


def _route(rng, seed):
    """A bus route: 2-5 bridges, the reference pass at 10 m/s, the test pass at 12-18 m/s."""
    bridges = _route_bridges(rng, int(rng.integers(2, 6)))
    return _std_pair(rng, seed, bridges=bridges, test_speed=float(rng.uniform(12.0, 18.0)))


def _other_speed(rng, seed):
    a, b = (8.0, 20.0) if seed % 2 == 0 else (20.0, 8.0)
    return _std_pair(rng, seed, ref_speed=a, test_speed=b)


def _softer(rng, seed):
    """The bridge has lost 10 % of its stiffness since the reference pass."""
    b = _bridge(damping=rng.uniform(0.01, 0.02))
    soft = dict(b, flexural_rigidity_nm2=0.9 * b["flexural_rigidity_nm2"])
    return _std_pair(rng, seed, bridges=[b], test_bridges=[soft])


BRIDGE_FREE_KM = 10.0
BRIDGE_FREE_SITES = 10


def _bridge_free(rng, seed, length_km: float = BRIDGE_FREE_KM, n_sites: int = BRIDGE_FREE_SITES):
    """A bridge-free road of ``length_km`` with potholes, joints and class B/C patches, driven with
    references of ``n_sites`` bridges whose GPS positions lie ON this road (the worst case: the
    detector is told a bridge is here; every event is false). Reference passes are short drives
    over the real bridges (another road)."""
    L = length_km * 1000.0
    sites = (np.arange(n_sites) + 0.5) * L / n_sites
    refs = []
    for i, c in enumerate(sites):
        b = _bridge(f"S{i + 1}", float(rng.uniform(15.0, 40.0)), float(c), rng.uniform(0.01, 0.02),
                    f1_hz=float(rng.uniform(2.5, 6.0)))
        refs.append(_pass(10_000 * seed + i, bridges=[b], road_seed=900 + 37 * seed + i, speed=10.0,
                          start_m=c - 130.0, end_m=c + b["span_m"] + 100.0))
    feats = []
    for x in rng.uniform(100.0, L - 100.0, int(L / 300.0)):
        feats.append({"type": "pothole", "at_m": float(x), "length_m": float(rng.uniform(0.2, 0.6)),
                      "depth_m": float(rng.uniform(0.01, 0.03))})
    for x in rng.uniform(100.0, L - 100.0, int(L / 500.0)):
        feats.append({"type": "joint", "at_m": float(x), "length_m": 0.05, "depth_m": 0.005})
    for i, c in enumerate(sites):     # joints where the references' bridge ends would be
        span = refs[i]["bridges"][0]["span_m"]
        feats += [{"type": "joint", "at_m": float(c), "length_m": 0.05, "depth_m": 0.005},
                  {"type": "joint", "at_m": float(c + span), "length_m": 0.05, "depth_m": 0.005}]
    for j, x in enumerate(rng.uniform(100.0, L - 300.0, int(L / 1000.0))):
        feats.append({"type": "patch", "from_m": float(x), "to_m": float(x + rng.uniform(50.0, 200.0)),
                      "class": "B" if j % 2 else "C", "seed": 20_000 + 100 * seed + j})
    test = _pass(2 * seed + 1, bridges=[], road_seed=3000 + seed, speed=float(rng.uniform(12.0, 20.0)),
                 start_m=-50.0, end_m=L, gps={"offset_m": float(rng.uniform(-15.0, 15.0))},
                 road={"type": "iso", "class": "A", "seed": 3000 + seed, "features": feats})
    return Case(refs, test)


def _s(name, desc, build, target=0.30, **kw) -> tuple[str, SuiteScenario]:
    return name, SuiteScenario(name, desc, build, target, **kw)


SCENARIOS: dict[str, SuiteScenario] = dict([
    _s("baseline", "one 30 m bridge, class A road, test 10-16 m/s, GPS +-15 m", _baseline, quick=True,
       equalise=True),
    _s("braking", "braking 20 -> 8 m/s on the bridge (-4.5 m/s^2)", _braking, quick=True),
    _s("accelerating", "accelerating 8 -> 20 m/s on the bridge (+3 m/s^2)", _accelerating),
    _s("stop_and_go", "two stops and a creep inside the window before the bridge", _stop_and_go),
    _s("bus_stop", "60 s stop 40 m before the bridge, accelerating over it", _bus_stop, quick=True),
    _s("odometer_2pct", "odometer scale error +-2 % (test pass only)", _odometer, quick=True),
    _s("mismatched_axles", "rear axle mass and tyre stiffness 20-45 % off; detector told Table I",
       _axles, quick=True, equalise=True),
    _s("gps_offset_40m", "GPS offset anywhere in +-40 m (search_m 45)", _gps_offset),
    _s("gps_degraded", "1 Hz GPS, 1-2 s lag, 10 s dropout, 5 s +-15 m multipath jump", _gps_degraded,
       quick=True),
    _s("sampling_100hz", "accelerometers at 100 Hz", _sampling(100.0), target=0.50, quick=True),
    _s("sampling_200hz", "accelerometers at 200 Hz", _sampling(200.0)),
    _s("wander", "lateral wander 0.1-0.5 m (2-D road surface)", _wander),
    _s("resurfaced", "road resurfaced since the reference pass (new class A surface)", _resurfaced,
       target=0.50, quick=True),
    _s("patched", "class B/C patches laid since the reference pass", _patched, target=0.50),
    _s("route", "2-5 bridges of 10-60 m (1-16 Hz), two 50 m apart, ref 10 m/s, test 12-18 m/s",
       _route, quick=True),
    _s("other_speed", "reference pass at 8 m/s, test at 20 m/s (and the reverse)", _other_speed),
    _s("bridge_softer", "bridge 10 % less stiff than at reference time", _softer),
    _s("bridge_free", f"{BRIDGE_FREE_KM:g} km bridge-free road, potholes, joints, B/C patches, "
       f"{BRIDGE_FREE_SITES} referenced sites on it", _bridge_free, target=None, bridge_free=True,
       quick=True),
])


# ------------------------------------------------------------------------------------------
# running and scoring
# ------------------------------------------------------------------------------------------
@dataclass
class EndResult:
    bridge_id: str
    span_m: float
    detected: bool
    entry_err_m: float = float("nan")
    exit_err_m: float = float("nan")
    method: str = ""
    score: float = float("nan")
    reason: str = ""


@dataclass
class CaseResult:
    scenario: str
    seed: int
    bridges: list[EndResult]
    false_events: int            # events with no bridge within WRONG_EVENT_M (counted per event)
    bridge_free_km: float        # km of the test pass with no bridge (for false events per 10 km)
    diagnostics: dict
    seconds: float
    rejections: list[str] = field(default_factory=list)
    false_detail: list[str] = field(default_factory=list)   # "bridge/event method score (error)"
    discovery: dict = field(default_factory=dict)            # see discovery_scores
    equalisation: dict = field(default_factory=dict)         # see equalisation_row


class _ListHandler(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def case_for(scenario: SuiteScenario, seed: int) -> Case:
    rng = np.random.default_rng([zlib.crc32(scenario.name.encode()), int(seed)])
    return scenario.build(rng, int(seed))


def run_case(scenario: SuiteScenario | str, seed: int, *, extras: bool = False) -> CaseResult:
    """Simulate both passes of one seed, build the references, detect, score against truth.

    ``extras``: also run bridge discovery (no reference) on the test pass and, for scenarios
    flagged ``equalise``, measure the axle-equalisation road cancellation."""
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    t0 = time.perf_counter()
    case = case_for(sc, seed)
    cfg = DetectorConfig(**case.detector)
    refs: list[ReferenceSignature] = []
    for rd in (case.reference if isinstance(case.reference, list) else [case.reference]):
        rs = scenario_from_dict(rd)
        refs += build_references(simulate(rs), cfg)
    ts = scenario_from_dict(case.test)
    drive = simulate(ts)
    log = logging.getLogger(f"vbi_ros.suite.{sc.name}.{seed}")
    log.propagate = False
    log.setLevel(logging.INFO)
    handler = _ListHandler()
    log.handlers[:] = [handler]
    det = Detector(refs, cfg, logger=log)
    events = detect_batches(drive_batches(drive), refs, detector=det)
    sites = {b.bridge_id: b for b in drive.bridges}
    by_bridge: dict[str, dict] = {}
    false_events = 0
    false_detail: list[str] = []
    for e in events:
        site = sites.get(e.bridge_id)
        if site is None:
            false_events += 1
            false_detail.append(f"{e.bridge_id}/{e.event} {e.method} {e.score:.2f} (no bridge)")
            continue
        end = site.entry_chainage_m if e.event == "entry" else site.exit_chainage_m
        err = float(true_chainage_at(drive, e.stamp_ns)) - end
        slot = by_bridge.setdefault(e.bridge_id, {})
        if e.event in slot or abs(err) > WRONG_EVENT_M:
            false_events += 1          # a second event for the same end, or far from it
            false_detail.append(f"{e.bridge_id}/{e.event} {e.method} {e.score:.2f} ({err:+.2f} m)")
            if e.event in slot:
                continue
        slot[e.event] = err
        slot["method"], slot["score"] = e.method, e.score
    results = []
    for b in drive.bridges:
        s = by_bridge.get(b.bridge_id, {})
        ok = ("entry" in s and "exit" in s and abs(s["entry"]) <= WRONG_EVENT_M
              and abs(s["exit"]) <= WRONG_EVENT_M)
        wrong = [f"{k} {s[k]:+.2f} m" for k in ("entry", "exit") if k in s and abs(s[k]) > WRONG_EVENT_M]
        why = "" if ok else (f"wrong event ({', '.join(wrong)}, {s.get('method')})" if wrong else next(
            (m for m in handler.messages if f"bridge {b.bridge_id}:" in m), "no pass opened (GPS)"))
        results.append(EndResult(b.bridge_id, b.exit_chainage_m - b.entry_chainage_m, ok,
                                 s.get("entry", float("nan")), s.get("exit", float("nan")),
                                 s.get("method", ""), s.get("score", float("nan")), why))
    length_km = (float(drive.truth.chainage_m[-1]) - float(drive.truth.chainage_m[0])) / 1000.0
    free_km = length_km if not drive.bridges else 0.0
    disc, eqr = {}, {}
    if extras:
        grid = gridded_batches(drive_batches(drive), cfg, where="test pass").grid
        disc = discovery_scores_grid(drive, grid)
        disc_d = discovery_scores_grid(drive, grid, _plain_d_discovery())
        disc.update({f"sub_{k}": v for k, v in disc_d.items()})
        if sc.equalise:
            eqr = equalisation_row_grid(drive, grid)
            disc_eq = discovery_scores_grid(drive, grid, _plain_d_discovery(), equalised=True)
            disc.update({f"eq_{k}": v for k, v in disc_eq.items()})
    return CaseResult(sc.name, int(seed), results, false_events, free_km, det.diagnostics(),
                      time.perf_counter() - t0, [m for m in handler.messages if "no event" in m],
                      false_detail, disc, eqr)


@dataclass
class Summary:
    scenario: str
    description: str
    seeds: int
    bridges: int
    detected: int
    p95_entry_m: float
    p95_exit_m: float
    max_entry_m: float
    max_exit_m: float
    p95_m: float                 # over entry and exit together (targeted spans)
    false_events: int
    false_per_10km: float
    target_p95_m: float | None
    seconds: float
    methods: dict
    top_reasons: list

    @property
    def detection_rate(self) -> float:
        return self.detected / self.bridges if self.bridges else float("nan")

    def meets(self) -> dict[str, bool | None]:
        """Target verdicts (None where not applicable)."""
        p95 = None if self.target_p95_m is None or not self.bridges else bool(self.p95_m <= self.target_p95_m)
        det = None if not self.bridges else bool(self.detection_rate >= 0.99)
        fa = None if math.isnan(self.false_per_10km) else bool(self.false_per_10km <= 1.0)
        return {"p95": p95, "detected": det, "false": fa}


def _p95(a) -> float:
    a = np.abs(np.asarray(a, float))
    a = a[np.isfinite(a)]
    return float(np.percentile(a, 95)) if a.size else float("nan")


def _max(a) -> float:
    a = np.abs(np.asarray(a, float))
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else float("nan")


def summarise(scenario: SuiteScenario, results: list[CaseResult], min_target_span_m: float = 15.0) -> Summary:
    ends = [b for r in results for b in r.bridges]
    tgt = [b for b in ends if b.span_m >= min_target_span_m - 1e-9]
    ent = [b.entry_err_m for b in tgt]
    ext = [b.exit_err_m for b in tgt]
    free_km = sum(r.bridge_free_km for r in results)
    fe = sum(r.false_events for r in results)
    methods: dict = {}
    for b in ends:
        if b.detected:
            methods[b.method] = methods.get(b.method, 0) + 1
    reasons: dict = {}
    for b in ends:
        if not b.detected:
            key = b.reason.split(": no event: ")[-1][:90]
            reasons[key] = reasons.get(key, 0) + 1
    return Summary(scenario.name, scenario.description, len(results), len(ends),
                   sum(b.detected for b in ends), _p95(ent), _p95(ext), _max(ent), _max(ext),
                   _p95(ent + ext), fe, (10.0 * fe / free_km) if free_km > 0 else float("nan"),
                   scenario.target_p95_m, sum(r.seconds for r in results), methods,
                   sorted(reasons.items(), key=lambda kv: -kv[1])[:3])


def run_suite(names: Iterable[str] | None = None, seeds: int = 20, *, quick: bool = False,
              extras: bool = False, progress: Callable[[str], None] | None = None,
              first_seed: int = 0) -> list[tuple[Summary, list[CaseResult]]]:
    """Run scenarios (default all; ``quick``: the --quick subset) over seeds
    first_seed .. first_seed + seeds - 1."""
    def describe(name: str, seed: int, r: CaseResult) -> str:
        bad = [f"{b.bridge_id}:{b.reason[:60]}" for b in r.bridges if not b.detected]
        errs = " ".join(f"{b.bridge_id} {b.entry_err_m:+.3f}/{b.exit_err_m:+.3f}" for b in r.bridges if b.detected)
        fd = f" {r.false_detail}" if r.false_detail else ""
        return f"{name} seed {seed}: {errs} false={r.false_events}{fd} {bad} ({r.seconds:.1f} s)"

    return run_conditions(SCENARIOS, names, seeds, first_seed, quick,
                          lambda sc, seed: run_case(sc, seed, extras=extras), summarise,
                          kind="scenario", describe=describe, progress=progress)


def _fmt(x: float, nd: int = 3) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def markdown_table(summaries: list[Summary]) -> str:
    """The results table (README): P95/max |entry|/|exit| error, detection, false events."""
    def mark(v):
        return "" if v is None else (" ✓" if v else " ✗")
    head = ("| scenario | seeds | P95 entry / exit (m) | max entry / exit (m) | target P95 | detected | "
            "false / 10 km | methods |\n|---|---|---|---|---|---|---|---|\n")
    rows = []
    for s in summaries:
        v = s.meets()
        tgt = "–" if s.target_p95_m is None else f"≤ {s.target_p95_m:.2f}{mark(v['p95'])}"
        det = "–" if not s.bridges else f"{s.detected}/{s.bridges} ({100 * s.detection_rate:.0f} %){mark(v['detected'])}"
        fa = f"{s.false_events}" if math.isnan(s.false_per_10km) else f"{s.false_per_10km:.2f}{mark(v['false'])}"
        meth = ", ".join(f"{k} {n}" for k, n in sorted(s.methods.items(), key=lambda kv: -kv[1]))
        rows.append(f"| {s.scenario} | {s.seeds} | {_fmt(s.p95_entry_m)} / {_fmt(s.p95_exit_m)} | "
                    f"{_fmt(s.max_entry_m)} / {_fmt(s.max_exit_m)} | {tgt} | {det} | {fa} | {meth or '–'} |")
    return head + "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------------------
# axle equalisation and bridge discovery figures (vbi_ros.dsp.equalise / discovery)
# ------------------------------------------------------------------------------------------
def _test_grid(name: str, seed: int, config: DetectorConfig | None = None):
    case = case_for(SCENARIOS[name], seed)
    drive = simulate(scenario_from_dict(case.test))
    grid = gridded_batches(drive_batches(drive), config or DetectorConfig(**case.detector)).grid
    return drive, grid


def equalisation_row_grid(drive: Drive, grid) -> dict:
    """Road cancellation off the (first) bridge of a gridded test pass: plain D vs equalised.

    Fit on odometer [entry - 110, entry - 30] m, measured on [entry - 28, entry - 6] m and
    [exit + 10, exit + 60] m (not used for the fit)."""
    from vbi_ros.dsp.equalise import cancellation_db, equalise_window
    entry, exit_ = next(iter(surveyed_ends_odom(drive).values()))
    eq, w = equalise_window(grid, entry - 110.0, entry - 30.0, wheelbase_m=drive.wheelbase_m)
    x = grid.x_m
    ev = ((x >= entry - 28.0) & (x <= entry - 6.0)) | ((x >= exit_ + 10.0) & (x <= exit_ + 60.0))
    veh = drive.metadata["scenario"]["vehicle"]
    return {"mass_ratio": veh["axle_mass_rear_kg"] / veh["axle_mass_front_kg"],
            "tyre_ratio": veh["tyre_stiffness_rear_npm"] / veh["tyre_stiffness_front_npm"],
            "raw_db": cancellation_db(grid.front_mps2, grid.rear_mps2, ev),
            "eq_db": cancellation_db(grid.front_mps2, w.rear_mps2, ev),
            "speed_mps": float(np.nanmedian(grid.speed_mps))}


def equalisation_row(seed: int, name: str = "mismatched_axles") -> dict:
    drive, grid = _test_grid(name, seed)
    return {"seed": seed, **equalisation_row_grid(drive, grid)}


def _plain_d_discovery():
    """The earlier discovery settings (plain D, > 16 dB, ends at 6 dB) for the comparison columns."""
    from vbi_ros.dsp.discovery import DiscoveryConfig
    return DiscoveryConfig(method="subtraction", threshold_db=16.0, edge_db=6.0)


def discovery_scores_grid(drive: Drive, grid, config=None, equalised: bool = False,
                          method: str | None = None) -> dict:
    """Candidates of :func:`vbi_ros.dsp.discovery.discover` on one gridded pass vs its bridges.

    ``method``: override ``config.method`` ("wheel_inputs", the default, or "subtraction": the
    plain D). ``equalised``: discover on S1 - H S2 (subtraction statistic) with H fitted on the
    first 20-100 m of the pass (which the suite's passes start off any bridge). Found = a
    candidate overlaps the bridge's [entry, exit]; false = a candidate overlapping none."""
    import dataclasses as _dc
    from vbi_ros.dsp.discovery import DiscoveryConfig, discover
    config = config or DiscoveryConfig()
    if method is not None:
        config = _dc.replace(config, method=method)
    sub = None
    if equalised:
        from vbi_ros.dsp.equalise import equalise_window
        _, w = equalise_window(grid, grid.x0_m + 20.0, grid.x0_m + 100.0, wheelbase_m=drive.wheelbase_m)
        sub = w.subtraction
    cands = discover(grid, config, subtraction=sub)
    ends = surveyed_ends_odom(drive)
    used = set()
    found, loc = 0, []
    for e, x in ends.values():
        hit = [i for i, c in enumerate(cands) if c.start_m <= x and c.end_m >= e]
        if hit:
            found += 1
            used.update(hit)
            loc.append(min(abs(cands[i].start_m - e) for i in hit))
    km = (float(drive.truth.chainage_m[-1]) - float(drive.truth.chainage_m[0])) / 1000.0
    return {"bridges": len(ends), "found": found, "false": len(cands) - len(used), "km": km,
            "entry_loc_m": loc}


def discovery_scores(name: str, seed: int, config=None, method: str | None = None) -> dict:
    drive, grid = _test_grid(name, seed)
    return discovery_scores_grid(drive, grid, config, method=method)


def equalisation_table(results: list[tuple[Summary, list[CaseResult]]]) -> str:
    """Markdown: road cancellation, plain D vs equalised (FIR) vs the detector's own (the
    alignment's wheel inputs with the identified rear axle, diagnostics
    ``last_road_cancellation_db``), per flagged scenario."""
    def stats(a):
        a = np.asarray([x for x in a if isinstance(x, (int, float)) and np.isfinite(x)], float)
        return (f"{a.min():.1f} / {np.median(a):.1f} / {a.max():.1f}", int(np.sum(a >= 20.0)), a.size) \
            if a.size else ("–", 0, 0)
    rows = []
    for s, rs in results:
        eq = [r for r in rs if r.equalisation]
        if not eq:
            continue
        raw, _, _ = stats([r.equalisation["raw_db"] for r in eq])
        equ, n_eq, m_eq = stats([r.equalisation["eq_db"] for r in eq])
        det, n_det, m_det = stats([r.diagnostics.get("last_road_cancellation_db") for r in eq])
        rows.append(f"| {s.scenario} | {len(eq)} | {raw} | {equ} | {n_eq}/{m_eq} | {det} | {n_det}/{m_det} |")
    if not rows:
        return ""
    return ("## Axle equalisation\n\n"
            "Road cancellation off the bridge. Plain D and FIR-equalised (vbi_ros.dsp.equalise): "
            "10 log10(P(S1) / P(S1 - X)), X = S2 or H S2 (FIR fitted on [entry - 110, entry - 30] m, "
            "measured on [entry - 28, entry - 6] and [exit + 10, exit + 60] m). Detector: what the "
            "alignment actually uses, -10 log10(P(du) / P(u1)) of the wheel inputs with the rear axle "
            "identified off the bridge, 5-40 Hz, |x - end| > 5 m (`last_road_cancellation_db` in the "
            "diagnostics). mismatched_axles: rear/front axle mass and tyre stiffness ratios 1.2-1.45 "
            "or their inverses. Target >= 20 dB.\n\n"
            "| scenario | seeds | plain D min / median / max (dB) | FIR-equalised min / median / max (dB) | "
            "FIR >= 20 dB | detector min / median / max (dB) | detector >= 20 dB |\n"
            "|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")


def discovery_table(results: list[tuple[Summary, list[CaseResult]]]) -> str:
    """Markdown: reference-free discovery per scenario (found bridges, false candidates / 10 km),
    the wheel-input statistic next to the plain-D statistic measured on the same passes."""
    from vbi_ros.dsp.discovery import DiscoveryConfig
    c = DiscoveryConfig()

    def pick(r: CaseResult, prefix: str) -> dict:
        if prefix:
            return {k[len(prefix):]: v for k, v in r.discovery.items() if k.startswith(prefix)}
        return {k: v for k, v in r.discovery.items() if not k.startswith(("eq_", "sub_"))}

    def agg(ds: list[dict]):
        b = sum(d["bridges"] for d in ds)
        f = sum(d["found"] for d in ds)
        fa = sum(d["false"] for d in ds)
        km = sum(d["km"] for d in ds)
        det = f"{f}/{b} ({100 * f / b:.0f} %)" if b else "–"
        return det, fa, km, (f"{10 * fa / km:.2f}" if km > 0 else "–")

    rows = []
    for s, rs in results:
        for prefix, label in (("", s.scenario), ("eq_", f"{s.scenario} (equalised D)")):
            ds = [d for d in (pick(r, prefix) for r in rs if r.discovery) if d]
            if not ds:
                continue
            det, fa, km, per = agg(ds)
            loc = [v for d in ds for v in d["entry_loc_m"]]
            locs = f"{np.median(loc):.1f} / {np.max(loc):.1f}" if loc else "–"
            plain = [d for d in (pick(r, "sub_") for r in rs if r.discovery) if d] if not prefix else []
            if plain:
                pdet, _, _, pper = agg(plain)
            else:
                pdet, pper = "–", "–"
            rows.append(f"| {label} | {len(ds)} | {det} | {locs} | {fa} | {km:.1f} | {per} | {pdet} | {pper} |")
    if not rows:
        return ""
    return ("## Bridge discovery without a reference (vbi_ros.dsp.discovery)\n\n"
            f"Wheel-input statistic: du = u1 - u2 of the half-car inverted on a time grid, band-passed to "
            f"{c.band_lo_hz:g}-{c.band_hi_hz:g} Hz, energy over {c.window_m:g} m relative to the running "
            f"{100 * c.floor_quantile:.0f} % quantile over {c.floor_m:g} m; > {c.threshold_db:g} dB for >= "
            f"{c.min_length_m:g} m is a candidate. Plain D: the earlier statistic (energy of S1 - S2 low-passed "
            f"to {c.band_hi_cpm:g} cycles/m, median floor, > 16 dB; speed-change stretches blanked), same passes; "
            "the equalised-D rows use the same plain-D settings. "
            "Found = a candidate overlaps the bridge; false = a candidate overlapping none.\n\n"
            "| scenario | seeds | bridges found | candidate start - entry, median / max (m) | false "
            "candidates | km driven | false / 10 km | plain D found | plain D false / 10 km |\n"
            "|---|---|---|---|---|---|---|---|---|\n"
            + "\n".join(rows) + "\n")
