"""Scenario schema: defaults = the paper's case, YAML round trip, speed profiles, clear errors."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from vbi_ros.errors import ScenarioError
from vbi_ros.params import BridgeParams, VehicleParams
from vbi_ros.scenario import (Scenario, SpeedProfile, SpeedSegment, load_scenario, scenario_from_dict,
                              scenario_to_dict, speed_plan)

PAPER_YAML = Path(__file__).resolve().parents[1] / "vbi_ros" / "config" / "paper.yaml"


def test_defaults_are_the_papers_case():
    s = scenario_from_dict({})
    assert s.vehicle == VehicleParams() and s.vehicle.body_mass_kg == 18000.0
    assert s.vehicle.pitch_inertia_kgm2 == 65000.0 and s.vehicle.wheelbase_m == 3.75
    assert s.bridges == (BridgeParams(),) and s.bridges[0].span_m == 30.0
    assert s.bridges[0].start_chainage_m == 0.0 and s.bridges[0].flexural_rigidity_nm2 == 1.56e10
    assert (s.start_m, s.end_m, s.speed.initial_mps, s.road.type) == (-30.0, 60.0, 10.0, "smooth")
    assert s.sensors.imu.fs_hz == 1000.0 and s.sensors.imu.noise_pct == 1.0 and s.solver_hz == 1000.0


def test_shipped_paper_yaml_is_the_default_scenario():
    assert load_scenario(PAPER_YAML) == Scenario()


def test_round_trip_through_dict_and_yaml(tmp_path):
    d = {
        "name": "busy", "seed": 4, "start_m": -50, "end_m": 300, "wander_m": 0.2,
        "vehicle": {"axle_mass_rear_kg": 1500.0, "tyre_stiffness_rear_npm": "2.8e6"},
        "bridges": [{"bridge_id": "B1", "span_m": 20, "start_chainage_m": 0},
                    {"bridge_id": "B2", "span_m": 40, "start_chainage_m": 70, "damping_ratio": 0.02}],
        "road": {"type": "iso", "class": "b", "seed": 9,
                 "features": [{"type": "pothole", "at_m": 100, "length_m": 0.4, "depth_m": 0.02},
                              {"type": "patch", "from_m": 150, "to_m": 200, "class": "C"}]},
        "speed": {"initial_mps": 15, "segments": [{"until_m": 60}, {"accel_mps2": -1, "until_speed_mps": 10}]},
        "sensors": {"imu": {"sigma_mps2": 0.01}, "gps": {"offset_m": -12, "dropouts": [[2, 4]],
                                                          "jumps": [{"from_s": 5, "to_s": 6, "offset_m": 15}]},
                    "odom": {"scale_error": 0.02}},
    }
    s = scenario_from_dict(d)
    assert s.sensors.imu.noise_pct is None and s.sensors.imu.sigma_mps2 == 0.01
    assert s.vehicle.tyre_stiffness_rear_npm == 2.8e6 and s.road.road_class == "b"
    again = scenario_from_dict(scenario_to_dict(s))
    assert again == s
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(scenario_to_dict(s)))
    assert load_scenario(f) == s


BAD = [
    ({"vehicle": {"body_mass_kg": -1}}, r"vehicle\.body_mass_kg must be > 0"),
    ({"vehicle": {"axle_mass_front_kg": 0}}, r"vehicle\.axle_mass_front_kg must be > 0"),
    ({"road": {"type": "iso", "class": "F"}}, r"road\.class must be one of A, B, C, D, E"),
    ({"road": {"type": "iso"}}, r"road\.class is required"),
    ({"road": {"type": "gravel"}}, r"road\.type must be one of"),
    ({"road": {"type": "csv", "csv": "/nonexistent/p.csv"}}, r"road\.csv /nonexistent/p\.csv: cannot read"),
    ({"bridges": [{"bridge_id": "a", "span_m": 30, "start_chainage_m": 0},
                  {"bridge_id": "b", "span_m": 10, "start_chainage_m": 20}]},
     r"bridges\[1\]\.start_chainage_m .*overlaps bridge 'a'"),
    ({"bridges": [{"bridge_id": "a"}, {"bridge_id": "a", "start_chainage_m": 50}]}, r"bridges\[1\]\.bridge_id"),
    ({"bridges": [{"span_m": -3}]}, r"bridges\[0\]\.span_m must be > 0"),
    ({"speed": 0}, r"speed\.initial_mps must be > 0"),
    ({"speed": -4.0}, r"speed\.initial_mps must be >= 0"),
    ({"speed": "fast"}, r"speed\.initial_mps must be a number"),
    ({"vehical": {}}, r"vehical is not a known key \(did you mean 'vehicle'\?\)"),
    ({"road": {"clas": "A"}}, r"road\.clas is not a known key \(did you mean 'class'\?\)"),
    ({"sensors": {"imu": {"noise_pct": 1, "sigma_mps2": 0.01}}}, r"sensors\.imu give either"),
    ({"sensors": {"imu": {"fs_hz": 300}}}, r"solver_rate_hz .*integer multiple"),
    ({"sensors": {"gps": {"rate_hz": 0}}}, r"sensors\.gps\.rate_hz must be > 0"),
    ({"end_m": -40}, r"end_m = -40 must be > start_m"),
    ({"vehicle_dynamics": "yes"}, r"vehicle_dynamics must be true or false"),
    ({"speed": {"initial_mps": 10, "segments": [{"accel_mps2": -1}]}}, r"speed\.segments\[0\] needs exactly one"),
    ({"speed": {"initial_mps": 10, "segments": [{"stop_s": 60}]}}, r"speed\.segments\[0\]\.stop_s needs the vehicle at rest"),
    ({"speed": {"initial_mps": 10, "segments": [{"accel_mps2": -2, "until_speed_mps": 0}]}},
     r"speed\.segments the vehicle is at rest at -5\.000 m before end_m"),
    ({"speed": {"initial_mps": 10, "segments": [{"accel_mps2": -2, "duration_s": 6}]}},
     r"speed\.segments\[0\] brakes to rest after 5 s"),
    ({"speed": {"initial_mps": 10, "segments": [{"accel_mps2": -1, "until_m": 40}]}},
     r"speed\.segments\[0\] never reaches until_m = 40"),
    ({"speed": {"initial_mps": 10, "segments": [{"until_m": -50}]}}, r"speed\.segments\[0\]\.until_m = -50 is behind"),
    ({"road": {"features": [{"type": "pothole", "at_m": 3}]}}, r"road\.features\[0\]\.length_m is required"),
    ({"road": {"type": "iso", "class": "A", "period_m": 64}, "end_m": 100}, r"road\.period_m"),
    ({"seed": -1}, r"seed must be a non-negative integer"),
    ({"road": {"type": "iso", "class": "A", "seed": 1.5}}, r"road\.seed must be an integer"),
    ({"bridges": 5}, r"bridges must be a list"),
    ({"vehicle": 3}, r"vehicle must be a mapping"),
    ({"start_m": float("nan")}, r"start_m must be finite"),
    ({"end_m": 1e9}, r"end_m gives a drive of"),
]


@pytest.mark.parametrize("data,message", BAD)
def test_invalid_scenarios_name_the_field(data, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(data)


def test_csv_road_path_relative_to_the_scenario_and_coverage(tmp_path):
    (tmp_path / "p.csv").write_text("x_m,elevation_m\n-40,0\n70,0.001\n")
    (tmp_path / "s.yaml").write_text("road: {type: csv, csv: p.csv}\n")
    s = load_scenario(tmp_path / "s.yaml")
    assert Path(s.road.csv) == tmp_path / "p.csv"
    (tmp_path / "short.yaml").write_text("road: {type: csv, csv: p.csv}\nend_m: 80\n")
    with pytest.raises(ScenarioError, match=r"road\.csv .*covers -40\.\.70 m but the drive needs -33\.75\.\.80 m"):
        load_scenario(tmp_path / "short.yaml")
    (tmp_path / "bad.yaml").write_text("road: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="top level must be a mapping"):
        load_scenario(tmp_path / "list.yaml")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")


def test_overrides_merge_into_the_file(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("speed: {initial_mps: 20, segments: [{accel_mps2: -1, until_speed_mps: 8}]}\nroad: {type: iso, class: A}\n")
    s = load_scenario(f, overrides={"speed": {"initial_mps": 12, "segments": []}, "road": {"seed": 5}})
    assert s.speed == SpeedProfile(12.0, ()) and s.road.road_class == "A" and s.road_seed == 5


def test_constant_speed_plan_gives_the_papers_samples():
    plan = speed_plan(SpeedProfile(10.0), -30.0, 60.0)
    t = plan.sample_times_s(1000.0)
    assert t.size == 9001 and plan.end_s == pytest.approx(9.0)
    np.testing.assert_allclose(plan.position_m(t), -30.0 + 10.0 * t, atol=1e-12)
    assert plan.position_m(t[-1]) == pytest.approx(60.0)


def test_braking_stop_and_go_profile_is_integrated_exactly():
    prof = SpeedProfile(20.0, (
        SpeedSegment(until_m=0.0),
        SpeedSegment(accel_mps2=-3.0, until_speed_mps=8.0),     # braking on the bridge
        SpeedSegment(accel_mps2=-2.0, until_speed_mps=0.0),
        SpeedSegment(stop_s=60.0),                               # a minute at a bus stop
        SpeedSegment(accel_mps2=1.5, duration_s=8.0),
    ))
    plan = speed_plan(prof, -30.0, 200.0)
    x_brake_end = (20.0 ** 2 - 8.0 ** 2) / (2 * 3.0)            # 56 m of braking
    x_rest = x_brake_end + 8.0 ** 2 / (2 * 2.0)                  # 16 m more to rest
    t_rest = 30.0 / 20.0 + 12.0 / 3.0 + 8.0 / 2.0
    t = plan.sample_times_s(100.0)
    x, v = plan.position_m(t), plan.speed_mps(t)
    assert np.all(np.diff(x) >= -1e-12) and np.all(v >= 0)
    braking = (x > 0.5) & (x < x_brake_end - 0.5)
    np.testing.assert_allclose(v[braking] ** 2, 20.0 ** 2 - 2 * 3.0 * x[braking], rtol=1e-9)
    stopped = (t > t_rest + 1e-6) & (t < t_rest + 60.0 - 1e-6)
    np.testing.assert_allclose(x[stopped], x_rest, atol=1e-9)
    assert np.all(v[stopped] == 0.0)
    x_go = x_rest + 0.5 * 1.5 * 8.0 ** 2
    t_end = t_rest + 60.0 + 8.0 + (200.0 - x_go) / 12.0
    assert plan.end_s == pytest.approx(t_end, rel=1e-12)
    assert plan.position_m(plan.end_s) == pytest.approx(200.0)
    assert math.isclose(plan.speed_mps(plan.end_s), 12.0)


def test_start_from_rest_needs_an_accelerating_segment():
    plan = speed_plan(SpeedProfile(0.0, (SpeedSegment(accel_mps2=2.0, until_speed_mps=10.0),)), 0.0, 100.0)
    assert plan.end_s == pytest.approx(5.0 + (100.0 - 25.0) / 10.0)
    with pytest.raises(ScenarioError, match=r"speed\.segments\[0\] the vehicle is at rest"):
        speed_plan(SpeedProfile(0.0, (SpeedSegment(duration_s=3.0),)), 0.0, 100.0)
