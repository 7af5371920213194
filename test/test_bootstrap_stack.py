"""Bootstrap when single passes do not resolve the ends: the stack of aligned passes, and the
classification of responses that are no deck (a culvert's joints on a smooth road)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vbi_ros.alignment.wheel_inputs import WindowSignals
from vbi_ros.bootstrap.bridge import NOT_CONFIRMED, TOO_FEW, _no_ends, response_length_vs_speed
from vbi_ros.bootstrap.consensus import PassInFrame
from vbi_ros.bootstrap.passes import BootstrapConfig, PassMeasurement
from vbi_ros.bootstrap.stack import PassStack

STEP = 0.01
ENTRY_SEED_M = 250.0          # the feature's position in the seed's metres


def _signals(x0: float, n: int, feature_at: float, sigma: float, rng) -> WindowSignals:
    x = x0 + STEP * np.arange(n)
    bump = np.exp(-0.5 * ((x - feature_at) / 0.2) ** 2)         # the common, road-fixed signal
    noise = [sigma * rng.standard_normal(n) for _ in range(5)]
    return WindowSignals(x0, STEP, *(bump + e for e in noise), np.full(n, 10.0), 10.0, 0.6)


def _stacked(sigmas, shifts, seed=3):
    """Passes whose odometers are offset by ``shifts`` from the seed's (seed: the first)."""
    rng = np.random.default_rng(seed)
    sigs, recs = [], []
    for i, (sig_noise, shift) in enumerate(zip(sigmas, shifts)):
        s = _signals(180.0 + shift - 0.37 * i, 14000, ENTRY_SEED_M + shift, sig_noise, rng)
        sigs.append(s)
        recs.append(PassInFrame(f"p{i}", "v", 10.0, 30.0, link="fingerprint", shift_m=shift, scale=1.0,
                                x0_m=s.x0_m))
    st = PassStack(sigs[0], (ENTRY_SEED_M - 10.0, ENTRY_SEED_M + 10.0))
    for s, r in zip(sigs, recs):
        assert st.add(s, r.own_from_seed(st.x))
    return st.signals()


def test_stack_maps_passes_into_the_seed_frame_and_averages_the_noise_down():
    n, sigma = 9, 0.5
    out = _stacked([sigma] * n, [0.0] + [17.3 * k - 40.0 for k in range(1, n)])
    x = out.x
    road = (np.abs(x - ENTRY_SEED_M) > 15.0) & (x > x[0] + 10) & (x < x[-1] - 10)
    assert float(np.std(out.du_env[road])) == pytest.approx(sigma / math.sqrt(n), rel=0.15)
    near = np.abs(x - ENTRY_SEED_M) < 1.0
    # the feature is where every pass has it, in the seed's metres, at full height
    assert float(x[near][np.argmax(out.du_entry[near])]) == pytest.approx(ENTRY_SEED_M, abs=0.1)
    assert float(np.max(out.du_entry[near])) == pytest.approx(1.0, abs=0.25)


def test_stack_weights_a_noisy_pass_down():
    sigmas = [0.2] * 5 + [5.0]
    out = _stacked(sigmas, [0.0, 3.0, -6.0, 9.5, 12.0, -2.5])
    x = out.x
    road = (np.abs(x - ENTRY_SEED_M) > 15.0) & (x > x[0] + 10) & (x < x[-1] - 10)
    # inverse-variance weights: ~ 1/sqrt(sum 1/sigma^2) (an unweighted mean would be ~0.85)
    expected = 1.0 / math.sqrt(sum(1.0 / s ** 2 for s in sigmas))
    assert float(np.std(out.du_env[road])) == pytest.approx(expected, rel=0.2)


def _responses(lengths_at_speed):
    out = []
    for i, (v, length) in enumerate(lengths_at_speed):
        m = PassMeasurement("X", f"p{i}", status="candidate", speed_mps=v)
        m.candidate = {"start_m": 100.0, "end_m": 100.0 + length}
        out.append((m, object()))
    return out


SPEEDS = (8.2, 9.5, 10.1, 11.6, 15.3, 15.4, 15.6, 18.3, 19.2, 19.8)


def test_a_response_that_lasts_a_time_is_no_deck():
    """The vehicle ringing after a culvert's joints: ~0.7 s at any speed, i.e. 4 m + 0.7 s x v
    (two passes where discovery cut it short); ends in no pass. Not a deck: "not confirmed"."""
    rng = np.random.default_rng(1)
    lengths = [4.0 + 0.7 * v + rng.normal(0, 0.8) for v in SPEEDS]
    lengths[8], lengths[9] = 4.6, 6.3
    resp = _responses(zip(SPEEDS, lengths))
    l0, tau, n = response_length_vs_speed(resp)
    # Theil-Sen: the two cut-short passes (high speed, high leverage) pull it up by ~2 m at most
    assert 2.0 < l0 < 8.0 and tau > 0.15 and n == 10
    entry, ref = _no_ends({}, resp, BootstrapConfig())
    assert ref is None and entry["status"] == NOT_CONFIRMED
    assert "no dynamic response of a deck" in entry["reason"]


def test_a_response_over_a_span_is_a_deck_whose_ends_need_more_passes():
    """A 30 m deck (plus the ringing after its exit): its ends resolved in no pass yet is "too
    few passes", not "not confirmed"."""
    rng = np.random.default_rng(2)
    resp = _responses((v, 30.0 + 0.3 * v + rng.normal(0, 1.0)) for v in SPEEDS)
    entry, ref = _no_ends({}, resp, BootstrapConfig())
    assert ref is None and entry["status"] == TOO_FEW
    assert entry["response_length_at_0_mps_m"] == pytest.approx(30.0, abs=3.0)


def _ends(mode: str, entry_u: float, exit_u: float, entry_m: float = 100.0):
    from vbi_ros.bootstrap.consensus import Ends
    return Ends(entry_m, entry_m + 35.5, entry_u, exit_u, mode, 10, 35.5, 0.01)


def test_an_unstable_stack_is_too_few_passes_naming_the_loose_end_not_a_rejected_deck():
    """Class B's 35.5 m deck (bench seed 0): stacked entry +-0.04 m, exit +-6 m; class A's 42.5 m
    deck: the stack's entry 2.35 m from the responses' start with a +-2.6 m jackknife. Both are
    decks whose ends need more passes ("too few passes"), not "not confirmed"."""
    from types import SimpleNamespace

    from vbi_ros.bootstrap.bridge import _ends_verdict

    cfg = BootstrapConfig()
    seed_ref = SimpleNamespace(window=SimpleNamespace(x0_m=0.0, x_end_m=500.0))
    status, why = _ends_verdict(_ends("stacked", 0.04, 6.0), (100.0, 135.0, {}), seed_ref, 10, cfg)
    assert status == TOO_FEW and "exit +-6.00 m" in why and "(entry +-0.04 m)" in why
    status, why = _ends_verdict(_ends("stacked", 2.6, 0.12, entry_m=97.65), (100.0, 135.0, {}), seed_ref, 10, cfg)
    assert status == TOO_FEW and "entry +-2.60 m" in why
    # the same entry from linked passes' own kinks, each resolved: a kink metres off where the
    # responses start is not this deck's end
    status, why = _ends_verdict(_ends("linked", 0.03, 0.03, entry_m=97.65), (100.0, 135.0, {}), seed_ref, 10, cfg)
    assert status == NOT_CONFIRMED and "from where the passes' bridge response starts" in why
    # a NaN uncertainty is no uncertainty: never a reference
    status, _ = _ends_verdict(_ends("linked", math.nan, 0.03), (100.0, 135.0, {}), seed_ref, 10, cfg)
    assert status == TOO_FEW
    assert _ends_verdict(_ends("stacked", 0.04, 0.13), (100.0, 135.0, {}), seed_ref, 10, cfg) is None


def _exit_under_vibration(amp: float, lam_m: float, exit_m: float = 50.0, theta: float = 1.5e-4) -> WindowSignals:
    """du near a deck's exit on a rough road: the support's kink (-theta x distance to it) under
    the deck's own vibration, zero at the support and growing into the span (amp x s x
    sin(2 pi s / lam)), sensor noise; filtered as :func:`window_signals` filters (6 Hz at 10 m/s)."""
    from vbi_ros.dsp.fingerprint import highpass_gain

    x = np.arange(0.0, 80.0, STEP)
    s = exit_m - x
    du = np.where((s > 0) & (s < 30.0), -theta * s + amp * s * np.sin(2 * np.pi * s / lam_m), 0.0)
    du = du + 2e-6 * np.random.default_rng(1).standard_normal(x.size)
    cpm = 0.6
    f = np.fft.rfftfreq(2 * x.size, STEP)
    filt = {k: np.fft.irfft(np.fft.rfft(du, 2 * x.size) * highpass_gain(f, cpm, k), 2 * x.size)[:x.size]
            for k in ("zero", "causal", "anticausal")}
    return WindowSignals(0.0, STEP, np.zeros_like(x), filt["zero"], filt["zero"], filt["causal"], filt["anticausal"],
                         np.full(x.size, 10.0), 10.0, cpm)


@pytest.mark.parametrize("amp, lam_m", [(5e-4, 1.2), (1e-3, 2.0), (2e-3, 1.5)])
def test_scan_finds_the_exit_support_under_the_decks_vibration(amp, lam_m):
    """One kink fit over metres of candidates takes a lobe of the vibration 1.5-2 m inside the
    deck for the exit (as the stacks of class A's 42.5 m and class B's 35.5 m decks did); fitted
    on each candidate's own interval, the only sharp kink with a quiet road side is the support."""
    from vbi_ros.alignment import AlignConfig
    from vbi_ros.alignment.kinks import kink_fit
    from vbi_ros.bootstrap.stack import scan_end

    sig, acfg = _exit_under_vibration(amp, lam_m), AlignConfig()
    assert kink_fit(sig, "exit", 49.2, 2.0, acfg.params).position_m < 49.0      # the failure scanned away
    f = scan_end(sig, "exit", 49.2, acfg, 3.0, 2.0)
    assert f is not None and f.position_m == pytest.approx(50.0, abs=0.03)
    assert f.slope_jump < 0
    # a rival kink of nearly the same sharpness makes the end ambiguous: none
    assert scan_end(sig, "exit", 49.2, acfg, 3.0, 1e6) is None
