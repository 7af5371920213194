"""Work moved off the decision point changes no decision (vbi_ros.detector.lookahead, issue 12).

The narrow attempt computed ahead of the decision point must give the events of computing it at
the decision, be used only when its inputs are identical, and the deferred vehicle check must
still reach the diagnostics. Behaviour only (no timing)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import pytest

from vbi_ros.detector import lookahead
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import detect_bag
from vbi_ros.detector.reference import load_reference

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "sample_drive"


@pytest.fixture(scope="module")
def refs():
    return [load_reference(p) for p in sorted((ROOT / "bags" / "references").glob("*.npz"))]


def _run(refs):
    det = Detector(refs)
    events = detect_bag(BAG, refs, detector=det)
    return [dataclasses.asdict(e) for e in events], det.diagnostics()


def _without_ahead_keys(d: dict) -> dict:
    return {k: v for k, v in d.items() if not k.startswith("alignments_ahead")}


@pytest.fixture(scope="module")
def plain(refs):
    """Everything computed at the decision point (nothing run ahead)."""
    mp = pytest.MonkeyPatch()
    mp.setattr(lookahead.LookaheadDecider, "run_ahead", lambda self, p, end_m, ring: None)
    try:
        return _run(refs)
    finally:
        mp.undo()


def test_attempts_ahead_are_used_and_change_nothing(refs, plain):
    events, diag = _run(refs)
    assert len(events) == 4
    assert diag["alignments_ahead_used"] == 2 and diag["alignments_ahead_redone"] == 0
    assert plain[1]["alignments_ahead_used"] == 0
    assert events == plain[0]                                     # stamps, positions, scores, ids
    assert _without_ahead_keys(diag) == _without_ahead_keys(plain[1])   # counters, last_* figures


def test_attempt_ahead_on_other_data_is_not_used(refs, plain, monkeypatch):
    """An attempt ahead whose window differs (here: one sample) from the decision's is computed
    again, not used (its fake outcome would reject the pass)."""
    real = lookahead.LookaheadDecider.run_ahead

    def tampered(self, p, end_m, ring):
        real(self, p, end_m, ring)
        got = self._ahead.get(id(p))
        if got is not None:
            front = got.window.front_mps2.copy()
            front[len(front) // 2] += 1e-9
            got.window = dataclasses.replace(got.window, front_mps2=front)
            got.result = "tampered attempt"
    monkeypatch.setattr(lookahead.LookaheadDecider, "run_ahead", tampered)
    events, diag = _run(refs)
    assert diag["alignments_ahead_redone"] == 2 and diag["alignments_ahead_used"] == 0
    assert events == plain[0]
    assert "tampered" not in diag["last_reason"]


def test_vehicle_check_runs_after_the_decision(refs, plain):
    """The deferred check still measures every decided window (diagnostics as before)."""
    _, diag = _run(refs)
    assert diag["vehicle_measured"] == plain[1]["vehicle_measured"]
    assert abs(diag["vehicle_measured"]["wheelbase_m"] - 3.75) < 0.01 and diag["vehicle_mismatch"] == ""


def test_deferred_check_waits_for_run_pending():
    seen = []

    class Check:
        confident_windows = 0

        def observe(self, win, bridge_m=None, hops=True):
            seen.append((win, bridge_m, hops))
    d = lookahead.DeferredCheck(Check())
    d.observe("w1", (1.0, 2.0))
    ref = SimpleNamespace(window="r1", entry_m=10.0, exit_m=40.0)
    d.observe_reference(ref)
    d.observe_reference(ref)              # once per reference
    assert seen == [] and d.pending == 2
    d.run_pending()
    # the reference pass's road off its ends by the margin, without the axle-hop fit
    m = lookahead.REFERENCE_BRIDGE_MARGIN_M
    assert seen == [("w1", (1.0, 2.0), True), ("r1", (10.0 - m, 40.0 + m), False)] and d.pending == 0
    # once the live road gave a confident wheelbase, another reference's pass is not read
    d.check.confident_windows = 1
    d.observe_reference(SimpleNamespace(window="r2", entry_m=0.0, exit_m=1.0))
    d.run_pending()
    assert len(seen) == 2 and d.pending == 0


def test_next_decision_in_m_counts_down_to_each_decision(refs):
    """Live feeding in 0.5 s slices: no pass, then the metres to the decision shrinking while the
    pass is open, the events when it reaches zero, None again after the flush."""
    from vbi_ros.detector.offline import FEED_ORDER, _feed, interleave_batches, iter_bag

    det = Detector(refs)
    seen, at_events = [], []
    for b in interleave_batches(iter_bag(BAG), FEED_ORDER, 0.5):
        before = det.next_decision_in_m()
        if _feed(det, b):
            at_events.append(before)
        seen.append(det.next_decision_in_m())
    det.flush()
    assert seen[0] is None and det.next_decision_in_m() is None
    assert len(at_events) == 2 and all(x is not None and 0.0 < x <= 15.0 for x in at_events)  # < one slice
    open_runs = [x for x in seen if x is not None]
    assert open_runs and min(open_runs) >= 0.0


def test_the_vehicle_checks_cached_band_pass_is_scipys_sosfiltfilt():
    """The check's lag search reuses one Butterworth design and initial state per band
    (vbi_ros.identify._band) in its own 1-D zero-phase filter: SciPy's sosfiltfilt with the
    filter designed afresh (to 1e-12 of the output: vbi_ros.dsp.iir filters by a banded solve,
    test_iir), the design bit-equal, and a caller cannot alter the shared design."""
    import numpy as np
    from scipy.signal import butter, sosfiltfilt

    from vbi_ros import identify
    rng = np.random.default_rng(7)
    for n, step_m, lo, hi in ((4000, 0.01, 0.2, 3.0), (4000, 0.01, 0.5, 60.0), (300, 0.05, 0.1, 1.0),
                              (28, 0.01, 0.2, 3.0)):
        sig = rng.normal(size=n) + 5.0                       # an offset: the initial state matters
        nyq = 0.5 / step_m
        fresh = sosfiltfilt(butter(4, [lo / nyq, min(hi, 0.9 * nyq) / nyq], btype="band", output="sos"), sig)
        sos = butter(4, [lo / nyq, min(hi, 0.9 * nyq) / nyq], btype="band", output="sos")
        for _ in range(2):                                   # designed, then from the cache
            got = identify._bandpass_m(sig, step_m, lo, hi)
            assert np.max(np.abs(got - fresh)) <= 1e-12 * np.max(np.abs(fresh))
            assert np.array_equal(identify._band(lo / nyq, min(hi, 0.9 * nyq) / nyq).sos, sos)
    assert identify._band.cache_info().hits >= 4
    with pytest.raises(ValueError):                          # too short for the padding, as SciPy
        identify._bandpass_m(np.ones(27), 0.01, 0.2, 3.0)
    with pytest.raises(ValueError):
        sosfiltfilt(identify._band(0.2 / 50.0, 3.0 / 50.0).sos, np.ones(27))
    with pytest.raises(ValueError):
        identify._band(0.1, 0.2).sos[0, 0] = 0.0


def _untold_bus_drives(n: int):
    """The envelope's untold city bus (6.0 m, the detector at 3.75 m): its reference and ``n``
    test drives with 300 m of approach (so the narrow attempt runs ahead), other sensor seeds."""
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites import envelope as ev
    from vbi_ros.suites import real_world as rw

    case = ev.case_for(ev.CONDITIONS["bus_not_told"], 0)
    cfg = ev.detector_config(case)
    refs = rw.build_references(simulate(scenario_from_dict(case.reference)), cfg)
    for r in refs:
        r.meta["wheelbase_m"] = cfg.wheelbase_m
    drives = [simulate(scenario_from_dict(dict(case.test, seed=case.test["seed"] + 2 * i, start_m=-300.0)))
              for i in range(n)]
    return refs, cfg, drives


def test_an_untold_vehicles_later_passes_use_their_attempt_ahead(monkeypatch):
    """With a wheelbase adopted, an attempt ahead depends on the adopted (held) wheelbase, not
    on the mismatch, which every new window moves by millimetres: the bus's second pass uses its
    attempt ahead (the first is computed again: adopted only at its decision), and the events
    are those of computing everything at the decision."""
    from vbi_ros.detector.offline import detect_batches
    from vbi_ros.suites import real_world as rw

    refs, cfg, drives = _untold_bus_drives(2)

    def run():
        det = Detector(refs, cfg)
        events = [dataclasses.asdict(e) for d in drives for e in detect_batches(rw.drive_batches(d), refs, detector=det)]
        return events, det.diagnostics()
    events, diag = run()
    assert diag["wheelbase_adopted_m"] == pytest.approx(6.0, abs=0.03) and len(events) == 4, diag
    assert diag["alignments_ahead_used"] == 1 and diag["alignments_ahead_redone"] == 1, diag
    monkeypatch.setattr(lookahead.LookaheadDecider, "run_ahead", lambda self, p, end_m, ring: None)
    plain_events, plain_diag = run()
    assert events == plain_events
    assert _without_ahead_keys(diag) == _without_ahead_keys(plain_diag)


def test_an_adopted_wheelbase_is_prepared_for_the_next_bridge_on_its_approach(monkeypatch):
    """Once the vehicle check adopted a wheelbase (the untold bus's first bridge), the next
    bridge's reference is derived for it while its pass is open, before any attempt needs it
    (live: that pass's event no longer waits ~1 s for the derivation)."""
    from vbi_ros.alignment import cache
    from vbi_ros.detector.offline import detect_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites import envelope as ev
    from vbi_ros.suites import real_world as rw

    case = ev.case_for(ev.CONDITIONS["bus_not_told"], 0)
    b1 = case.test["bridges"][0]
    b2 = dict(b1, bridge_id="B2", start_chainage_m=b1["start_chainage_m"] + 300.0)
    two = lambda d, **kw: dict(d, bridges=[b1, b2], end_m=d["end_m"] + 300.0, **kw)
    cfg = ev.detector_config(case)
    refs = rw.build_references(simulate(scenario_from_dict(two(case.reference))), cfg)
    for r in refs:
        r.meta["wheelbase_m"] = cfg.wheelbase_m
    drive = simulate(scenario_from_dict(two(case.test)))
    calls, inside = [], []
    real_derive, real_prepare = cache.derive_reference, Detector._prepare_reference

    def derive(ref, w, vehicle, p):
        calls.append((ref.bridge_id, w, "prepare" if inside else "attempt"))
        return real_derive(ref, w, vehicle, p)

    def prepare(self, ref, w):
        inside.append(1)
        try:
            return real_prepare(self, ref, w)
        finally:
            inside.pop()
    monkeypatch.setattr(cache, "derive_reference", derive)
    monkeypatch.setattr(Detector, "_prepare_reference", prepare)
    det = Detector(refs, cfg, reference_cache=cache.ReferenceCache())
    events = detect_batches(rw.drive_batches(drive), refs, detector=det)
    w = det.adopted_wheelbase_m()
    assert w == pytest.approx(6.0, abs=0.03) and [(e.bridge_id, e.event) for e in events] == [
        ("B1", "entry"), ("B1", "exit"), ("B2", "entry"), ("B2", "exit")], events
    assert ("B2", w, "prepare") in calls, calls
    assert [c for c in calls if c[0] == "B2"] == [("B2", w, "prepare")], calls    # nothing else derived
