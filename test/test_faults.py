"""Issue 6 "bad input and faults" on a simulated drive (real physics, class A road, one 30 m bridge).

Every fault must give a clear error or a counted degradation in ``Detector.diagnostics()``,
never a crash or a wrong event. A fault the detector does not handle yet is a strict xfail with
the precise reason (it flips to a failure, i.e. must be un-marked, once the owner fixes it).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import (TOPIC_FRONT, TOPIC_GPS, TOPIC_ODOM, TOPIC_REAR,
                                      detect_bag, detect_batches)
from vbi_ros.errors import BagError, UserError
from vbi_ros.params import VehicleParams
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites.real_world import (_bridge, _pass, build_references, drive_streams,
                                       stream_batches, true_chainage_at)

G = 9.81
TOL_M = 0.15          # a correct event (the clean run is within a few cm)
WRONG_M = 1.0


@pytest.fixture(scope="module")
def world():
    """Reference pass at 10 m/s and a test pass at 12 m/s with GPS 9 m behind; refs built once."""
    b = [_bridge(damping=0.015)]
    ref_s = scenario_from_dict(_pass(10, bridges=b, road_seed=101, speed=10.0, start_m=-130.0, end_m=130.0))
    test_s = scenario_from_dict(_pass(11, bridges=b, road_seed=101, speed=12.0, start_m=-200.0,
                                      end_m=130.0, gps={"offset_m": -9.0}))
    cfg = DetectorConfig()
    refs = build_references(simulate(ref_s), cfg)
    drive = simulate(test_s)
    return drive, refs, cfg


def run(world, streams=None, *, config=None, refs=None):
    drive, refs0, cfg = world
    refs = refs0 if refs is None else refs
    det = Detector(refs, config or cfg)
    batches = stream_batches(streams if streams is not None else drive_streams(drive), 1.0, drive.t0_ns)
    ev = detect_batches(batches, refs, detector=det, interleave=False)
    return ev, det


def errors(drive, events, stamp_shift_ns=0) -> dict[str, float]:
    site = drive.bridges[0]
    out = {}
    for e in events:
        end = site.entry_chainage_m if e.event == "entry" else site.exit_chainage_m
        out[e.event] = float(true_chainage_at(drive, e.stamp_ns + stamp_shift_ns)) - end
    return out


def assert_never_wrong(drive, ev, det, stamp_shift_ns=0):
    """Either the correct pair of events, or none with a counted rejection; never a wrong one."""
    err = errors(drive, ev, stamp_shift_ns)
    assert all(abs(v) <= WRONG_M for v in err.values()), (err, det.diagnostics())
    if not ev:
        assert det.diagnostics()["passes_rejected"] >= 1, det.diagnostics()
    return err


def assert_correct(drive, ev, det, stamp_shift_ns=0):
    err = errors(drive, ev, stamp_shift_ns)
    assert set(err) == {"entry", "exit"}, det.diagnostics()
    assert abs(err["entry"]) <= TOL_M and abs(err["exit"]) <= TOL_M, err
    return err


def streams_copy(drive):
    return {k: (t.copy(), {n: v.copy() for n, v in vals.items()}) for k, (t, vals) in drive_streams(drive).items()}


def imu_index_at(drive, chainage_m: float) -> int:
    """IMU sample index when the front axle is at ``chainage_m``."""
    t = float(np.interp(chainage_m, drive.truth.chainage_m, drive.truth.t_s))
    return int(round(t * drive.fs_hz))


# ---------------------------------------------------------------------------------------------
def test_clean_run_is_correct(world):
    drive, _, _ = world
    ev, det = run(world)
    assert_correct(drive, ev, det)


def test_nan_and_inf_samples_are_counted(world):
    """0.5 % of IMU samples NaN/inf (both axles), some odometry and GPS NaN: dropped, counted."""
    drive, _, _ = world
    s = streams_copy(drive)
    rng = np.random.default_rng(1)
    for topic in (TOPIC_FRONT, TOPIC_REAR):
        a = s[topic][1]["acc_z_mps2"]
        idx = rng.choice(a.size, a.size // 200, replace=False)
        a[idx[::2]] = np.nan
        a[idx[1::2]] = np.inf
    s[TOPIC_ODOM][1]["speed_mps"][rng.choice(s[TOPIC_ODOM][0].size, 20, replace=False)] = np.nan
    s[TOPIC_GPS][1]["latitude_deg"][rng.choice(s[TOPIC_GPS][0].size, 10, replace=False)] = np.nan
    ev, det = run(world, s)
    d = det.diagnostics()
    assert d["front_nonfinite_dropped"] > 0 and d["rear_nonfinite_dropped"] > 0, d
    assert d["gps_invalid"] + d["gps_no_fix"] > 0, d
    assert_correct(drive, ev, det)


def _stuck(drive, chainage_m: float, seconds: float):
    s = streams_copy(drive)
    i = imu_index_at(drive, chainage_m)
    n = int(seconds * drive.fs_hz)
    a = s[TOPIC_FRONT][1]["acc_z_mps2"]
    a[i:i + n] = a[i]
    return s


def test_stuck_at_sensor_on_the_bridge_gives_no_wrong_event(world):
    """Front accelerometer stuck at one value for 1.5 s while on the bridge (default config; gave
    a +4.19/+4.36 m event with align.py 74a609c, fixed in 736aef5)."""
    drive, _, _ = world
    ev, det = run(world, _stuck(drive, 8.0, 1.5))
    assert_never_wrong(drive, ev, det)


def test_stuck_at_sensor_is_counted(world):
    """With stuck-at detection on (``stuck_samples``), the run is dropped and counted."""
    drive, _, cfg = world
    ev, det = run(world, _stuck(drive, 8.0, 1.5), config=dataclasses.replace(cfg, stuck_samples=20))
    d = det.diagnostics()
    assert d["front_stuck_dropped"] >= 1400 and d["rear_stuck_dropped"] == 0, d
    assert_never_wrong(drive, ev, det)


def _saturated(drive):
    """Accelerometer range exceeded: specific force clipped to +- range, the range set so that
    ~3 % of the samples saturate (both axles)."""
    s = streams_copy(drive)
    rng_mps2 = float(np.percentile(np.abs(s[TOPIC_FRONT][1]["acc_z_mps2"]), 97))
    for topic in (TOPIC_FRONT, TOPIC_REAR):
        a = s[topic][1]["acc_z_mps2"]
        np.clip(a, -rng_mps2, rng_mps2, out=a)
    return s, rng_mps2


def test_saturated_samples_give_no_wrong_event(world):
    """Without the sensor range configured, clipped samples are data: still no wrong event."""
    drive, _, _ = world
    s, _ = _saturated(drive)
    ev, det = run(world, s)
    assert_never_wrong(drive, ev, det)


def test_saturated_samples_are_counted(world):
    """With the sensor range configured (``saturation_mps2``), readings at it are dropped, counted."""
    drive, _, cfg = world
    s, rng_mps2 = _saturated(drive)
    n_sat = int(np.count_nonzero(np.abs(s[TOPIC_FRONT][1]["acc_z_mps2"]) >= rng_mps2))
    ev, det = run(world, s, config=dataclasses.replace(cfg, saturation_mps2=rng_mps2))
    d = det.diagnostics()
    assert d["front_saturated_dropped"] == n_sat > 0, d
    assert d["rear_saturated_dropped"] > 0, d
    assert_never_wrong(drive, ev, det)


def test_duplicated_messages_are_counted_and_harmless(world):
    """10 % of the messages of every topic delivered twice."""
    drive, _, _ = world
    rng = np.random.default_rng(2)
    s = {}
    for topic, (t, vals) in drive_streams(drive).items():
        rep = np.where(rng.uniform(size=t.size) < 0.1, 2, 1)
        s[topic] = (np.repeat(t, rep), {k: np.repeat(v, rep) for k, v in vals.items()})
    ev, det = run(world, s)
    d = det.diagnostics()
    assert d["front_duplicate_dropped"] > 0 and d["rear_duplicate_dropped"] > 0, d
    assert d["odom_duplicate_dropped"] > 0 and d["gps_duplicate_dropped"] > 0, d
    assert_correct(drive, ev, det)


def _dropped(drive, frac=0.1, seed=3):
    rng = np.random.default_rng(seed)
    s = {}
    for topic, (t, vals) in drive_streams(drive).items():
        keep = rng.uniform(size=t.size) >= frac
        s[topic] = (t[keep], {k: v[keep] for k, v in vals.items()})
    return s


def test_dropped_messages_10pct_still_correct(world):
    """10 % of the messages of every topic lost (independently per topic)."""
    drive, _, _ = world
    ev, det = run(world, _dropped(drive))
    assert_correct(drive, ev, det)


def test_dropped_messages_are_counted(world):
    """The holes are counted per stream in nominal sample periods (a sample lost before the
    first or after the last one received cannot be seen)."""
    drive, _, _ = world
    s = _dropped(drive)
    ev, det = run(world, s)
    d = det.diagnostics()
    full = drive_streams(drive)
    for key, topic in (("front", TOPIC_FRONT), ("rear", TOPIC_REAR), ("gps", TOPIC_GPS)):
        lost = full[topic][0].size - s[topic][0].size
        assert lost - 2 <= d[f"{key}_missing_samples"] <= lost, (key, lost, d[f"{key}_missing_samples"])


def test_out_of_order_messages_are_counted_and_harmless(world):
    """2 % of IMU messages swapped with their successor, odometry and GPS likewise."""
    drive, _, _ = world
    rng = np.random.default_rng(4)
    s = streams_copy(drive)
    for topic, (t, vals) in s.items():
        i = rng.choice(np.arange(0, t.size - 1, 2), max(2, t.size // 50), replace=False)
        for arr in [t] + list(vals.values()):
            arr[i], arr[i + 1] = arr[i + 1].copy(), arr[i].copy()
    ev, det = run(world, s)
    d = det.diagnostics()
    assert d["front_out_of_order_dropped"] > 0 and d["odom_out_of_order_dropped"] > 0, d
    assert d["gps_out_of_order_dropped"] > 0, d
    assert_correct(drive, ev, det)


def test_clock_jump_backwards_is_counted_and_never_wrong(world):
    """Every clock jumps back by 3 s (NTP step) when the front axle is 150 m before the bridge."""
    drive, _, _ = world
    t_jump = int(float(np.interp(-150.0, drive.truth.chainage_m, drive.truth.t_s)) * 1e9) + drive.t0_ns
    s = streams_copy(drive)
    back = 3_000_000_000
    for topic, (t, vals) in s.items():
        t[t >= t_jump] -= back
    ev, det = run(world, s)
    d = det.diagnostics()
    # DESIGN.md, stream breaks: a back-jump beyond break_backjump_s ends the stream (no pass is
    # open 150 m before the bridge) and a fresh stream on the new clock detects the bridge
    assert d["stream_breaks"] == 1 and "jumped back" in d["last_break_reason"], d
    assert d["passes_dropped_at_break"] == 0 and d["streams_lagging"] == 0, d
    assert_correct(drive, ev, det, stamp_shift_ns=back)


def _reversing(drive, at_m=-120.0, back_m=20.0):
    """Forward to ``at_m``, back up ``back_m`` (the same messages replayed backwards in time,
    odometer decreasing, speed negative), then forward again over the same road."""
    s = drive_streams(drive)
    ta = float(np.interp(at_m, drive.truth.chainage_m, drive.truth.t_s))
    tb = float(np.interp(at_m - back_m, drive.truth.chainage_m, drive.truth.t_s))
    ta_ns, tb_ns = drive.t0_ns + int(ta * 1e9), drive.t0_ns + int(tb * 1e9)
    dur = ta_ns - tb_ns
    out = {}
    for topic, (t, vals) in s.items():
        pre = t < ta_ns
        seg = (t >= tb_ns) & (t < ta_ns)
        post = t >= tb_ns
        rev_t = ta_ns + (ta_ns - t[seg][::-1])          # backing up: mirrored in time
        parts_t = [t[pre], rev_t, t[post] + 2 * dur]
        parts_v = {}
        for k, v in vals.items():
            r = v[seg][::-1]
            if k == "speed_mps":
                r = -r
            parts_v[k] = np.concatenate([v[pre], r, v[post]])
        tt = np.concatenate(parts_t)
        order = np.argsort(tt, kind="stable")
        out[topic] = (tt[order], {k: v[order] for k, v in parts_v.items()})
    return out, 2 * dur, ta_ns + 2 * dur


def test_reversing_is_counted_and_never_wrong(world):
    drive, _, _ = world
    s, shift, after_ns = _reversing(drive)
    ev, det = run(world, s)
    d = det.diagnostics()
    assert d["odom_backwards_clamped"] > 0, d
    # events are after the manoeuvre: their true time is stamp - shift
    err = assert_never_wrong(drive, ev, det, stamp_shift_ns=-shift)
    assert all(e.stamp_ns > after_ns for e in ev)
    assert set(err) in (set(), {"entry", "exit"})


def test_truncated_bag_is_a_clear_error(world, tmp_path):
    from vbi_ros.bag.writer import write_drive_bag
    drive, refs, cfg = world
    bag = write_drive_bag(drive, tmp_path / "drive")
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(BagError) as exc:
        detect_bag(bag, refs, cfg)
    assert str(mcap.name) in str(exc.value) or str(bag) in str(exc.value)
    assert "truncat" in str(exc.value).lower() or "corrupt" in str(exc.value).lower()


def _wheelbase_config(cfg, wheelbase_m):
    return dataclasses.replace(cfg, wheelbase_m=wheelbase_m,
                               vehicle=dataclasses.replace(cfg.vehicle, d1_m=wheelbase_m / 2,
                                                           d2_m=wheelbase_m / 2))


def test_reference_for_another_wheelbase_is_refused(world):
    """(Before the refusal, this pass produced a wrong entry/exit pair 17.1 m off.)"""
    drive, refs, cfg = world
    assert refs[0].meta["wheelbase_m"] == pytest.approx(3.75)
    with pytest.raises(UserError) as exc:
        Detector(refs, _wheelbase_config(cfg, 4.5))
    msg = str(exc.value)
    assert "wheelbase" in msg and "3.75" in msg and "4.5" in msg and refs[0].bridge_id in msg


def test_reference_for_another_vehicle_is_refused(world):
    drive, refs, cfg = world
    other = VehicleParams(axle_mass_front_kg=1540.0, axle_mass_rear_kg=1540.0)
    with pytest.raises(UserError) as exc:
        Detector(refs, dataclasses.replace(cfg, vehicle=other, vehicle_id="bus-2"))
    assert "vehicle" in str(exc.value) and "axle_mass_front_kg" in str(exc.value)


def test_crossing_in_the_opposite_direction_is_refused(world):
    """The same bridge driven westwards (its exit first) with the eastbound reference: the GPS
    track runs backwards along the reference, the pass is rejected with that reason."""
    from vbi_ros.geo import chainage_to_latlon
    drive, refs, cfg = world
    span = drive.bridges[0].exit_chainage_m - drive.bridges[0].entry_chainage_m
    lat0, lon0 = chainage_to_latlon(span, 36.08, 140.11, 90.0)   # westbound chainage 0 = old exit
    d = _pass(12, bridges=[_bridge(damping=0.015)], road_seed=202, speed=12.0, start_m=-200.0, end_m=130.0)
    d["route"] = {"origin_lat_deg": float(lat0), "origin_lon_deg": float(lon0), "heading_deg": 270.0}
    west = simulate(scenario_from_dict(d))
    det = Detector(refs, cfg)
    ev = detect_batches(stream_batches(drive_streams(west), 1.0, west.t0_ns), refs, detector=det,
                        interleave=False)
    diag = det.diagnostics()
    assert ev == [], [e.to_json() for e in ev]
    assert diag["passes_rejected"] >= 1 and "opposite direction" in diag["last_reason"], diag


def test_reversing_on_the_bridge_never_gives_a_wrong_event(world):
    """Backing up 8 m on the deck (from 10 m past the entry), then driving on."""
    drive, _, _ = world
    s, shift, after_ns = _reversing(drive, at_m=10.0, back_m=8.0)
    ev, det = run(world, s)
    d = det.diagnostics()
    assert d["odom_backwards_clamped"] > 0, d
    t_rev = drive.t0_ns + int(float(np.interp(10.0, drive.truth.chainage_m, drive.truth.t_s)) * 1e9)
    for e in ev:   # map stamps back to the forward drive: before the manoeuvre as is
        true_ns = e.stamp_ns if e.stamp_ns < t_rev else e.stamp_ns - shift
        end = drive.bridges[0].entry_chainage_m if e.event == "entry" else drive.bridges[0].exit_chainage_m
        assert abs(float(true_chainage_at(drive, true_ns)) - end) <= WRONG_M, (e.event, d)
    if not ev:
        assert d["passes_rejected"] >= 1, d
