"""Issue 14: ``vbi-ros vehicle identify`` from ordinary driving (no bridge), against the true
parameters of the simulated vehicle."""
from __future__ import annotations

import dataclasses

import pytest
import yaml

from vbi_ros.cli import main
from vbi_ros.identify import (
    IdentifyError,
    identify,
    series_from_batches,
    true_axle_hops_hz,
)
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites import real_world as rw
from vbi_ros.suites.envelope import VEHICLES
from vbi_ros.vehicle_file import load_vehicle_file


def _drive(vehicle, *, length_m=2000.0, road="A", speed=12.0, fs=500.0, seed=4):
    sc = {"start_m": 0.0, "end_m": length_m, "bridges": [], "vehicle": dataclasses.asdict(vehicle), "seed": seed,
          "road": {"type": "smooth"} if road == "smooth" else {"type": "iso", "class": road, "seed": seed},
          "speed": speed, "sensors": {"imu": {"fs_hz": fs, "noise_pct": None, "sigma_mps2": 0.02}}}
    return simulate(scenario_from_dict(sc))


@pytest.mark.parametrize("name,road,speed,fs", [("light_truck", "A", 12.0, 500.0), ("light_car", "B", 9.0, 200.0),
                                                 ("paper", "B", 18.0, 1000.0)])
def test_identification_meets_the_targets(name, road, speed, fs):
    """2 km of class A/B road at 8-20 m/s: wheelbase within 1 %, axle hops within 3 % of the
    half-car's eigenfrequencies, each with a finite 1-sigma."""
    v = VEHICLES[name]
    r = identify(series_from_batches(rw.drive_batches(_drive(v, road=road, speed=speed, fs=fs))))
    hf, hr = true_axle_hops_hz(v)
    assert r.wheelbase_m.value == pytest.approx(v.wheelbase_m, rel=0.01)
    assert r.hop_front_hz.value == pytest.approx(hf, rel=0.03)
    assert r.hop_rear_hz.value == pytest.approx(hr, rel=0.03)
    assert all(0 < e.sigma < 0.05 * e.value for e in (r.wheelbase_m, r.hop_front_hz, r.hop_rear_hz))


def test_too_short_or_too_smooth_identifies_nothing():
    v = VEHICLES["light_truck"]
    with pytest.raises(IdentifyError, match="too short"):
        identify(series_from_batches(rw.drive_batches(_drive(v, length_m=300.0))))
    with pytest.raises(IdentifyError, match="smooth"):
        identify(series_from_batches(rw.drive_batches(_drive(v, length_m=900.0, road="smooth"))))


def test_vehicle_identify_cli_writes_a_vehicle_file_or_nothing(tmp_path, capsys):
    v = VEHICLES["light_truck"]
    sc = {"start_m": 0.0, "end_m": 1500.0, "bridges": [], "vehicle": dataclasses.asdict(v), "seed": 2,
          "road": {"type": "iso", "class": "A", "seed": 2}, "speed": 15.0,
          "sensors": {"imu": {"fs_hz": 200.0, "noise_pct": None, "sigma_mps2": 0.01}}}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(tmp_path / "s.yaml"), "-o", str(tmp_path / "drive")]) == 0
    out = tmp_path / "truck.yaml"
    assert main(["vehicle", "identify", str(tmp_path / "drive"), "-o", str(out)]) == 0
    got = load_vehicle_file(out)
    assert got.wheelbase_m == pytest.approx(4.5, rel=0.01)
    assert "+-" in out.read_text()
    # the written file sets a detector up: its axle hop matches the truck's
    hf, _ = true_axle_hops_hz(got)
    assert hf == pytest.approx(true_axle_hops_hz(v)[0], rel=0.05)
    # too short: says so, writes nothing, exit 2
    sc.update(end_m=250.0)
    (tmp_path / "s2.yaml").write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(tmp_path / "s2.yaml"), "-o", str(tmp_path / "short")]) == 0
    capsys.readouterr()
    assert main(["vehicle", "identify", str(tmp_path / "short"), "-o", str(tmp_path / "no.yaml")]) == 2
    assert "too short" in capsys.readouterr().err and not (tmp_path / "no.yaml").exists()
