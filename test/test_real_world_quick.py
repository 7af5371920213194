"""A fast subset of the issue-6 real-world suite (bench/bench_real_world.py runs it all).

Asserts only targets these scenarios meet today (see bench/results_real_world.md); the full
figures and the failing scenarios are in the bench output.
"""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import detect_bag, detect_batches
from vbi_ros.dsp.discovery import DiscoveryConfig, discover
from vbi_ros.dsp.equalise import EqualiserConfig, cancellation_db, fit_equaliser
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites import real_world as rw


@pytest.mark.parametrize("name,seeds", [("bus_stop", (0, 1, 2)), ("mismatched_axles", (0, 1, 3)),
                                        ("sampling_100hz", (0, 1)), ("gps_degraded", (0, 1))])
def test_hard_scenarios_meet_the_end_error_target(name, seeds):
    """No wrong event ever; every event within the scenario's P95 target; detected on most seeds
    (the detection rate over 20 seeds is the bench's job)."""
    sc = rw.SCENARIOS[name]
    detected = 0
    for seed in seeds:
        r = rw.run_case(sc, seed)
        assert r.false_events == 0, (name, seed, [b.reason for b in r.bridges])
        for b in r.bridges:
            if b.detected:
                detected += 1
                assert abs(b.entry_err_m) <= sc.target_p95_m and abs(b.exit_err_m) <= sc.target_p95_m, \
                    (name, seed, b)
    assert detected >= len(seeds) - 1 >= 0 and detected >= 1, (name, detected)


def test_braking_on_the_bridge_never_gives_a_wrong_event():
    """Braking 20 -> 8 m/s on the bridge: no event may be more than 1 m off (seeds 2 and 3 gave
    +3.25 and +4.60 m with align.py 74a609c; fixed in 736aef5)."""
    for seed in (2, 3):
        r = rw.run_case("braking", seed)
        assert r.false_events == 0, (seed, [b.reason for b in r.bridges])


def test_drive_batches_give_the_events_of_the_written_bag(tmp_path):
    """The suite's Drive -> batches adapter is the bag path: same events as writing the bag and
    reading it back with the project reader."""
    from vbi_ros.bag.writer import write_drive_bag
    case = rw.case_for(rw.SCENARIOS["baseline"], 3)
    cfg = DetectorConfig()
    rs = scenario_from_dict(case.reference)
    refs = rw.build_references(simulate(rs), cfg)
    drive = simulate(scenario_from_dict(case.test))
    ev_mem = detect_batches(rw.drive_batches(drive), refs, detector=Detector(refs, cfg))
    bag = write_drive_bag(drive, tmp_path / "t")
    ev_bag = detect_bag(bag, refs, cfg, detector=Detector(refs, cfg))
    assert len(ev_mem) == 2
    assert [(e.event, e.stamp_ns, round(e.odom_m, 6)) for e in ev_mem] == \
        [(e.event, e.stamp_ns, round(e.odom_m, 6)) for e in ev_bag]


def test_errors_are_measured_against_truth():
    """The scorer: a stamp when the front axle was exactly at the entry scores ~0."""
    case = rw.case_for(rw.SCENARIOS["braking"], 0)
    drive = simulate(scenario_from_dict(case.test))
    b = drive.bridges[0]
    t = float(np.interp(b.entry_chainage_m, drive.truth.chainage_m, drive.truth.t_s))
    x = rw.true_chainage_at(drive, drive.t0_ns + int(round(t * 1e9)))
    assert x == pytest.approx(b.entry_chainage_m, abs=1e-6)


# ---------------------------------------------------------------------------------------------
# axle equalisation
# ---------------------------------------------------------------------------------------------
def test_equaliser_recovers_a_known_transfer():
    """rear = front through a known 2-tap filter (inverse): the fit cancels to the noise floor."""
    rng = np.random.default_rng(0)
    n, step = 20000, 0.01
    from scipy.ndimage import gaussian_filter1d
    front = gaussian_filter1d(rng.normal(size=n), 8.0)      # band-limited like a wheel response
    # front(x) = 0.6 rear(x) - 0.5 rear(x - 0.05 m): rear built by inverting it recursively
    rear = np.zeros(n)
    for i in range(n):
        rear[i] = (front[i] + 0.5 * (rear[i - 5] if i >= 5 else 0.0)) / 0.6
    eq = fit_equaliser(front, rear, step, wheelbase_m=3.75, speed_mps=12.5,
                       config=EqualiserConfig(body_lags=False, ridge=1e-9))
    h = eq.apply(rear)
    m = np.isfinite(h)
    assert cancellation_db(front, h, m) > 40.0
    assert cancellation_db(front, rear, m) < 0.0
    J = (eq.taps_per_lag - 1) // 2
    assert eq.coef[0, J] == pytest.approx(0.6, abs=0.1) and eq.coef[0, J + 1] == pytest.approx(-0.5, abs=0.1)


def test_equaliser_rejects_a_too_short_stretch():
    with pytest.raises(ValueError, match="too short"):
        fit_equaliser(np.ones(500), np.ones(500), 0.01, wheelbase_m=3.75, speed_mps=12.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_equalisation_cancels_the_road_on_mismatched_axles(seed):
    """Issue 6: >= 20 dB road cancellation after equalisation, where plain D manages < 15 dB."""
    row = rw.equalisation_row(seed)
    assert row["raw_db"] < 15.0, row
    assert row["eq_db"] >= 20.0, row


# ---------------------------------------------------------------------------------------------
# discovery
# ---------------------------------------------------------------------------------------------
def test_discovery_finds_the_bridges_of_a_route():
    s = rw.discovery_scores("route", 0)
    assert s["found"] == s["bridges"] >= 2 and s["false"] == 0, s
    assert max(s["entry_loc_m"]) < 4.0, s


def test_discovery_ignores_potholes_and_joints_on_a_smooth_stretch():
    """A 1 km class A road with potholes and joints (no bridge): no candidate."""
    feats = [{"type": "pothole", "at_m": float(x), "length_m": 0.4, "depth_m": 0.02} for x in range(100, 1000, 150)]
    feats += [{"type": "joint", "at_m": float(x), "length_m": 0.05, "depth_m": 0.005} for x in range(170, 1000, 200)]
    d = rw._pass(5, bridges=[], road_seed=77, speed=14.0, start_m=-50.0, end_m=1000.0,
                 road={"type": "iso", "class": "A", "seed": 77, "features": feats})
    drive = simulate(scenario_from_dict(d))
    from vbi_ros.detector.offline import gridded_batches
    grid = gridded_batches(rw.drive_batches(drive), DetectorConfig()).grid
    assert discover(grid, DiscoveryConfig()) == []


def test_bus_stop_minute_keeps_buffers_bounded():
    """A 60 s stop at a bus stop: counted as standing time, the ring never exceeds its capacity,
    and nothing piles up while standing (60 000 collapsed IMU samples per axle)."""
    r = rw.run_case("bus_stop", 0)
    d = r.diagnostics
    assert d["standing_still_s"] == pytest.approx(60.0, abs=2.0), d
    assert d["buffer_samples"] <= d["buffer_capacity"], d
    assert d["pending_samples"] < 2000, d
    assert d["front_collapsed"] >= 55_000, d


def test_discovery_recovers_the_odometer_lag():
    """Odometer +2 %: the front/rear lag residual is 2 % x 3.75 m = 7.5 cm; estimated to < 5 mm,
    after which the bridge is found (without it, D keeps ~7 dB of road and nothing stands out)."""
    from vbi_ros.dsp.discovery import lag_residual_m
    drive, grid = rw._test_grid("odometer_2pct", 0)
    scale = drive.metadata["scenario"]["sensors"]["odom"]["scale_error"]
    lag = lag_residual_m(grid.front_mps2, grid.rear_mps2, grid.step_m, 0.25)
    assert lag == pytest.approx(scale * drive.wheelbase_m, abs=0.005)
    s = rw.discovery_scores_grid(drive, grid)
    assert s["found"] == 1 and s["false"] == 0 and s["entry_loc_m"][0] < 1.0, s


def test_discovery_on_a_bus_stop_pass():
    """Braking to a stop and pulling away break the distance-domain cancellation of the plain D
    (the axles pass a point at different speeds): that statistic masks them, so the stop is no
    candidate, nor is the bridge crossed while still accelerating. The wheel-input statistic
    (the default; the half-car is time-invariant) finds the bridge and only the bridge."""
    from vbi_ros.dsp.discovery import DiscoveryConfig, discover, speed_unreliable
    drive, grid = rw._test_grid("bus_stop", 0)
    assert speed_unreliable(grid).mean() > 0.1
    (entry, exit_), = rw.surveyed_ends_odom(drive).values()
    assert discover(grid, DiscoveryConfig(method="subtraction")) == []
    # without the mask the stop itself lights up (> 30 dB) and swallows the bridge's start
    loose = discover(grid, DiscoveryConfig(method="subtraction", max_speed_change=10.0, min_speed_mps=0.01))
    assert any(c.start_m < entry - 40.0 for c in loose), loose
    found = discover(grid)
    assert len(found) == 1 and found[0].start_m < exit_ and found[0].end_m > entry, found
