"""Issue 14: vehicle identification from ordinary driving against the true parameters.

    python bench/bench_identify.py

For the paper's half-car, the light truck and the light car of issue 14: 2 km of class A or B
road at 8-20 m/s (IMU 100 Hz-1 kHz, sigma 0.02 m/s^2), no bridge; identified wheelbase and
axle-hop frequencies (vbi_ros.identify) beside the truth (d1 + d2; the half-car's axle-hop
eigenfrequencies). Targets: wheelbase within 1 %, axle hops within 3 %. Baseline in the same run:
the plain spectral peak of each axle's acceleration PSD (5-25 Hz).
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy.signal import welch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vbi_ros.identify import identify, series_from_batches, true_axle_hops_hz
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate
from vbi_ros.suites import real_world as rw
from vbi_ros.suites.envelope import VEHICLES

CASES = [("A", 8.0, 1000.0, 1), ("B", 20.0, 200.0, 2), ("A", 14.0, 100.0, 3), ("B", 11.0, 500.0, 4)]


def _peak(a, fs):
    f, p = welch(a - a.mean(), fs=fs, nperseg=int(4 * fs))
    m = (f > 5) & (f < 25)
    return float(f[m][np.argmax(p[m])])


def main() -> int:
    t0 = time.perf_counter()
    rows, ok_w, ok_h, n = [], 0, 0, 0
    for name, v in VEHICLES.items():
        hf, hr = true_axle_hops_hz(v)
        for cls, sp, fs, seed in CASES:
            sc = {"start_m": 0.0, "end_m": 2000.0, "bridges": [], "vehicle": dataclasses.asdict(v), "seed": seed,
                  "road": {"type": "iso", "class": cls, "seed": seed}, "speed": sp,
                  "sensors": {"imu": {"fs_hz": fs, "noise_pct": None, "sigma_mps2": 0.02}}}
            d = simulate(scenario_from_dict(sc))
            r = identify(series_from_batches(rw.drive_batches(d)))
            ew = 100 * (r.wheelbase_m.value / v.wheelbase_m - 1)
            ef = 100 * (r.hop_front_hz.value / hf - 1)
            er = 100 * (r.hop_rear_hz.value / hr - 1)
            pf = 100 * (_peak(d.imu.acc_front_mps2, fs) / hf - 1)
            n += 1
            ok_w += abs(ew) <= 1.0
            ok_h += abs(ef) <= 3.0 and abs(er) <= 3.0
            rows.append(f"| {name} | {cls}, {sp:g} m/s, {fs:g} Hz | {v.wheelbase_m:g} / {r.wheelbase_m.value:.3f} ± "
                        f"{r.wheelbase_m.sigma:.3f} ({ew:+.2f} %) | {hf:.2f} / {r.hop_front_hz.value:.2f} ± "
                        f"{r.hop_front_hz.sigma:.2f} ({ef:+.1f} %) | {hr:.2f} / {r.hop_rear_hz.value:.2f} ± "
                        f"{r.hop_rear_hz.sigma:.2f} ({er:+.1f} %) | {r.damping_front.value:.2f} / "
                        f"{r.damping_rear.value:.2f} | {pf:+.1f} % |")
            print(rows[-1], flush=True)
    md = ("| vehicle | drive (2 km) | wheelbase true / identified (m) | front axle hop true / identified (Hz) | "
          "rear axle hop true / identified (Hz) | hop damping ratio front / rear | baseline: PSD peak, front |\n"
          "|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
    print("\n" + md)
    print(f"wheelbase within 1 %: {ok_w}/{n}; both axle hops within 3 %: {ok_h}/{n}  ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
