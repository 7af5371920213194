"""simulate(): Drive contents against VBI-2D and known kinematics; `vbi-ros simulate` end to end."""
from __future__ import annotations


import numpy as np
import pytest

from vbi_ros.cli import main
from vbi_ros.geo import latlon_to_local_m
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import TRACE_CSV_COLUMNS, road_line, simulate, write_trace_csv


def _read_csv(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def test_cli_trace_csv_matches_vbi2d_smooth_v15(reference_data, tmp_path, capsys):
    out = tmp_path / "v15.csv"
    rc = main(["simulate", "--speed", "15", "--noise-pct", "0", "--csv", str(out)])
    assert rc == 0
    assert "6001 IMU samples" in capsys.readouterr().out
    ours, ref = _read_csv(out), _read_csv(reference_data / "vbi2d" / "smooth_v15.csv")
    assert ours.dtype.names == TRACE_CSV_COLUMNS and ours.size == ref.size == 6001
    for col in TRACE_CSV_COLUMNS:
        a, b = ours[col], ref[col]
        both = ~np.isnan(a) & ~np.isnan(b)
        if col.startswith("contact_force"):
            # ours is NaN while that axle is on no bridge; VBI-2D keeps the tyre force after the
            # first contact. They must agree wherever the axle is on the beam.
            on = (ours["x_front_m" if "front" in col else "x_rear_m"] >= 0.0) & \
                 (ours["x_front_m" if "front" in col else "x_rear_m"] <= 30.0)
            assert np.all(both[on]) and np.all(np.isnan(a[~on])), col
        else:
            assert np.all(both), col
        scale = max(np.max(np.abs(b[both])), 1e-12)
        assert np.max(np.abs(a[both] - b[both])) <= 1e-7 * scale + 1e-12, col


def test_csv_road_drive_matches_vbi2d_class_a(reference_data):
    vbi2d = reference_data / "vbi2d"
    s = scenario_from_dict({"road": {"type": "csv", "csv": str(vbi2d / "isoA_seed1_profile.csv"), "fade_in_m": 0},
                            "sensors": {"imu": {"noise_pct": 0}}})
    d = simulate(s)
    ref = _read_csv(vbi2d / "isoA_seed1_v10.csv")
    np.testing.assert_allclose(d.trace.profile_under_rear_m, ref["profile_under_rear_m"], atol=1e-12)
    for ours, col in [(d.trace.acc_front_mps2, "acc_front_axle_m_s2"), (d.trace.acc_rear_mps2, "acc_rear_axle_m_s2"),
                      (d.trace.midspan_disp_m, "bridge_midspan_disp_m")]:
        assert np.max(np.abs(ours - ref[col])) < 1e-7 * np.max(np.abs(ref[col])), col
    np.testing.assert_array_equal(d.imu.acc_front_mps2, d.trace.acc_front_mps2)  # X = 0: no noise


def test_drive_contents_rates_noise_and_truth():
    s = scenario_from_dict({"seed": 3, "sensors": {"imu": {"noise_pct": 2.0}, "gps": {"offset_m": 8.0},
                                                   "odom": {"scale_error": -0.01}}})
    d = simulate(s)
    assert d.imu.t_s.size == 9001 and d.odom.t_s.size == 901 and d.gps.t_s.size == 91
    assert d.fs_hz == 1000.0 and d.wheelbase_m == 3.75 and d.t0_ns == s.t0_ns
    assert [(b.bridge_id, b.entry_chainage_m, b.exit_chainage_m) for b in d.bridges] == [("P30", 0.0, 30.0)]
    for clean, meas, sigma in [(d.trace.acc_front_mps2, d.imu.acc_front_mps2, d.imu.sigma_front_mps2),
                               (d.trace.acc_rear_mps2, d.imu.acc_rear_mps2, d.imu.sigma_rear_mps2)]:
        assert sigma == pytest.approx(0.02 * np.max(np.abs(clean)) / 3.5)
        assert np.std(meas - clean) == pytest.approx(sigma, rel=0.05)
    assert d.imu.sigma_front_mps2 != d.imu.sigma_rear_mps2
    np.testing.assert_allclose(d.truth.chainage_m, -30.0 + 10.0 * d.truth.t_s, atol=1e-9)
    np.testing.assert_allclose(d.odom.distance_m, 0.99 * 10.0 * d.odom.t_s, atol=1e-9)
    np.testing.assert_allclose(d.odom.speed_mps, 9.9)
    east, _ = latlon_to_local_m(d.gps.latitude_deg, d.gps.longitude_deg, 36.08, 140.11)
    assert np.mean(east - (-30.0 + 10.0 * d.gps.t_s)) == pytest.approx(8.0, abs=0.15)
    np.testing.assert_allclose(d.trace.x_rear_m, d.trace.x_front_m - 3.75)
    on = ~np.isnan(d.trace.contact_force_front_n)
    assert np.all((d.trace.x_front_m[on] >= 0) & (d.trace.x_front_m[on] <= 30))
    assert d.metadata["scenario"]["seed"] == 3 and d.metadata["gravity_mps2"] == 9.81


def test_seeds_change_noise_not_physics():
    a = simulate(scenario_from_dict({"seed": 1}))
    b = simulate(scenario_from_dict({"seed": 1}))
    c = simulate(scenario_from_dict({"seed": 2}))
    np.testing.assert_array_equal(a.imu.acc_front_mps2, b.imu.acc_front_mps2)
    np.testing.assert_array_equal(a.gps.longitude_deg, b.gps.longitude_deg)
    np.testing.assert_array_equal(a.trace.acc_front_mps2, c.trace.acc_front_mps2)
    assert not np.array_equal(a.imu.acc_front_mps2, c.imu.acc_front_mps2)


def test_rough_road_wander_and_fade_in():
    base = {"road": {"type": "iso", "class": "A", "seed": 7}, "sensors": {"imu": {"sigma_mps2": 0.01}}}
    s0 = scenario_from_dict(base)
    s1 = scenario_from_dict({**base, "wander_m": 0.3, "start_m": -40.0})
    d0, d1 = simulate(s0), simulate(s1)
    tr = d0.trace
    assert tr.profile_under_front_m[0] == 0.0 and tr.profile_under_rear_m[0] == 0.0
    np.testing.assert_allclose(tr.profile_under_rear_m, road_line(s0)(tr.x_rear_m))
    # the same surface seen from another line: equal long waves, different short ones
    x = np.linspace(0.0, 60.0, 6001)
    z0, z1 = road_line(s0)(x), road_line(s1)(x)
    assert 0.3 < np.corrcoef(z0, z1)[0, 1] < 0.999
    # the rough road dominates the axle response off the bridge
    off = tr.x_rear_m < -5
    assert np.std(tr.acc_front_mps2[off]) > 10 * d0.imu.sigma_front_mps2
    assert d0.imu.sigma_front_mps2 == 0.01 and d1.trace.x_front_m[0] == -40.0


def test_stop_and_go_drive_at_200_hz_with_features():
    s = scenario_from_dict({
        "end_m": 80.0, "sensors": {"imu": {"fs_hz": 200.0, "noise_pct": 0}, "odom": {"scale_error": 0.02}},
        "road": {"features": [{"type": "pothole", "at_m": -20.0, "length_m": 0.5, "depth_m": 0.01}]},
        "speed": {"initial_mps": 14.0, "segments": [{"until_m": 0.0}, {"accel_mps2": -2.0, "until_speed_mps": 0.0},
                                                    {"stop_s": 5.0}, {"accel_mps2": 2.0, "until_speed_mps": 10.0}]},
    })
    d = simulate(s)
    assert d.metadata["solver_rate_hz"] == 1000.0 and d.fs_hz == 200.0
    duration = 30 / 14 + 7.0 + 5.0 + 5.0 + (80 - 49 - 25) / 10.0
    assert d.metadata["duration_s"] == pytest.approx(duration)
    assert d.imu.t_s.size == int(np.floor(duration * 200 + 1e-6)) + 1
    assert d.trace.t_s.size == int(np.floor(duration * 1000 + 1e-6)) + 1
    assert np.all(np.diff(d.trace.x_front_m) >= 0)
    stopped = (d.truth.t_s > 30 / 14 + 7.01) & (d.truth.t_s < 30 / 14 + 11.99)
    np.testing.assert_allclose(d.truth.chainage_m[stopped], 49.0)
    assert np.all(d.truth.speed_mps[stopped] == 0)
    assert d.truth.chainage_m[-1] == pytest.approx(80.0, abs=0.1)
    np.testing.assert_allclose(d.odom.distance_m, 1.02 * (d.truth.chainage_m + 30.0), atol=1e-9)
    assert d.trace.profile_under_front_m.min() == pytest.approx(-0.01, abs=1e-4)
    # 200 Hz samples are the decimated 1 kHz response (zero-phase), not a delayed copy
    lag = np.argmax(np.correlate(d.imu.acc_front_mps2, d.trace.acc_front_mps2[::5], "full")) - (d.imu.t_s.size - 1)
    assert lag == 0


def test_cli_writes_a_bag_rosbags_can_read(tmp_path, capsys):
    from rosbags.highlevel import AnyReader
    bag = tmp_path / "drive"
    png = tmp_path / "drive.png"
    rc = main(["simulate", "-o", str(bag), "--road", "B", "--seed", "2", "--speed", "12",
               "--wander-m", "0.2", "--gps-offset-m", "-5", "--start-m", "-20", "--end-m", "40",
               "--plot", str(png)])
    assert rc == 0
    assert "1 bridge(s)" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drive", "drive.png"]
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        n_imu = int(np.floor(60 / 12 * 1000 + 1e-6)) + 1
        assert counts["/vehicle/front_axle/imu"] == counts["/vehicle/rear_axle/imu"] == n_imu
        assert counts["/vehicle/odom"] == counts["/ground_truth/odom"] == 501 and counts["/gps/fix"] == 51
        assert types["/gps/fix"] == "sensor_msgs/msg/NavSatFix" and types["/vehicle/odom"] == "nav_msgs/msg/Odometry"
        conn = [c for c in reader.connections if c.topic == "/vehicle/front_axle/imu"]
        first = next(reader.messages(connections=conn))
        msg = reader.deserialize(first[2], first[0].msgtype)
        assert msg.header.frame_id == "front_axle"
        assert msg.linear_acceleration.z == pytest.approx(9.81, abs=0.05)   # at rest on a flat start


def test_cli_bad_input_exits_2_and_leaves_nothing(tmp_path, capsys):
    cases = [
        ("vehicle:\n  body_mass_kg: -5\n", [], "vehicle.body_mass_kg must be > 0"),
        ("road: {type: iso, class: Q}\n", [], "road.class must be one of"),
        ("bridges:\n  - {bridge_id: a, span_m: 30}\n  - {bridge_id: b, span_m: 30, start_chainage_m: 10}\n", [],
         "overlaps"),
        ("speed: 0\n", [], "speed.initial_mps must be > 0"),
        ("road: {type: csv, csv: nothere.csv}\n", [], "road.csv"),
        ("sensorz: {}\n", [], "sensorz is not a known key (did you mean 'sensors'?)"),
        ("{}\n", ["--road", "F"], "--road must be"),
        ("{}\n", ["--speed", "-3"], "speed.initial_mps must be"),
    ]
    for i, (text, extra, message) in enumerate(cases):
        d = tmp_path / f"case{i}"
        d.mkdir()
        (d / "s.yaml").write_text(text)
        rc = main(["simulate", str(d / "s.yaml"), "-o", str(d / "bag"), "--csv", str(d / "t.csv")] + extra)
        err = capsys.readouterr().err
        assert rc == 2, text
        assert message in err and len(err.strip().splitlines()) == 1, err
        assert sorted(p.name for p in d.iterdir()) == ["s.yaml"], text
    assert main(["simulate", "-o", str(tmp_path / "b"), "--csv", str(tmp_path / "nodir" / "t.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err and not (tmp_path / "b").exists()
    (tmp_path / "exists").mkdir()
    assert main(["simulate", "-o", str(tmp_path / "exists")]) == 2
    assert "exists already" in capsys.readouterr().err


def test_write_trace_csv_columns(tmp_path):
    d = simulate(scenario_from_dict({"bridges": [], "end_m": -20.0}))
    path = write_trace_csv(d, tmp_path / "t.csv")
    data = _read_csv(path)
    assert data.dtype.names == TRACE_CSV_COLUMNS and data.size == d.trace.t_s.size
    assert np.all(np.isnan(data["bridge_midspan_disp_m"])) and np.all(np.isnan(data["contact_force_front_N"]))
    np.testing.assert_allclose(data["x_front_m"], d.trace.x_front_m)


@pytest.mark.parametrize("name", ["smooth_ref_v10_X1", "smooth_v13_X2.5_gps+8"])
def test_reproduces_the_independent_simulators_noise_rule(reference_data, name):
    import json
    truth = json.loads((reference_data / "drives" / f"{name}.truth.json").read_text())
    spec = truth["spec"]
    s = scenario_from_dict({
        "bridges": [{"bridge_id": spec["bridge_id"], "start_chainage_m": spec["bridge_chainage_m"]}],
        "start_m": truth["x_start_m"], "end_m": spec["bridge_chainage_m"] + spec["span_m"] + spec["after_m"],
        "speed": spec["v"], "sensors": {"imu": {"noise_pct": spec["X"]}, "gps": {"offset_m": spec["gps_offset_m"]}},
    })
    d = simulate(s)
    np.testing.assert_allclose(d.metadata["noise_free_max_abs_acc_mps2"], truth["noise_free_max_abs_acc"], rtol=1e-8)
    np.testing.assert_allclose([d.imu.sigma_front_mps2, d.imu.sigma_rear_mps2], truth["imu_sigma"], rtol=1e-8)
