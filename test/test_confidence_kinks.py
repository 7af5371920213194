"""detector/confidence.py: a kink that does not place its end (issue 14): weak on a textured road,
not of the bridge's size, or the one end left of a pair but weaker than a single end.

Measured figures of the envelope suite (seeds 10-14): bridge_free 10 (a false pair on an ISO A
road, kink sharpness 0.0029 / 0.0015) and rough_wander 13 (1.1 m off, 0.0031 / 0.0027) scored 0.99;
the correct smooth-road pair of the bootstrap bench's BR3 has 0.004 / 0.011."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from vbi_ros.detector.confidence import assess


def _case(sh_entry: float, sh_exit: float, road_rms_m: float, method: str = "transient", **extra):
    d = {"tr_entry_sigma_m": 0.03, "tr_exit_sigma_m": 0.04, "tr_entry_sharpness": sh_entry,
         "tr_exit_sharpness": sh_exit, "road_rms_m": road_rms_m, **extra}
    al = SimpleNamespace(details=d, method=method, shift_m=1.0, entry_m=101.0, exit_m=131.0)
    ref = SimpleNamespace(entry_m=100.0, exit_m=130.0)
    return assess(al, ref, SimpleNamespace(x0_m=50.0))


@pytest.mark.parametrize("sh", [(0.0029, 0.0015), (0.0031, 0.0027), (0.0004, 0.0171)])
def test_weak_kinks_alone_on_a_textured_road_abstain(sh):
    c = _case(*sh, road_rms_m=5e-4)
    assert c.abstain_reason.startswith("end uncertainty")


def test_weak_kinks_on_a_smooth_road_still_place_the_ends():
    c = _case(0.004, 0.011, road_rms_m=2e-6)
    assert not c.abstain_reason and c.entry_sigma_m < 0.1 and c.entry_score > 0.95


def test_one_resolved_kink_carries_the_other_end_like_a_single_end():
    both = _case(0.05, 0.03, road_rms_m=5e-4)
    one = _case(0.05, 0.005, road_rms_m=5e-4)
    assert not both.abstain_reason and not one.abstain_reason
    assert one.p_gross > both.p_gross                        # the span assumed: gross-mismatch risk
    # the exit from the entry + span: the entry's sigma plus the span's (30 m x 0.3 %, 5 mm)
    assert one.exit_sigma_m ** 2 == pytest.approx(one.entry_sigma_m ** 2 + 0.09 ** 2 + 0.005 ** 2)
    assert one.exit_score < both.exit_score


def test_an_accepted_fingerprint_still_bounds_weak_kinks():
    c = _case(0.001, 0.002, road_rms_m=5e-4, method="fingerprint+transient", fp_ok=True,
              fp_shift_m=1.0, fp_peak=0.8, fp_rival=0.3)
    assert not c.abstain_reason and max(c.entry_sigma_m, c.exit_sigma_m) < 0.15


def test_a_kink_not_of_the_bridges_size_leaves_the_other_end_alone():
    """The bootstrap bench's smooth-road BR2 (held-out pass at 9.8 m/s, both ends ~1 m off at
    score 0.90-0.99): its refined exit kink has 0.034 x the reference's slope jump, its entry a
    sharpness of 0.014 -- one end left, not as sharp as a single end needs: no event."""
    br2 = _case(0.0139, 0.0076, road_rms_m=1.8e-6, tr_entry_slope_ratio=1.48, tr_exit_slope_ratio=0.034)
    assert br2.abstain_reason.startswith("end uncertainty")
    sharp = _case(0.05, 0.0076, road_rms_m=1.8e-6, tr_entry_slope_ratio=1.48, tr_exit_slope_ratio=0.034)
    assert not sharp.abstain_reason
    assert sharp.exit_sigma_m > sharp.entry_sigma_m and sharp.p_gross > 0.01
    sized = _case(0.0139, 0.0076, road_rms_m=1.8e-6, tr_entry_slope_ratio=1.48, tr_exit_slope_ratio=0.8)
    assert not sized.abstain_reason                      # a smooth road: weak kinks of the right size


def test_one_end_unresolved_needs_a_single_ends_sharpness():
    d = {"tr_exit_sigma_m": float("inf")}
    weak = _case(0.0105, 0.01, road_rms_m=1e-6, **d)
    sharp = _case(0.03, 0.01, road_rms_m=1e-6, **d)
    assert weak.abstain_reason and not sharp.abstain_reason


def _single(side: str, sharpness: float, span_m: float = 30.0, sigma_m: float = 0.03, ratio: float = 1.0,
            road_rms_m: float = 5e-4, meta: dict | None = None):
    """The ``details`` kinks.single_end writes: one end's kink, the other end from the span."""
    d = {f"tr_{side}_m": 101.0, f"tr_{side}_sharpness": sharpness, f"tr_{side}_sigma_m": sigma_m,
         f"tr_{side}_slope_ratio": ratio, "tr_single_end": side, "road_rms_m": road_rms_m}
    al = SimpleNamespace(details=d, method="transient", shift_m=1.0, entry_m=101.0, exit_m=101.0 + span_m)
    ref = SimpleNamespace(entry_m=100.0, exit_m=100.0 + span_m, meta=meta or {})
    return assess(al, ref, SimpleNamespace(x0_m=50.0))


@pytest.mark.parametrize("side", ["entry", "exit"])
@pytest.mark.parametrize("span_m", [10.0, 30.0, 60.0])
def test_a_single_sharp_kink_and_the_span_place_both_ends(side, span_m):
    """Its own end: the kink's curvature sigma; the carried end: that plus the span's
    (span x odometer-scale sigma, the reference span's 5 mm) in quadrature; the floor
    (15 mm) on both. Analytical values, not 0.5 m."""
    c = _single(side, 0.05, span_m)
    common = 0.015 ** 2
    own = math.sqrt(0.03 ** 2 + common)
    carried = math.sqrt(0.03 ** 2 + (span_m * 0.003) ** 2 + 0.005 ** 2 + common)
    got_own, got_carried = ((c.entry_sigma_m, c.exit_sigma_m) if side == "entry"
                            else (c.exit_sigma_m, c.entry_sigma_m))
    assert got_own == pytest.approx(own) and got_carried == pytest.approx(carried)
    assert not c.abstain_reason and c.p_gross == pytest.approx(0.06)
    assert min(c.entry_score, c.exit_score) == pytest.approx(
        math.erf(0.3 / (math.sqrt(2) * carried)) * 0.94)


def test_a_single_end_takes_the_references_own_span_sigma():
    c = _single("entry", 0.05, 30.0, meta={"span_sigma_m": 0.3})
    assert c.exit_sigma_m == pytest.approx(math.sqrt(0.03 ** 2 + 0.09 ** 2 + 0.3 ** 2 + 0.015 ** 2))
    assert c.abstain_reason.startswith("end uncertainty")     # > 0.25 m: a bootstrap span too loose


@pytest.mark.parametrize("case", [dict(sharpness=0.015),                 # below a single end's 0.02
                                  dict(sharpness=0.015, road_rms_m=1e-6),  # ... on a smooth road too
                                  dict(sharpness=0.05, ratio=0.1),        # not the bridge's size
                                  dict(sharpness=0.05, ratio=5.0),
                                  dict(sharpness=0.05, sigma_m=float("nan"))])
def test_a_weak_or_wrong_single_kink_still_abstains(case):
    c = _single("exit", **case)
    assert c.abstain_reason.startswith("end uncertainty")


def test_a_flat_kink_on_a_smooth_road_does_not_place_its_end():
    """Envelope suite seed 27, mixed (smooth road, light truck, 200 Hz, sigma 0.028 m/s^2): kinks
    alone of sharpness 0.0014 / 0.0136, 0.77 m off at score 0.99. The flat entry no longer places
    its end; the exit alone is weaker than a single end needs: no event."""
    flat = _case(0.0014, 0.0136, road_rms_m=5e-6)
    assert flat.abstain_reason.startswith("end uncertainty")
    one = _case(0.0014, 0.03, road_rms_m=5e-6)              # a sharp exit carries the entry by the span
    assert not one.abstain_reason and one.p_gross > 0.01
