"""Sensor models: axle accelerometers, GNSS antenna above the front axle, wheel odometry.

All random draws come from numpy Generators passed in by the caller (seeded per stream, so
changing one sensor's settings never changes another's noise).
"""
from __future__ import annotations

import numpy as np

from vbi_ros.drive import GpsSeries, OdomSeries
from vbi_ros.geo import chainage_to_latlon


def paper_sigma_mps2(clean_mps2: np.ndarray, noise_pct: float) -> float:
    """The paper's noise rule (Sec. III-B): 3.5 sigma = X % of max |noise-free signal|."""
    a = np.asarray(clean_mps2, dtype=float)
    peak = float(np.max(np.abs(a))) if a.size else 0.0
    return noise_pct / 100.0 * peak / 3.5


def imu_sigma_mps2(clean_mps2: np.ndarray, noise_pct: float | None = None,
                   sigma_mps2: float | None = None) -> float:
    """Noise sigma of one axle: absolute ``sigma_mps2`` if given, else the paper's rule."""
    if sigma_mps2 is not None:
        return float(sigma_mps2)
    if noise_pct is None:
        return 0.0
    return paper_sigma_mps2(clean_mps2, noise_pct)


def add_white_noise(clean: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """clean + N(0, sigma^2) white Gaussian noise (a copy; sigma = 0 returns a copy unchanged)."""
    clean = np.asarray(clean, dtype=float)
    if sigma <= 0:
        return clean.copy()
    return clean + rng.normal(0.0, sigma, clean.shape)


def decimate_zero_phase(x: np.ndarray, factor: int) -> np.ndarray:
    """Anti-aliased downsampling by an integer factor (zero-phase FIR, so features are not delayed).

    Keeps samples 0, factor, 2 factor, ... of the filtered signal.
    """
    x = np.asarray(x, dtype=float)
    if factor == 1:
        return x.copy()
    n_out = (x.size - 1) // factor + 1
    if x.size < 64 * factor:
        return x[::factor][:n_out].copy()
    from scipy import signal    # late: scipy.signal costs ~1 s of start-up (simulate at the IMU rate never needs it)

    taps = signal.firwin(20 * factor + 1, 0.8 / factor)
    y = signal.filtfilt(taps, [1.0], x, padtype="odd", padlen=min(3 * taps.size, x.size - 1))
    return y[::factor][:n_out]


def odometry(t_s: np.ndarray, chainage_m: np.ndarray, speed_mps: np.ndarray,
             scale_error: float = 0.0) -> OdomSeries:
    """Wheel odometry: distance since the start and speed, both multiplied by (1 + scale_error)."""
    k = 1.0 + float(scale_error)
    x = np.asarray(chainage_m, dtype=float)
    return OdomSeries(t_s=np.asarray(t_s, dtype=float), distance_m=k * (x - x[0]),
                      speed_mps=k * np.asarray(speed_mps, dtype=float))


def gps_fixes(t_s: np.ndarray, chainage_at, *, offset_m: float, sigma_m: float,
              origin_lat_deg: float, origin_lon_deg: float, heading_deg: float,
              altitude_m: float, rng: np.random.Generator, lag_s: float = 0.0,
              dropouts=(), jumps=()) -> GpsSeries:
    """GNSS fixes of the antenna above the front axle at times ``t_s``.

    Fix = true chainage at (t - lag) + ``offset_m`` (+ any multipath ``jumps`` active at t) along
    the road, plus white noise of ``sigma_m`` east and north; no fixes inside ``dropouts``.
    ``chainage_at(t)`` gives the true front-axle chainage (clamped to the start for t < 0).
    """
    t = np.asarray(t_s, dtype=float)
    keep = np.ones(t.size, dtype=bool)
    for a, b in dropouts:
        keep &= ~((t >= a) & (t < b))
    along = np.asarray(chainage_at(np.maximum(t - lag_s, 0.0)), dtype=float) + offset_m
    for j in jumps:
        along = along + np.where((t >= j.from_s) & (t < j.to_s), j.offset_m, 0.0)
    east_noise = rng.normal(0.0, sigma_m, t.size) if sigma_m > 0 else np.zeros(t.size)
    north_noise = rng.normal(0.0, sigma_m, t.size) if sigma_m > 0 else np.zeros(t.size)
    lat, lon = chainage_to_latlon(along, origin_lat_deg, origin_lon_deg, heading_deg)
    # east/north noise as displacements along headings 90 and 0 from the fix
    lat_e, lon_e = chainage_to_latlon(east_noise, origin_lat_deg, origin_lon_deg, 90.0)
    lat_n, lon_n = chainage_to_latlon(north_noise, origin_lat_deg, origin_lon_deg, 0.0)
    lat = lat + (lat_e - origin_lat_deg) + (lat_n - origin_lat_deg)
    lon = lon + (lon_e - origin_lon_deg) + (lon_n - origin_lon_deg)
    return GpsSeries(t_s=t[keep], latitude_deg=lat[keep], longitude_deg=lon[keep],
                     altitude_m=np.full(int(keep.sum()), float(altitude_m)), sigma_m=float(sigma_m))
