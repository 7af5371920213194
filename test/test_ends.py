"""Bridge ends from one pass without a survey (vbi_ros.alignment.ends): the paper's max/min baseline
reproduces its bias; the kink estimator finds the ends against the simulation's truth."""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.alignment import AlignConfig, estimate_ends, paper_maxmin_ends
from vbi_ros.dsp.window import DistanceWindow


def _pass(speed, road, *, noise_pct=None, sigma=None, seed=0, span=30.0, bridge=True):
    from vbi_ros.detector.offline import gridded_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites.real_world import drive_batches, surveyed_ends_odom

    d = {"seed": seed, "start_m": -110.0, "end_m": span + 90.0, "speed": float(speed), "road": road,
         "sensors": {"imu": {"noise_pct": noise_pct, "sigma_mps2": sigma}},
         "bridges": [{"bridge_id": "P", "span_m": span, "n_elements": int(span // 2)}] if bridge else []}
    drive = simulate(scenario_from_dict(d))
    grid = gridded_batches(drive_batches(drive)).grid
    e, x = surveyed_ends_odom(drive).get("P", (110.0, 110.0 + span))
    return grid.slice_m(e - 60.0, x + 60.0), e, x


@pytest.fixture(scope="module")
def paper_pass():
    """The paper's reference pass: smooth road, 10 m/s, X = 1 %."""
    return _pass(10.0, {"type": "smooth"}, noise_pct=1.0, seed=11)


def test_paper_maxmin_rule_is_biased_into_the_bridge(paper_pass):
    """Max of D at the entrance, min at the exit (paper: 0.21 m / 30.19 m at 10 m/s, X = 1):
    both features trail the true ends by 0.1-0.4 m."""
    w, e, x = paper_pass
    pe, px = paper_maxmin_ends(w, e - 10.0, x + 10.0)
    assert 0.1 < pe - e < 0.4
    assert 0.1 < px - x < 0.4
    with pytest.raises(ValueError):
        paper_maxmin_ends(w, w.x_end_m + 1.0, w.x_end_m + 2.0)


def test_kink_estimator_beats_the_paper(paper_pass):
    w, e, x = paper_pass
    est = estimate_ends(w, AlignConfig())
    assert est.ok, est.reason
    assert abs(est.entry_m - e) < 0.05 and abs(est.exit_m - x) < 0.05
    with_span = estimate_ends(w, AlignConfig(), span_m=x - e)
    assert with_span.ok and abs(with_span.entry_m - e) < 0.05 and abs(with_span.exit_m - x) < 0.05
    assert est.method == "transient" and 0.0 < est.score <= 1.0


@pytest.mark.parametrize("speed,span", [(15.0, 10.0), (10.0, 60.0)])
def test_kink_estimator_other_spans(speed, span):
    w, e, x = _pass(speed, {"type": "smooth"}, noise_pct=2.0, seed=12, span=span)
    est = estimate_ends(w, AlignConfig(), span_m=span)
    assert est.ok, est.reason               # a smooth road, 2 % noise: the kinks are clear
    assert est.method == "transient"
    assert abs(est.entry_m - e) < 0.05 and abs(est.exit_m - x) < 0.05


def test_no_bridge_no_ends():
    w, _, _ = _pass(12.0, {"type": "iso", "class": "A", "seed": 3}, sigma=0.01, seed=13, bridge=False)
    est = estimate_ends(w, AlignConfig())
    assert not est.ok and est.reason


def test_bad_input(paper_pass):
    w, e, x = paper_pass
    assert not estimate_ends(w, AlignConfig(), span_m=-3.0).ok
    front = np.array(w.front_mps2, float)
    front[::10] = np.nan
    holes = DistanceWindow(w.x0_m, w.step_m, front, w.rear_mps2, w.speed_mps, w.stamp_ns)
    r = estimate_ends(holes, AlignConfig())
    assert not r.ok and "missing" in r.reason
    short = w.slice_m(e, e + 4.0)
    r = estimate_ends(short, AlignConfig())
    assert not r.ok and r.reason
