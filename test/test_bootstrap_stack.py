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
