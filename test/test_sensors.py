"""Sensor models: the paper's noise rule, decimation, odometry scale error, GPS offset/noise/lag/dropouts."""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.geo import latlon_to_local_m
from vbi_ros.scenario import GpsJump
from vbi_ros.sensors import (add_white_noise, decimate_zero_phase, gps_fixes, imu_sigma_mps2, odometry,
                             paper_sigma_mps2)

LAT0, LON0 = 36.08, 140.11


def test_paper_noise_rule_per_axle():
    t = np.arange(200000) / 1000.0
    front = 0.7 * np.sin(2 * np.pi * 3 * t)
    rear = -1.4 * np.cos(2 * np.pi * 5 * t)
    sf, sr = paper_sigma_mps2(front, 2.0), paper_sigma_mps2(rear, 2.0)
    assert sf == pytest.approx(0.02 * 0.7 / 3.5, rel=1e-6)
    assert sr == pytest.approx(2 * sf, rel=1e-6)           # each axle its own sigma
    rng = np.random.default_rng(5)
    noisy = add_white_noise(front, sf, rng)
    resid = noisy - front
    assert np.std(resid) == pytest.approx(sf, rel=0.01) and abs(np.mean(resid)) < 4 * sf / np.sqrt(t.size)
    # white: lag-1 autocorrelation ~ 0
    assert abs(np.corrcoef(resid[:-1], resid[1:])[0, 1]) < 0.01
    assert imu_sigma_mps2(front, noise_pct=2.0, sigma_mps2=0.01) == 0.01
    assert imu_sigma_mps2(front, noise_pct=None) == 0.0
    np.testing.assert_array_equal(add_white_noise(front, 0.0, rng), front)


def test_zero_phase_decimation_keeps_the_band_and_removes_aliases():
    fs, q = 1000.0, 5
    t = np.arange(20000) / fs
    low = np.sin(2 * np.pi * 12.0 * t + 0.3)
    high = np.sin(2 * np.pi * 170.0 * t)                      # above the 100 Hz output Nyquist
    y = decimate_zero_phase(low + high, q)
    t_out = t[::q]
    inner = slice(200, -200)
    np.testing.assert_allclose(y[inner], low[::q][inner], atol=0.01)   # no delay, no gain error
    assert y.size == t_out.size
    np.testing.assert_array_equal(decimate_zero_phase(low, 1), low)


def test_odometry_scale_error_multiplies_distance_and_speed():
    t = np.arange(0, 10, 0.01)
    x = -30 + 10 * t + 0.1 * t ** 2
    v = 10 + 0.2 * t
    o = odometry(t, x, v, scale_error=0.02)
    np.testing.assert_allclose(o.distance_m, 1.02 * (x - x[0]))
    np.testing.assert_allclose(o.speed_mps, 1.02 * v)
    assert o.distance_m[0] == 0.0


def _along_cross(lat, lon, heading_deg):
    east, north = latlon_to_local_m(lat, lon, LAT0, LON0)
    h = np.deg2rad(heading_deg)
    return east * np.sin(h) + north * np.cos(h), east * np.cos(h) - north * np.sin(h)


@pytest.mark.parametrize("heading", [90.0, 30.0])
def test_gps_offset_noise_rate_lag_dropouts_and_jumps(heading):
    speed = 12.0
    chain = lambda t: -40.0 + speed * np.asarray(t)          # noqa: E731
    t = np.arange(0, 400.0, 0.1)                             # 10 Hz
    gps = gps_fixes(t, chain, offset_m=8.0, sigma_m=0.3, origin_lat_deg=LAT0, origin_lon_deg=LON0,
                    heading_deg=heading, altitude_m=5.0, rng=np.random.default_rng(1), lag_s=1.5,
                    dropouts=[(100.0, 110.0)], jumps=[GpsJump(200.0, 210.0, 15.0)])
    assert not np.any((gps.t_s >= 100.0) & (gps.t_s < 110.0))
    assert gps.t_s.size == t.size - 100
    along, cross = _along_cross(gps.latitude_deg, gps.longitude_deg, heading)
    err = along - chain(gps.t_s)
    in_jump = (gps.t_s >= 200.0) & (gps.t_s < 210.0)
    late = gps.t_s >= 1.5
    normal = late & ~in_jump
    # lag: the fix is where the antenna was 1.5 s before, i.e. 18 m behind; plus the offset
    assert np.mean(err[normal]) == pytest.approx(8.0 - speed * 1.5, abs=0.03)
    assert np.mean(err[in_jump & late]) == pytest.approx(8.0 - 18.0 + 15.0, abs=0.15)
    assert np.std(err[normal]) == pytest.approx(0.3, rel=0.05)
    assert np.std(cross) == pytest.approx(0.3, rel=0.05) and abs(np.mean(cross)) < 0.03
    assert np.all(gps.altitude_m == 5.0) and gps.sigma_m == 0.3


def test_gps_is_seeded():
    chain = lambda t: 5.0 * np.asarray(t)                      # noqa: E731
    kw = dict(offset_m=0.0, sigma_m=0.5, origin_lat_deg=LAT0, origin_lon_deg=LON0, heading_deg=90.0,
              altitude_m=0.0)
    a = gps_fixes(np.arange(50) / 10, chain, rng=np.random.default_rng(3), **kw)
    b = gps_fixes(np.arange(50) / 10, chain, rng=np.random.default_rng(3), **kw)
    c = gps_fixes(np.arange(50) / 10, chain, rng=np.random.default_rng(4), **kw)
    np.testing.assert_array_equal(a.longitude_deg, b.longitude_deg)
    assert not np.array_equal(a.longitude_deg, c.longitude_deg)
