"""Streaming detector: known-offset synthetic drives, chunk invariance, bad input, shared drives."""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass

import numpy as np
import pytest

from fakes import ncc_align

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.detector.offline import (_Batch, detect_bag, detect_batches, gridded_batches,
                                      gridded_pass, iter_bag, TOPIC_FRONT, TOPIC_GPS, TOPIC_ODOM,
                                      TOPIC_REAR)
from vbi_ros.detector.reference import make_reference
from vbi_ros.errors import ReferenceFileError
from vbi_ros.geo import chainage_to_latlon

G = 9.81
LAT0, LON0 = 36.08, 140.11


# ---------------------------------------------------------------------------------------------
# synthetic drive: a spatial road pattern both axles see, a bridge pattern only in D
# ---------------------------------------------------------------------------------------------
def road_acc(x):
    """Road-induced axle acceleration as a fixed function of position (same for both axles)."""
    rng = np.random.default_rng(7)
    k = rng.uniform(0.05, 2.0, 40)
    ph = rng.uniform(0, 2 * np.pi, 40)
    a = 0.02 / np.sqrt(k)
    return (a[None, :] * np.sin(2 * np.pi * k[None, :] * np.asarray(x)[:, None] + ph[None, :])).sum(1)


def bridge_acc(x, entry, span, axle):
    """A spatial bridge signature (front and rear differ, so D shows it)."""
    x = np.asarray(x)
    out = np.zeros_like(x, dtype=float)
    for end, sgn in ((entry, 1.0), (entry + span, -1.0)):
        s = x - end
        on = s >= 0
        out[on] += sgn * 0.08 * np.exp(-s[on] / 2.0) * np.sin(2 * np.pi * s[on] / 0.9)
    on = (x > entry) & (x < entry + span)
    out[on] += 0.03 * np.sin(np.pi * (x[on] - entry) / span) * np.sin(2 * np.pi * x[on] / 2.3)
    return out if axle == "front" else 0.3 * out


@dataclass
class Synth:
    batches: list
    t_ns: np.ndarray          # 1 kHz sample stamps
    chainage_m: np.ndarray    # true front-axle chainage at t_ns
    entry_c: float
    exit_c: float
    odom_offset_m: float      # odometer = chainage - start chainage + offset

    def x_true(self, stamp_ns: int) -> float:
        return float(np.interp(stamp_ns, self.t_ns, self.chainage_m))


def make_drive(speed_mps=10.0, gps_offset_m=0.0, start_c=950.0, end_c=1090.0, entry_c=1000.0,
               span_m=30.0, seed=1, sigma=1e-3, stop_at_c=None, stop_s=0.0, odom_offset_m=0.0,
               wheelbase_m=3.75, t0_ns=1_767_225_600_000_000_000, odom_scale=1.0) -> Synth:
    fs = 1000.0
    rng = np.random.default_rng(seed)
    # speed profile: constant, optionally a stop (decelerate 1 m/s^2, stand, accelerate)
    dt = 1.0 / fs
    t, c, v = [0.0], [start_c], [speed_mps]
    state, stood = "run", 0.0
    while c[-1] < end_c:
        vi = v[-1]
        if stop_at_c is not None and state == "run" and c[-1] >= stop_at_c - vi * vi / 2.0:
            state = "brake"
        if state == "brake":
            vi = max(0.0, vi - 1.0 * dt)
            if vi == 0.0:
                state = "stand"
        elif state == "stand":
            stood += dt
            if stood >= stop_s:
                state = "go"
        elif state == "go":
            vi = min(speed_mps, vi + 1.0 * dt)
            if vi >= speed_mps:
                state = "done"
        t.append(t[-1] + dt)
        c.append(c[-1] + 0.5 * (vi + v[-1]) * dt)
        v.append(vi)
    t, c, v = np.array(t), np.array(c), np.array(v)
    t_ns = t0_ns + np.round(t * 1e9).astype(np.int64)
    front = road_acc(c) + bridge_acc(c, entry_c, span_m, "front") + rng.normal(0, sigma, c.size)
    rear = (road_acc(c - wheelbase_m) + bridge_acc(c - wheelbase_m, entry_c, span_m, "rear")
            + rng.normal(0, sigma, c.size))
    gps = slice(None, None, 100)
    lat, lon = chainage_to_latlon(c[gps] + gps_offset_m + rng.normal(0, 0.3, c[gps].size), LAT0, LON0)
    batches = []
    # one-second slices, all topics, time-ordered like a bag reader
    for i0 in range(0, c.size, 1000):
        sl = slice(i0, min(i0 + 1000, c.size))
        idx = np.arange(c.size)[sl]
        batches.append(_Batch(TOPIC_FRONT, "imu", t_ns[sl], {"acc_z_mps2": front[sl] + G}))
        batches.append(_Batch(TOPIC_REAR, "imu", t_ns[sl], {"acc_z_mps2": rear[sl] + G}))
        o = idx[idx % 10 == 0]
        batches.append(_Batch(TOPIC_ODOM, "odom", t_ns[o], {"distance_m": (c[o] - start_c) * odom_scale + odom_offset_m,
                                                           "speed_mps": v[o]}))
        gi = idx[idx % 100 == 0] // 100
        batches.append(_Batch(TOPIC_GPS, "gps", t_ns[::100][gi], {"latitude_deg": lat[gi],
                                                                 "longitude_deg": lon[gi]}))
    return Synth(batches, t_ns, c, entry_c, entry_c + span_m, odom_offset_m)


def synth_reference(drive: Synth, bridge_id="SYN", **kw):
    gp = gridded_batches(drive.batches)
    start_c = drive.chainage_m[0]
    entry = drive.entry_c - start_c + drive.odom_offset_m
    exit_ = drive.exit_c - start_c + drive.odom_offset_m
    return make_reference(gp.grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id=bridge_id,
                          entry_m=entry, exit_m=exit_, ends_source="surveyed", **kw)


@pytest.fixture(scope="module")
def syn_ref():
    return synth_reference(make_drive(speed_mps=10.0, seed=1))


def errors(drive: Synth, events: list[BridgeEvent]) -> dict[str, float]:
    out = {}
    for e in events:
        end = drive.entry_c if e.event == "entry" else drive.exit_c
        out[e.event] = drive.x_true(e.stamp_ns) - end
    return out


def run(drive, refs, config=None, align=ncc_align, **kw):
    det = Detector(refs, config or DetectorConfig(), align=align, **kw)
    ev = detect_batches(drive.batches, refs, detector=det)
    return ev, det


# ---------------------------------------------------------------------------------------------
def test_synthetic_known_offset_found(syn_ref):
    """GPS off by +8 m, 13 m/s, odometer starting elsewhere: ends to a few cm, offset found."""
    d = make_drive(speed_mps=13.0, gps_offset_m=8.0, seed=2, odom_offset_m=123.4, start_c=945.0)
    ev, det = run(d, [syn_ref])
    assert [e.event for e in ev] == ["entry", "exit"], det.diagnostics()
    err = errors(d, ev)
    assert abs(err["entry"]) < 0.03 and abs(err["exit"]) < 0.03, err
    # GPS says 8 m ahead: the bridge is 8 m further on the odometer than GPS predicted
    assert ev[0].gps_offset_m == pytest.approx(8.0, abs=0.5)
    assert ev[0].odom_m == pytest.approx(1000.0 - 945.0 + 123.4, abs=0.03)
    assert ev[0].latitude == pytest.approx(syn_ref.entry_lat) and ev[1].longitude == pytest.approx(syn_ref.exit_lon)
    assert ev[0].event_id != ev[1].event_id and ev[0].pass_id == ev[1].pass_id
    assert det.diagnostics()["passes_detected"] == 1


def test_events_emitted_as_soon_as_window_is_past(syn_ref):
    """The events come out while feeding, at the batch where the rear axle passes
    predicted exit + search + context, not at flush()."""
    d = make_drive(speed_mps=12.0, gps_offset_m=-5.0, seed=3, end_c=1150.0)
    det = Detector([syn_ref], align=ncc_align)
    got_at = None
    for b in d.batches:
        from vbi_ros.detector.offline import _feed
        if _feed(det, b):
            got_at = int(b.stamp_ns[-1])
            break
    assert got_at is not None, "no event before the end of input"
    # predicted exit = 1030 + 5 (GPS 5 m behind); decision at + search + context for the rear axle
    c = DetectorConfig()
    x_front_at = d.x_true(got_at)
    after = c.search_m + c.context_m
    assert 1030 + 5 + after + 3.75 - 1.5 < x_front_at < 1030 + 5 + after + 3.75 + 13.0


def test_no_event_on_a_pass_that_misses_the_bridge(syn_ref):
    """A drive on the same road that stops 100 m before the bridge: no pass, no event."""
    d = make_drive(speed_mps=10.0, start_c=700.0, end_c=880.0, seed=4)
    ev, det = run(d, [syn_ref])
    assert ev == [] and det.diagnostics()["passes_opened"] == 0


def test_unconvincing_alignment_gives_no_event(syn_ref):
    """A pass whose D does not contain the signature (no bridge) under a high score bar."""
    d = make_drive(speed_mps=11.0, seed=5)
    # same road, but the bridge signature removed from the test pass
    for b in d.batches:
        if b.topic in (TOPIC_FRONT, TOPIC_REAR):
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            L = 0.0 if b.topic == TOPIC_FRONT else 3.75
            b.values["acc_z_mps2"] = b.values["acc_z_mps2"] - bridge_acc(c - L, d.entry_c, 30.0,
                                                                         "front" if L == 0 else "rear")
    ev, det = run(d, [syn_ref], DetectorConfig(min_score=0.5))
    diag = det.diagnostics()
    assert ev == [] and diag["passes_rejected"] == 1 and "score" in diag["last_reason"]


def _split_samples(batches):
    """Every batch split into single samples, merged across topics by stamp."""
    rows = []
    for b in batches:
        for i in range(len(b.stamp_ns)):
            vals = {k: (v[i:i + 1] if isinstance(v, np.ndarray) else v) for k, v in b.values.items()}
            rows.append((int(b.stamp_ns[i]), b.topic, _Batch(b.topic, b.kind, b.stamp_ns[i:i + 1], vals)))
    rows.sort(key=lambda r: (r[0], r[1]))
    return [r[2] for r in rows]


def _one_chunk(batches):
    """Each topic in one batch (GPS and odometry first)."""
    out = []
    for topic in (TOPIC_GPS, TOPIC_ODOM, TOPIC_FRONT, TOPIC_REAR):
        bs = [b for b in batches if b.topic == topic]
        vals = {k: (np.concatenate([b.values[k] for b in bs]) if np.ndim(bs[0].values[k]) else bs[0].values[k])
                for k in bs[0].values}
        out.append(_Batch(topic, bs[0].kind, np.concatenate([b.stamp_ns for b in bs]), vals))
    return out


def _random_chunks(batches, seed):
    rng = np.random.default_rng(seed)
    out = []
    for b in batches:
        n = len(b.stamp_ns)
        cuts = np.unique(np.concatenate(([0, n], rng.integers(0, n + 1, 4))))
        for a, c in zip(cuts[:-1], cuts[1:]):
            if c > a:
                vals = {k: (v[a:c] if isinstance(v, np.ndarray) else v) for k, v in b.values.items()}
                out.append(_Batch(b.topic, b.kind, b.stamp_ns[a:c], vals))
    return out


def test_identical_events_whatever_the_chunking(syn_ref):
    d = make_drive(speed_mps=14.0, gps_offset_m=12.0, seed=6, start_c=955.0, end_c=1070.0)
    ref_ev = [e.to_json() for e in run(d, [syn_ref])[0]]
    assert len(ref_ev) == 2
    for batches, inter in ((_one_chunk(d.batches), False), (_random_chunks(d.batches, 1), True),
                           (_split_samples(d.batches), False)):
        det = Detector([syn_ref], align=ncc_align)
        ev = detect_batches(batches, [syn_ref], detector=det, interleave=inter)
        assert [e.to_json() for e in ev] == ref_ev


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------
def test_nan_inf_duplicate_and_out_of_order_samples_are_counted(syn_ref, caplog):
    d = make_drive(speed_mps=12.0, gps_offset_m=6.0, seed=7)
    rng = np.random.default_rng(0)
    bad = []
    for b in d.batches:
        if b.topic == TOPIC_FRONT:
            a = b.values["acc_z_mps2"].copy()
            i = rng.choice(a.size, 3, replace=False)
            a[i[0]], a[i[1]], a[i[2]] = np.nan, np.inf, -np.inf
            b.values["acc_z_mps2"] = a
        if b.topic == TOPIC_REAR:   # every rear sample twice (duplicate stamps, other value)
            b = _Batch(b.topic, b.kind, np.repeat(b.stamp_ns, 2),
                       {"acc_z_mps2": np.stack([b.values["acc_z_mps2"], np.full(len(b.stamp_ns), 50.0)],
                                               axis=1).ravel()})
        bad.append(b)
    # and an old batch again, late (out of order)
    bad.append(_Batch(TOPIC_REAR, "imu", d.batches[1].stamp_ns[:5], {"acc_z_mps2": np.zeros(5)}))
    ev, det = run(_Holder(bad), [syn_ref])
    diag = det.diagnostics()
    n_front = sum(1 for b in d.batches if b.topic == TOPIC_FRONT)
    assert diag["front_nonfinite_dropped"] == 3 * n_front
    assert diag["rear_duplicate_dropped"] == d.t_ns.size and diag["rear_out_of_order_dropped"] == 5
    assert diag["stream_breaks"] == 0      # 5 late samples are not a clock step
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05


@dataclass
class _Holder:
    batches: list


def test_gap_inside_signature_window_gives_no_event(syn_ref):
    d = make_drive(speed_mps=12.0, seed=8)
    cut = []
    for b in d.batches:       # 0.3 s of front IMU missing while on the bridge (3.6 m)
        if b.topic == TOPIC_FRONT:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            keep = ~((c > 1010.0) & (c < 1013.6))
            b = _Batch(b.topic, b.kind, b.stamp_ns[keep], {"acc_z_mps2": b.values["acc_z_mps2"][keep]})
        cut.append(b)
    ev, det = run(_Holder(cut), [syn_ref])
    diag = det.diagnostics()
    assert ev == []
    assert diag["passes_rejected"] == 1 and "gap" in diag["last_reason"]
    assert diag["front_gaps"] == 1 and diag["front_longest_gap_s"] == pytest.approx(0.3, abs=0.002)


def test_short_gap_far_from_the_bridge_is_tolerated(syn_ref):
    d = make_drive(speed_mps=12.0, gps_offset_m=3.0, seed=9, start_c=900.0)
    cut = []
    for b in d.batches:       # 20 ms missing 80 m before the bridge
        if b.topic == TOPIC_REAR:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            keep = ~((c > 920.0) & (c < 920.24))
            b = _Batch(b.topic, b.kind, b.stamp_ns[keep], {"acc_z_mps2": b.values["acc_z_mps2"][keep]})
        cut.append(b)
    ev, det = run(_Holder(cut), [syn_ref])
    assert det.diagnostics()["rear_gaps"] == 1
    err = errors(d, ev)
    assert max(map(abs, err.values())) < 0.05


def test_gps_dropout_after_trigger_dead_reckons(syn_ref):
    """GPS lost from 20 m before the bridge to the end: the odometer carries the prediction."""
    d = make_drive(speed_mps=12.0, gps_offset_m=-7.0, seed=10)
    out = []
    for b in d.batches:
        if b.topic == TOPIC_GPS:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            keep = c < 980.0
            if not keep.any():
                continue
            b = _Batch(b.topic, b.kind, b.stamp_ns[keep], {k: v[keep] for k, v in b.values.items()})
        out.append(b)
    ev, det = run(_Holder(out), [syn_ref])
    assert det.diagnostics()["gps_dropouts"] >= 1
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05
    # fed as one chunk per stream, the whole rest of the drive is consumed in one call: the
    # window must still be cut before the ring buffer overwrites it, with identical events
    det1 = Detector([syn_ref], align=ncc_align)
    ev1 = detect_batches(_one_chunk(out), [syn_ref], detector=det1, interleave=False)
    assert [e.to_json() for e in ev1] == [e.to_json() for e in ev]


def _gps_filtered(d, keep_chainage):
    """The drive's batches with GPS fixes kept only where ``keep_chainage(c)`` (optionally
    displaced: keep_chainage may return (keep, north_m))."""
    out = []
    for b in d.batches:
        if b.topic == TOPIC_GPS:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            res = keep_chainage(c)
            keep, north = res if isinstance(res, tuple) else (res, np.zeros(c.size))
            if not keep.any():
                continue
            vals = {k: v[keep] for k, v in b.values.items()}
            vals["latitude_deg"] = vals["latitude_deg"] + north[keep] / 111_320.0
            b = _Batch(b.topic, b.kind, b.stamp_ns[keep], vals)
        out.append(b)
    return out


def _search_region(d, margin_m=15.0):
    """Chainage of the default config's GPS search region of the synthetic bridge, widened."""
    c = DetectorConfig()
    return d.entry_c - c.search_m - c.context_m - margin_m, d.exit_c + c.search_m + margin_m


@pytest.mark.parametrize("after", [True, False], ids=["fixes-after", "silent-to-the-end"])
def test_gps_dropout_over_the_whole_search_region_dead_reckons(syn_ref, after):
    """No fix at all within the search region +- 15 m (a 14 s dropout at 14 m/s): the fixes on
    the approach (and after the bridge, when GPS returns) dead-reckon the entry by the odometer."""
    d = make_drive(speed_mps=14.0, gps_offset_m=-9.0, start_c=600.0, end_c=1300.0, seed=21)
    lo, hi = _search_region(d)
    out = _gps_filtered(d, (lambda c: (c < lo) | (c > hi)) if after else (lambda c: c < lo))
    ev, det = run(_Holder(out), [syn_ref])
    diag = det.diagnostics()
    assert diag["passes_dead_reckoned"] == 1 and diag["passes_opened"] == 1
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05
    det1 = Detector([syn_ref], align=ncc_align)
    ev1 = detect_batches(_one_chunk(out), [syn_ref], detector=det1, interleave=False)
    assert [e.to_json() for e in ev1] == [e.to_json() for e in ev]


def test_dead_reckoning_stops_when_gps_shows_another_road(syn_ref):
    """Approach fixes, then a dropout, then fixes 200 m off the bridge axis (a parallel road):
    no pass is decided on dead reckoning, no event, no alignment attempted."""
    d = make_drive(speed_mps=14.0, start_c=600.0, end_c=1300.0, seed=22)
    lo, _ = _search_region(d)
    out = _gps_filtered(d, lambda c: ((c < lo) | (c > 1000.0), np.where(c > 1000.0, 200.0, 0.0)))
    ev, det = run(_Holder(out), [syn_ref])
    diag = det.diagnostics()
    assert ev == [] and diag["passes_rejected"] == 0 and diag["passes_dead_reckoned"] == 0


def test_approach_off_gives_no_pass_across_the_dropout(syn_ref):
    """approach_m = 0 restores 'only fixes in the search region open a pass'."""
    d = make_drive(speed_mps=14.0, start_c=600.0, end_c=1300.0, seed=21)
    lo, hi = _search_region(d)
    out = _gps_filtered(d, lambda c: (c < lo) | (c > hi))
    ev, det = run(_Holder(out), [syn_ref], DetectorConfig(approach_m=0.0))
    assert ev == [] and det.diagnostics()["passes_opened"] == 0


@pytest.mark.parametrize("gps_offset_m,start_c,end_c", [(-27.0, 955.0, 1060.0), (27.0, 975.0, 1090.0)],
                         ids=["gps-behind-short-tail", "gps-ahead-short-lead"])
def test_short_recording_with_a_large_gps_error(syn_ref, gps_offset_m, start_c, end_c):
    """A recording that starts 25 m before the bridge or ends 30 m after it (like the shared
    drives) with GPS 27 m off: the prediction's window runs past the data, but the bridge is
    inside it, so the pass is decided (not dropped as incomplete)."""
    d = make_drive(speed_mps=13.0, gps_offset_m=gps_offset_m, start_c=start_c, end_c=end_c, seed=23)
    ev, det = run(d, [syn_ref])
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"}, det.diagnostics()["last_reason"]
    assert max(map(abs, err.values())) < 0.05


@pytest.mark.parametrize("gps_offset_m", [-40.0, 40.0])
def test_gps_error_beyond_the_narrow_search_widens(syn_ref, gps_offset_m):
    """GPS 40 m off: nothing within +- search_narrow_m (30 m), so the alignment widens to
    +- search_m (45 m) and finds the ends; counted in passes_wide_search."""
    d = make_drive(speed_mps=13.0, gps_offset_m=gps_offset_m, start_c=850.0, end_c=1180.0, seed=24)
    ev, det = run(d, [syn_ref])
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"}, det.diagnostics()["last_reason"]
    assert max(map(abs, err.values())) < 0.05
    assert det.diagnostics()["passes_wide_search"] == 1
    ev30, det30 = run(d, [syn_ref], DetectorConfig(search_m=30.0, search_narrow_m=0.0))
    assert ev30 == [] and det30.diagnostics()["passes_rejected"] == 1


def test_no_gps_at_all_gives_no_event_and_counts_dropout(syn_ref):
    d = make_drive(speed_mps=12.0, seed=11)
    ev, det = run(_Holder([b for b in d.batches if b.topic != TOPIC_GPS]), [syn_ref])
    diag = det.diagnostics()
    assert ev == [] and diag["gps_dropouts"] == 1 and diag["passes_opened"] == 0


def test_vehicle_standing_for_minutes_before_the_bridge(syn_ref):
    """Stops 15 m before the entry for 3 minutes: bounded buffers, still the right ends."""
    d = make_drive(speed_mps=10.0, gps_offset_m=4.0, seed=12, stop_at_c=985.0, stop_s=180.0)
    ev, det = run(d, [syn_ref])
    diag = det.diagnostics()
    assert diag["standing_still_s"] > 170.0
    assert diag["buffer_samples"] <= diag["buffer_capacity"]
    assert diag["front_collapsed"] > 170_000          # the standing samples collapsed
    assert diag["pending_samples"] < 1000
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05, err


def test_bad_feed_arguments_raise_clear_errors(syn_ref):
    det = Detector([syn_ref])
    with pytest.raises(ValueError, match="axle"):
        det.feed_imu("middle", [1], [9.81])
    with pytest.raises(ValueError, match="stamps"):
        det.feed_imu("front", [1, 2], [9.81])
    with pytest.raises(ValueError, match="search_m"):
        Detector([syn_ref], DetectorConfig(search_m=-1.0))
    with pytest.raises(ReferenceFileError, match="grid step"):
        Detector([syn_ref], DetectorConfig(step_m=0.02))
    assert det.flush() == [] and det.flush() == []


def test_input_after_flush_starts_a_fresh_stream(syn_ref):
    """flush() ends a drive; feeding again (the ROS node after silence) detects the next one."""
    d1 = make_drive(speed_mps=12.0, gps_offset_m=5.0, seed=16)
    d2 = make_drive(speed_mps=13.0, gps_offset_m=-6.0, seed=17, t0_ns=1_767_300_000_000_000_000,
                    odom_offset_m=50.0)
    det = Detector([syn_ref], align=ncc_align)
    ev1 = detect_batches(d1.batches, [syn_ref], detector=det)
    ev2 = detect_batches(d2.batches, [syn_ref], detector=det)
    assert len(ev1) == 2 and len(ev2) == 2
    assert max(map(abs, errors(d2, ev2).values())) < 0.05
    assert det.diagnostics()["passes_detected"] == 2


def test_alignment_exception_is_a_counted_rejection(syn_ref, caplog):
    def broken(ref, win, cfg):
        raise RuntimeError("boom")
    class MiniLog:            # the ROS node's adapter offers only these three
        def __init__(self):
            self.lines = []

        def info(self, msg, *a):
            self.lines.append(("I", msg % a))

        def warning(self, msg, *a):
            self.lines.append(("W", msg % a))

        def error(self, msg, *a):
            self.lines.append(("E", msg % a))

    d = make_drive(speed_mps=12.0, seed=13)
    log = MiniLog()
    ev, det = run(d, [syn_ref], align=broken, logger=log)
    assert ev == [] and det.diagnostics()["alignment_errors"] == 1
    assert "boom" in det.diagnostics()["last_reason"]
    assert any(k == "E" and "RuntimeError: boom" in m for k, m in log.lines)
    assert any(k == "W" and "no event" in m for k, m in log.lines)


# ---------------------------------------------------------------------------------------------
# shared drives of an independent simulator (README there): error = x_true(stamp) - true end
# ---------------------------------------------------------------------------------------------
def _shared_case(reference_data, ref_name, test_name):
    drives = reference_data / "drives"
    tr = json.loads((drives / f"{ref_name}.truth.json").read_text())
    gp = gridded_pass(drives / ref_name)
    ref = make_reference(gp.grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id=tr["bridge_id"],
                         entry_m=tr["entry_odom_m"], exit_m=tr["exit_odom_m"], ends_source="surveyed")
    tt = json.loads((drives / f"{test_name}.truth.json").read_text())
    tab = np.asarray(tt["table"]["rows"], dtype=float)
    return drives / test_name, ref, tt, tab


def _shared_errors(events, tt, tab):
    out = {}
    for e in events:
        end = tt["bridge"]["entry_chainage_m" if e.event == "entry" else "exit_chainage_m"]
        out[e.event] = float(np.interp(e.stamp_ns, tab[:, 0], tab[:, 1])) - end
    return out


@pytest.mark.parametrize("ref_name,test_name,tol_m", [
    ("smooth_ref_v10_X1", "smooth_v13_X2.5_gps+8", 0.10),
    ("roadA2D_ref_v10", "roadA2D_v16_wander0.15_gps-12", 0.10),
])
def test_shared_drives_against_truth(reference_data, ref_name, test_name, tol_m):
    bag, ref, tt, tab = _shared_case(reference_data, ref_name, test_name)
    det = Detector([ref])
    ev = detect_bag(bag, [ref], detector=det)
    err = _shared_errors(ev, tt, tab)
    assert set(err) == {"entry", "exit"}, det.diagnostics()
    assert abs(err["entry"]) <= tol_m and abs(err["exit"]) <= tol_m, err


def test_shared_drive_pipeline_and_gps_prior(reference_data):
    """Whatever the alignment: the pass is found from GPS, the window holds the bridge, and the
    chunking does not change the events (one chunk vs 1 s slices vs single samples)."""
    bag, ref, tt, tab = _shared_case(reference_data, "smooth_ref_v10_X1", "smooth_v13_X2.5_gps+8")
    seen = {}

    def spy(r, win, cfg):
        seen["window"] = (win.x0_m, win.x_end_m)
        seen["prior"] = cfg.prior_shift_m
        return ncc_align(r, win, cfg)

    batches = list(iter_bag(bag))
    ev = detect_batches(batches, [ref], detector=Detector([ref], DetectorConfig(min_score=0.0), align=spy))
    # GPS is +8 m: predicted entry 8 m early on the odometer; true entry odometer = tt entry_odom_m
    assert seen["prior"] + ref.entry_m == pytest.approx(tt["entry_odom_m"] - 8.0, abs=0.5)
    assert seen["window"][0] <= tt["entry_odom_m"] - 30 and seen["window"][1] >= tt["exit_odom_m"] + 20
    want = [e.to_json() for e in ev]
    assert len(want) == 2
    for variant, inter in ((_one_chunk(batches), False), (_split_samples(batches), False)):
        got = detect_batches(variant, [ref], detector=Detector([ref], DetectorConfig(min_score=0.0),
                                                                align=ncc_align), interleave=inter)
        assert [e.to_json() for e in got] == want


def test_opposite_direction_gives_no_event(syn_ref):
    """GPS shows the vehicle crossing the bridge exit-to-entry: the reference does not apply."""
    d = make_drive(speed_mps=12.0, seed=14, start_c=940.0, end_c=1100.0)
    out = []
    for b in d.batches:
        if b.topic == TOPIC_GPS:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            lat, lon = chainage_to_latlon(2 * 1015.0 - c, LAT0, LON0)
            b = _Batch(b.topic, b.kind, b.stamp_ns, {"latitude_deg": lat, "longitude_deg": lon})
        out.append(b)
    ev, det = run(_Holder(out), [syn_ref])
    diag = det.diagnostics()
    assert ev == [] and diag["passes_rejected"] == 1 and "opposite direction" in diag["last_reason"]


def test_short_gap_on_the_bridge_is_filled_and_counted(syn_ref):
    """A 10 ms IMU drop-out (0.12 m at 12 m/s, under max_window_gap_m) does not cost the event."""
    d = make_drive(speed_mps=12.0, gps_offset_m=2.0, seed=15)
    cut = []
    for b in d.batches:
        if b.topic == TOPIC_FRONT:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            keep = ~((c > 1012.0) & (c < 1012.12))
            b = _Batch(b.topic, b.kind, b.stamp_ns[keep], {"acc_z_mps2": b.values["acc_z_mps2"][keep]})
        cut.append(b)
    ev, det = run(_Holder(cut), [syn_ref])
    assert det.diagnostics()["front_gaps"] == 1
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05


def test_reference_of_another_vehicle_or_wheelbase_is_refused(syn_ref):
    import dataclasses
    from vbi_ros.params import VehicleParams
    veh = dataclasses.asdict(VehicleParams())
    ok = dataclasses.replace(syn_ref, meta={**syn_ref.meta, "wheelbase_m": 3.75, "vehicle": veh})
    Detector([ok])                                    # same vehicle: accepted
    wb = dataclasses.replace(syn_ref, meta={**syn_ref.meta, "wheelbase_m": 4.2})
    with pytest.raises(ReferenceFileError, match="wheelbase 4.2 m"):
        Detector([wb])
    other = dataclasses.replace(syn_ref, meta={**syn_ref.meta, "vehicle": {**veh, "axle_mass_rear_kg": 1500.0}})
    with pytest.raises(ReferenceFileError, match="another vehicle.*axle_mass_rear_kg"):
        Detector([other])
    with pytest.raises(ReferenceFileError, match="duplicate"):
        Detector([syn_ref, syn_ref])


def test_stuck_and_saturated_sensor_samples_are_dropped_and_counted(syn_ref):
    """A front sensor stuck for 0.5 s far before the bridge and clipped readings: counted."""
    d = make_drive(speed_mps=12.0, gps_offset_m=4.0, seed=18, start_c=900.0)
    out = []
    for b in d.batches:
        if b.topic == TOPIC_FRONT:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            a = b.values["acc_z_mps2"].copy()
            a[(c > 910.0) & (c < 916.0)] = 9.5          # stuck at one reading (0.5 s)
            a[(c > 930.0) & (c < 930.1)] = 30.0         # saturated at the +-3 g rail... above
            b = _Batch(b.topic, b.kind, b.stamp_ns, {"acc_z_mps2": a})
        out.append(b)
    cfg = DetectorConfig(stuck_samples=50, saturation_mps2=29.0)
    ev, det = run(_Holder(out), [syn_ref], cfg)
    diag = det.diagnostics()
    assert diag["front_stuck_dropped"] == pytest.approx(500 - 50, abs=2)
    assert diag["front_saturated_dropped"] == pytest.approx(8, abs=1)
    assert diag["front_gaps"] == 2
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05


def test_odometer_scale_error_is_estimated_from_the_wheelbase_lag(syn_ref):
    """Odometer 1.5 % long: the rear lands 5.6 cm off the nominal shift; diagnostics say so."""
    d = make_drive(speed_mps=12.0, seed=19, start_c=900.0, odom_scale=1.015)
    ev, det = run(d, [syn_ref])
    diag = det.diagnostics()
    assert diag["odometer_scale_error_est"] == pytest.approx(0.015, abs=0.0015)
    assert diag["wheelbase_lag_corrected"] == 1
    # the window is rescaled to the reference's metres: the ends stay right
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05, err
    assert ev[1].odom_m - ev[0].odom_m == pytest.approx(30.0 * 1.015, abs=0.05)
    ev_raw, _ = run(d, [syn_ref], DetectorConfig(correct_wheelbase_lag=False, min_score=0.0))
    assert max(map(abs, errors(d, ev_raw).values())) > 0.1       # without: off by ~0.2 m
    d0 = make_drive(speed_mps=12.0, seed=19, start_c=900.0)
    _, det0 = run(d0, [syn_ref])
    assert abs(det0.diagnostics()["odometer_scale_error_est"]) < 0.001


def test_road_crossing_under_the_bridge_gives_no_event(syn_ref):
    """GPS track perpendicular to the bridge (a road passing under it): no pass is aligned."""
    d = make_drive(speed_mps=12.0, seed=20, start_c=940.0, end_c=1100.0)
    out = []
    for b in d.batches:
        if b.topic == TOPIC_GPS:
            c = np.interp(b.stamp_ns, d.t_ns, d.chainage_m)
            lat, lon = chainage_to_latlon(np.full(c.size, 1015.0), LAT0, LON0)   # mid-bridge ...
            lat = lat + np.rad2deg((c - 1015.0) / 6378137.0)                     # ... heading north
            b = _Batch(b.topic, b.kind, b.stamp_ns, {"latitude_deg": lat, "longitude_deg": lon})
        out.append(b)
    ev, det = run(_Holder(out), [syn_ref])
    diag = det.diagnostics()
    assert ev == [] and diag["passes_rejected"] == 1 and "does not follow" in diag["last_reason"]


def test_exit_event_carries_the_on_bridge_indicator(syn_ref):
    """The exit event's indicator is computed over the aligned on-bridge stretch: the synthetic
    on-bridge pattern sin(pi x / L) sin(2 pi x / 2.3 m) at 13 m/s peaks at 13 / 2.3 = 5.65 Hz."""
    d = make_drive(speed_mps=13.0, gps_offset_m=8.0, seed=2, start_c=945.0)
    ev, det = run(d, [syn_ref])
    assert [e.event for e in ev] == ["entry", "exit"], det.diagnostics()
    assert ev[0].indicator is None
    ind = ev[1].indicator
    assert ind["ok"], ind
    assert ind["entry_m"] == pytest.approx(ev[0].odom_m) and ind["exit_m"] == pytest.approx(ev[1].odom_m)
    assert ind["peak_frequency_hz"] == pytest.approx(13.0 / 2.3, abs=0.3)
    assert ind["duration_s"] == pytest.approx(30.0 / 13.0, rel=0.02)
    # the vehicle's own modes are excluded by default
    assert ind["exclude_hz"] and all(lo < hi for lo, hi in ind["exclude_hz"])
    # JSON: the indicator travels on the exit line only, and round-trips
    lines = [e.to_json() for e in ev]
    assert "indicator" not in json.loads(lines[0]) and json.loads(lines[1])["indicator"]["ok"]
    back = BridgeEvent.from_json(lines[1])
    assert back.indicator["peak_frequency_hz"] == pytest.approx(ind["peak_frequency_hz"])
    assert BridgeEvent.from_json(lines[0]).indicator is None


def test_event_json_indicator_nan_null_and_bad_type():
    kw = dict(bridge_id="B", event="exit", stamp_ns=5, odom_m=1.0, latitude=1.0, longitude=2.0,
              score=0.9, method="m", gps_offset_m=0.0)
    e = BridgeEvent(**kw, indicator={"ok": False, "peak_frequency_hz": float("nan"), "x": [1.0, float("inf")]})
    d = json.loads(e.to_json())
    assert d["indicator"] == {"ok": False, "peak_frequency_hz": None, "x": [1.0, None]}
    line = BridgeEvent(**kw).to_json()
    assert "indicator" not in json.loads(line)
    assert BridgeEvent.from_json(line.replace("}", ', "indicator": null}')).indicator is None
    with pytest.raises(ValueError, match="indicator"):
        BridgeEvent.from_json(line.replace("}", ', "indicator": 3}'))
    with pytest.raises(ValueError, match="indicator"):
        BridgeEvent(**kw, indicator=[1, 2])


# ---------------------------------------------------------------------------------------------
# stream breaks: clock steps, odometer resets, long holes (one implementation, in the core)
# ---------------------------------------------------------------------------------------------
def _stamp_jump(drive: Synth, at_c: float, back_s: float):
    """Every clock steps back by ``back_s`` when the front axle is at chainage ``at_c`` (arrival
    order kept: the batches are the same, their stamps from then on lower)."""
    t_jump = int(np.interp(at_c, drive.chainage_m, drive.t_ns))
    out = []
    for b in drive.batches:
        st = b.stamp_ns.copy()
        st[st >= t_jump] -= int(back_s * 1e9)
        out.append(_Batch(b.topic, b.kind, st, b.values))
    return out, t_jump


def _reorder_topics(batches, order):
    """Within each arrival second, the topics in another order."""
    out, group = [], []
    for b in batches + [None]:
        if b is None or (group and b.topic == TOPIC_FRONT):
            out += sorted(group, key=lambda x: order.index(x.topic))
            group = []
        if b is not None:
            group.append(b)
    return out


def test_clock_step_back_is_a_stream_break_not_lost_data(syn_ref):
    """All clocks step back 25 s, 250 m before the bridge. Counting the new stamps as out of
    order would lose 300 m of road and the bridge with it; as a stream break the detector starts
    a fresh stream and finds the bridge on the new clock, whatever the chunking or topic order."""
    d = make_drive(speed_mps=12.0, gps_offset_m=6.0, seed=21, start_c=700.0)
    batches, t_jump = _stamp_jump(d, 750.0, 25.0)
    det = Detector([syn_ref], align=ncc_align)
    ev = detect_batches(batches, [syn_ref], detector=det, interleave=False)
    diag = det.diagnostics()
    assert diag["stream_breaks"] == 1 and "stamps jumped back by 24.99" in diag["last_break_reason"], diag
    assert diag["streams_lagging"] == 0 and diag["streams_adopted_without_jump"] == 0
    assert diag["front_out_of_order_dropped"] == 0 and diag["odom_out_of_order_dropped"] == 0
    assert diag["front_samples_in"] == d.t_ns.size          # counters span both streams
    err = {e.event: d.x_true(e.stamp_ns + 25_000_000_000) - (d.entry_c if e.event == "entry" else d.exit_c)
           for e in ev}
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05, err
    ref_ev = [e.to_json() for e in ev]
    for variant, inter in ((_random_chunks(batches, 3), False), (batches, True),
                           (_reorder_topics(batches, [TOPIC_ODOM, TOPIC_GPS, TOPIC_REAR, TOPIC_FRONT]), False)):
        det2 = Detector([syn_ref], align=ncc_align)
        got = [e.to_json() for e in detect_batches(variant, [syn_ref], detector=det2, interleave=inter)]
        assert got == ref_ev, det2.diagnostics()
        assert det2.diagnostics()["stream_breaks"] == 1
    # the old behaviour (breaks off): the new stamps are out-of-order drops and the bridge is lost
    off = DetectorConfig(break_backjump_s=0.0)
    det3 = Detector([syn_ref], off, align=ncc_align)
    assert detect_batches(batches, [syn_ref], detector=det3, interleave=False) == []
    assert det3.diagnostics()["front_out_of_order_dropped"] > 15_000


def test_clock_step_during_a_pass_drops_it_with_a_counted_reason(syn_ref, caplog):
    """A step back 2 m before the bridge: the pass in progress ends there (counted, logged);
    the fresh stream has too little road before the bridge, so no event at all, never a wrong one."""
    d = make_drive(speed_mps=12.0, gps_offset_m=0.0, seed=22, start_c=900.0)
    batches, _ = _stamp_jump(d, 998.0, 10.0)
    det = Detector([syn_ref], align=ncc_align)
    with caplog.at_level(logging.WARNING, logger="vbi_ros.detector"):
        ev = detect_batches(batches, [syn_ref], detector=det, interleave=False)
    diag = det.diagnostics()
    assert ev == [] and diag["stream_breaks"] == 1 and diag["passes_dropped_at_break"] == 1, diag
    assert diag["passes_rejected"] == 2        # the dropped pass and the incomplete reopened one
    assert any("stream break" in r.getMessage() and "1 pass(es) in progress" in r.getMessage()
               for r in caplog.records)


def test_odometer_reset_starts_a_fresh_stream(syn_ref):
    """The odometer restarts from 0 at chainage 850 (stamps continuous). Clamped to its old
    maximum it would stand still for 150 m; as a break the bridge is found on the new odometer."""
    d = make_drive(speed_mps=12.0, gps_offset_m=-7.0, seed=23, start_c=700.0)
    t_reset = int(np.interp(850.0, d.chainage_m, d.t_ns))
    batches = []
    for b in d.batches:
        if b.topic == TOPIC_ODOM:
            dist = b.values["distance_m"].copy()
            after = b.stamp_ns >= t_reset
            dist[after] -= 150.0
            b = _Batch(b.topic, b.kind, b.stamp_ns, {"distance_m": dist, "speed_mps": b.values["speed_mps"]})
        batches.append(b)
    det = Detector([syn_ref], align=ncc_align)
    ev = detect_batches(batches, [syn_ref], detector=det)
    diag = det.diagnostics()
    assert diag["stream_breaks"] == 1 and "odometer went back" in diag["last_break_reason"], diag
    err = errors(d, ev)
    assert set(err) == {"entry", "exit"} and max(map(abs, err.values())) < 0.05, err
    assert ev[0].odom_m == pytest.approx(1000.0 - 850.0, abs=0.05)
    det_off = Detector([syn_ref], DetectorConfig(break_odom_drop_m=0.0), align=ncc_align)
    detect_batches(batches, [syn_ref], detector=det_off)
    assert det_off.diagnostics()["odom_backwards_clamped"] > 1000 and det_off.diagnostics()["stream_breaks"] == 0


def _two_drives(gps_after=True, end2_c=1100.0):
    """Two passes of the bridge, the odometer restarting from 0 between them (stamps continuous:
    the vehicle's next drive), the reset 1 s after the first drive's last sample."""
    d1 = make_drive(speed_mps=12.0, gps_offset_m=-6.0, seed=31, start_c=940.0, end_c=1100.0)
    d2 = make_drive(speed_mps=11.0, gps_offset_m=4.0, seed=32, start_c=930.0, end_c=end2_c,
                    t0_ns=int(d1.t_ns[-1]) + 1_000_000_000)
    second = d2.batches if gps_after else [b for b in d2.batches if b.topic != TOPIC_GPS]
    return d1, d2, d1.batches + second


def _per_topic(batches, order):
    """Each topic in one batch, the topics in ``order``: a live node's backlog (odometry first)."""
    out = []
    for topic in order:
        bs = [b for b in batches if b.topic == topic]
        vals = {k: np.concatenate([b.values[k] for b in bs]) for k in bs[0].values}
        out.append(_Batch(topic, bs[0].kind, np.concatenate([b.stamp_ns for b in bs]), vals))
    return out


def test_odometer_reset_between_passes_keeps_both_whatever_the_topic_order(syn_ref):
    """Soak pass 79: a backlog held the end of one drive and the start of the next, the odometer's
    reset arriving before the IMU samples that precede it. The samples stamped before the reset
    still belong to the first drive, those after it to the second: both passes give the events
    they give alone, in any topic order, chunking or slicing (live and offline alike)."""
    d1, d2, both = _two_drives()
    alone = [e.to_json() for d in (d1, d2) for e in run(d, [syn_ref])[0]]
    assert len(alone) == 4
    variants = {
        "live backlog, odometry first": (_per_topic(both, [TOPIC_ODOM, TOPIC_GPS, TOPIC_FRONT, TOPIC_REAR]), False),
        "one batch per topic, GPS first": (_per_topic(both, [TOPIC_GPS, TOPIC_ODOM, TOPIC_FRONT, TOPIC_REAR]), False),
        "IMUs first": (_per_topic(both, [TOPIC_REAR, TOPIC_FRONT, TOPIC_GPS, TOPIC_ODOM]), False),
        "offline slices": (both, True),
        "random chunks, other order": (_reorder_topics(_random_chunks(both, 5),
                                                       [TOPIC_ODOM, TOPIC_REAR, TOPIC_FRONT, TOPIC_GPS]), False),
    }
    for name, (batches, inter) in variants.items():
        det = Detector([syn_ref], align=ncc_align)
        got = [e.to_json() for e in detect_batches(batches, [syn_ref], detector=det, interleave=inter)]
        diag = det.diagnostics()
        assert got == alone, (name, diag)
        assert diag["stream_breaks"] == 1 and "odometer went back" in diag["last_break_reason"], (name, diag)
        assert diag["streams_lagging"] == 0 and diag["streams_silent_at_break"] == 0, (name, diag)


def test_stream_silent_after_a_reset_is_not_waited_for_beyond_break_wait_s(syn_ref):
    """GPS stops at the odometer reset: the first drive's passes are decided once the other
    streams are ``break_wait_s`` past the reset (GPS counted as silent), not held to the end."""
    d1, d2, both = _two_drives(gps_after=False, end2_c=1400.0)
    t_reset = int(d2.t_ns[0])
    det = Detector([syn_ref], align=ncc_align)
    early = []
    for b in both:   # one-second batches, all topics, in time order
        if b.topic == TOPIC_ODOM:
            got = det.feed_odom(b.stamp_ns, b.values["distance_m"], b.values["speed_mps"])
        elif b.topic == TOPIC_GPS:
            got = det.feed_gps(b.stamp_ns, b.values["latitude_deg"], b.values["longitude_deg"])
        else:
            got = det.feed_imu("front" if b.topic == TOPIC_FRONT else "rear", b.stamp_ns, b.values["acc_z_mps2"])
        early += [(int(b.stamp_ns[-1]), e) for e in got]
    diag = det.diagnostics()
    assert diag["streams_silent_at_break"] == 1 and diag["streams_lagging"] == 0, diag
    first = [e.to_json() for e in run(d1, [syn_ref])[0]]
    assert [e.to_json() for _, e in early] == first
    wait_ns = int(DetectorConfig().break_wait_s * 1e9)
    assert all(t_reset + wait_ns < t <= t_reset + wait_ns + 2_000_000_000 for t, _ in early), \
        [(t - t_reset) / 1e9 for t, _ in early]


def test_long_hole_is_a_break_gps_dropout_is_not(syn_ref):
    """3 s without any message (sensors restarted) is a stream break; 3 s without GPS only is a
    GPS dropout (dead reckoning), not a break."""
    d = make_drive(speed_mps=12.0, gps_offset_m=5.0, seed=24, start_c=700.0)
    t_a, t_b = (int(np.interp(c, d.chainage_m, d.t_ns)) for c in (800.0, 836.0))

    def cut(topics):
        out = []
        for b in d.batches:
            if b.topic in topics:
                keep = (b.stamp_ns < t_a) | (b.stamp_ns >= t_b)
                b = _Batch(b.topic, b.kind, b.stamp_ns[keep], {k: v[keep] for k, v in b.values.items()})
            out.append(b)
        return out

    det = Detector([syn_ref], align=ncc_align)
    ev = detect_batches(cut({TOPIC_FRONT, TOPIC_REAR, TOPIC_ODOM, TOPIC_GPS}), [syn_ref], detector=det)
    diag = det.diagnostics()
    assert diag["stream_breaks"] == 1 and "stamps jumped ahead by 3.0" in diag["last_break_reason"], diag
    assert max(map(abs, errors(d, ev).values())) < 0.05 and len(ev) == 2
    det = Detector([syn_ref], align=ncc_align)
    ev = detect_batches(cut({TOPIC_GPS}), [syn_ref], detector=det)
    assert det.diagnostics()["stream_breaks"] == 0 and len(ev) == 2


def test_one_stream_alone_stepping_back_does_not_hold_the_others_forever(syn_ref):
    """Only the GPS clock steps back 10 s: the IMUs and odometry never jump, so after
    ``break_catchup_s`` of their stamps they are taken into the new stream (counted)."""
    d = make_drive(speed_mps=12.0, gps_offset_m=5.0, seed=25, start_c=700.0)
    t_jump = int(np.interp(750.0, d.chainage_m, d.t_ns))
    batches = []
    for b in d.batches:
        if b.topic == TOPIC_GPS:
            st = b.stamp_ns.copy()
            st[st >= t_jump] -= 10_000_000_000
            b = _Batch(b.topic, b.kind, st, b.values)
        batches.append(b)
    det = Detector([syn_ref], align=ncc_align)
    detect_batches(batches, [syn_ref], detector=det, interleave=False)
    diag = det.diagnostics()
    assert diag["stream_breaks"] == 1 and diag["streams_adopted_without_jump"] == 3, diag
    assert diag["streams_lagging"] == 0
    # everything after the adoption reached the new stream
    assert diag["front_samples_in"] == d.t_ns.size and diag["buffer_samples"] > 10_000


def test_prepare_warms_the_alignment_cache_for_each_reference(syn_ref):
    """Detector.prepare() computes the references' derived signals up front (the live node's
    start-up); a custom align function or a library beyond the cache is left alone."""
    from vbi_ros.alignment import ReferenceCache, shared_cache
    ref = synth_reference(make_drive(speed_mps=10.0, seed=1), bridge_id="PREP")
    assert Detector([ref]).reference_cache is shared_cache()      # one per process by default
    det = Detector([ref], reference_cache=ReferenceCache())
    assert ref not in det.reference_cache
    assert det.prepare() == 1
    assert ref in det.reference_cache
    assert Detector([ref], align=ncc_align).prepare() == 0


def test_a_registered_method_is_selected_by_align_method(syn_ref):
    """The alignment registry: a method registered under a name is what DetectorConfig.align_method
    selects through the default alignment (no ``align=`` callable); an unknown name is a counted,
    reasoned rejection."""
    from vbi_ros.alignment import register_method, unregister_method
    calls = []

    def fake(reference, window, config, cache=None):
        calls.append(config.method)
        return ncc_align(reference, window, config)

    register_method("test-fake", fake)
    try:
        d = make_drive(speed_mps=13.0, gps_offset_m=8.0, seed=2)
        ev, det = run(d, [syn_ref], DetectorConfig(align_method="test-fake"), align=None)
        assert calls and set(calls) == {"test-fake"}
        assert [e.event for e in ev] == ["entry", "exit"], det.diagnostics()
        assert max(abs(v) for v in errors(d, ev).values()) < 0.03
    finally:
        unregister_method("test-fake")
    ev, det = run(d, [syn_ref], DetectorConfig(align_method="test-fake"), align=None)
    assert ev == [] and "unknown alignment method 'test-fake'" in det.diagnostics()["last_reason"]


def test_align_section_reaches_the_alignment(tmp_path):
    """DetectorConfig.align: from a nested ``align:`` mapping or flat ``align.<name>`` keys (ROS
    parameters), and from detector.yaml; unknown names and wrong types are refused."""
    from vbi_ros.detector.config import load_detector_config
    cfg = DetectorConfig.from_dict({"align": {"fp_min_peak": 0.6}, "align.eq_max_evals": 10})
    assert cfg.align.fp_min_peak == 0.6 and cfg.align.eq_max_evals == 10
    assert cfg.align.fp_min_clarity == DetectorConfig().align.fp_min_clarity
    with pytest.raises(ValueError, match="unknown align parameter"):
        DetectorConfig.from_dict({"align": {"fp_min_peek": 0.6}})
    with pytest.raises(ValueError, match="align.lag_refine"):
        DetectorConfig.from_dict({"align.lag_refine": "yes"})
    p = tmp_path / "d.yaml"
    p.write_text("/**/detector_node:\n  ros__parameters:\n    imu_queue_depth: 10\n    search_m: 40.0\n"
                 "    align:\n      act_min_ratio: 2.0\n")
    cfg = load_detector_config(p)
    assert cfg.search_m == 40.0 and cfg.align.act_min_ratio == 2.0
    from vbi_ros.detector.decision import window_settings
    assert window_settings(cfg).params.act_min_ratio == 2.0     # what every pass's AlignConfig carries


def test_confidence_section_reaches_the_decision(syn_ref, tmp_path):
    """DetectorConfig.confidence: the confidence model's constants from a ``confidence:`` section
    or ``confidence.<name>`` keys, validated; the decision uses them (an abstention limit below
    every end's sigma turns the events into counted abstentions), live through reconfigure too."""
    from vbi_ros.detector.config import load_detector_config
    cfg = DetectorConfig.from_dict({"confidence": {"max_uncertainty_m": 0.2}, "confidence.min_event_score": 0.6})
    assert (cfg.confidence.max_uncertainty_m, cfg.confidence.min_event_score) == (0.2, 0.6)
    with pytest.raises(ValueError, match="unknown confidence parameter"):
        DetectorConfig.from_dict({"confidence.floor": 0.01})
    with pytest.raises(ValueError, match="detector.confidence.p_gross_base must be in"):
        DetectorConfig.from_dict({"confidence": {"p_gross_base": 1.5}})
    with pytest.raises(ValueError, match="detector.confidence.sigma_scale must be > 0"):
        DetectorConfig.from_dict({"confidence.sigma_scale": 0})
    p = tmp_path / "d.yaml"
    p.write_text("/**/detector_node:\n  ros__parameters:\n    confidence:\n      floor_m: 0.02\n")
    assert load_detector_config(p).confidence.floor_m == 0.02

    d = make_drive(speed_mps=13.0, gps_offset_m=8.0, seed=2)
    ev, det = run(d, [syn_ref], DetectorConfig(), align=None)
    assert [e.event for e in ev] == ["entry", "exit"], det.diagnostics()
    strict = DetectorConfig.from_dict({"confidence.max_uncertainty_m": 1e-4})
    ev, det = run(d, [syn_ref], strict, align=None)
    diag = det.diagnostics()
    assert ev == [] and diag["passes_abstained"] == 1 and "abstained" in diag["last_reason"], diag
    live = Detector([syn_ref])
    assert live.reconfigure({"confidence.max_uncertainty_m": 1e-4}).confidence.max_uncertainty_m == 1e-4
