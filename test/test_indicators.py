"""Bridge indicators on synthetic D with a known bridge frequency and energy."""
from __future__ import annotations

import json

import numpy as np
import pytest

from vbi_ros.dsp.indicators import (IndicatorConfig, bridge_indicators, combine_spectra,
                                    refine_peak)
from vbi_ros.dsp.window import DistanceWindow

SPAN_M = 30.0
ENTRY_M = 50.0
F1_HZ = 3.98


def synthetic_window(speed_mps: float, *, f1_hz: float = F1_HZ, amp: float = 0.2, noise: float = 0.0,
                     decel_mps2: float = 0.0, road: bool = True, seed: int = 0, phase: float = 0.3,
                     step_m: float = 0.01) -> DistanceWindow:
    """Front axle sees road + mode-1 response A sin(pi x/L) cos(2 pi f1 t) on the bridge; the rear
    sees the same road (so D = S1 - S2 holds only the bridge part and the noise)."""
    rng = np.random.default_rng(seed)
    x = np.arange(0.0, 130.0, step_m)
    if decel_mps2 > 0.0:  # v(x)^2 = v0^2 - 2 a x
        v = np.sqrt(np.maximum(speed_mps ** 2 - 2.0 * decel_mps2 * x, 1.0))
    else:
        v = np.full_like(x, speed_mps)
    t = np.concatenate(([0.0], np.cumsum(np.diff(x) / (0.5 * (v[1:] + v[:-1])))))
    r = rng.standard_normal(len(x)).cumsum() * 0.01 if road else np.zeros_like(x)
    xi = x - ENTRY_M
    on = (xi >= 0.0) & (xi <= SPAN_M)
    bridge = np.where(on, amp * np.sin(np.pi * xi / SPAN_M) * np.cos(2 * np.pi * f1_hz * t + phase), 0.0)
    front = r + bridge + noise * rng.standard_normal(len(x))
    rear = r + noise * rng.standard_normal(len(x))
    stamps = (1_000_000_000 + np.round(t * 1e9)).astype(np.int64)
    return DistanceWindow(x0_m=0.0, step_m=step_m, front_mps2=front, rear_mps2=rear, speed_mps=v,
                          stamp_ns=stamps)


@pytest.mark.parametrize("speed", [10.0, 15.0, 20.0])
def test_single_pass_peak_and_energy(speed):
    w = synthetic_window(speed)
    ind = bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M)
    assert ind["ok"], ind
    # the half-sine window's spectrum is centred on f1: the peak sits on it
    assert ind["peak_frequency_hz"] == pytest.approx(F1_HZ, abs=0.03)
    T = SPAN_M / speed
    assert ind["duration_s"] == pytest.approx(T, rel=1e-3)
    assert ind["mean_speed_mps"] == pytest.approx(speed, rel=1e-3)
    # Parseval: integral of (A sin(pi t/T) cos(2 pi f t))^2 dt = A^2 T / 4 (f >> 1/T)
    assert ind["band_energy"] == pytest.approx(0.2 ** 2 * T / 4.0, rel=0.05)
    assert ind["rms_mps2"] == pytest.approx(0.2 / 2.0, rel=0.05)
    spec = ind["spectrum"]
    dens = np.asarray(spec["density"])
    assert np.sum(dens) * spec["df_hz"] == pytest.approx(1.0, rel=1e-3)
    json.dumps(ind)  # JSON-able, for the event line


def test_varying_speed_is_handled_in_time():
    """Braking on the bridge: a distance-domain spectrum would smear, the time re-sampling not."""
    w = synthetic_window(20.0, decel_mps2=4.0)
    ind = bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M)
    assert ind["ok"]
    assert ind["peak_frequency_hz"] == pytest.approx(F1_HZ, abs=0.05)
    assert ind["mean_speed_mps"] < 19.0


def test_combined_spectrum_across_speeds_under_noise():
    cfg = IndicatorConfig()
    inds = [bridge_indicators(synthetic_window(v, noise=0.3, seed=i, phase=i), ENTRY_M, ENTRY_M + SPAN_M, cfg)
            for i, v in enumerate(np.arange(10.0, 21.0, 1.0))]
    singles = np.array([i["peak_frequency_hz"] for i in inds])
    comb = combine_spectra(inds, cfg)
    assert comb.ok and comb.n_passes == 11
    assert comb.frequency_hz == pytest.approx(F1_HZ, rel=0.01)
    # the average is at least as good as the typical single pass
    assert abs(comb.frequency_hz - F1_HZ) <= np.median(np.abs(singles - F1_HZ)) + 0.02


def test_other_frequency_and_exclusion():
    w = synthetic_window(12.0, f1_hz=7.1)
    assert bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M)["peak_frequency_hz"] == pytest.approx(7.1, abs=0.03)
    # excluding the band around the true peak forces another answer: the exclusion is honoured
    cfg = IndicatorConfig(exclude_hz=((6.0, 8.0),))
    f = bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M, cfg)["peak_frequency_hz"]
    assert not (6.0 <= f <= 8.0)


def test_road_cancels_off_bridge():
    w = synthetic_window(10.0)
    on = bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M)
    off = bridge_indicators(w, 5.0, 5.0 + SPAN_M)  # same length of plain road: D == 0 there
    assert off["band_energy"] < 1e-9 * on["band_energy"] or not off["ok"]


def test_degraded_inputs_give_reasons_not_numbers():
    w = synthetic_window(10.0)
    short = bridge_indicators(w, ENTRY_M, ENTRY_M + 2.0)  # 0.2 s
    assert not short["ok"] and "short" in short["reason"]
    bad = bridge_indicators(w, ENTRY_M + 5, ENTRY_M)
    assert not bad["ok"]
    front = np.array(w.front_mps2, copy=True)
    front[int((ENTRY_M + 5) / 0.01):int((ENTRY_M + 15) / 0.01)] = np.nan
    gappy = DistanceWindow(w.x0_m, w.step_m, front, w.rear_mps2, w.speed_mps, w.stamp_ns)
    g = bridge_indicators(gappy, ENTRY_M, ENTRY_M + SPAN_M)
    assert not g["ok"] and "valid" in g["reason"]
    assert not combine_spectra([short, g]).ok
    with pytest.raises(ValueError, match="taper"):
        bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M, IndicatorConfig(taper="kaiser"))


def test_refine_peak_is_exact_on_a_gaussian():
    f = np.arange(0.0, 10.0, 0.1)
    p = np.exp(-((f - 4.037) / 0.4) ** 2)
    est, _ = refine_peak(f, p)
    assert est == pytest.approx(4.037, abs=1e-9)


def test_simulated_pass_gives_the_fem_first_frequency(tmp_path):
    """Physics check: one simulated smooth-road pass (paper's bridge, 13 m/s, noise-free), D
    from the detector's own distance grid: the on-bridge peak is the beam's first mode."""
    from vbi_ros.bag.writer import write_drive_bag
    from vbi_ros.detector.offline import gridded_pass
    from vbi_ros.dsp.indicators import vehicle_exclusion_bands
    from vbi_ros.params import BridgeParams, VehicleParams
    from vbi_ros.physics.beam import assemble_beam, beam_frequencies_hz
    from vbi_ros.physics.vehicle import vehicle_frequencies_hz
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate

    sc = scenario_from_dict({"start_m": -40.0, "end_m": 75.0, "speed": 13.0, "sensors": {"imu": {"noise_pct": 0.0}}})
    write_drive_bag(simulate(sc), tmp_path / "pass")
    grid = gridded_pass(tmp_path / "pass").grid
    entry = 40.0  # odometer = chainage - start_m (exact odometry)
    cfg = IndicatorConfig(exclude_hz=vehicle_exclusion_bands(vehicle_frequencies_hz(VehicleParams())))
    ind = bridge_indicators(grid, entry, entry + 30.0, cfg)
    f1 = beam_frequencies_hz(assemble_beam(BridgeParams()))[0]
    assert f1 == pytest.approx(3.97997, abs=1e-4)
    assert ind["ok"] and ind["off_bridge_segments"] >= 1
    assert ind["peak_frequency_hz"] == pytest.approx(f1, rel=0.05)
    # and the road either side of the bridge holds (almost) nothing of it
    off = bridge_indicators(grid, 2.0, 32.0, IndicatorConfig(off_bridge=False))
    assert off["raw_band_energy"] < 0.01 * ind["raw_band_energy"]
