"""Alignment on the kinds of pass issue 6's suite used to miss: axles that differ (the wheelbase
lag measured on the accelerations is biased, the one on the wheel inputs is not), a road
resurfaced or patched since the reference pass (no fingerprint: the bridge's own signal must
locate it). Physics against known values, and simulated drives against truth."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vbi_ros import alignment as A
from vbi_ros.dsp import fingerprint as fp
from vbi_ros.dsp.subtraction import wheelbase_residual_m
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

STEP = 0.01
V = VehicleParams()
MISMATCHED = dataclasses.replace(V, axle_mass_rear_kg=1.4 * V.axle_mass_rear_kg,
                                 tyre_stiffness_rear_npm=V.tyre_stiffness_rear_npm / 1.35)


def _window(vehicle: VehicleParams, extra_wheelbase_m: float, speed=12.0, n=16000, seed=5,
            road_rms_m=2e-3):
    """Half-car (Eqs. 1-4, FFT forward model) driven over one class-A-like road at constant
    speed, the rear wheel ``extra_wheelbase_m`` further back than the nominal wheelbase (as an
    odometer scale error or a wrong wheelbase makes it look); gridded like the detector does."""
    L = 3.75
    k = int(round(L / STEP))
    dt = STEP / speed
    m = n + k + 4000
    rng = np.random.default_rng(seed)
    # ISO 8608-like: displacement PSD ~ n^-2 (amplitude ~ 1/n), 0.05-10 cycles/m
    nr = m + 2000
    n_cpm = np.fft.rfftfreq(nr, STEP)
    spec = (rng.normal(size=n_cpm.size) + 1j * rng.normal(size=n_cpm.size)) / np.maximum(n_cpm, 0.05)
    spec[(n_cpm < 0.05) | (n_cpm > 10.0)] = 0.0
    road = np.fft.irfft(spec, nr)
    road *= road_rms_m / road.std()
    xr = (np.arange(m + 2000) - 1000) * STEP
    xf = np.arange(m) * STEP + 10.0
    u1 = np.interp(xf, xr, road)
    u2 = np.interp(xf - L - extra_wheelbase_m, xr, road)
    f = np.fft.rfftfreq(m, dt)
    H = fp.axle_transfer(vehicle, 2 * np.pi * f)
    a = np.einsum("kij,jk->ik", H, np.vstack([np.fft.rfft(u1), np.fft.rfft(u2)]))
    a1, a2 = np.fft.irfft(a[0], m), np.fft.irfft(a[1], m)
    i0 = 2000                                 # skip the periodic wrap-around
    s1 = a1[i0:i0 + n]
    s2 = a2[i0 + k:i0 + k + n]                # rear when the FRONT was a nominal wheelbase ahead
    t = (np.arange(n) * dt * 1e9).astype(np.int64)
    return DistanceWindow(xf[i0], STEP, s1, s2, np.full(n, speed), t)


def test_wheel_input_lag_is_unbiased_on_differing_axles():
    """A rear 4 cm further back shows as u_2(x) = u_1(x - 0.04): the wheel-input lag finds
    -0.040 m within 1 mm on axles 40 % / 35 % apart (with the right axle parameters), while the
    acceleration lag is lost or pulled off by the rear axle's different response."""
    p = A.AlignParams()
    for extra in (0.0, 0.04):
        w = _window(MISMATCHED, extra)
        lag, peak = A.wheel_input_lag_m(w, 3.75, MISMATCHED, p)
        assert peak > 0.99
        assert lag == pytest.approx(-extra, abs=1e-3)
        r_acc, _ = wheelbase_residual_m(w.front_mps2, w.rear_mps2, STEP)
        # the accelerations of differing axles do not line up: no peak, or a wrong one
        assert not (np.isfinite(r_acc) and abs(r_acc + extra) < 5e-3)
    # matched axles: both measures agree
    w = _window(V, 0.04)
    assert A.wheel_input_lag_m(w, 3.75, V, p)[0] == pytest.approx(-0.04, abs=1e-3)
    assert wheelbase_residual_m(w.front_mps2, w.rear_mps2, STEP)[0] == pytest.approx(-0.04, abs=3e-3)


def test_no_lag_is_measured_on_a_road_without_texture():
    """A lag needs a road to see: the same 4 cm defect on a road 1000x smoother than class A
    (a smooth deck approach, where the correlation is the body's, not the road's) gives no lag,
    so no odometer scale correction; on the class-A-like road it is measured."""
    p = A.AlignParams()
    assert A.wheel_input_lag_m(_window(V, 0.04, road_rms_m=2e-6), 3.75, V, p) == (
        pytest.approx(float("nan"), nan_ok=True), 0.0)
    assert A.wheel_input_lag_m(_window(V, 0.04), 3.75, V, p)[0] == pytest.approx(-0.04, abs=1e-3)


def test_shift_rear_and_rescale_are_exact_inverses_of_the_defects():
    """shift_rear(w, r) undoes S2(x) = S1(x + r); rescale_window(w, k) samples u = x0 + (w-x0) k."""
    w = _window(V, 0.04)
    fixed = A.shift_rear(w, -0.04)
    lag, _ = A.wheel_input_lag_m(fixed, 3.75, V, A.AlignParams())
    assert abs(lag) < 1e-3
    k = 1.01
    r = A.rescale_window(w, k)
    x = r.x_m[100:-100]
    src = w.x0_m + (x - w.x0_m) * k
    assert np.allclose(r.front_mps2[100:-100], np.interp(src, w.x_m, w.front_mps2))
    assert np.allclose(r.speed_mps, w.speed_mps[0] / k)


def _run(monkeypatch, name, seed):
    from vbi_ros.suites import real_world as rw

    seen = []
    orig = A.align_window

    def spy(ref, win, cfg, cache=None):
        al = orig(ref, win, cfg, cache)
        seen.append(al)
        return al

    monkeypatch.setattr(A, "align_window", spy)
    return rw.run_case(name, seed), seen


@pytest.mark.parametrize("name,seed", [("mismatched_axles", 11), ("resurfaced", 4), ("patched", 19)])
def test_formerly_missed_passes_are_detected_within_half_a_metre(monkeypatch, name, seed):
    """Seeds the 19:37 suite missed (biased lag on differing axles; an envelope 8.5 m / 16 m
    off on a new surface): both ends within 0.5 m of truth, no wrong event. (mismatched_axles
    11 was an issue-14 abstention: the fingerprint's shift and the reference span were compared
    with the kinks across the odometer-scale resampling, 0.37 m of frame, not of evidence.)"""
    res, seen = _run(monkeypatch, name, seed)
    assert res.false_events == 0, res.false_detail
    (b,) = res.bridges
    assert b.detected, b.reason
    assert abs(b.entry_err_m) <= 0.5 and abs(b.exit_err_m) <= 0.5
    (al,) = seen
    d = al.details
    # the road cancellation figures are published on every call
    assert np.isfinite(d["road_cancellation_db"]) and np.isfinite(d["road_cancellation_plain_db"])
    assert d["road_cancellation_db"] >= 20.0
    if name == "mismatched_axles":
        # plain D does not cancel the road on differing axles; the wheel inputs do
        assert d["road_cancellation_plain_db"] < d["road_cancellation_db"] - 15.0
        assert abs(d["lag_live_m"]) > 0.03          # the detector's rear re-shift was wrong
