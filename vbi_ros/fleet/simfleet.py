"""A simulated fleet for tests and benchmarks: many short drives over a two-bridge route.

``make_fleet(root, FleetSpec(...))`` writes

    root/references/<bridge>.npz            reference signatures from one reference pass per road
    root/bags/<vehicle>/<trip>/              rosbag2 MCAP drives (vehicle id = directory name)
    root/truth.json                          the true bridge ends (chainage) and FEM frequencies

The drives differ in vehicle (directory), speed, sensor-noise seed and level, GPS offset and
the day they were driven; on a rough road they follow the reference's wheel path or one
``wander_m`` to the side.
Chainage 0 is the first bridge's entry; odometry is exact, so the odometer reads
``chainage - start_m``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SECONDS_PER_DAY = 86400


@dataclass(frozen=True)
class FleetSpec:
    n_bags: int = 20
    n_vehicles: int = 4
    road: str = "smooth"                 # "smooth" or an ISO class letter ("A", "B")
    speeds_mps: tuple[float, float] = (10.0, 20.0)
    noise_pct: tuple[float, float] = (0.5, 3.0)   # paper's rule (smooth road)
    sigma_mps2: float | None = None      # absolute sensor sigma instead (MEMS class, rough roads)
    gps_offset_m: tuple[float, float] = (-10.0, 10.0)
    wander_m: tuple[float, float] = (0.0, 0.0)    # lateral wheel-path offset (rough 2-D road)
    start_m: float = -45.0
    end_m: float = 185.0
    seed: int = 0
    t0_ns: int = 1_767_225_600_000_000_000
    bridges: tuple[dict, ...] = field(default_factory=lambda: (
        {"bridge_id": "B1", "span_m": 30.0, "n_elements": 15, "mass_per_length_kgpm": 3000.0,
         "flexural_rigidity_nm2": 1.56e10, "start_chainage_m": 0.0},
        {"bridge_id": "B2", "span_m": 20.0, "n_elements": 10, "mass_per_length_kgpm": 2500.0,
         "flexural_rigidity_nm2": 8.0e9, "start_chainage_m": 110.0},
    ))


def _scenario_dict(spec: FleetSpec, *, speed: float, seed: int, noise_pct: float | None,
                   gps_offset_m: float, t0_ns: int, name: str, wander_m: float = 0.0) -> dict:
    road = {"type": "smooth"} if spec.road == "smooth" else {"type": "iso", "class": spec.road,
                                                             "seed": spec.seed + 1000}
    imu = {"noise_pct": None, "sigma_mps2": spec.sigma_mps2} if spec.sigma_mps2 is not None \
        else {"noise_pct": noise_pct}
    return {"name": name, "seed": int(seed), "t0_ns": int(t0_ns), "start_m": spec.start_m,
            "end_m": spec.end_m, "wander_m": float(wander_m), "bridges": [dict(b) for b in spec.bridges], "road": road,
            "speed": float(speed), "sensors": {"imu": imu, "gps": {"offset_m": float(gps_offset_m)}}}


def fem_first_frequencies_hz(spec: FleetSpec) -> dict[str, float]:
    from vbi_ros.params import BridgeParams
    from vbi_ros.physics.beam import assemble_beam, beam_frequencies_hz

    return {b["bridge_id"]: float(beam_frequencies_hz(assemble_beam(BridgeParams(**b)))[0]) for b in spec.bridges}


def make_fleet(root: str | Path, spec: FleetSpec = FleetSpec()) -> dict:
    """Simulate the reference pass and ``spec.n_bags`` test drives under ``root``; returns the
    truth document (also written to root/truth.json)."""
    from vbi_ros.bag.writer import write_drive_bag
    from vbi_ros.detector.offline import gridded_pass
    from vbi_ros.detector.reference import make_reference, save_reference
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate

    root = Path(root)
    (root / "references").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(spec.seed)
    # reference pass: 10 m/s, X = 1 % (or the MEMS sigma), exact GPS offset 0, surveyed ends
    ref_bag = root / "reference_pass"
    if not ref_bag.exists():
        write_drive_bag(simulate(scenario_from_dict(_scenario_dict(
            spec, speed=10.0, seed=spec.seed + 99, noise_pct=1.0, gps_offset_m=0.0,
            t0_ns=spec.t0_ns - SECONDS_PER_DAY * 10**9, name="reference"))), ref_bag)
    gp = gridded_pass(ref_bag)
    for b in spec.bridges:
        entry = b["start_chainage_m"] - spec.start_m
        ref = make_reference(gp.grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id=b["bridge_id"],
                             entry_m=entry, exit_m=entry + b["span_m"], ends_source="surveyed")
        save_reference(ref, root / "references" / f"{b['bridge_id']}.npz")
    drives = []
    for i in range(spec.n_bags):
        vehicle = f"bus-{i % spec.n_vehicles:02d}"
        speed = float(rng.uniform(*spec.speeds_mps))
        noise = float(rng.uniform(*spec.noise_pct))
        gps = float(rng.uniform(*spec.gps_offset_m))
        wander = float(rng.uniform(*spec.wander_m))
        day = i // spec.n_vehicles
        t0 = spec.t0_ns + (day * SECONDS_PER_DAY + int(rng.integers(6 * 3600, 20 * 3600))) * 10**9
        trip = f"trip{i:03d}"
        path = root / "bags" / vehicle / trip
        if not path.exists():
            sc = _scenario_dict(spec, speed=speed, seed=spec.seed * 1000 + i, noise_pct=noise,
                                gps_offset_m=gps, t0_ns=t0, name=trip, wander_m=wander)
            write_drive_bag(simulate(scenario_from_dict(sc)), path)
        drives.append({"trip": trip, "vehicle_id": vehicle, "speed_mps": speed, "noise_pct": noise,
                       "gps_offset_m": gps, "wander_m": wander, "t0_ns": t0, "path": str(path)})
    truth = {"road": spec.road, "bridges": {b["bridge_id"]: {"entry_chainage_m": b["start_chainage_m"],
                                                             "exit_chainage_m": b["start_chainage_m"] + b["span_m"]}
                                            for b in spec.bridges},
             "fem_f1_hz": fem_first_frequencies_hz(spec), "drives": drives}
    (root / "truth.json").write_text(json.dumps(truth, indent=1))
    return truth


def score_fleet(out_dir: str | Path, truth: dict) -> dict:
    """Compare a fleet output's bridges.json with the truth: consensus end errors (m, from the
    per-pass true chainage at the event stamps) and frequency error (relative to FEM)."""
    bridges = {b["bridge_id"]: b for b in json.loads((Path(out_dir) / "bridges.json").read_text())["bridges"]}
    out = {}
    for bid, t in truth["bridges"].items():
        b = bridges.get(bid)
        if b is None:
            out[bid] = {"found": False}
            continue
        r = {"found": True, "n_passes": b["n_passes"]}
        for end in ("entry", "exit"):
            tc = b.get(end, {}).get("truth_chainage_m", {})
            med = tc.get("median")
            r[f"{end}_consensus_error_m"] = None if med is None else med - t[f"{end}_chainage_m"]
            r[f"{end}_mad_m"] = tc.get("mad")
            r[f"{end}_max_pass_error_m"] = None if med is None else max(
                abs(tc["min"] - t[f"{end}_chainage_m"]), abs(tc["max"] - t[f"{end}_chainage_m"]))
        f = b.get("indicator", {}).get("frequency_hz")
        f1 = truth["fem_f1_hz"][bid]
        r.update(frequency_hz=f, fem_f1_hz=f1, frequency_error_rel=None if f is None else f / f1 - 1.0,
                 per_pass_frequency=b.get("indicator", {}).get("per_pass_frequency_hz"))
        out[bid] = r
    return out
