"""Simulator benchmark (issue 2): the paper's 90 m crossing at 10 m/s (9001 steps) and a 1 km
route with five bridges at 1 kHz, fast numba solver vs the dense per-step numpy reference
(measured in the same run on a shorter span and extrapolated) and VBI-2D under Octave (quoted).

    python bench/bench_simulator.py [--quick]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_ros.params import BridgeParams, VehicleParams  # noqa: E402
from vbi_ros.physics import coupled  # noqa: E402
from vbi_ros.physics.coupled import simulate_coupled, simulate_coupled_dense  # noqa: E402

VBI2D_OCTAVE_CROSSING_S = 19.0  # README of reference-data/vbi2d: 9001 steps under Octave 7.3
FS_HZ = 1000.0


def synthetic_road(x: np.ndarray, seed: int = 1) -> np.ndarray:
    """A deterministic rough road (sum of random sines, wavelengths 0.5-50 m, ~3 mm rms)."""
    rng = np.random.default_rng(seed)
    k = 2 * np.pi / rng.uniform(0.5, 50.0, 40)
    amp = 0.004 * rng.uniform(0.2, 1.0, 40) / np.sqrt(40)
    ph = rng.uniform(0, 2 * np.pi, 40)
    return np.sum(amp[:, None] * np.sin(k[:, None] * x[None, :] + ph[:, None]), axis=0)


def scenario(name: str):
    v = VehicleParams()
    dt = 1.0 / FS_HZ
    if name == "crossing":
        bridges = [BridgeParams()]
        x = -30.0 + 10.0 * dt * np.arange(9001)
    else:
        spans = [20.0, 30.0, 45.0, 25.0, 60.0]
        starts = [100.0, 280.0, 470.0, 650.0, 850.0]
        bridges = [BridgeParams(f"B{i}", span_m=s, start_chainage_m=c, damping_ratio=0.02)
                   for i, (s, c) in enumerate(zip(spans, starts))]
        x = 10.0 * dt * np.arange(100001)  # 1 km at 10 m/s
    return v, bridges, x, synthetic_road(x), synthetic_road(x - v.wheelbase_m), dt


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a shorter dense baseline")
    args = ap.parse_args(argv)
    repeat = 2 if args.quick else 5
    dense_steps = 500 if args.quick else 2000

    v, b, x, rf, rr, dt = scenario("crossing")
    t0 = time.perf_counter()
    simulate_coupled(v, b, x[:10], rf[:10], rr[:10], dt)
    first = time.perf_counter() - t0
    stats = coupled._kernel.stats
    how = "cache load" if stats.cache_hits else "JIT compile"
    print(f"numba first call ({how}, excluded below): {first:.2f} s")

    print(f"{'case':<22}{'steps':>8}{'drive s':>9}{'fast s':>9}{'RTF':>9}{'dense s*':>10}{'speed-up':>9}  max |fast-dense|/peak")
    for name in ("crossing", "route_1km_5_bridges"):
        v, b, x, rf, rr, dt = scenario(name)
        n = x.size
        t_fast = best_of(lambda: simulate_coupled(v, b, x, rf, rr, dt), repeat)
        res = simulate_coupled(v, b, x, rf, rr, dt)
        # dense baseline on a span where the vehicle is on a bridge (the expensive part), extrapolated
        on = np.flatnonzero((res.axle_bridge_index >= 0).any(axis=1))
        k0 = max(int(on[0]) - dense_steps // 4, 0)
        sl = slice(k0, k0 + dense_steps)
        t0 = time.perf_counter()
        ref = simulate_coupled_dense(v, b, x[sl], rf[sl], rr[sl], dt)
        t_dense = (time.perf_counter() - t0) * n / (sl.stop - sl.start)
        part = simulate_coupled(v, b, x[sl], rf[sl], rr[sl], dt)
        errs = []
        for a, r in ((part.vehicle_acc, ref.vehicle_acc), (part.bridge_midspan_disp_m, ref.bridge_midspan_disp_m),
                     (part.contact_force_n, ref.contact_force_n)):
            m = np.isfinite(r)
            errs.append(np.max(np.abs(a[m] - r[m])) / max(np.max(np.abs(r[m])), 1e-300))
        drive_s = (n - 1) * dt
        print(f"{name:<22}{n:>8}{drive_s:>9.1f}{t_fast:>9.4f}{drive_s / t_fast:>9.0f}{t_dense:>10.2f}"
              f"{t_dense / t_fast:>9.0f}  {max(errs):.1e}")
        target = 0.05 if name == "crossing" else 1.0
        print(f"    target <= {target} s: {'met' if t_fast <= target else 'NOT met'}"
              + (f"; VBI-2D/Octave (quoted) {VBI2D_OCTAVE_CROSSING_S:.0f} s -> x{VBI2D_OCTAVE_CROSSING_S / t_fast:.0f}"
                 if name == "crossing" else ""))
    print("* dense numpy per-step solve of the whole system, timed on", dense_steps, "steps and extrapolated")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
