"""Bridge discovery without a reference (vbi_ros.dsp.discovery, ``vbi-ros discover``).

Detection against simulated truth: the wheel-input statistic finds a bridge crossed while
braking and one crossed with mismatched axles (where the plain D statistic finds neither), and
flags nothing on a bridge-free road with potholes, joints, a class C patch and a stop.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vbi_ros.cli import main
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.offline import gridded_batches
from vbi_ros.dsp.discovery import DiscoveryConfig, discover, discover_with_info
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites import real_world as rw

ROOT = Path(__file__).resolve().parents[1]


def _grid(d: dict):
    drive = simulate(scenario_from_dict(d))
    return drive, gridded_batches(rw.drive_batches(drive), DetectorConfig()).grid


def _hits(cands, entry, exit_):
    return [c for c in cands if c.start_m <= exit_ and c.end_m >= entry]


def test_found_while_braking_on_the_bridge():
    """20 -> 8 m/s at -4.5 m/s^2 on the deck: the axles pass each point at speeds 10-20 % apart,
    so the distance-domain D keeps the road (plain statistic: blanked, nothing found); the
    time-domain inversion cancels it and the bridge stands out, its ends within 3 m."""
    drive, grid = rw._test_grid("braking", 11)
    (entry, exit_), = rw.surveyed_ends_odom(drive).values()
    cands = discover(grid)
    assert len(cands) == 1 and _hits(cands, entry, exit_), (cands, entry, exit_)
    c = cands[0]
    assert abs(c.start_m - entry) < 3.0 and abs(c.end_m - exit_) < 3.0, (c, entry, exit_)
    assert c.peak_db > DiscoveryConfig().threshold_db + 6.0, c
    assert c.start_stamp_ns == grid.stamp_at(c.start_m)
    plain = discover(grid, DiscoveryConfig(method="subtraction"))
    assert not _hits(plain, entry, exit_), plain


def test_found_with_mismatched_axles_and_the_rear_axle_fitted():
    """Rear axle mass and tyre 20-45 % off Table I: with the nominal half-car du keeps the road
    (residual > max_residual); the fitted rear axle cancels it >= 10x better and its factors
    come out near the simulated ones."""
    drive, grid = rw._test_grid("mismatched_axles", 12)
    (entry, exit_), = rw.surveyed_ends_odom(drive).values()
    veh = drive.metadata["scenario"]["vehicle"]
    cands, info = discover_with_info(grid)
    assert info.residual_nominal > DiscoveryConfig().max_residual, info
    assert info.residual < 0.1 * info.residual_nominal, info
    assert info.rear_mass_factor == pytest.approx(veh["axle_mass_rear_kg"] / 1100.0, rel=0.2), info
    assert info.rear_tyre_factor == pytest.approx(veh["tyre_stiffness_rear_npm"] / 3.5e6, rel=0.2), info
    assert len(cands) == 1 and _hits(cands, entry, exit_), (cands, entry, exit_)
    assert abs(cands[0].start_m - entry) < 3.0, (cands, entry)
    # the plain-D statistic sees only the unequalised road
    plain = discover(grid, DiscoveryConfig(method="subtraction"))
    assert not _hits(plain, entry, exit_), plain


def test_nothing_on_a_bridge_free_road_with_potholes_joints_a_patch_and_a_stop():
    """1.2 km of class A road, potholes every 150 m, joints every 200 m, a 60 m class C patch and a
    stop of 5 s with braking and pulling away: no candidate (the stop itself has no statistic)."""
    feats = [{"type": "pothole", "at_m": float(x), "length_m": 0.4, "depth_m": 0.025} for x in range(100, 1200, 150)]
    feats += [{"type": "joint", "at_m": float(x), "length_m": 0.05, "depth_m": 0.005} for x in range(170, 1200, 200)]
    feats.append({"type": "patch", "from_m": 700.0, "to_m": 760.0, "class": "C", "seed": 4242})
    speed = {"initial_mps": 15.0, "segments": [{"until_m": 350.0}, {"accel_mps2": -2.5, "until_speed_mps": 0.0},
                                               {"stop_s": 5.0}, {"accel_mps2": 2.0, "until_speed_mps": 15.0}]}
    d = rw._pass(9, bridges=[], road_seed=91, speed=speed, start_m=-50.0, end_m=1200.0,
                 road={"type": "iso", "class": "A", "seed": 91, "features": feats})
    drive, grid = _grid(d)
    cands, info = discover_with_info(grid)
    assert cands == [], cands
    assert info.blocks_failed == 0 and info.covered_m > 1000.0, info


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="discovery.method"):
        DiscoveryConfig(method="magic").validate()
    with pytest.raises(ValueError, match="discovery.band_hi_hz"):
        DiscoveryConfig(band_lo_hz=20.0, band_hi_hz=5.0).validate()
    with pytest.raises(ValueError, match="discovery.floor_quantile"):
        DiscoveryConfig(floor_quantile=1.0).validate()


def test_cli_discovers_both_bridges_of_the_sample_drive(capsys):
    """``vbi-ros discover bags/sample_drive --json``: one line per candidate, B1 (odometer 50-80 m)
    and B2 (190-210 m) found, nothing else; a missing bag exits 2 naming it."""
    bag = ROOT / "bags" / "sample_drive"
    truth = json.loads((ROOT / "bags" / "sample_drive.truth.json").read_text())["surveyed_ends_odom_m"]
    assert main(["discover", str(bag), "--json"]) == 0
    recs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(recs) == len(truth) == 2, recs
    for bid, (entry, exit_) in truth.items():
        hit = [r for r in recs if r["start_m"] <= exit_ and r["end_m"] >= entry]
        assert len(hit) == 1, (bid, recs)
        r = hit[0]
        assert abs(r["start_m"] - entry) < 3.0 and abs(r["end_m"] - exit_) < 3.0, (bid, r)
        assert r["bag"] == str(bag) and r["start_stamp_ns"] < r["end_stamp_ns"]
        assert np.isfinite(r["latitude"]) and np.isfinite(r["longitude"])
    assert main(["discover", str(bag / "nope")]) == 2
    assert "no such bag" in capsys.readouterr().err
