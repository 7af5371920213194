"""The detector's scipy.signal-free DSP (issue 12 start-up): vbi_ros.dsp.iir (Butterworth
band-pass design, initial state, filtering) and vbi_ros.dsp.fftconv (FFT convolution, zoom DFT),
against SciPy and against analytical values."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from vbi_ros.dsp.fftconv import fft_convolve, zoom_dft
from vbi_ros.dsp.iir import butter_band_sos, sos_filter, sos_initial_state

BANDS = [(lo, lo * f) for lo in np.geomspace(1e-3, 0.45, 17) for f in (1.1, 2.0, 6.0, 30.0) if lo * f < 0.95]


@pytest.mark.parametrize("order", [2, 4, 6])
def test_the_band_pass_design_and_initial_state_are_scipys_bit_for_bit(order):
    for lo, hi in BANDS:
        sos = signal.butter(order, [lo, hi], btype="band", output="sos")
        assert np.array_equal(butter_band_sos(order, lo, hi), sos), (lo, hi)
        assert np.array_equal(sos_initial_state(sos), signal.sosfilt_zi(sos)), (lo, hi)


def test_the_band_pass_passes_its_centre_and_halves_the_power_at_its_edges():
    """Butterworth: |H| = 1 at the (pre-warped) geometric centre, 1/sqrt(2) at both edges."""
    lo, hi = 0.02, 0.08
    sos = butter_band_sos(4, lo, hi)
    warp = np.tan(np.pi * np.array([lo, hi]) / 2)
    centre = 2 / np.pi * np.arctan(np.sqrt(warp[0] * warp[1]))   # fraction of Nyquist
    n = np.arange(40000)
    for f, gain in ((centre, 1.0), (lo, 2 ** -0.5), (hi, 2 ** -0.5)):
        y = sos_filter(sos, np.sin(np.pi * f * n), np.zeros((4, 2)))[20000:]
        assert np.max(np.abs(y)) == pytest.approx(gain, rel=2e-3), f


@pytest.mark.skipif(np.finfo(np.longdouble).eps >= np.finfo(float).eps, reason="no extended precision")
def test_the_filter_is_sosfilt_to_rounding_and_no_less_accurate():
    """Against SciPy's sosfilt run in extended precision (the reference), the banded solve errs
    no more than SciPy's own double-precision sosfilt; and it is SciPy's to 1e-12 of the output
    down to bands at 0.003 of Nyquist (below that, both err by ~3e-12 against the reference)."""
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.standard_normal(8000)) * 0.02 + rng.standard_normal(8000) + 4.0
    for lo, hi in [(0.001, 0.005), (0.002, 0.01), (0.003, 0.05), (0.01, 0.05), (0.1, 0.4), (0.5, 0.9)]:
        sos = signal.butter(4, [lo, hi], btype="band", output="sos")
        zi = signal.sosfilt_zi(sos) * x[0]
        ref, _ = signal.sosfilt(sos, x, zi=zi)
        exact, _ = signal.sosfilt(sos.astype(np.longdouble), x.astype(np.longdouble), zi=zi.astype(np.longdouble))
        got = sos_filter(sos, x, zi)
        assert np.max(np.abs(got - exact)) <= np.max(np.abs(ref - exact)), (lo, hi)
        if lo >= 0.003:
            assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref)), (lo, hi)
    assert sos_filter(sos, x[:1], zi).shape == (1,)


def test_bad_band_is_a_clear_error():
    for order, lo, hi in ((4, 0.2, 0.1), (4, 0.0, 0.1), (4, 0.1, 1.0), (3, 0.1, 0.2)):
        with pytest.raises(ValueError, match="even order >= 2 and 0 < lo < hi < 1"):
            butter_band_sos(order, lo, hi)


def test_fft_convolution_is_scipys_bit_for_bit_and_the_true_convolution():
    rng = np.random.default_rng(5)
    for na, nb in ((1, 1), (7, 300), (1000, 999), (4097, 13)):
        a, b = rng.standard_normal(na), rng.standard_normal(nb)
        got = fft_convolve(a, b)
        assert np.array_equal(got, signal.fftconvolve(a, b))
        assert np.allclose(got, np.convolve(a, b), rtol=0, atol=1e-12 * np.sqrt(na * nb))
    assert fft_convolve(np.array([]), np.ones(3)).size == 0
    with pytest.raises(ValueError):
        fft_convolve(np.ones((2, 2)), np.ones(2))


def test_the_zoom_dft_is_scipys_bit_for_bit_and_the_dft():
    rng = np.random.default_rng(9)
    x = rng.standard_normal(900)
    fs, f1, f2, m = 200.0, 3.0, 41.0, 380
    got = zoom_dft(x, f1, f2, m, fs)
    assert np.array_equal(got, signal.zoom_fft(x, [f1, f2], m=m, fs=fs, endpoint=False))
    f = f1 + (f2 - f1) * np.arange(m) / m
    direct = np.exp(-2j * np.pi * np.outer(f, np.arange(900)) / fs) @ x
    assert np.max(np.abs(got - direct)) <= 1e-9 * np.max(np.abs(direct))
