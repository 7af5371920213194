"""Issue 14: a handful of envelope cases (bench/bench_envelope.py runs the whole suite).

Asserts the envelope targets on each case: no emitted event more than 0.5 m off; every event
more than 0.3 m off carries uncertainty_m >= 0.15 m; each event's uncertainty and score are
present; a snippet [entry - 10..15 m, exit + 10..20 m] that is its own reference finds itself
within 0.05 m.
"""
from __future__ import annotations

import dataclasses
import math

import pytest

from vbi_ros.detector.events import BridgeEvent
from vbi_ros.suites import envelope as ev


def _check_targets(o):
    for e in o.events:
        assert math.isfinite(e.error_m), (o.label, e)            # no event without a bridge
        assert abs(e.error_m) <= ev.WRONG_M, (o.label, e)
        assert math.isfinite(e.uncertainty_m) and 0.0 <= e.score <= 1.0, e
        if abs(e.error_m) > ev.WITHIN_M:
            assert e.uncertainty_m >= 0.15, (o.label, e)


@pytest.mark.parametrize("cond,seed", [
    ("mixed", 4),          # paper half-car, 55 m span, braking 25 -> 6 m/s, class C: was 2.6 m off, score 0.50
    ("mixed", 5),
    ("light_truck", 2),
    ("light_car", 0),
    ("short_fast", 3),
    ("accelerating", 0),
])
def test_envelope_cases_meet_the_event_targets(cond, seed):
    _check_targets(ev.run_case(cond, seed))


@pytest.mark.parametrize("cond,seed", [
    ("resurfaced", 21),    # an unresolved kink pair between sharp single kinks: 2.0 m off, score 0.94
    ("mixed", 27),         # a flat kink on a smooth road: 0.77 m off, score 0.99
    ("mixed", 31),         # GPS 39.4 m off, kinks on a cut bridge signal in the narrow search: 14.8 m off
    ("resurfaced", 51),    # the wide search inside the narrow range, on a kink with no residual minimum: 0.8 m off
    ("resurfaced", 43),    # the true pair refused by the exit's activity check, a pair 1.17 m early taken: score 0.94
    ("mixed", 82),         # a fingerprint vetoed by an envelope 3.8 m off (braking), kinks there: 4.7 m off, score 0.94
])
def test_wrong_locks_found_on_seeds_20_to_89_give_no_event(cond, seed):
    """Seeds 20-89 were new on 2026-12-25: these passes gave confident wrong events (both ends);
    their rules (alignment/decision.py, detector/confidence.py, the detector's wide-search checks)
    leave them without an event and changed nothing else on the seeds run before each."""
    o = ev.run_case(cond, seed)
    _check_targets(o)
    assert not o.events, o.events


@pytest.mark.parametrize("seed", [0, 1, 5, 9, 39])
def test_a_snippet_finds_itself_within_5_cm(seed):
    """39: a reference too short to measure its road beside the bridge; 9: a flat exit kink
    0.17 m off the (perfect) fingerprint, which now places that end."""
    o = ev.run_case("snippet_self", seed)
    assert o.found == 1, (o.label, o.reasons)
    assert all(abs(e.error_m) <= 0.05 for e in o.events), o.events
    _check_targets(o)


def test_event_json_gains_uncertainty_and_still_reads_old_lines():
    e = BridgeEvent("B1", "entry", 10, 1.0, 36.0, 140.0, 0.9, "transient", 2.0, uncertainty_m=0.04)
    line = e.to_json()
    assert '"pass_id": "", "uncertainty_m": 0.04' in line
    assert BridgeEvent.from_json(line).uncertainty_m == 0.04
    old = ('{"schema": "vbi_ros/bridge_event/1", "bridge_id": "B1", "event": "exit", "stamp_ns": 5, "odom_m": 1.0, '
           '"latitude": 36.0, "longitude": 140.0, "score": 0.8, "method": "fingerprint", "gps_offset_m": 0.0}')
    assert math.isnan(BridgeEvent.from_json(old).uncertainty_m)


@pytest.mark.parametrize("seed", [0, 4, 44, 53])
def test_a_snippet_is_found_against_a_full_pass_reference(seed):
    """A recording [entry - 10..15 m, exit + 10..20 m] against a reference from a full pass: the
    road fingerprint over the whole snippet (the deck included) places it, within 0.1 m (44, 53:
    fingerprints of peak 0.78 / 0.71 and clarity 2.3 / 2.2 with no kink to confirm them)."""
    o = ev.run_case("snippet", seed)
    assert o.found == 1, (o.label, o.reasons)
    assert all(abs(e.error_m) <= 0.1 for e in o.events), o.events
    _check_targets(o)


@pytest.mark.parametrize("seed", [9, 11])
def test_a_drive_shaped_like_the_sample_drives_is_found(seed):
    """Reference and test passes both recorded from 40-46 m before the bridge to 30 m after it
    (the independent simulator's sample drives), GPS 37 / 40 m off: the search window reaches
    beyond both recordings and the vehicle check has no road of its own; found within 0.1 m."""
    case = ev.case_for(ev.CONDITIONS["drive_like"], seed)
    for rec in (case.test, case.reference):
        assert -46.0 <= rec["start_m"] <= -40.0 and rec["end_m"] == rec["bridges"][0]["span_m"] + 30.0, rec
    o = ev.run_case("drive_like", seed)
    assert o.label["gps"] < -35.0, o.label
    assert o.found == 1, (o.label, o.reasons)
    assert all(abs(e.error_m) <= 0.1 for e in o.events), o.events
    _check_targets(o)


def test_a_clear_fingerprint_is_not_vetoed_by_a_biased_bridge_envelope():
    """accelerating 43 (5 -> 20 m/s, ISO B): the fingerprint (peak 0.61, clarity 2.35) was within
    0.01 m, the bridge envelope (peak 0.84) 4 m off, and the envelope's veto left no event."""
    o = ev.run_case("accelerating", 43)
    assert o.found == 1, (o.label, o.reasons)
    assert all(abs(e.error_m) <= 0.1 for e in o.events), o.events
    _check_targets(o)


def test_a_fingerprint_just_below_its_threshold_counts_where_the_bridge_envelope_agrees():
    """rough_wander 21 (class C, 0.35 m wander): the fingerprint's peak 0.48 (< 0.5, clarity 1.5)
    lay 0.07 m from a bridge envelope of peak 0.97, and its shift was right within 0.01 m."""
    o = ev.run_case("rough_wander", 21)
    assert o.found == 1, (o.label, o.reasons)
    assert all(abs(e.error_m) <= 0.1 for e in o.events), o.events
    _check_targets(o)


def test_a_snippet_of_a_resurfaced_road_gives_no_event():
    """No road to match: the snippet's fingerprint is a chance peak. Seed 152 holds the clearest
    such peak of the bench's resurfaced snippets that passes the fingerprint's own thresholds
    (0.56 at x1.58); were it to decide alone, both ends would be 3.5 m off."""
    seed = 152
    o = ev.run_case("snippet_resurfaced", seed)
    _check_targets(o)
    assert not o.events, o.events


def test_an_untold_vehicle_mismatch_widens_the_uncertainty(monkeypatch):
    """The light car (wheelbase 3.0 m) with the detector left at the half-car's 3.75 m and told
    not to adopt the measured wheelbase: the vehicle check measures it, and each event's sigma
    holds |W - W0| / sqrt(12) (adopting it: test_wheelbase_adoption)."""
    made = ev.detector_config
    monkeypatch.setattr(ev, "detector_config",
                        lambda case: dataclasses.replace(made(case), adopt_measured_wheelbase=False))
    o = ev.run_case("car_not_told", 0)
    assert "wheelbase" in o.diagnostics["vehicle_mismatch"], o.diagnostics
    dw = abs(o.diagnostics["vehicle_measured"]["wheelbase_m"] - 3.75)
    assert dw == pytest.approx(0.75, abs=0.05)
    assert o.events, o.reasons
    for e in o.events:
        assert e.uncertainty_m >= dw / math.sqrt(12.0), e
        assert e.score < 0.9, e
    _check_targets(o)


def test_a_smooth_roads_body_transient_does_not_widen_a_told_vehicles_uncertainty():
    """On a smooth road the axles' body transients correlate at some lag (about 2.1 m here): the
    road before and after the bridge do not agree on it, so it is no confident measurement: no
    vehicle-mismatch warning, and the sweep's smooth cell keeps its events within 0.1 m."""
    from vbi_ros.commands import sweep

    r = sweep.run_cell(sweep.Cell("smooth", 0, 10.0, 0.0))
    assert r.detected, r
    assert abs(r.entry_err_m) <= 0.10 and abs(r.exit_err_m) <= 0.10
    assert r.false_events == 0
    assert r.vehicle_mismatch == "", r.vehicle_mismatch
