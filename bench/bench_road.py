"""Road surface throughput: the 2-D ISO surface (FFT line + cubic interpolation) against a naive
direct sum of the same plane waves, measured in the same run.

    python bench/bench_road.py

Prints build and evaluation times for 1e5 and 1e6 points along one wheel path, the naive
baseline extrapolated from a sample of points, and a 10 km class-A drive through simulate().
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_ros.physics.road import ISO_CLASSES_M3, IsoSurface  # noqa: E402


def timed(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> int:
    gd = ISO_CLASSES_M3["A"]
    t_build, surf = timed(lambda: IsoSurface(gd, seed=1), repeat=1)
    t_line, _ = timed(lambda: (surf._cache.clear(), surf.line_grid(0.2)), repeat=3)
    n_waves = surf._coef.size
    print(f"surface: period {surf.period_m:g} m, {surf._index.size} along-road wavenumbers x "
          f"{surf._coef.shape[1]} lateral = {n_waves} plane waves")
    print(f"build {t_build * 1e3:.0f} ms, one wheel-path line (inverse FFT of {surf.nfft}) {t_line * 1e3:.0f} ms")
    n_vec = surf._index / surf.period_m
    c = (surf._coef * np.exp(2j * np.pi * surf._m_cpm * 0.2)).sum(axis=1)
    for n_pts in (10**5, 10**6):
        x = np.linspace(-30.0, -30.0 + n_pts * 0.01, n_pts)
        t_eval, z = timed(lambda: surf.elevation_m(x, 0.2))
        # naive baseline: the same sum evaluated directly, on a sample of points, extrapolated
        sample = x[:: max(1, n_pts // 200)][:200]
        t_naive, z_direct = timed(lambda: np.real(np.exp(2j * np.pi * np.outer(sample, n_vec)) @ c), repeat=1)
        t_naive_all = t_naive * n_pts / sample.size
        err = np.max(np.abs(surf.elevation_m(sample, 0.2) - z_direct)) / np.std(z)
        print(f"{n_pts:>8d} points: {t_eval * 1e3:7.1f} ms ({n_pts / t_eval / 1e6:.1f} M pts/s); "
              f"naive direct sum ~{t_naive_all:8.1f} s (x{t_naive_all / t_eval:,.0f}); "
              f"max |difference| {err:.1e} of the rms")
    from vbi_ros.scenario import scenario_from_dict
    from vbi_ros.simulate import simulate
    s = scenario_from_dict({"bridges": [], "start_m": 0.0, "end_m": 10000.0, "speed": 15.0,
                            "road": {"type": "iso", "class": "A", "seed": 1}, "wander_m": 0.2})
    simulate(scenario_from_dict({"end_m": -25.0}))  # numba warm-up
    t_drive, d = timed(lambda: simulate(s), repeat=1)
    print(f"10 km class-A drive at 15 m/s: {d.trace.t_s.size} steps in {t_drive:.2f} s "
          f"(real-time factor {d.trace.t_s[-1] / t_drive:,.0f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
