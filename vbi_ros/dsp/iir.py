"""A Butterworth band-pass, run forward and backward, without importing ``scipy.signal``.

``import scipy.signal`` also imports scipy.stats and scipy.optimize (about 0.3 s of CPU, a fifth of
a ``vbi-ros detect``), while the detector's vehicle check needs only a 4th-order Butterworth
band-pass applied forward-backward. This module designs it as
``scipy.signal.butter(order, [lo, hi], btype="band", output="sos")`` does (analog prototype
poles, band-pass transform, bilinear transform with pre-warping, sections paired as
``zpk2sos(pairing="nearest")`` pairs them for this pole/zero set: each conjugate pole pair,
closest to the unit circle last, takes the two zeros nearest to it), with the initial state of
``sosfilt_zi``, and filters each section as a banded lower-triangular system solved by LAPACK
``dtbtrs`` (``scipy.linalg``, imported anyway): the same difference equation as ``sosfilt``'s
direct form II transposed, summed in another order, so results agree to rounding (about 1e-13
relative; test_iir checks the design and the filtering against SciPy).
"""
from __future__ import annotations

import numpy as np


def _conjugate_upper(p: np.ndarray) -> np.ndarray:
    """The upper-half-plane member of each conjugate pair, averaged with its partner's conjugate
    and ordered as ``scipy.signal`` orders them (by real part, then |imag|); all poles complex."""
    p = p[np.lexsort((abs(p.imag), p.real))]
    zp, zn = p[p.imag > 0], p[p.imag < 0]
    if len(zp) != len(zn) or len(zp) + len(zn) != len(p):
        raise ValueError("band-pass poles must come in complex-conjugate pairs")
    tol = 100 * np.finfo(float).eps
    same_real = np.diff(zp.real) <= tol * abs(zp[:-1])
    diffs = np.diff(np.concatenate(([0], same_real, [0])))
    for start, stop in zip(np.nonzero(diffs > 0)[0], np.nonzero(diffs < 0)[0] + 1):
        for chunk in (zp[start:stop], zn[start:stop]):
            chunk[...] = chunk[np.lexsort([abs(chunk.imag)])]
    return (zp + zn.conj()) / 2


def butter_band_sos(order: int, lo: float, hi: float) -> np.ndarray:
    """Second-order sections (order, 6) of the digital Butterworth band-pass of an even ``order``
    between ``lo`` and ``hi`` (fractions of the Nyquist frequency, 0 < lo < hi < 1; an even order
    has only complex poles, the case the section pairing here follows)."""
    if not (order >= 2 and order % 2 == 0 and 0.0 < lo < hi < 1.0):
        raise ValueError(f"band-pass needs an even order >= 2 and 0 < lo < hi < 1, got {order}, {lo}, {hi}")
    fs = 2.0
    warped = 2 * fs * np.tan(np.pi * np.array([lo, hi], dtype=float) / fs)
    bw, wo = warped[1] - warped[0], np.sqrt(warped[0] * warped[1])
    m = np.arange(-order + 1, order, 2, dtype=float)
    p = -np.exp(1j * np.pi * m / (2 * order))                       # analog prototype (buttap)
    p_lp = (p * bw / 2).astype(np.complex128)
    p_bp = np.concatenate((p_lp + np.sqrt(p_lp**2 - wo**2), p_lp - np.sqrt(p_lp**2 - wo**2)))
    z_bp = np.zeros(order, dtype=np.complex128)                     # lp2bp: `order` zeros at s = 0
    k = 1.0 * bw**order
    fs2 = 2.0 * fs                                                  # bilinear transform
    p_z = (fs2 + p_bp) / (fs2 - p_bp)
    z_z = np.concatenate(((fs2 + z_bp) / (fs2 - z_bp), -np.ones(order))).real
    k_z = k * np.real(np.prod(fs2 - z_bp) / np.prod(fs2 - p_bp))
    zeros = list(np.sort(z_z))
    poles = _conjugate_upper(p_z)
    sos = np.zeros((order, 6))
    for si in range(order - 1, -1, -1):
        i = int(np.argmin(np.abs(1 - np.abs(poles))))              # nearest the unit circle
        p1 = poles[i]
        poles = np.delete(poles, i)
        z2 = []
        for _ in range(2):
            j = int(np.argsort(np.abs(np.asarray(zeros) - p1))[0])
            z2.append(zeros.pop(j))
        sos[si, :3] = np.poly(z2)
        sos[si, 3:] = np.poly([p1, p1.conj()]).real
    sos[0, :3] *= k_z
    return sos


def sos_initial_state(sos: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfilt_zi(sos)``: each section's steady state for a unit step."""
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for s in range(sos.shape[0]):
        b, a = sos[s, :3] / sos[s, 3], sos[s, 3:] / sos[s, 3]
        i_minus_a = np.array([[1.0 + a[1], -1.0], [a[2], 1.0]])  # eye(2) - companion(a).T
        zi[s] = scale * np.linalg.solve(i_minus_a, b[1:] - a[1:] * b[0])
        scale *= np.sum(sos[s, :3]) / np.sum(sos[s, 3:])
    return zi


def sos_filter(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfilt(sos, x, zi=zi)[0]`` of a 1-D float signal (to rounding): per
    section, y[n] + a1 y[n-1] + a2 y[n-2] = b0 x[n] + b1 x[n-1] + b2 x[n-2] with the direct-form-II
    state ``zi`` entering the first two samples, solved as a unit lower-triangular banded system."""
    from scipy.linalg.lapack import dtbtrs

    y = np.array(x, dtype=float)
    n = y.shape[0]
    for s in range(sos.shape[0]):
        b0, b1, b2, a0, a1, a2 = sos[s] / sos[s, 3]
        r = b0 * y
        r[1:] += b1 * y[:-1]
        r[2:] += b2 * y[:-2]
        r[0] += zi[s, 0]
        if n > 1:
            r[1] += zi[s, 1]
        ab = np.empty((3, n))
        ab[0], ab[1], ab[2] = 1.0, a1, a2
        out, info = dtbtrs(ab, r.reshape(-1, 1), uplo="L", diag="U", overwrite_b=1)
        if info != 0:
            raise ValueError(f"band-pass filter: LAPACK dtbtrs failed (info {info})")
        y = out[:, 0]
    return y
