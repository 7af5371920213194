"""Issue 14: an accepted road fingerprint against kinks that contradict it (alignment/hybrid.py).

Kinks refine a fingerprint; they overrule it only as evidence of the bridge. A strong
fingerprint is never overruled (kinks more than ``fp_strong_kink_tol_m`` from it are biased:
acceleration over the deck, a second vehicle's load on it), and kinks more than
``fp_transient_tol_m`` away that are not resolved are no evidence. Resolved kinks far from a
non-strong fingerprint still overrule it (the road may have changed). Decision logic on fixed
figures, then envelope drives against truth that these rules recover.
"""
from __future__ import annotations

import math

import pytest

from vbi_ros.alignment.hybrid import Evidence, _fingerprint_stands
from vbi_ros.alignment.params import AlignParams
from vbi_ros.dsp.fingerprint import FingerprintResult
from vbi_ros.dsp.transient import OnsetFit
from vbi_ros.suites import envelope as ev

P = AlignParams()


def _evidence(peak: float, rival: float) -> Evidence:
    fp = FingerprintResult(0.0, peak, rival, 100.0)
    strong = peak >= P.fp_strong_peak and peak / rival >= P.fp_strong_clarity
    return Evidence(fp, True, strong, FingerprintResult(0.0, 0.8, 0.3, 60.0), True, 5e-4)


def _fits(sharpness: float) -> dict:
    return {"entry": OnsetFit(100.2, 1e-3, sharpness, 0.01, 1.0),
            "exit": OnsetFit(130.2, -1e-3, 0.05, 0.01, 1.0)}


def test_a_strong_fingerprint_is_refined_by_near_kinks_and_stands_against_far_ones():
    strong = _evidence(0.82, 0.23)
    assert strong.fp_strong
    assert _fingerprint_stands(strong, _fits(0.05), 0.15, P) == ""            # refined
    assert "strong" in _fingerprint_stands(strong, _fits(0.05), 0.25, P)      # even resolved kinks
    assert "strong" in _fingerprint_stands(strong, _fits(0.007), 0.36, P)


def test_only_resolved_kinks_overrule_a_fingerprint_that_is_not_strong():
    clear = _evidence(0.56, 0.19)                  # accepted (x2.9), peak below the strong 0.65
    assert not clear.fp_strong
    assert _fingerprint_stands(clear, _fits(-0.001), 0.25, P) == ""          # within tolerance
    assert "not resolved" in _fingerprint_stands(clear, _fits(-0.001), 2.5, P)
    assert "not resolved" in _fingerprint_stands(clear, _fits(P.tr_resolved_sharpness * 0.9), 0.4, P)
    assert _fingerprint_stands(clear, _fits(P.tr_resolved_sharpness), 2.5, P) == ""   # resolved: overrules


@pytest.mark.parametrize("cond,seed,why", [
    ("accelerating", 4, "strong"),     # 5 -> 23 m/s: kinks 0.36 m off beside a fingerprint 0.82 / 0.23
    ("second_vehicle", 1, "strong"),   # truck on the deck: kinks 0.25-0.29 m off, ends were theirs
    ("mixed", 4, "not resolved"),      # braking 25 -> 6 m/s, class C: unresolved kinks 2.5 m away
])
def test_passes_the_kinks_contradicted_are_found_by_the_fingerprint(cond, seed, why):
    """These passes abstained (sigma 0.29-2.6 m from the disagreement); the fingerprint was right."""
    o = ev.run_case(cond, seed, record_alignments=True)
    assert o.found == 1, (o.label, o.reasons)
    assert {e.method for e in o.events} == {"fingerprint"}
    for e in o.events:
        assert abs(e.error_m) <= 0.05, e
        assert math.isfinite(e.uncertainty_m) and e.uncertainty_m >= abs(e.error_m), e
    assert any(why in str(a["details"].get("transient_rejected", "")) for a in o.alignments)


def test_a_narrow_search_answer_at_its_edge_is_widened():
    """detector/decision.py: ends found within the kink search's reach (5 m) of the narrow
    range's edge are not trusted; the wide search decides."""
    from types import SimpleNamespace

    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.decision import Attempt, _inside_search
    c = DetectorConfig()
    inside = Attempt("", SimpleNamespace(entry_m=100.0 + 24.0))
    assert _inside_search(inside, 100.0, 30.0, c) is inside
    edge = Attempt("", SimpleNamespace(entry_m=100.0 - 31.6))
    assert "widened" in _inside_search(edge, 100.0, 30.0, c).reason
    assert "widened" in _inside_search(Attempt("", SimpleNamespace(entry_m=100.0 + 25.5)), 100.0, 30.0, c).reason


def test_a_gps_error_beyond_the_narrow_search_is_found_by_the_wide_one():
    """gps_40 seed 10 (GPS 32.8 m off): the +-30 m search held only the edge of the bridge
    signal, and unresolved kinks there gave both ends 1.16 / 1.13 m off at score 0.99."""
    o = ev.run_case("gps_40", 10)
    assert o.found == 1, (o.label, o.reasons)
    for e in o.events:
        assert abs(e.error_m) <= 0.05, e
