"""Road profiles: ISO 8608 PSD/RMS along a line, 2-D isotropic coherence, CSV profiles, fade-in."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import quad
from scipy.special import k1

from vbi_ros.errors import ScenarioError
from vbi_ros.physics import road


@pytest.mark.parametrize("cls,seed", [("A", 1), ("B", 2), ("C", 3), ("D", 4), ("E", 5)])
def test_iso_psd_and_rms_along_a_line_match_the_class(cls, seed):
    gd = road.ISO_CLASSES_M3[cls]
    surf = road.IsoSurface(gd, seed=seed)
    z = surf.line_grid(0.37)
    rms_expected = road.iso_rms_m(gd, 2.0, 0.01, 10.0)
    # analytic band RMS: sqrt(Gd(n0) n0^2 (1/n1 - 1/n2)); class A = 4.0 mm
    assert rms_expected == pytest.approx(np.sqrt(gd * 0.01 * (100 - 0.1)))
    assert np.std(z) == pytest.approx(rms_expected, rel=0.10)
    fs = 1.0 / surf.grid_step_m
    f, pxx = signal.welch(z, fs=fs, nperseg=4096)
    for lo in [0.125, 0.25, 0.5, 1.0, 2.0, 4.0]:
        band = (f >= lo) & (f < 2 * lo)
        measured = np.trapezoid(pxx[band], f[band])
        expected = quad(lambda n: road.iso_psd_m3(n, gd), f[band][0], f[band][-1])[0]
        assert measured == pytest.approx(expected, rel=0.10), (cls, lo)
    above = f > 11.0  # nothing above the band's upper edge
    assert np.trapezoid(pxx[above], f[above]) < 1e-6 * np.var(z)


def test_abel_pair_reproduces_iso_psd_and_class_values():
    assert [road.ISO_CLASSES_M3[c] for c in "ABCDE"] == pytest.approx(
        [16e-6, 64e-6, 256e-6, 1024e-6, 4096e-6])
    gd = road.ISO_CLASSES_M3["B"]
    for n in [0.03, 0.4, 2.0, 6.0]:
        mmax = np.sqrt(10.0 ** 2 - n ** 2)
        # substitute m = mmax sin(t) to remove the cut-off singularity
        f = lambda t: road.isotropic_spectrum_2d(np.hypot(n, mmax * np.sin(t)), gd) * mmax * np.cos(t)
        line_psd = 4 * quad(f, 0, np.pi / 2, limit=200, epsabs=0, epsrel=1e-10)[0]
        assert line_psd == pytest.approx(road.iso_psd_m3(n, gd), rel=1e-6)


def test_importance_weights_are_unbiased_and_bounded():
    psi = np.linspace(0, np.pi / 2, 200001)[None, :]
    for w in [1.5, 2.0, 3.0]:
        _, m, weight = road._lateral_sample(np.array([[0.01], [0.3], [3.0], [9.99]]), psi, w, 10.0)
        assert np.trapezoid(weight, psi[0], axis=1) * 2 / np.pi == pytest.approx(1.0, rel=1e-4)
        assert weight.max() < 2.5 and np.all(m >= 0)


def test_theoretical_coherence_matches_unbounded_power_law():
    # for s ~ k^-3 (w = 2, no cut-off) the line coherence is (z K1(z))^2, z = 2 pi n dy
    for n, dy in [(0.5, 0.2), (1.0, 0.2), (1.0, 0.4)]:
        z = 2 * np.pi * n * dy
        assert road.line_coherence(n, dy)[0] == pytest.approx((z * k1(z)) ** 2, abs=0.01)
    assert road.line_coherence(1.0, 0.2)[0] == pytest.approx(0.25, abs=0.02)
    assert road.line_coherence(4.0, 0.2)[0] < 1e-3
    assert road.line_coherence(1.0, 0.0)[0] == pytest.approx(1.0, abs=1e-9)


def test_coherence_between_two_lines_matches_the_isotropic_model():
    surf = road.IsoSurface(road.ISO_CLASSES_M3["A"], seed=11)
    fs = 1.0 / surf.grid_step_m
    for dy in [0.2, 0.5]:
        a, b = surf.line_grid(0.1), surf.line_grid(0.1 + dy)
        f, coh = signal.coherence(a, b, fs=fs, nperseg=2048)
        for n in [0.25, 1.0, 2.0, 4.0]:
            band = (f > 0.9 * n) & (f < 1.1 * n)
            theory = float(np.mean(road.line_coherence(f[band], dy)))
            assert np.mean(coh[band]) == pytest.approx(theory, abs=0.04), (dy, n)
    f, coh = signal.coherence(surf.line_grid(0.0), surf.line_grid(0.2), fs=fs, nperseg=2048)
    assert np.mean(coh[(f > 0.9) & (f < 1.1)]) == pytest.approx(0.25, abs=0.05)
    assert np.mean(coh[(f > 3.6) & (f < 4.4)]) < 0.03


def test_same_seed_same_surface_independent_of_query():
    a = road.IsoSurface(64e-6, seed=7)
    b = road.IsoSurface(64e-6, seed=7)
    c = road.IsoSurface(64e-6, seed=8)
    x = np.linspace(-50.0, 150.0, 20001)
    za = a.elevation_m(x, 0.3)
    np.testing.assert_array_equal(za, b.elevation_m(x, 0.3))
    assert np.corrcoef(za, c.elevation_m(x, 0.3))[0, 1] < 0.5
    # a sub-range queried on its own sees the same road
    np.testing.assert_allclose(a.elevation_m(x[5000:6000], 0.3), za[5000:6000], rtol=0, atol=1e-15)
    # the same line again after another line was cached
    a.elevation_m(x, 0.0)
    a.elevation_m(x, 0.1)
    np.testing.assert_array_equal(a.elevation_m(x, 0.3), za)


def test_interpolated_surface_equals_the_spectral_sum():
    surf = road.IsoSurface(256e-6, seed=3, period_m=256.0, lateral_waves=3)
    rng = np.random.default_rng(0)
    x = rng.uniform(-300, 300, 40)
    y = 0.23
    n = surf._index / surf.period_m
    c = (surf._coef * np.exp(2j * np.pi * surf._m_cpm * y)).sum(axis=1)
    exact = np.real(np.exp(2j * np.pi * np.outer(x, n)) @ c)
    got = surf.elevation_m(x, y)
    rms = np.std(surf.line_grid(y))
    assert np.max(np.abs(got - exact)) < 0.01 * rms


def test_csv_road_reads_interpolates_and_rejects_bad_files(tmp_path):
    good = tmp_path / "p.csv"
    good.write_text("x_m,elevation_m\n-40,0.0\n0,0.004\n10,-0.006\n70,0\n")
    r = road.CsvRoad(good)
    np.testing.assert_allclose(r.elevation_m(np.array([-40, -20, 5, 40])), [0, 0.002, -0.001, -0.003])
    with pytest.raises(ScenarioError, match="covers"):
        r.elevation_m(np.array([-50.0]))
    bad_cases = {
        "missing.csv": None,
        "nan.csv": "x_m,elevation_m\n0,0\n1,nan\n2,0\n",
        "mono.csv": "x_m,elevation_m\n0,0\n2,0\n1,0\n",
        "text.csv": "x_m,elevation_m\n0,0\n1,abc\n",
        "short.csv": "x_m,elevation_m\n0,0\n",
        "onecol.csv": "0\n1\n",
    }
    for name, text in bad_cases.items():
        p = tmp_path / name
        if text is not None:
            p.write_text(text)
        with pytest.raises(ScenarioError, match=name):
            road.CsvRoad(p)


def test_fade_in_is_a_raised_cosine_from_the_start():
    class Ones:
        def elevation_m(self, x, y=0.0):
            return np.ones(np.shape(x))
    line = road.FadedLine(Ones(), y_m=0.0, x_start_m=-30.0, fade_in_m=10.0)
    z = line(np.array([-40.0, -30.0, -27.5, -25.0, -20.0, 0.0]))
    np.testing.assert_allclose(z, [0, 0, 0.5 - 0.5 * np.cos(np.pi / 4), 0.5, 1.0, 1.0], atol=1e-12)
    assert np.all(road.SmoothRoad().elevation_m(np.arange(5.0)) == 0)


def test_structure_functions_along_and_across_the_road():
    gd = road.ISO_CLASSES_M3["A"]
    surf = road.IsoSurface(gd, seed=2)
    z0 = surf.line_grid(0.0).copy()
    for d in [0.0625, 0.25, 1.0]:
        along_exp, across_exp = road.structure_functions_m2(d, gd)
        k = int(round(d / surf.grid_step_m))
        along = np.mean((np.roll(z0, -k) - z0) ** 2)
        across = np.mean((surf.line_grid(d) - z0) ** 2)
        assert along == pytest.approx(along_exp, rel=0.05) and across == pytest.approx(across_exp, rel=0.05)
        # isotropic except for the omitted along-road wavenumbers < n_min (predicted deficit)
        deficit = 2 * 0.01 * d * (np.log(1 / (2 * np.pi * 0.01 * d)) + 0.9)
        assert across_exp / along_exp == pytest.approx(1 - deficit, abs=0.01)
    # short lags: isotropic to 1 %; analytic small-lag law D = 2 pi^2 Gd(n0) n0^2 d
    along_exp, across_exp = road.structure_functions_m2(0.0625, gd)
    assert across_exp == pytest.approx(along_exp, rel=0.012)
    assert road.structure_functions_m2(0.5, gd)[0] == pytest.approx(2 * np.pi ** 2 * gd * 0.01 * 0.5, rel=0.1)
