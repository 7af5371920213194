"""detector/confidence.py: a weak kink on a textured road does not place its end (issue 14).

Measured figures of the envelope suite (seeds 10-14): bridge_free 10 (a false pair on an ISO A
road, kink sharpness 0.0029 / 0.0015) and rough_wander 13 (1.1 m off, 0.0031 / 0.0027) scored 0.99;
the correct smooth-road pair of the bootstrap bench's BR3 has 0.004 / 0.011."""
from __future__ import annotations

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
    assert one.exit_sigma_m == pytest.approx(one.entry_sigma_m)   # the exit from the entry + span
    assert one.exit_score < both.exit_score


def test_an_accepted_fingerprint_still_bounds_weak_kinks():
    c = _case(0.001, 0.002, road_rms_m=5e-4, method="fingerprint+transient", fp_ok=True,
              fp_shift_m=1.0, fp_peak=0.8, fp_rival=0.3)
    assert not c.abstain_reason and max(c.entry_sigma_m, c.exit_sigma_m) < 0.15
