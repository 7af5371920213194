"""FFT convolution and the zoom DFT on :mod:`scipy.fft` alone (no ``scipy.signal`` import).

``import scipy.signal`` also imports scipy.stats and scipy.optimize (about 0.3 s of CPU per
``vbi-ros detect``). These are the operations of ``scipy.signal.fftconvolve(a, b)`` (full mode,
1-D real input) and ``scipy.signal.zoom_fft`` (Bluestein's chirp-z transform on an arc of the unit
circle), step for step with the same ``scipy.fft`` calls, so the results are bit-identical
(test_fftconv checks them against SciPy).
"""
from __future__ import annotations

import numpy as np


def fft_convolve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Full linear convolution of two real 1-D arrays (``scipy.signal.fftconvolve(a, b)``)."""
    from scipy import fft as sp_fft

    a, b = np.asarray(a), np.asarray(b)
    if a.ndim != 1 or b.ndim != 1 or np.iscomplexobj(a) or np.iscomplexobj(b):
        raise ValueError("fft_convolve takes two real 1-D arrays")
    if a.size == 0 or b.size == 0:
        return np.asarray([])
    a = a.astype(np.float64) if a.dtype.kind in "iub" else a
    b = b.astype(np.float64) if b.dtype.kind in "iub" else b
    n = a.shape[0] + b.shape[0] - 1
    nfft = sp_fft.next_fast_len(n, True)
    out = sp_fft.irfftn(sp_fft.rfftn(a, [nfft], axes=[0]) * sp_fft.rfftn(b, [nfft], axes=[0]), [nfft], axes=[0])
    return out[:n].copy()


def zoom_dft(x: np.ndarray, f1_hz: float, f2_hz: float, m: int, fs_hz: float) -> np.ndarray:
    """The DFT of the 1-D ``x`` at the ``m`` frequencies f1 + (f2 - f1) k / m, k = 0..m-1
    (``scipy.signal.zoom_fft(x, [f1, f2], m=m, fs=fs, endpoint=False)``)."""
    from scipy.fft import fft, ifft, next_fast_len

    x = np.asarray(x)
    n = x.shape[-1]
    if x.ndim != 1 or n < 1 or m < 1:
        raise ValueError("zoom_dft takes a non-empty 1-D array and m >= 1")
    k = np.arange(max(m, n), dtype=np.min_scalar_type(-max(m, n) ** 2))
    scale = (f2_hz - f1_hz) / fs_hz
    wk2 = np.exp(-(1j * np.pi * scale * k**2) / m)
    ak = np.exp(-2j * np.pi * f1_hz / fs_hz * k[:n])
    awk2 = ak * wk2[:n]
    nfft = next_fast_len(n + m - 1)
    fwk2 = fft(1 / np.hstack((wk2[n - 1:0:-1], wk2[:m])), nfft)
    y = ifft(fwk2 * fft(x * awk2, nfft))
    return y[n - 1:n + m - 1] * wk2[:m]
