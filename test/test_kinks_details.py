"""The kink pair's ``details`` describe the ends actually emitted (issue 14).

detector/confidence.py builds each end's uncertainty from ``tr_<end>_sigma_m`` and reads
``tr_<end>_sharpness``; after the local refinement of the pair (kinks._refine_ends) these must be
the refined fit's, not the wide search's."""
from __future__ import annotations

import math

import pytest

from vbi_ros.alignment import AlignParams, window_signals
from vbi_ros.alignment.cache import derive_reference
from vbi_ros.alignment.kinks import joint_kinks
from vbi_ros.params import VehicleParams


class _Ref:
    def __init__(self, window, entry_m, exit_m):
        self.bridge_id, self.window, self.entry_m, self.exit_m = "P", window, entry_m, exit_m

    @property
    def span_m(self) -> float:
        return self.exit_m - self.entry_m


def _pass(speed: float, seed: int, span: float = 30.0):
    from vbi_ros.detector.offline import gridded_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites.real_world import drive_batches, surveyed_ends_odom

    d = {"seed": seed, "start_m": -110.0, "end_m": span + 90.0, "speed": float(speed),
         "road": {"type": "smooth"}, "sensors": {"imu": {"noise_pct": 2.0}},
         "bridges": [{"bridge_id": "P", "span_m": span, "n_elements": int(span // 2)}]}
    drive = simulate(scenario_from_dict(d))
    return gridded_batches(drive_batches(drive)).grid, surveyed_ends_odom(drive)["P"]


@pytest.fixture(scope="module")
def pair():
    (rg, (re, rx)), (tg, (te, tx)) = _pass(10.0, 1), _pass(14.0, 3)
    ref = _Ref(rg.slice_m(re - 50, rx + 50), re, rx)
    win = tg.slice_m(te - 45, tx + 55)
    return ref, win, te, tx


def test_details_carry_the_refined_ends_sigma_and_sharpness(pair):
    ref, win, te, tx = pair
    p, veh = AlignParams(), VehicleParams()
    L = veh.wheelbase_m
    derived = derive_reference(ref, L, veh, p)
    test = window_signals(win, L, derived.fits["vehicle"], p)
    d: dict = {}
    # a coarse guess 0.6 m off: the wide search finds the pair, the refinement moves it
    fits, why = joint_kinks(test, ref, derived.fits, te - ref.entry_m + 0.6, p.tr_search_coarse_m,
                            ref.span_m, p, d)
    assert fits is not None, why
    assert "tr_refine" not in d              # the refined pair was kept
    assert abs(fits["entry"].position_m - te) < 0.1 and abs(fits["exit"].position_m - tx) < 0.1
    for side in ("entry", "exit"):
        f = fits[side]
        assert d[f"tr_{side}_m"] == f.position_m
        assert math.isfinite(f.sigma_m) and d[f"tr_{side}_sigma_m"] == f.sigma_m
        assert d[f"tr_{side}_sharpness"] == f.sharpness
        assert d[f"tr_{side}_slope"] == f.slope_jump
        sign = 1.0 if side == "entry" else -1.0
        ref_c1 = abs(derived.fits[side].slope_jump)
        assert d[f"tr_{side}_slope_ratio"] == pytest.approx(f.slope_jump * sign / ref_c1)
        assert 0.2 <= d[f"tr_{side}_slope_ratio"] <= 4.0      # the bridge's kink: the reference's size
    assert d["tr_span_m"] == fits["exit"].position_m - fits["entry"].position_m
