"""Issue 14: the vehicle as a user sets it up (vehicle file, --vehicle, vehicle_file parameter)."""
from __future__ import annotations

import dataclasses
import json
import subprocess

import pytest
import yaml
from ros_helpers import ros_session  # noqa: F401

from vbi_ros.cli import main
from vbi_ros.params import VehicleParams
from vbi_ros.suites.envelope import VEHICLES
from vbi_ros.vehicle_file import (
    REQUIRED_KEYS,
    VehicleFileError,
    load_vehicle_file,
    save_vehicle_file,
)

TRUCK = VEHICLES["light_truck"]


def _write(path, data) -> str:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


def test_the_paper_yaml_vehicle_section_is_a_vehicle_file(tmp_path):
    from importlib.resources import files
    sc = yaml.safe_load(files("vbi_ros").joinpath("config/paper.yaml").read_text())
    assert set(sc["vehicle"]) == set(REQUIRED_KEYS)
    v = load_vehicle_file(_write(tmp_path / "p.yaml", sc["vehicle"]))
    assert v == VehicleParams() and v.wheelbase_m == 3.75


def test_save_and_load_round_trip(tmp_path):
    p = save_vehicle_file(TRUCK, tmp_path / "truck.yaml", {"d1_m": "surveyed"}, header="light truck")
    assert load_vehicle_file(p) == TRUCK
    assert "# surveyed" in p.read_text() and load_vehicle_file(p).wheelbase_m == 4.5


@pytest.mark.parametrize("change,field", [
    ({"tyre_stiffnes_front_npm": 1.0}, "tyre_stiffnes_front_npm"),        # unknown key (typo)
    ({"d2_m": None}, "d2_m"),                                              # missing key
    ({"axle_mass_rear_kg": 0.0}, "axle_mass_rear_kg"),                     # non-positive mass
    ({"body_mass_kg": -5.0}, "body_mass_kg"),
    ({"suspension_stiffness_front_npm": 0.0}, "suspension_stiffness_front_npm"),  # stiffness
    ({"tyre_stiffness_rear_npm": "stiff"}, "tyre_stiffness_rear_npm"),      # not a number
])
def test_bad_vehicle_files_name_the_field_and_exit_2(tmp_path, capsys, change, field):
    d = {k: float(v) for k, v in dataclasses.asdict(TRUCK).items() if k in REQUIRED_KEYS}
    for k, v in change.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    path = _write(tmp_path / "bad.yaml", d)
    with pytest.raises(VehicleFileError, match=field):
        load_vehicle_file(path)
    for cmd in (["vehicle", "check", path], ["detect", "nobag", "--references", "x", "--vehicle", path]):
        capsys.readouterr()
        assert main(cmd) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err


def _bag(tmp_path, name, vehicle: VehicleParams, seed: int, speed: float, gps: float = 0.0):
    sc = {"name": name, "seed": seed, "start_m": -90.0, "end_m": 110.0, "vehicle": dataclasses.asdict(vehicle),
          "bridges": [{"bridge_id": "B1", "span_m": 25.0, "n_elements": 12, "damping_ratio": 0.01}],
          "road": {"type": "iso", "class": "A", "seed": 3}, "speed": speed,
          "sensors": {"imu": {"noise_pct": None, "sigma_mps2": 0.01}, "gps": {"offset_m": gps}}}
    sp = tmp_path / f"{name}.yaml"
    sp.write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(sp), "-o", str(tmp_path / name)]) == 0
    return tmp_path / name


@pytest.fixture(scope="module")
def truck(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("truck")
    vf = save_vehicle_file(TRUCK, tmp / "truck.yaml")
    ref = _bag(tmp, "ref", TRUCK, 1, 10.0)
    test = _bag(tmp, "test", TRUCK, 2, 14.0, gps=9.0)
    return tmp, vf, ref, test, None


def test_truck_told_by_vehicle_file_on_reference_build_and_detect(truck, capsys):
    tmp, vf, ref, test, _ = truck
    from vbi_ros.detector.reference import load_reference
    # surveyed ends: the front axle at 0 and 25 m chainage; odometer = chainage + 90 m at the start
    rc = main(["reference", "build", str(ref), "-o", str(tmp / "B1.npz"), "--bridge-id", "B1",
               "--entry-odom", "90.0", "--exit-odom", "115.0", "--vehicle", str(vf)])
    assert rc == 0
    r = load_reference(tmp / "B1.npz")
    assert r.meta["wheelbase_m"] == 4.5 and r.meta["vehicle"]["axle_mass_rear_kg"] == 900.0
    capsys.readouterr()
    assert main(["detect", str(test), "--references", str(tmp / "B1.npz"), "--vehicle", str(vf),
                 "-o", str(tmp / "ev.jsonl")]) == 0
    evs = [json.loads(ln) for ln in (tmp / "ev.jsonl").read_text().splitlines()]
    assert [e["event"] for e in evs] == ["entry", "exit"]
    assert abs(evs[0]["odom_m"] - 90.0) < 0.1 and abs(evs[1]["odom_m"] - 115.0) < 0.1
    assert all(0 < e["uncertainty_m"] < 0.15 and 0.5 <= e["score"] <= 1 for e in evs)
    # a detector set up for another vehicle (the default half-car) refuses the truck's reference
    capsys.readouterr()
    assert main(["detect", str(test), "--references", str(tmp / "B1.npz")]) == 2
    err = capsys.readouterr().err
    assert "wheelbase" in err and "--vehicle" in err
    # --wheelbase-m contradicting the vehicle file is refused
    assert main(["detect", str(test), "--references", str(tmp / "B1.npz"), "--vehicle", str(vf),
                 "--wheelbase-m", "3.75"]) == 2


def test_vehicle_option_on_discover_plot_and_fleet(truck, tmp_path):
    tmp, vf, _, test, _ = truck
    assert main(["discover", str(test), "--vehicle", str(vf), "--json"]) == 0
    assert main(["plot", str(test), "--vehicle", str(vf), "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 0
    if not (tmp / "B1.npz").exists():
        pytest.skip("needs the reference of the previous test")
    out = tmp_path / "fleet"
    rc = main(["fleet", str(test), "--references", str(tmp / "B1.npz"), "--vehicle", str(vf), "-o", str(out),
               "--quiet"])
    assert rc == 0
    lines = [ln for f in (out / "bags").glob("*.jsonl") for ln in f.read_text().splitlines() if ln.strip()]
    assert sum('"event": "entry"' in ln or '"event": "exit"' in ln for ln in lines) == 2, lines
    # without --vehicle the fleet's detector is the default half-car: the truck's reference is refused
    assert main(["fleet", str(test), "--references", str(tmp / "B1.npz"), "-o", str(tmp_path / "f0"),
                 "--quiet"]) == 1
    assert "wheelbase" in (tmp_path / "f0" / "failures.jsonl").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text("d1_m: 1.0\n")
    assert main(["fleet", str(test), "--references", str(tmp / "B1.npz"), "--vehicle", str(bad), "-o",
                 str(tmp_path / "f2")]) == 2 and not (tmp_path / "f2").exists()


@pytest.mark.ros
def test_detector_node_vehicle_file_parameter(ros_session, tmp_path):  # noqa: F811
    """vehicle_file: a bad file or a contradicting wheelbase_m is a refused parameter (exit 2 naming
    the field); a good one starts the node."""
    from ros_helpers import wait_until

    from vbi_ros.ros import procs
    env = ros_session.env
    good = save_vehicle_file(TRUCK, tmp_path / "truck.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**{k: 1.0 for k in REQUIRED_KEYS}, "axle_mass_front_kg": 0.0}))
    r = subprocess.run(procs.node_command("detector_node", params={"vehicle_file": str(bad)}), env=env,
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "axle_mass_front_kg" in r.stderr and "Traceback" not in r.stderr, r.stderr[-1500:]
    r = subprocess.run(procs.node_command("detector_node", params={"vehicle_file": str(good), "wheelbase_m": 3.0}),
                       env=env, capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "wheelbase_m" in r.stderr, r.stderr[-1500:]
    log = tmp_path / "det.log"
    p = procs.start(procs.node_command("detector_node", params={"vehicle_file": str(good)}), env, log)
    assert wait_until(lambda: "listening on" in log.read_text(), 30.0), log.read_text()
    assert procs.stop(p) == 0, log.read_text()
