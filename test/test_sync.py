"""Odometer interpolation, distance-grid resampling, rolling subtraction (pipeline steps 1-3)."""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.dsp.odometry import OdometerInterpolator, monotonic_keep
from vbi_ros.dsp.subtraction import DistanceRing, JoinedChunk, SpatialPipeline
from vbi_ros.dsp.sync import AxleResampler, lagrange4

T0 = 1_767_225_600_000_000_000


def test_monotonic_keep_counts_duplicates_and_out_of_order():
    keep, dup, ooo = monotonic_keep(np.array([5, 6, 6, 4, 7, 7, 8]), 5)
    assert keep.tolist() == [False, True, False, False, True, False, True]
    assert (dup, ooo) == (3, 1)


def test_odometer_linear_interpolation_and_bracketing():
    odo = OdometerInterpolator()
    t = T0 + np.arange(0, 11) * 10_000_000            # 100 Hz
    d = 3.0 + 12.0 * (t - T0) * 1e-9                   # 12 m/s
    odo.add(t, d, np.full(t.size, 12.0))
    q = T0 + np.arange(0, 150) * 1_000_000             # 1 kHz, beyond the last odometry sample
    r = odo.resolve(q)
    assert r.n == 101                                   # only stamps <= last odometry stamp
    assert np.allclose(r.distance_m, 3.0 + 12.0 * (q[:101] - T0) * 1e-9, atol=1e-12)
    assert r.ok.all()


def test_odometer_integrates_speed_when_distance_is_missing():
    """Constant acceleration: the trapezoid rule is exact for a linear speed."""
    odo = OdometerInterpolator()
    t = T0 + np.arange(0, 201) * 10_000_000
    ts = (t - T0) * 1e-9
    v = 5.0 + 0.8 * ts
    d = np.full(t.size, np.nan)
    d[0] = 0.0
    odo.add(t[:50], d[:50], v[:50])
    odo.add(t[50:], d[50:], v[50:])                    # chunked: state carries over
    r = odo.resolve(t)
    assert np.allclose(r.distance_m, 5.0 * ts + 0.4 * ts ** 2, atol=1e-9)
    assert odo.counters.integrated_from_speed == 200


def test_odometer_gap_marks_samples_not_ok_and_never_runs_backwards():
    odo = OdometerInterpolator(max_gap_s=0.5)
    t = T0 + np.array([0, 10, 20, 1020, 1030]) * 1_000_000
    odo.add(t, np.array([0.0, 0.1, 0.2, 0.1, 10.4]), np.full(5, 10.0))
    assert odo.counters.backwards_clamped == 1 and odo.counters.gaps == 1
    r = odo.resolve(T0 + np.array([5, 500, 1025]) * 1_000_000)
    assert r.ok.tolist() == [True, False, True]


def test_lagrange4_is_exact_for_cubics():
    xs = np.array([[0.0, 0.013, 0.031, 0.04]])
    f = lambda x: 2 - x + 3 * x ** 2 - 50 * x ** 3
    assert lagrange4(np.array([0.022]), xs, f(xs))[0] == pytest.approx(f(0.022), abs=1e-14)


def _resample(t, d, a, chunks, **kw):
    r = AxleResampler(**kw)
    out, i = [], 0
    for c in chunks:
        out.append(r.feed(t[i:i + c], d[i:i + c], a[i:i + c], np.full(c, 1.0)))
        i += c
    out.append(r.flush())
    out = [o for o in out if len(o)]
    return out[0].k0, np.concatenate([o.value for o in out]), np.concatenate([o.stamp_ns for o in out]), r


@pytest.mark.parametrize("speed", [7.3, 20.0, 27.0])
def test_resampler_cubic_accuracy_and_chunk_invariance(speed):
    """At 20 m/s the samples are 2 cm apart: the local cubic recovers a 1.7 m wave to ~1e-5."""
    n = 4000
    t = T0 + np.arange(n) * 1_000_000
    d = 0.1234 + speed * np.arange(n) / 1000.0
    a = np.sin(2 * np.pi * d / 1.7)
    k0, val, st, _ = _resample(t, d, a, [n])
    x = (k0 + np.arange(val.size)) * 0.01
    assert x[0] >= d[0] and x[-1] <= d[-1] and x[0] - d[0] < 0.01
    assert not np.isnan(val).any()
    inner = slice(5, -5)
    h = speed / 1000.0
    assert np.max(np.abs(val - np.sin(2 * np.pi * x / 1.7))[inner]) < 3 * (2 * np.pi / 1.7) ** 4 * h ** 4 / 24 + 1e-12
    # stamps: the time the axle was at x (linear in distance at constant speed)
    assert np.allclose(st, T0 + (x - 0.1234) / speed * 1e9, atol=2.0)
    rng = np.random.default_rng(0)
    chunks = []
    while sum(chunks) < n:
        chunks.append(int(min(rng.integers(1, 40), n - sum(chunks))))
    k1, val1, st1, _ = _resample(t, d, a, chunks)
    assert k1 == k0 and np.array_equal(val, val1) and np.array_equal(st, st1)


def test_stamp_gap_gives_nan_grid_points_not_interpolation():
    n = 3000
    t = T0 + np.arange(n) * 1_000_000
    keep = np.ones(n, bool)
    keep[1000:1100] = False                              # 0.1 s IMU drop-out at 10 m/s = 1 m
    d = 10.0 * np.arange(n) / 1000.0
    a = np.cos(d)
    k0, val, _, r = _resample(t[keep], d[keep], a[keep], [int(keep.sum())])
    x = (k0 + np.arange(val.size)) * 0.01
    nan = np.isnan(val)
    assert r.counters["gaps"] == 1 and r.counters["longest_gap_s"] == pytest.approx(0.101)
    assert nan[(x > d[999] + 1e-9) & (x < d[1100] - 1e-9)].all()
    assert not nan[(x < d[999]) | (x > d[1100])].any()


def test_standing_still_collapses_samples_and_bounds_memory():
    """60 s at zero speed: one kept sample, tail buffer stays tiny, no NaN/zero division."""
    fs = 1000
    v = np.concatenate([np.full(2000, 10.0), np.zeros(60 * fs), np.full(2000, 10.0)])
    t = T0 + np.arange(v.size) * 1_000_000
    d = np.concatenate([[0.0], np.cumsum(v[1:]) / fs])
    a = np.sin(d)
    r = AxleResampler()
    out = []
    with np.errstate(all="raise"):
        for i in range(0, v.size, 500):
            out.append(r.feed(t[i:i + 500], d[i:i + 500], a[i:i + 500], v[i:i + 500]))
            assert r._d.size <= 4
        out.append(r.flush())
    val = np.concatenate([o.value for o in out])
    assert r.counters["collapsed"] >= 60 * fs - 1
    assert val.size == pytest.approx(d[-1] / 0.01, abs=2)
    assert not np.isnan(val).any()


def _pipeline_feed(pipe, t_imu, front, rear, t_odo, dist, speed, chunk):
    out = []
    for i in range(0, t_imu.size, chunk):
        pipe.add_imu("front", t_imu[i:i + chunk], front[i:i + chunk])
        pipe.add_imu("rear", t_imu[i:i + chunk], rear[i:i + chunk])
        sel = (t_odo >= (t_imu[i] if i else 0)) & (t_odo < (t_imu[i + chunk] if i + chunk < t_imu.size else 2 ** 62))
        pipe.add_odom(t_odo[sel], dist[sel], speed[sel])
        out.append(pipe.process())
    out.append(pipe.process(final=True))
    return JoinedChunk.concat(out)


def test_wheelbase_shift_cancels_the_road_with_varying_speed():
    """Both axles see the same road r(x); after sync + shift, D = S1 - S2 ~ 0 (Eq. 12)."""
    L = 3.75
    fs = 1000
    ts = np.arange(0, 12.0, 1 / fs)
    v = 8.0 + 4.0 * np.sin(ts / 2.0)                     # 8..12 m/s
    c = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / fs)])
    road = lambda x: 0.05 * np.sin(2 * np.pi * x / 3.1) + 0.02 * np.sin(2 * np.pi * x / 0.83 + 1)
    t = T0 + np.round(ts * 1e9).astype(np.int64)
    front = road(c) + 9.81
    rear = road(c - L) + 9.81
    odo = slice(None, None, 10)
    pipe = SpatialPipeline(wheelbase_m=L)
    j = _pipeline_feed(pipe, t, front, rear, t[odo], c[odo], v[odo], 250)
    x = (j.k0 + np.arange(len(j))) * 0.01
    ok = np.isfinite(j.rear_mps2)
    assert x[ok][0] == pytest.approx(0.0, abs=0.011)      # joined from where the front starts
    assert np.std(j.front_mps2[ok]) > 0.03
    assert np.max(np.abs(j.subtraction[ok][10:-10])) < 2e-3  # odometry is linear between 100 Hz samples
    # speed and stamp describe the FRONT axle at x
    assert np.allclose(j.speed_mps[ok], np.interp(x[ok], c, v), atol=0.01)
    assert np.allclose(j.stamp_ns[ok], np.interp(x[ok], c, t.astype(float)), atol=2e5)


def test_pipeline_is_chunk_invariant():
    fs = 1000
    ts = np.arange(0, 6.0, 1 / fs)
    v = 15.0 - ts
    c = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / fs)])
    rng = np.random.default_rng(3)
    t = T0 + np.round(ts * 1e9).astype(np.int64)
    front = rng.normal(9.81, 0.1, ts.size)
    rear = rng.normal(9.81, 0.1, ts.size)
    odo = slice(None, None, 10)
    a = _pipeline_feed(SpatialPipeline(), t, front, rear, t[odo], c[odo], v[odo], 6000)
    b = _pipeline_feed(SpatialPipeline(), t, front, rear, t[odo], c[odo], v[odo], 7)
    assert a.k0 == b.k0 and len(a) == len(b) > 5000
    for f in ("front_mps2", "rear_mps2", "speed_mps", "stamp_ns"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)


def test_ring_buffer_keeps_only_the_last_capacity_samples():
    ring = DistanceRing(1000, 0.01)
    for k in range(0, 5000, 300):
        n = 300
        ring.push(JoinedChunk(k, np.arange(k, k + n, dtype=float), np.zeros(n), np.ones(n),
                              np.arange(k, k + n, dtype=np.int64)))
    assert len(ring) == 1000 and ring.k_next == 5100
    w = ring.window(3000, 6000)
    assert w.x0_m == pytest.approx(41.0) and len(w) == 1000
    assert np.array_equal(w.front_mps2, np.arange(4100, 5100, dtype=float))
    assert w.stamp_at(w.x0_m + 0.3 * 0.01) == 4100 and w.stamp_at(w.x0_m + 1.7 * 0.01) == 4102


def test_100_hz_sensor_is_not_one_long_gap():
    """The break threshold follows the stream's own rate (100 Hz: 10 ms steps are no gap)."""
    n = 1000
    t = T0 + np.arange(n) * 10_000_000
    d = 8.0 * np.arange(n) / 100.0
    a = np.sin(2 * np.pi * d / 4.0)
    k0, val, _, r = _resample(t, d, a, [7] * (n // 7) + [n % 7])
    assert r.gap_s == pytest.approx(0.035) and r.counters["gaps"] == 0
    x = (k0 + np.arange(val.size)) * 0.01
    assert not np.isnan(val).any()
    assert np.max(np.abs(val - np.sin(2 * np.pi * x / 4.0))[10:-10]) < 1e-4
    keep = np.ones(n, bool)
    keep[500:505] = False                    # 60 ms missing: a gap at 100 Hz
    _, val2, _, r2 = _resample(t[keep], d[keep], a[keep], [int(keep.sum())])
    assert r2.counters["gaps"] == 1 and np.isnan(val2).any()


def test_wheelbase_residual_from_front_rear_correlation():
    """An odometer reading 1 % long makes the rear land 3.75 cm off; the correlation finds it."""
    from vbi_ros.dsp.subtraction import wheelbase_residual_m
    x = np.arange(0, 40, 0.01)
    rng = np.random.default_rng(2)
    k = rng.uniform(0.2, 3.0, 30)
    ph = rng.uniform(0, 6.3, 30)
    road = lambda xx: (np.sin(2 * np.pi * k[None, :] * xx[:, None] + ph[None, :]) / k).sum(1)
    r_true = 0.0375
    front = road(x)
    rear = road(x + r_true) + rng.normal(0, 0.05, x.size)
    r, peak = wheelbase_residual_m(front, rear, 0.01)
    assert r == pytest.approx(r_true, abs=0.003) and peak > 0.9
    assert np.isnan(wheelbase_residual_m(np.zeros(x.size), rng.normal(0, 1, x.size), 0.01)[0])


def test_compiled_kernels_match_the_numpy_references():
    """The numba grid, collapse and odometry kernels give bit-identical results to the
    vectorised numpy references (breaks, unusable samples, exact hits, a lone odometry sample)."""
    from vbi_ros.dsp import odometry, sync
    if not sync.compile_kernels():
        pytest.skip("numba not installed: the numpy path is the only one")
    rng = np.random.default_rng(3)
    n = 20_000
    D = np.cumsum(rng.uniform(0.002, 0.03, n)) + 5.0
    A, V = rng.normal(size=n), rng.uniform(5, 20, n)
    T = np.cumsum(rng.integers(900_000, 1_100_000, n)).astype(np.int64)
    B = rng.random(n) < 0.002
    B[0] = True
    k0, k_end = int(D[0] / 0.01) - 3, int(D[-1] / 0.01) - 1
    for x, y in zip(sync.grid_values_numpy(D, A, V, T, B, k0, k_end, 0.01),
                    sync._grid_kernel(D, A, V, T, B, k0, k_end, 0.01)):
        assert np.array_equal(x, y, equal_nan=True)
    # collapse, in three chunks, with stamp gaps and unusable samples
    t = np.cumsum(rng.integers(500_000, 1_500_000, n)).astype(np.int64)
    for g in rng.integers(0, n, 10):
        t[g:] += 10_000_000
    d = np.cumsum(rng.uniform(0, 0.006, n))
    ok = rng.random(n) > 0.01
    runs = []
    for method in ("_collapse_numpy", "_collapse"):
        r = AxleResampler(0.01)
        r.gap_s = 0.005
        parts = [getattr(r, method)(t[a:b], d[a:b], A[a:b], V[a:b], ok[a:b])
                 for a, b in ((0, 9000), (9000, 9003), (9003, n))]
        runs.append(([np.concatenate([p[i] for p in parts]) for i in range(5)], dict(r.counters),
                     bool(r._pending_break), r._last_cell))
    (a1, c1, p1, l1), (a2, c2, p2, l2) = runs
    assert all(np.array_equal(x, y) for x, y in zip(a1, a2)) and c1 == c2 and c1["gaps"] == 10
    assert p1 == p2 and l1 == l2
    # odometry interpolation (the compiled kernel exists once numba is loaded, as in the simulator)
    import numba  # noqa: F401
    kernel = odometry._compiled_kernel()
    assert kernel is not None
    for m in (1, 2, 500):
        to = np.cumsum(rng.integers(1, 20_000_000, m)).astype(np.int64)
        do, vo = np.cumsum(rng.uniform(0, 0.2, m)), rng.uniform(0, 20, m)
        s = np.concatenate((np.sort(rng.integers(to[0] - 10**8, to[-1] + 1, 5000)), to[:10])).astype(np.int64)
        for x, y in zip(odometry.resolve_numpy(s, to, do, vo, 0.005),
                        kernel(s, to, do, vo, 0.005)):
            assert np.array_equal(x, y)


def test_missing_imu_samples_are_counted_whatever_the_chunking():
    """Holes in a 1 kHz stamp sequence count the lost samples (a hole of k periods = k - 1),
    independently of chunking; NaN or duplicate samples are counted elsewhere, not as missing."""
    from vbi_ros.dsp.subtraction import SpatialPipeline
    rng = np.random.default_rng(5)
    t = 1_000_000_000 + np.arange(20_000, dtype=np.int64) * 1_000_000
    lost = rng.choice(np.arange(100, t.size - 100), 1500, replace=False)
    lost = np.concatenate((lost, np.arange(5000, 5300)))       # and one 300-sample hole
    keep = np.ones(t.size, bool)
    keep[lost] = False
    tk = t[keep]
    a = np.full(tk.size, 9.81)
    a[::97] = np.nan                                            # non-finite: not "missing"
    expected = int((~keep).sum())
    for chunks in ([tk.size], list(np.diff(np.unique(np.concatenate(([0, tk.size], rng.integers(0, tk.size, 40))))))):
        p = SpatialPipeline()
        i = 0
        for c in chunks:
            p.add_imu("front", tk[i:i + c], a[i:i + c])
            i += c
        p.add_imu("front", np.repeat(tk[-1], 3), np.full(3, 9.81))    # duplicates
        c = p.axles["front"].counters
        assert c.missing_samples == expected and c.duplicate_dropped == 3
        assert c.nonfinite_dropped == np.count_nonzero(np.isnan(a))
