"""A detector not told the vehicle synchronises with the wheelbase the axles show (issue 14):
``DetectorConfig.adopt_measured_wheelbase``, :meth:`VehicleCheck.adopted_wheelbase_m`, the
window's and the reference's rear re-shifted to it."""
from __future__ import annotations

import dataclasses
import logging
import math
from types import SimpleNamespace

import numpy as np
import pytest

from vbi_ros.alignment.cache import synchronised_reference
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.vehicle_check import VehicleCheck
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.suites import envelope as ev

LOG = logging.getLogger("test_wheelbase_adoption")


def _check(wheelbases, confident, **cfg) -> VehicleCheck:
    chk = VehicleCheck(DetectorConfig(**cfg), LOG)
    chk.wheelbases, chk.confident = list(wheelbases), list(confident)
    chk.peaks = [0.9] * len(chk.wheelbases)
    return chk


def test_a_confident_mismatch_is_adopted_and_nothing_else():
    # (the first confident value, held while the median stays within 1 cm of it)
    assert _check([6.01, 5.99, 6.0], [True, True, True]).adopted_wheelbase_m() == pytest.approx(6.01)
    assert _check([6.03, 5.97, 6.0], [True, True, True]).adopted_wheelbase_m() == pytest.approx(6.0)
    # within the 2 % tolerance, only unconfident windows, or adoption off: the configured one holds
    assert _check([3.80], [True]).adopted_wheelbase_m() is None
    assert _check([6.0, 6.0], [False, False]).adopted_wheelbase_m() is None
    assert _check([6.0], [True], adopt_measured_wheelbase=False).adopted_wheelbase_m() is None


def test_an_adopted_wheelbase_is_held_against_millimetre_moves_of_the_median():
    """Each new value would derive every reference again: the adopted wheelbase moves only when
    the median leaves it by more than ADOPTED_HOLD_M, and it does not depend on when it is asked."""
    values = [6.000, 6.004, 6.008, 6.011, 6.05, 6.05, 6.05, 6.05]
    asked_each_time = _check([], [])
    seen = []
    for w in values:
        asked_each_time.wheelbases.append(w)
        asked_each_time.confident.append(True)
        asked_each_time.peaks.append(0.9)
        seen.append(asked_each_time.adopted_wheelbase_m())
    # medians 6.000, 6.002, 6.004, 6.006, 6.008, 6.0095 stay within 1 cm of 6.000; then 6.011
    # (adopted), 6.0305 (adopted)
    assert seen == pytest.approx([6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.011, 6.0305])
    assert _check(values, [True] * len(values)).adopted_wheelbase_m() == pytest.approx(6.0305)
    # a median back within the 2 % tolerance: the configured wheelbase holds again
    assert _check([6.0, 3.75, 3.75], [True] * 3).adopted_wheelbase_m() is None


def _road(x: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(3)
    k = rng.uniform(0.5, 6.0, 40)
    ph = rng.uniform(0, 2 * np.pi, 40)
    return np.sin(np.outer(x, k) + ph).sum(axis=1)


def test_the_references_rear_is_reshifted_to_the_adopted_wheelbase():
    """A reference recorded at W0 = 3.75 m of a vehicle whose wheelbase is 6.0 m holds the rear
    misregistered by W - W0 (rear(x) = front(x - 2.25)); synchronised with 6.0 m it lines up."""
    step = 0.01
    x = np.arange(0.0, 100.0, step)
    front = _road(x)
    rear = _road(x - 2.25)
    win = DistanceWindow(0.0, step, front, rear, np.full(x.size, 10.0), (x / 10.0 * 1e9).astype(np.int64))
    ref = SimpleNamespace(window=win, meta={"wheelbase_m": 3.75})
    assert synchronised_reference(ref, 3.75) is win                  # recorded wheelbase: untouched
    out = synchronised_reference(ref, 6.0).rear_mps2
    inner = (x > 5.0) & (x < 95.0)
    assert np.max(np.abs(out[inner] - front[inner])) < 1e-3 * np.max(np.abs(front))
    wrong_way = synchronised_reference(ref, 1.5).rear_mps2          # the other sign misregisters it more
    assert np.max(np.abs(wrong_way[inner] - front[inner])) > 0.5 * np.max(np.abs(front))


def _without_adoption(monkeypatch) -> None:
    made = ev.detector_config
    monkeypatch.setattr(ev, "detector_config",
                        lambda case: dataclasses.replace(made(case), adopt_measured_wheelbase=False))


@pytest.mark.parametrize("seed", [0, 1])
def test_an_untold_bus_is_found_with_the_wheelbase_its_axles_show(seed, monkeypatch):
    """A 6.0 m bus, the detector left at the half-car's 3.75 m: with its measured wheelbase the
    ends are within 0.3 m; left at 3.75 m there is no event (the uncertainty, |W - W0| / sqrt(12)
    = 0.65 m, makes it abstain, or the misregistered rear hides the bridge)."""
    o = ev.run_case("bus_not_told", seed)
    assert o.found == 1, o.reasons
    assert o.diagnostics["vehicle_measured"]["wheelbase_m"] == pytest.approx(6.0, abs=0.06)
    assert o.diagnostics.get("alignments_wheelbase_adopted", 0) >= 1, o.diagnostics
    d = o.diagnostics             # the odometer scale error of the residual lag at the wheelbase used
    assert math.isfinite(d["last_wheelbase_residual_m"]), d
    assert d["odometer_scale_error_est"] == pytest.approx(-d["last_wheelbase_residual_m"] / d["wheelbase_adopted_m"])
    c = DetectorConfig().confidence
    for e in o.events:            # the untold half-car's model delay: sigma >= v x 8 ms
        assert abs(e.error_m) <= 0.3, e
        assert e.uncertainty_m >= max(c.adopted_wheelbase_sigma_m, o.label["speed"] * c.adopted_model_sigma_s), e
    _without_adoption(monkeypatch)
    o = ev.run_case("bus_not_told", seed)
    assert o.found == 0 and not o.events, o.events


def test_adoption_switched_off_live_takes_effect(monkeypatch):
    """``adopt_measured_wheelbase`` is a live parameter (Detector.reconfigure, the node's
    SetParameters): switched off on a running detector, the untold bus's pass is not synchronised
    with its 6 m (no event, nothing adopted), as when it was off from the start."""
    made = ev.Detector

    def switched_off(*args, **kwargs):
        det = made(*args, **kwargs)
        det.reconfigure({"adopt_measured_wheelbase": False})
        return det
    monkeypatch.setattr(ev, "Detector", switched_off)
    o = ev.run_case("bus_not_told", 0)
    assert o.found == 0 and not o.events, o.events
    assert not o.diagnostics.get("alignments_wheelbase_adopted") and o.diagnostics["wheelbase_adopted_m"] is None
    assert o.diagnostics["vehicle_measured"]["wheelbase_m"] == pytest.approx(6.0, abs=0.06)   # still measured


def test_an_untold_light_car_is_synchronised_with_its_3_m_wheelbase():
    """The light car (3.0 m) left at 3.75 m: the adopted wheelbase is the car's, the mismatch
    is still reported, and the ends stay within 0.3 m with the adopted wheelbase's sigma."""
    o = ev.run_case("car_not_told", 0)
    assert "wheelbase" in o.diagnostics["vehicle_mismatch"], o.diagnostics
    assert o.diagnostics["wheelbase_adopted_m"] == pytest.approx(3.0, abs=0.03)
    assert o.diagnostics["alignments_wheelbase_adopted"] >= 1, o.diagnostics
    assert o.found == 1, o.reasons
    for e in o.events:
        assert abs(e.error_m) <= 0.3, e
        assert e.uncertainty_m >= DetectorConfig().confidence.adopted_wheelbase_sigma_m, e


@pytest.mark.parametrize("seed", [0, 7])
def test_an_untold_buss_snippet_takes_its_wheelbase_from_the_reference_pass(seed):
    """A snippet (10-15 m before the bridge) holds too little road for a confident wheelbase;
    the reference pass, recorded with the same set-up, holds enough: the vehicle check measures
    it there and the snippet is synchronised with 6.0 m."""
    o = ev.run_case("bus_snippet_not_told", seed)
    assert o.diagnostics["wheelbase_adopted_m"] == pytest.approx(6.0, abs=0.06), o.diagnostics
    assert o.diagnostics["alignments_wheelbase_adopted"] >= 1
    assert o.found == 1, o.reasons
    for e in o.events:
        assert abs(e.error_m) <= 0.3, e


def test_shift_rear_puts_a_gap_where_its_samples_now_lie():
    """S2'(x) = S2(x - lag): a gap of the rear at 40-41 m lies at 37.75-38.75 m after a lag of
    2.25 m; beyond the last finite sample its value is held; too few samples give an all-NaN rear."""
    from vbi_ros.alignment.odometer import shift_rear

    step = 0.01
    x = np.arange(0.0, 100.0, step)
    rear = np.sin(x)
    rear[(x >= 40.0) & (x < 41.0)] = np.nan
    win = DistanceWindow(0.0, step, np.sin(x), rear, np.full(x.size, 10.0), (x / 10.0 * 1e9).astype(np.int64))
    out = shift_rear(win, -2.25).rear_mps2                         # S2'(x) = S2(x + 2.25)
    gap = x[~np.isfinite(out)]
    assert gap.min() == pytest.approx(37.75 - step, abs=1.01 * step) and gap.max() == pytest.approx(38.74, abs=1.01 * step)
    inner = np.isfinite(out) & (x < 97.0)
    assert np.max(np.abs(out[inner] - np.sin(x[inner] + 2.25))) < 1e-6
    assert np.allclose(out[x > 97.76], rear[-1], rtol=0, atol=1e-12)    # held past the data
    few = DistanceWindow(0.0, step, np.sin(x), np.where(x < 0.005, 1.0, np.nan), win.speed_mps, win.stamp_ns)
    assert np.all(np.isnan(shift_rear(few, 1.0).rear_mps2))


def test_a_dead_rear_imu_after_adoption_is_a_refused_pass_not_a_crash():
    """The untold bus's second drive with the rear accelerometer silent (NaN) from 30 to 270 m:
    with a wheelbase adopted, the window is re-synchronised before it is checked; the pass is
    refused for its data gap, as without adoption, and detect_batches returns."""
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import TOPIC_REAR, detect_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites import real_world as rw

    case = ev.case_for(ev.CONDITIONS["bus_not_told"], 0)
    cfg = ev.detector_config(case)
    refs = rw.build_references(simulate(scenario_from_dict(case.reference)), cfg)
    for r in refs:
        r.meta["wheelbase_m"] = cfg.wheelbase_m
    drive = simulate(scenario_from_dict(case.test))
    odom_s, odom_m = np.asarray(drive.odom.t_s), np.asarray(drive.odom.distance_m)
    dead = [drive.t0_ns + int(1e9 * float(np.interp(m, odom_m, odom_s))) for m in (30.0, 270.0)]

    def rear_dead(batches):
        for b in batches:
            if b.topic == TOPIC_REAR:
                v, t = np.array(b.values["acc_z_mps2"], float), np.asarray(b.stamp_ns)
                v[(t > dead[0]) & (t < dead[1])] = np.nan
                b = dataclasses.replace(b, values={**b.values, "acc_z_mps2": v})
            yield b
    det = Detector(refs, cfg)
    assert len(detect_batches(rw.drive_batches(drive), refs, detector=det)) == 2
    assert det.adopted_wheelbase_m() == pytest.approx(6.0, abs=0.03)
    assert detect_batches(rear_dead(rw.drive_batches(drive)), refs, detector=det) == []
    d = det.diagnostics()
    assert "data gap" in d["last_reason"] and not d.get("alignment_errors"), d


def test_a_reference_without_a_recorded_wheelbase_is_taken_as_recorded_with_the_configured_one():
    """A reference built through the Python API may carry no meta["wheelbase_m"]; the detector
    accepts it as recorded with its configured 3.75 m, so re-synchronising it to the adopted
    wheelbase must start from 3.75 m too: the untold light car's ends are those with the key
    (0.29 / 0.44 m off when it was left un-shifted)."""
    from vbi_ros.alignment.cache import ReferenceCache
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites import real_world as rw

    case = ev.case_for(ev.CONDITIONS["car_not_told"], 0)
    cfg = ev.detector_config(case)
    drive = simulate(scenario_from_dict(case.test))
    ref_drive = simulate(scenario_from_dict(case.reference))
    got = []
    for keep in (True, False):
        refs = rw.build_references(ref_drive, cfg)
        for r in refs:
            r.meta.pop("wheelbase_m", None)
            if keep:
                r.meta["wheelbase_m"] = cfg.wheelbase_m
        det = Detector(refs, cfg, reference_cache=ReferenceCache())
        got.append([(e.event, e.odom_m, e.uncertainty_m) for e in detect_batches(rw.drive_batches(drive), refs, detector=det)])
        assert refs[0].meta.get("wheelbase_m") == (cfg.wheelbase_m if keep else None)   # the caller's left alone
    assert len(got[0]) == 2 and got[1] == got[0], got


def test_the_signature_fallback_correlates_d_synchronised_like_the_window():
    """The paper's xcorr of D (the short-recording fallback) with an adopted wheelbase: the live
    window's rear is re-synchronised to W, so the reference's D must be too. A window that is the
    reference pass itself, re-synchronised 3.75 -> 6.0 m, is found at shift 0 with rho ~ 1 (against
    the reference's un-shifted D: rho 0.95 with a rival lobe at 0.81, refused)."""
    from vbi_ros.alignment import AlignConfig
    from vbi_ros.alignment.odometer import resynchronised
    from vbi_ros.detector.signature import signature_align

    step = 0.01
    x = np.arange(0.0, 200.0, step)
    on = np.exp(-0.5 * ((x - 95.0) / 8.0) ** 2)                       # a bridge response around 80-110 m
    win = DistanceWindow(0.0, step, on * np.sin(3.1 * x), on * np.sin(2.3 * x + 1.0),
                         np.full(x.size, 10.0), (x / 10.0 * 1e9).astype(np.int64))
    ref = SimpleNamespace(window=win, entry_m=80.0, exit_m=110.0, meta={"wheelbase_m": 3.75})
    live = resynchronised(win, 3.75, 6.0)
    al = signature_align(ref, live, AlignConfig(prior_shift_m=0.0, search_m=10.0, wheelbase_m=6.0))
    assert al.ok and abs(al.shift_m) < 0.02 and al.details["sig_rho"] > 0.99, al


class _Log:
    def __init__(self) -> None:
        self.warnings: list[str] = []

    def warning(self, msg, *args) -> None:
        self.warnings.append(msg % args if args else msg)

    info = error = debug = lambda self, *a: None


def test_a_wheelbase_adopted_after_the_first_warning_is_logged_too():
    """The mismatch warning is logged once; a wheelbase adopted later (the first warning was about
    the axle hops) or moved beyond the hold gets its own line, and nothing more while it holds."""
    log = _Log()
    chk = VehicleCheck(DetectorConfig(), log)

    def window(w, hops=None):
        chk.wheelbases.append(w)
        chk.confident.append(True)
        chk.peaks.append(0.9)
        if hops is not None:
            chk.hops.append(hops)
        chk._verdict()
    window(3.76, (1.2 * chk.expected_hops[0], 1.2 * chk.expected_hops[1]))
    assert len(log.warnings) == 1 and "axle hop" in log.warnings[0] and "synchronising" not in log.warnings[0]
    window(6.0)                                    # median 4.88 m: adopted
    window(6.0)                                    # median 6.0 m: moved beyond the hold
    window(6.0)                                    # median 6.0 m: held, nothing logged
    assert log.warnings[1:] == ["vehicle mismatch: synchronising with the measured wheelbase 4.880 m",
                                "vehicle mismatch: synchronising with the measured wheelbase 6.000 m"], log.warnings
