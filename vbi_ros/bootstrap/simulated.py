"""A simulated bootstrap case for the bench and the tests: a route, its inventory, many passes.

``make_case(root, CaseSpec(...))`` writes

    root/inventory.geojson     RFC 7946: the route's bridges with ends off by +-``inventory_error_m``
                               along the road, plus entries that are not bridges on the road: an
                               overpass (nothing in the road), a culvert (two joints, no deck), a
                               twin bridge on a parallel road ``parallel_offset_m`` to the side
    root/bags/<vehicle>/<trip>/   the passes (rosbag2 MCAP); vehicles alternate between the
                               paper's half-car ("bus-a") and a lighter variant ("bus-b")
    root/truth.json            true ends (chainage), each pass's start chainage (odometer = chainage
                               - start), speed, GPS offset, wander, vehicle

Passes start at different chainages (so odometers differ), drive 8-20 m/s, GPS offsets +-10 m
(along the road; plus an optional common bias), ISO road class ``road`` (smooth / A / B) with a
wheel-path wander 0-``max_wander_m``. Spans 15-50 m, decks with f1 ~ 95 / L Hz.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ORIGIN = (36.08, 140.11)
LIGHT_VEHICLE = {"body_mass_kg": 13000.0, "pitch_inertia_kgm2": 47000.0}


@dataclass(frozen=True)
class CaseSpec:
    road: str = "A"                       # smooth | A | B
    spans_m: tuple[float, ...] = (15.0, 30.0, 50.0)
    n_passes: int = 10
    speeds_mps: tuple[float, float] = (8.0, 20.0)
    max_wander_m: float = 0.3
    gps_offset_m: float = 10.0            # per-pass along-road GPS error, uniform +- this
    gps_bias_m: float = 0.0               # common to every pass (does not average out)
    inventory_error_m: float = 15.0
    sigma_mps2: float = 0.01              # MEMS accelerometer
    gap_m: float = 160.0                  # road between structures
    non_bridges: bool = True
    parallel_offset_m: float = 20.0
    seed: int = 0
    t0_ns: int = 1_767_225_600_000_000_000
    extra_start_m: tuple[float, float] = (-140.0, -100.0)   # where passes start (chainage)
    vehicles: tuple[str, ...] = ("bus-a", "bus-b")
    first_pass: int = 0                   # index of the first pass (a held-out test set: another range)
    light: dict = field(default_factory=lambda: dict(LIGHT_VEHICLE))


def _deck(span: float, bid: str, start: float) -> dict:
    mass = 3000.0 * math.sqrt(span / 30.0)
    f1 = 95.0 / span
    ei = mass * (2.0 * span ** 2 * f1 / math.pi) ** 2
    return {"bridge_id": bid, "span_m": float(span), "n_elements": int(max(6, round(span / 2.0))),
            "mass_per_length_kgpm": float(mass), "flexural_rigidity_nm2": float(ei), "start_chainage_m": float(start)}


def layout(spec: CaseSpec) -> dict:
    """Chainages of the bridges and of the non-bridge entries."""
    decks, c = [], 0.0
    for i, s in enumerate(spec.spans_m):
        decks.append(_deck(s, f"BR{i + 1}", c))
        c += s + spec.gap_m
    others = {}
    if spec.non_bridges:
        others = {"OVERPASS": (c, c + 12.0), "CULVERT": (c + spec.gap_m, c + spec.gap_m + 4.0)}
        c += spec.gap_m + 4.0
    return {"decks": decks, "others": others, "end_m": c + 120.0}


def _lonlat(chainage: float, north_m: float = 0.0) -> list[float]:
    from vbi_ros.geo import EARTH_RADIUS_M, chainage_to_latlon
    lat, lon = chainage_to_latlon(chainage, *ORIGIN, 90.0)
    lat = float(lat) + math.degrees(north_m / EARTH_RADIUS_M)
    return [round(float(lon), 9), round(lat, 9)]


def inventory_doc(spec: CaseSpec, lay: dict, rng: np.random.Generator) -> tuple[dict, dict]:
    """GeoJSON inventory with along-road errors, and the truth of what each entry is."""
    feats, kinds = [], {}
    err = spec.inventory_error_m
    for i, d in enumerate(lay["decks"]):
        a = d["start_chainage_m"] + rng.uniform(-err, err)
        b = d["start_chainage_m"] + d["span_m"] + rng.uniform(-err, err)
        if b - a < 5.0:
            b = a + 5.0
        props = {"bridge_id": d["bridge_id"], "name": f"deck {d['span_m']:g} m"}
        if i == 1:                      # one entry as a Point with an approximate span
            geom = {"type": "Point", "coordinates": _lonlat(0.5 * (a + b))}
            props["span_m"] = round(d["span_m"] * rng.uniform(0.9, 1.1), 1)
        else:
            geom = {"type": "LineString", "coordinates": [_lonlat(a), _lonlat(b)]}
        feats.append({"type": "Feature", "geometry": geom, "properties": props})
        kinds[d["bridge_id"]] = "bridge"
    if spec.non_bridges:
        for bid, (a, b) in lay["others"].items():
            feats.append({"type": "Feature", "properties": {"bridge_id": bid, "name": bid.lower()},
                          "geometry": {"type": "LineString", "coordinates": [_lonlat(a), _lonlat(b)]}})
            kinds[bid] = bid.lower()
        d = lay["decks"][0]            # the twin of the first deck on a parallel road
        feats.append({"type": "Feature", "properties": {"bridge_id": "PARALLEL", "name": "twin deck"},
                      "geometry": {"type": "LineString", "coordinates": [
                          _lonlat(d["start_chainage_m"], spec.parallel_offset_m),
                          _lonlat(d["start_chainage_m"] + d["span_m"], spec.parallel_offset_m)]}})
        kinds["PARALLEL"] = "parallel road"
    return {"type": "FeatureCollection", "features": feats}, kinds


def _scenario(spec: CaseSpec, lay: dict, *, i: int, speed: float, start: float, gps: float, wander: float,
              vehicle: str) -> dict:
    road: dict = {"type": "smooth"} if spec.road == "smooth" else {"type": "iso", "class": spec.road,
                                                                   "seed": spec.seed + 1000}
    feats = []
    if spec.non_bridges:
        a, b = lay["others"]["CULVERT"]
        feats = [{"type": "joint", "at_m": a, "length_m": 0.05, "depth_m": 0.004},
                 {"type": "joint", "at_m": b, "length_m": 0.05, "depth_m": 0.004}]
    road["features"] = feats
    sc = {"name": f"pass{i:03d}", "seed": int(spec.seed * 1000 + i), "t0_ns": int(spec.t0_ns + i * 3600 * 10**9),
          "start_m": float(start), "end_m": float(lay["end_m"]), "wander_m": float(wander),
          "bridges": [dict(d) for d in lay["decks"]], "road": road, "speed": float(speed),
          "sensors": {"imu": {"noise_pct": None, "sigma_mps2": spec.sigma_mps2},
                      "gps": {"offset_m": float(gps + spec.gps_bias_m)}},
          "route": {"origin_lat_deg": ORIGIN[0], "origin_lon_deg": ORIGIN[1], "heading_deg": 90.0}}
    if vehicle != spec.vehicles[0]:
        sc["vehicle"] = dict(spec.light)
    return sc


def make_case(root, spec: CaseSpec = CaseSpec(), inventory: bool = True) -> dict:
    """Write the inventory (unless ``inventory`` is False), the passes and truth.json under ``root``."""
    from vbi_ros.bag.writer import write_drive_bag
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate

    root = Path(root)
    rng = np.random.default_rng(spec.seed)
    lay = layout(spec)
    inv, kinds = inventory_doc(spec, lay, rng)
    if inventory:
        root.mkdir(parents=True, exist_ok=True)
        (root / "inventory.geojson").write_text(json.dumps(inv, indent=1))
    prng = np.random.default_rng(spec.seed * 7919 + spec.first_pass)
    passes = []
    for i in range(spec.first_pass, spec.first_pass + spec.n_passes):
        vehicle = spec.vehicles[i % len(spec.vehicles)]
        speed = float(prng.uniform(*spec.speeds_mps))
        start = float(prng.uniform(*spec.extra_start_m))
        gps = float(prng.uniform(-spec.gps_offset_m, spec.gps_offset_m))
        wander = 0.0 if spec.road == "smooth" else float(prng.uniform(0.0, spec.max_wander_m))
        path = root / "bags" / vehicle / f"trip{i:03d}"
        if not path.exists():
            sc = _scenario(spec, lay, i=i, speed=speed, start=start, gps=gps, wander=wander, vehicle=vehicle)
            write_drive_bag(simulate(scenario_from_dict(sc)), path)
        passes.append({"path": str(path.resolve()), "vehicle_id": vehicle, "speed_mps": speed, "start_m": start,
                       "gps_offset_m": gps + spec.gps_bias_m, "wander_m": wander})
    truth = {"road": spec.road, "kinds": kinds, "passes": passes,
             "bridges": {d["bridge_id"]: {"entry_chainage_m": d["start_chainage_m"],
                                          "exit_chainage_m": d["start_chainage_m"] + d["span_m"],
                                          "span_m": d["span_m"]} for d in lay["decks"]}}
    (root / f"truth{spec.first_pass}.json").write_text(json.dumps(truth, indent=1))
    return truth
