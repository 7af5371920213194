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


def test_a_single_end_carries_its_kinks_sigma_and_size(pair):
    """One end's kink only (the other vanished): ``details`` carry that kink's curvature sigma and
    slope ratio (before, no sigma: the confidence gave every single end 0.5 m and abstained),
    and the confidence then places both ends, the carried one with the span's sigma added. This
    pass's entry kink alone is too weak (sharpness < 0, 0.29 x the reference's slope jump): refused."""
    from types import SimpleNamespace

    from vbi_ros.alignment.kinks import admissible_kinks, single_end
    from vbi_ros.detector.confidence import assess

    ref, win, te, tx = pair
    p, veh = AlignParams(), VehicleParams()
    L = veh.wheelbase_m
    derived = derive_reference(ref, L, veh, p)
    test = window_signals(win, L, derived.fits["vehicle"], p)
    profs, adm, _ = admissible_kinks(test, ref, derived.fits, te - ref.entry_m, p.tr_search_coarse_m, p)
    weak, why = single_end({"entry": profs["entry"]}, {"entry": adm["entry"]}, ref.span_m, p, {}, derived.fits)
    assert weak is None and "single kink not resolved" in why
    side, other = "exit", "entry"
    d: dict = {}
    fits, why = single_end({side: profs[side]}, {side: adm[side]}, ref.span_m, p, d, derived.fits)
    assert fits is not None, why
    f = fits[side]
    assert d["tr_single_end"] == side and math.isfinite(f.sigma_m) and d[f"tr_{side}_sigma_m"] == f.sigma_m
    sign = 1.0 if side == "entry" else -1.0
    assert d[f"tr_{side}_slope_ratio"] == pytest.approx(f.slope_jump * sign / abs(derived.fits[side].slope_jump))
    assert f"tr_{other}_sigma_m" not in d                   # the carried end has no kink of its own
    assert abs(fits["entry"].position_m - te) < 0.1 and abs(fits["exit"].position_m - tx) < 0.1
    al = SimpleNamespace(details=dict(d, road_rms_m=0.0), method="transient", shift_m=0.0,
                         entry_m=fits["entry"].position_m, exit_m=fits["exit"].position_m)
    c = assess(al, ref, win)
    own, carried = ((c.entry_sigma_m, c.exit_sigma_m) if side == "entry" else (c.exit_sigma_m, c.entry_sigma_m))
    assert not c.abstain_reason, c.abstain_reason
    assert carried ** 2 == pytest.approx(own ** 2 + c.parts["span_sigma_m"] ** 2)
    assert carried < 0.15 and c.parts["span_sigma_m"] == pytest.approx(math.hypot(ref.span_m * 0.003, 0.005))
