"""Alignment (vbi_ros.alignment and its parts): physics of the inversion, synthetic signals with
known kinks and shifts, simulated passes with known truth, the independent simulator's drives,
and bad input."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vbi_ros.dsp import fingerprint as fp
from vbi_ros.alignment import AlignConfig, AlignParams, align_window, span_energy_ratio, window_signals
from vbi_ros.dsp.transient import kink_profile, onset_fit
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

STEP = 0.01
V = VehicleParams()


# ------------------------------------------------------------------------------------------
# transfer function and inversion
# ------------------------------------------------------------------------------------------
def test_transfer_limits_and_hop_resonance():
    """High frequency: the unsprung mass is driven through its tyre alone, a = (k_u/m_u) u;
    low frequency: the whole vehicle follows the road, a = -w^2 u; the axle-hop resonance sits
    at the 4-DOF undamped frequency (10.21 Hz, issue 2)."""
    H = fp.axle_transfer(V, 2 * np.pi * np.array([500.0]))[0]
    assert H[0, 0].real == pytest.approx(V.tyre_stiffness_front_npm / V.axle_mass_front_kg, rel=0.02)
    assert abs(H[0, 1]) < 1e-3 * abs(H[0, 0])
    w = 2 * np.pi * 0.05
    Hl = fp.axle_transfer(V, np.array([w]))[0]
    assert (Hl[0, 0] + Hl[0, 1]).real == pytest.approx(-w * w, rel=0.02)
    f = np.linspace(8.0, 12.0, 4001)
    mag = np.abs(fp.axle_transfer(V, 2 * np.pi * f)[:, 0, 0])
    assert f[np.argmax(mag)] == pytest.approx(10.21, abs=0.05)


def _forward(u1, u2, dt):
    """Accelerations of the half-car for wheel inputs u1(t), u2(t) (FFT, periodic)."""
    n = len(u1)
    f = np.fft.rfftfreq(n, dt)
    H = fp.axle_transfer(V, 2 * np.pi * f)
    U = np.vstack([np.fft.rfft(u1), np.fft.rfft(u2)])
    A = np.einsum("kij,jk->ik", H, U)
    return np.fft.irfft(A[0], n), np.fft.irfft(A[1], n)


def _road(n, step, seed, lo=0.05, hi=5.0, rms=2e-3):
    rng = np.random.default_rng(seed)
    r = fp.bandpass(rng.normal(size=n), step, lo, hi)
    return r / r.std() * rms


def test_deconvolution_recovers_inputs_and_cancels_the_road():
    """Forward-simulate a road under both wheels (rear = front one wheelbase later), invert:
    u_1 is the road (within 1 % in 0.5-5 cycles/m) and u_1 - u_2 at the same position is ~0."""
    v, L, dt = 15.0, 3.75, 0.001      # wheelbase = 250 samples exactly
    n = 24000
    t = np.arange(n) * dt
    xf = v * t
    road = _road(n + 2000, v * dt, 1)
    xr = np.arange(n + 2000) * v * dt - 20.0
    u1 = np.interp(xf, xr, road)
    u2 = np.interp(xf - L, xr, road)
    a1, a2 = _forward(u1, u2, dt)
    (r1, r2), = fp.deconvolve_time(a1, a2, dt, V, ((0.5, "zero"),))
    core = slice(4000, n - 4000)
    b1 = fp.bandpass(r1, v * dt, 0.5, 5.0)[core]
    t1 = fp.bandpass(u1, v * dt, 0.5, 5.0)[core]
    assert np.std(b1 - t1) < 0.01 * np.std(t1)
    k = int(round(L / (v * dt)))
    du = fp.bandpass(r1[:-k] - r2[k:], v * dt, 0.5, 5.0)
    assert np.std(du[4000:-4000]) < 0.01 * np.std(t1)


def test_causal_highpass_keeps_the_past_clean():
    """A causal high-pass leaves the road before a step (bridge entry) nearly untouched (only
    the sampled filter's ringing, < 1e-3 of the step 10 cm away), the anti-causal one the road
    after it; the zero-phase filter smears the step over metres (> 5 %% at 0.5 m)."""
    n = 4096
    x = np.zeros(n)
    x[2000:] = 1.0
    f = np.fft.rfftfreq(4 * n, STEP)

    def filt(sig, kind):
        return np.fft.irfft(np.fft.rfft(sig, 4 * n) * fp.highpass_gain(f, 0.5, kind), 4 * n)[:n]

    yc = filt(x, "causal")
    ya = filt(x - 1.0, "anticausal")
    yz = filt(x - 0.5, "zero")
    assert np.max(np.abs(yc[1000:1990])) < 1e-3
    assert np.max(np.abs(ya[2010:3000])) < 1e-3
    assert abs(yz[1950] - yz[1000]) > 0.05
    with pytest.raises(ValueError, match="kind"):
        fp.highpass_gain(f, 0.5, "acausal")


# ------------------------------------------------------------------------------------------
# kink fit and fingerprint on synthetic signals
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("side", ["entry", "exit"])
def test_kink_fit_finds_a_sub_grid_kink(side):
    """du = theta*(distance into the bridge) from an off-grid kink at 52.347 m, high-passed like
    the real signal, plus noise: the fit lands within 1.5 cm."""
    rng = np.random.default_rng(3)
    n = 10000
    x0 = 5.0
    x = x0 + STEP * np.arange(n)
    xk = 52.347
    s = (x - xk) if side == "entry" else (xk - x)
    sgn = 1.0 if side == "entry" else -1.0     # du rises into the bridge at the entry, falls at the exit
    du = sgn * np.where(s > 0, 2e-4 * s + 3e-5 * s ** 2 * np.sin(x), 0.0) + rng.normal(0, 2e-6, n)
    kind = "causal" if side == "entry" else "anticausal"
    hp = 0.4
    f = np.fft.rfftfreq(4 * n, STEP)
    base = du - (du[0] if side == "entry" else du[-1])
    duf = np.fft.irfft(np.fft.rfft(base, 4 * n) * fp.highpass_gain(f, hp, kind), 4 * n)[:n]
    fit = onset_fit(duf, x0, STEP, xk + 0.3, side, highpass_cpm=hp, highpass_kind=kind,
                    search_m=0.8, before_m=1.5, after_m=0.5, order=3, degree=2)
    assert fit is not None
    assert fit.position_m == pytest.approx(xk, abs=0.015)
    assert np.sign(fit.slope_jump) == (1 if side == "entry" else -1)
    assert kink_profile(duf, x0, STEP, x[5], side, search_m=0.8) is None   # leaves the data


def test_fingerprint_shift_recovers_a_known_shift_and_rejects_another_road():
    n = 15000
    ref = _road(n, STEP, 7)
    shift = 7.23
    k = int(round(shift / STEP))
    test = np.roll(ref, k)[2000:] + _road(n, STEP, 8, rms=2e-4)[2000:]
    res = fp.fingerprint_shift(test, 20.0, ref, 0.0, STEP, search=(-10, 40))
    # test[i] (at x = 20 + i*step) = ref[i + 2000 - k] (at x = (i + 2000 - k) * step):
    expected = 20.0 - (2000 - k) * STEP
    assert res.shift_m == pytest.approx(expected, abs=0.01)
    assert res.peak > 0.95 and res.clarity > 1.5
    other = fp.fingerprint_shift(_road(n, STEP, 9)[2000:], 20.0, ref, 0.0, STEP, search=(-10, 40))
    assert other.peak < 0.5


# ------------------------------------------------------------------------------------------
# simulated passes (the project's simulator) through the detector's own gridding
# ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Ref:
    bridge_id: str
    window: DistanceWindow
    entry_m: float
    exit_m: float
    ends_source: str = "surveyed"
    speed_mps: float = 10.0

    @property
    def span_m(self) -> float:
        return self.exit_m - self.entry_m


def _pass(speed, road, *, noise_pct=None, sigma=None, seed=0, wander=0.0, bridge=True, span=30.0):
    from vbi_ros.detector.offline import gridded_batches
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    from vbi_ros.suites.real_world import drive_batches, surveyed_ends_odom

    imu = {"noise_pct": noise_pct, "sigma_mps2": sigma}
    d = {"seed": seed, "start_m": -110.0, "end_m": span + 90.0, "speed": float(speed), "wander_m": wander,
         "road": road, "sensors": {"imu": imu},
         "bridges": [{"bridge_id": "P", "span_m": span, "n_elements": int(span // 2)}] if bridge else []}
    drive = simulate(scenario_from_dict(d))
    grid = gridded_batches(drive_batches(drive)).grid
    ends = surveyed_ends_odom(drive).get("P", (110.0, 110.0 + span))
    return grid, ends


def _align(ref_pass, test_pass, gps_err=8.0, **extra):
    (rg, (re, rx)), (tg, (te, tx)) = ref_pass, test_pass
    ref = _Ref("P", rg.slice_m(re - 50, rx + 50), re, rx)
    pred = te + gps_err
    win = tg.slice_m(pred - 50, pred + (rx - re) + 50)
    cfg = AlignConfig(prior_shift_m=pred - re, params=AlignParams(**extra))
    return align_window(ref, win, cfg), te, tx


@pytest.fixture(scope="module")
def smooth_ref():
    return _pass(10.0, {"type": "smooth"}, noise_pct=1.0, seed=1)


@pytest.fixture(scope="module")
def rough_ref():
    return _pass(10.0, {"type": "iso", "class": "A", "seed": 5}, sigma=0.01, seed=2)


@pytest.mark.parametrize("speed,noise", [(13.0, 2.5), (20.0, 5.0)])
def test_smooth_road_ends_within_10_cm(smooth_ref, speed, noise):
    al, te, tx = _align(smooth_ref, _pass(speed, {"type": "smooth"}, noise_pct=noise, seed=3))
    assert al.ok, al.reason
    assert al.method == "transient"
    assert abs(al.entry_m - te) < 0.10 and abs(al.exit_m - tx) < 0.10
    assert 0.5 <= al.score <= 1.0


def test_rough_road_with_wander_uses_the_fingerprint(rough_ref):
    test = _pass(16.0, {"type": "iso", "class": "A", "seed": 5}, sigma=0.01, seed=4, wander=0.2)
    al, te, tx = _align(rough_ref, test, gps_err=-12.0)
    assert al.ok, al.reason
    assert al.method == "fingerprint+transient"     # the road matches and the kinks confirm it
    assert al.details["fp_ok"] and al.details["fp_strong"] and al.details["tr_ok"]
    assert abs(al.entry_m - te) < 0.15 and abs(al.exit_m - tx) < 0.15
    assert al.details["fp_peak"] > 0.6


def test_resurfaced_road_falls_back_to_the_bridge_transient(rough_ref):
    test = _pass(15.0, {"type": "iso", "class": "A", "seed": 905}, sigma=0.01, seed=6)
    al, te, tx = _align(rough_ref, test)
    assert al.ok, al.reason
    assert al.method == "transient"          # the fingerprint of another road must not decide
    assert not al.details["fp_ok"]
    assert abs(al.entry_m - te) < 0.3 and abs(al.exit_m - tx) < 0.3


@pytest.mark.parametrize("road_seed", [5, 77])
def test_no_event_when_the_pass_does_not_cross_the_bridge(rough_ref, road_seed):
    """GPS says the bridge is here but the pass crosses none: on another road (seed 77) nothing
    matches; on the same road with the bridge gone (seed 5) the road fingerprint matches
    perfectly (a strong fingerprint decides alone): the ends where the bridge was."""
    test = _pass(12.0, {"type": "iso", "class": "A", "seed": road_seed}, sigma=0.01, seed=7, bridge=False)
    al, te, tx = _align(rough_ref, test)
    if road_seed == 77:
        assert not al.ok and al.reason
        assert not al.details["fp_ok"] and not al.details["env_ok"]
    else:
        assert al.ok, al.reason
        assert al.method == "fingerprint" and al.details["fp_strong"] and not al.details["tr_ok"]
        assert abs(al.entry_m - te) < 0.1 and abs(al.exit_m - tx) < 0.1


def test_span_energy_ratio_separates_bridge_from_road(rough_ref):
    grid, (e, x) = rough_ref
    w = grid.slice_m(e - 50, x + 50)
    sig = window_signals(w, 3.75, V, AlignParams())
    assert span_energy_ratio(sig, e, x) > 2.0
    assert span_energy_ratio(sig, e - 40.0, x - 40.0) < 1.4 or np.isnan(span_energy_ratio(sig, e - 40.0, x - 40.0))


# ------------------------------------------------------------------------------------------
# the independent simulator's drives (shared reference data)
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ref_name,test_name", [
    ("smooth_ref_v10_X1", "smooth_v13_X2.5_gps+8"),
    ("roadA2D_ref_v10", "roadA2D_v16_wander0.15_gps-12"),
])
def test_independent_simulator_drives(reference_data, ref_name, test_name):
    from vbi_ros.detector.offline import gridded_pass

    drives = reference_data / "drives"
    rt = json.loads((drives / f"{ref_name}.truth.json").read_text())
    tt = json.loads((drives / f"{test_name}.truth.json").read_text())
    rg = gridded_pass(drives / ref_name).grid
    tg = gridded_pass(drives / test_name).grid
    re, rx = rt["entry_odom_m"], rt["exit_odom_m"]
    ref = _Ref("P", rg.slice_m(re - 50, rx + 50), re, rx)
    te, tx = tt["entry_odom_m"], tt["exit_odom_m"]
    gps = tt["spec"]["gps_offset_m"]
    pred = te - gps   # GPS ahead by +offset: it shows the entry that much early
    win = tg.slice_m(min(te, pred) - 50, max(te, pred) + 30 + 50)
    al = align_window(ref, win, AlignConfig(prior_shift_m=pred - re))
    assert al.ok, al.reason
    assert abs(al.entry_m - te) < 0.10 and abs(al.exit_m - tx) < 0.10


# ------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------
def test_bad_input_gives_reasons_not_crashes(smooth_ref):
    grid, (e, x) = smooth_ref
    ref = _Ref("P", grid.slice_m(e - 50, x + 50), e, x)
    w = grid.slice_m(e - 50, x + 50)
    al = align_window(ref, w, AlignConfig(method="nonsense"))
    assert not al.ok and "unknown alignment method" in al.reason
    front = np.array(w.front_mps2, float)
    front[100:800] = np.nan
    holes = DistanceWindow(w.x0_m, w.step_m, front, w.rear_mps2, w.speed_mps, w.stamp_ns)
    al = align_window(ref, holes, AlignConfig())
    assert not al.ok and "missing" in al.reason
    coarse = DistanceWindow(w.x0_m, 0.02, w.front_mps2[::2], w.rear_mps2[::2], w.speed_mps[::2], w.stamp_ns[::2])
    al = align_window(ref, coarse, AlignConfig())
    assert not al.ok and "grid step" in al.reason
    tiny = w.slice_m(e, e + 5.0)
    al = align_window(ref, tiny, AlignConfig())
    assert not al.ok and al.reason


# ------------------------------------------------------------------------------------------
# choice among the kink candidates of the different coarse guesses
# ------------------------------------------------------------------------------------------
class _RefEnds:
    entry_m, exit_m = 100.0, 130.0


def _cand(src, shift, sharp_e, sharp_x, single=False):
    from vbi_ros.dsp.transient import OnsetFit
    e = OnsetFit(100.0 + shift, 1e-3, sharp_e, 0.01, 1.0)
    x = OnsetFit(130.0 + shift, float("nan") if single else -1e-3, sharp_x, 0.01, 1.0)
    return (src, {"entry": e, "exit": x}, single, {})


def test_pick_candidate_rejects_contradictions_and_uncorroborated_single_ends():
    """Rival kink pairs 2.8 m apart, both resolved: no answer (ok=False); a resolved pair against
    unresolved ones wins; a single end needs a fingerprint or a strong envelope at its shift;
    a pair outranks a single end; one cluster of agreeing candidates is taken as is."""
    from vbi_ros.alignment.decision import pick_candidate
    from vbi_ros.dsp.fingerprint import FingerprintResult
    p = AlignParams()
    weak_env = FingerprintResult(2.7, 0.5, 0.2, 60.0)
    strong_env = FingerprintResult(2.7, 0.9, 0.2, 60.0)
    both = [_cand("envelope", 2.78, 0.03, 0.02), _cand("envelope-2.0", -0.01, 0.014, 0.05)]
    fits, why, _ = pick_candidate(both, _RefEnds, None, weak_env, p)
    assert fits is None and "contradicting" in why
    # the fingerprint confirms one of them
    fits, _, _ = pick_candidate(both, _RefEnds, 0.05, weak_env, p)
    assert fits is both[1][1]
    # a resolved pair against an unresolved one (an end forced by the pairing)
    mixed = [_cand("envelope", 2.78, 0.001, 0.04), _cand("envelope-2.0", -0.01, 0.014, 0.05)]
    fits, _, _ = pick_candidate(mixed, _RefEnds, None, weak_env, p)
    assert fits is mixed[1][1]
    # single ends
    single = [_cand("envelope", 2.94, 0.06, 0.06, single=True)]
    fits, why, _ = pick_candidate(single, _RefEnds, None, weak_env, p)
    assert fits is None and "not corroborated" in why
    fits, _, _ = pick_candidate(single, _RefEnds, None, strong_env, p)
    assert fits is single[0][1]
    fits, _, _ = pick_candidate(single, _RefEnds, 2.9, weak_env, p)
    assert fits is single[0][1]
    pair_and_single = single + [_cand("envelope-2.0", -0.01, 0.014, 0.05)]
    fits, _, _ = pick_candidate(pair_and_single, _RefEnds, None, strong_env, p)
    assert fits is pair_and_single[1][1]
    agree = [_cand("envelope", 0.01, 0.03, 0.02), _cand("envelope-1.0", 0.02, 0.04, 0.02)]
    fits, _, _ = pick_candidate(agree, _RefEnds, None, weak_env, p)
    assert fits is agree[0][1]


def test_an_unresolved_kink_pair_against_resolved_kinks_elsewhere_is_ambiguous():
    """Envelope suite seed 21, resurfaced (light truck, new ISO B road, no fingerprint): the only
    pair had an exit kink of sharpness -0.001 (no minimum) and lay 2.0 m off, while sharp single
    kinks stood at +1.96 and -2.07 m -- both ends 2.0 m off at score 0.94. Such a pair no longer
    wins by rank; alone, beside agreeing kinks, or with a fingerprint it still does."""
    from vbi_ros.alignment.decision import pick_candidate
    from vbi_ros.dsp.fingerprint import FingerprintResult
    p = AlignParams()
    env = FingerprintResult(0.6, 0.95, 0.2, 60.0)
    weak_pair = _cand("envelope+2.0", 1.98, 0.0386, -0.0011)
    cands = [_cand("envelope+1.0", 1.96, 0.07, 0.07, single=True),
             _cand("envelope-2.0", -2.07, 0.039, 0.04, single=True), weak_pair]
    fits, why, _ = pick_candidate(cands, _RefEnds, None, env, p)
    assert fits is None and "unresolved kink pair against resolved kinks elsewhere" in why
    fits, _, _ = pick_candidate([weak_pair], _RefEnds, None, env, p)
    assert fits is weak_pair[1]
    fits, _, _ = pick_candidate(cands[:1] + [weak_pair], _RefEnds, None, env, p)   # the sharp kink agrees
    assert fits is weak_pair[1]
    fits, _, _ = pick_candidate(cands, _RefEnds, 1.9, env, p)                    # an accepted fingerprint
    assert fits is weak_pair[1]


def test_a_kink_pair_refused_only_by_the_activity_check_weighs_against_the_chosen_one():
    """Envelope suite seed 43, resurfaced (light truck, 8.4 m/s, new ISO A road, no fingerprint):
    the true pair read an exit activity ratio of 1.27 (< 1.5) and was refused, while a pair
    1.17 m early (weaker kink 0.017 against the true pair's 0.012) passed and was emitted at
    score 0.94. A refused pair the chosen one does not dominate (3x as sharp) now leaves the pass
    ambiguous unless the bridge envelope lies nearer the chosen pair; a dominated one, one in
    the same place, or a fingerprint leave the choice as is."""
    from vbi_ros.alignment.decision import pick_candidate
    from vbi_ros.dsp.fingerprint import FingerprintResult
    p = AlignParams()
    env = FingerprintResult(-0.2, 0.9, 0.28, 60.0)
    chosen = [_cand("envelope-1.0", -1.17, 0.0173, 0.0231)]
    true_pair = _cand("envelope+1.0", 0.07, 0.0201, 0.0122)[:2]
    fits, why, _ = pick_candidate(chosen, _RefEnds, None, env, p, [true_pair])
    assert fits is None and "failed only the activity check" in why
    dominated = _cand("envelope+1.0", 0.07, 0.02, 0.005)[:2]              # 0.0173 >= 3 x 0.005
    same_place = _cand("envelope", -1.10, 0.03, 0.03)[:2]
    unresolved = _cand("envelope", 0.07, 0.03, -0.002)[:2]
    for refused in ([dominated], [same_place], [unresolved], []):
        fits, _, _ = pick_candidate(chosen, _RefEnds, None, env, p, refused)
        assert fits is chosen[0][1]
    fits, _, _ = pick_candidate(chosen, _RefEnds, -1.2, env, p, [true_pair])  # an accepted fingerprint
    assert fits is chosen[0][1]
    # the bridge envelope breaks the tie: nearer the chosen pair it keeps it; too weak, it cannot
    fits, _, _ = pick_candidate(chosen, _RefEnds, None, FingerprintResult(-1.0, 0.9, 0.28, 60.0), p, [true_pair])
    assert fits is chosen[0][1]
    fits, why, _ = pick_candidate(chosen, _RefEnds, None, FingerprintResult(-1.0, 0.3, 0.28, 60.0), p, [true_pair])
    assert fits is None and "activity check" in why


def test_a_snippets_fingerprint_decides_alone_only_clear_of_chance_peaks():
    """A snippet has few independent road samples: its chance peaks run high (resurfaced
    snippets on the envelope bench: up to 0.62), but their rivals stay close (clarity <= 1.58).
    Alone it decides at peak 0.65 and clarity 1.6, or lower peaks at higher clarity."""
    from vbi_ros.alignment.hybrid import _snippet_fingerprint_stands_alone as alone
    from vbi_ros.dsp.fingerprint import FingerprintResult
    p = AlignParams()

    def peak_at(peak, clarity):
        return FingerprintResult(0.0, peak, peak / clarity, 30.0)

    for peak, clarity in ((0.65, 1.61), (0.71, 2.2), (0.60, 1.72), (0.56, 1.9), (0.95, 1.61)):
        assert alone(peak_at(peak, clarity), p), (peak, clarity)
    for peak, clarity in ((0.62, 1.47), (0.59, 1.53), (0.57, 1.58), (0.60, 1.68), (0.54, 3.0), (0.95, 1.55)):
        assert not alone(peak_at(peak, clarity), p), (peak, clarity)


@pytest.mark.parametrize("seed", [3, 4])
def test_patched_road_never_gives_a_wrong_event(seed):
    """Class B/C patches laid since the reference pass (suite scenario ``patched``): these seeds
    once gave events 2.9 / 3.4 m off (a single kink at a patch edge, a kink pair inside the
    bridge found around an envelope guess 3 m off). Every event must now lie within 0.3 m of
    the truth, or there is none."""
    from vbi_ros.suites import real_world as rw
    r = rw.run_case("patched", seed)
    assert r.false_events == 0
    for b in r.bridges:
        if b.detected:
            assert abs(b.entry_err_m) <= 0.3 and abs(b.exit_err_m) <= 0.3


def test_stop_and_go_before_the_bridge_keeps_the_odometer_scale():
    """Stop, creep and go before the bridge (suite scenario ``stop_and_go``, seed 5): the
    front/rear lag measured while accelerating once read as a 1.8 % odometer scale error,
    which stretched the window against the reference and destroyed the road fingerprint (no
    event). The lag is now measured on the steady-speed stretch only: the ends are found."""
    from vbi_ros.suites import real_world as rw
    r = rw.run_case("stop_and_go", 5)
    assert r.false_events == 0
    est = r.diagnostics["odometer_scale_error_est"]
    assert not (abs(est) > 0.005)          # nan (no steady stretch) or small: the truth is 0
    b = r.bridges[0]
    assert b.detected and abs(b.entry_err_m) <= 0.3 and abs(b.exit_err_m) <= 0.3
