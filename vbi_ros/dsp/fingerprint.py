"""Wheel-input deconvolution and road-fingerprint correlation.

The unsprung accelerations are the output of the linear half-car (Eqs. 1-4) driven by the two
wheel inputs u_1, u_2 (Eqs. 8-9: road + bridge deflection under each wheel). At a speed v a
spatial frequency n (cycles/m) is the temporal frequency f = v n, so on the distance grid

    [A_1(n), A_2(n)]^T = H(2 pi v n) [U_1(n), U_2(n)]^T,
    H(w) = -w^2 [(K + i w C - w^2 M)^-1 B]_{axle rows}                         (Eqs. 1-4)

with B the tyre coupling (k_ui + i w c_ti on the unsprung DOFs). Inverting this 2x2 transfer
matrix frequency by frequency recovers both wheel inputs; because both axles of one vehicle
ride the same wheel path, the road cancels exactly in u_1(x) - u_2(x) (each at its own axle's
position), leaving only the bridge deflection difference y(x, t_1(x)) - y(x, t_2(x)), which is
identically zero off the bridge (supports do not move). That is the bridge signal used by
:mod:`vbi_ros.dsp.transient`. The road itself, band-limited to wavelengths that survive lateral
wander (0.1-1 cycles/m by default), is a fingerprint of the place: cross-correlating it with the
reference pass's gives the shift (:func:`fingerprint_shift`).

Everything here works on plain numpy arrays on a uniform distance grid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbi_ros.params import VehicleParams
from vbi_ros.physics.vehicle import AXLE_DOFS, tyre_input_matrix, tyre_properties, vehicle_matrices


def axle_transfer(v: VehicleParams, omega_rps: np.ndarray) -> np.ndarray:
    """H(w), shape (len(w), 2, 2): wheel inputs (m) -> unsprung absolute accelerations (m/s^2),
    from the half-car of :mod:`vbi_ros.physics.vehicle` (Eqs. 1-4; the tyres couple the inputs
    as k_ui u_i + c_ui du_i/dt)."""
    M, C, K = vehicle_matrices(v)
    Bk = tyre_input_matrix(v)
    Bc = np.zeros_like(Bk)
    Bc[AXLE_DOFS[0], 0], Bc[AXLE_DOFS[1], 1] = tyre_properties(v)[1]
    w = np.asarray(omega_rps, dtype=float)
    Z = K[None] + 1j * w[:, None, None] * C[None] - (w ** 2)[:, None, None] * M[None]
    B = Bk[None] + 1j * w[:, None, None] * Bc[None]
    X = np.linalg.solve(Z, B)            # (nw, 4, 2) displacement per unit input
    return -(w ** 2)[:, None, None] * X[:, 2:4, :]


_BUTTER4 = (1.0, 2.6131259297527532, 3.4142135623730949, 2.6131259297527532, 1.0)


def highpass_gain(ncyc: np.ndarray, cutoff_cpm: float, kind: str = "zero") -> np.ndarray:
    """4th-order high-pass response at frequencies ``ncyc`` (>= 0, any unit, same as cutoff).

    ``kind="zero"``: zero-phase ``r / (1 + r)``, ``r = (n / n_c)^4`` (real). ``"causal"``: the
    Butterworth high-pass ``s^4 / B_4(s)``, ``s = i n / n_c``, whose output at x depends only on
    inputs at <= x (numpy's FFT sign convention); ``"anticausal"``: its mirror (inputs >= x).
    A causal filter keeps the road before a bridge entry free of the bridge's signal.
    """
    q = np.asarray(ncyc, float) / cutoff_cpm
    if kind == "zero":
        r = q ** 4
        return r / (1.0 + r)
    if kind not in ("causal", "anticausal"):
        raise ValueError(f"highpass kind must be zero, causal or anticausal, got {kind!r}")
    sgn = 1.0 if kind == "causal" else -1.0
    s_ = 1j * sgn * q
    b = _BUTTER4
    den = (((b[0] * s_ + b[1]) * s_ + b[2]) * s_ + b[3]) * s_ + b[4]
    return s_ ** 4 / den


def _next_fast_len(n: int) -> int:
    from scipy.fft import next_fast_len
    return next_fast_len(n)


def bandpass(signal: np.ndarray, step_m: float, lo_cpm: float, hi_cpm: float) -> np.ndarray:
    """Zero-phase band-pass by FFT with raised-cosine edges (half an octave wide each side)."""
    s = np.asarray(signal, float)
    n = len(s)
    nfft = _next_fast_len(2 * n)
    spec = np.fft.rfft(s - s.mean(), nfft)
    f = np.fft.rfftfreq(nfft, d=step_m)
    g = np.zeros_like(f)
    with np.errstate(divide="ignore"):
        lf = np.log2(np.maximum(f, 1e-12))
    lo, hi = np.log2(lo_cpm), np.log2(hi_cpm)
    w = 0.5
    g = np.clip((lf - (lo - w / 2)) / w, 0, 1) * np.clip(((hi + w / 2) - lf) / w, 0, 1)
    g = 0.5 - 0.5 * np.cos(np.pi * g)
    return np.fft.irfft(spec * g, nfft)[:n]


@dataclass(frozen=True)
class FingerprintResult:
    """Outcome of a road-profile correlation.

    ``shift_m``: test position = reference position + shift. ``peak`` is the normalised
    correlation coefficient at the best lag, ``rival`` the best one farther than
    ``exclusion_m`` from it; ``n_overlap_m`` the overlap length used.
    """

    shift_m: float
    peak: float
    rival: float
    n_overlap_m: float

    @property
    def clarity(self) -> float:
        return self.peak / max(self.rival, 1e-9)


def normalised_xcorr(test: np.ndarray, ref: np.ndarray, test_w: np.ndarray, ref_w: np.ndarray,
                     min_overlap: int, local: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Weighted normalised cross-correlation rho[k] of ``test[i + k]`` with ``ref[i]``.

    Lags k from -(len(ref)-1) to len(test)-1. Weights (0..1) mask samples out (bridge span,
    tapered edges); the normalisation uses only the overlapping weighted parts, so rho is a
    true correlation coefficient in [-1, 1] at every lag (``local=False``: normalised by the
    whole weighted energies instead, so a lag that overlaps little scores little — right for a
    transient signature). Lags with less than ``min_overlap``
    weighted samples get rho = 0.
    """
    from vbi_ros.dsp.fftconv import fft_convolve as fftconvolve   # (no scipy.signal import)

    t = test * test_w
    r = ref * ref_w
    rr = r[::-1]
    num = fftconvolve(t, rr)                      # sum_i t[i+k] r[i]
    et = fftconvolve(t * t, (ref_w ** 2)[::-1])   # sum_i t^2[i+k] w_r[i]^2
    er = fftconvolve(test_w ** 2, (r * r)[::-1])
    cnt = fftconvolve(test_w, ref_w[::-1])
    lags = np.arange(-(len(ref) - 1), len(test))
    if not local:
        et = np.full_like(num, np.sum(t * t))
        er = np.full_like(num, np.sum(r * r))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = num / np.sqrt(np.maximum(et, 1e-300) * np.maximum(er, 1e-300))
    rho[(cnt < min_overlap) | ~np.isfinite(rho)] = 0.0
    return lags, rho


def fingerprint_shift(test_profile: np.ndarray, test_x0_m: float, ref_profile: np.ndarray,
                      ref_x0_m: float, step_m: float, *, test_mask: np.ndarray | None = None,
                      ref_mask: np.ndarray | None = None, lo_cpm: float = 0.1,
                      hi_cpm: float = 1.0, search: tuple[float, float] | None = None,
                      min_overlap_m: float = 40.0, exclusion_m: float = 1.5,
                      local: bool = True) -> FingerprintResult:
    """Align two band-passed road profiles on the same grid step; returns the shift
    (test x = ref x + shift) of the best normalised-correlation peak with a parabolic sub-sample
    refinement, and the best rival peak outside ``exclusion_m``. ``search`` limits the shift.
    """
    tp = bandpass(test_profile, step_m, lo_cpm, hi_cpm)
    rp = bandpass(ref_profile, step_m, lo_cpm, hi_cpm)
    tw = np.ones_like(tp) if test_mask is None else np.asarray(test_mask, float)
    rw = np.ones_like(rp) if ref_mask is None else np.asarray(ref_mask, float)
    lags, rho = normalised_xcorr(tp, rp, tw, rw, int(min_overlap_m / step_m), local)
    shifts = test_x0_m - ref_x0_m + lags * step_m
    ok = np.ones_like(rho, bool)
    if search is not None:
        ok &= (shifts >= search[0]) & (shifts <= search[1])
    if not ok.any() or not np.any(rho[ok] > 0):
        return FingerprintResult(float("nan"), 0.0, 0.0, 0.0)
    rr = np.where(ok, rho, -np.inf)
    k = int(np.argmax(rr))
    frac = 0.0
    if 0 < k < len(rho) - 1 and np.isfinite(rr[k - 1]) and np.isfinite(rr[k + 1]):
        den = rr[k - 1] - 2 * rr[k] + rr[k + 1]
        if den < 0:
            frac = 0.5 * (rr[k - 1] - rr[k + 1]) / den
    far = np.abs(shifts - shifts[k]) > exclusion_m
    rival = float(np.max(rr[far & ok])) if np.any(far & ok) else 0.0
    overlap = float(np.sum(tw) * step_m)
    return FingerprintResult(float(shifts[k] + frac * step_m), float(rr[k]), max(rival, 0.0), overlap)


def deconvolve_time(a1: np.ndarray, a2: np.ndarray, dt_s: float, vehicle: VehicleParams,
                           filters) -> list[tuple[np.ndarray, np.ndarray]]:
    """MIMO inversion of H(w) on a uniform time grid, one output pair per high-pass."""
    a = np.vstack([a1, a2])
    n = a.shape[1]
    pad = min(n - 1, max(n // 2, 1))
    ext = np.concatenate([a[:, pad:0:-1], a, a[:, -2:-pad - 2:-1]], axis=1)
    ext = ext - ext.mean(axis=1, keepdims=True)
    nfft = _next_fast_len(ext.shape[1])
    spec = np.fft.rfft(ext, nfft, axis=1)
    f_hz = np.fft.rfftfreq(nfft, d=dt_s)
    U = np.zeros_like(spec)
    good = f_hz > 0
    H = axle_transfer(vehicle, 2.0 * np.pi * f_hz[good])
    U[:, good] = np.einsum("kij,jk->ik", np.linalg.inv(H), spec[:, good])
    res = []
    for hz, kind in filters:
        u = np.fft.irfft(U * highpass_gain(f_hz, hz, kind), nfft, axis=1)[:, pad:pad + n]
        res.append((u[0], u[1]))
    return res


def wheel_inputs_multi(x0_m: float, step_m: float, front_mps2: np.ndarray,
                       rear_shifted_mps2: np.ndarray, stamp_s: np.ndarray, wheelbase_m: float,
                       vehicle: VehicleParams, filters: tuple[tuple[float, str], ...],
                       ) -> tuple[float, list[tuple[np.ndarray, np.ndarray]]]:
    """Wheel inputs (x0', [(u_1(x), u_2(x)) per high-pass]) on the subtraction grid, each at its own axle's
    position, for ANY speed profile: the half-car is time-invariant, not distance-invariant, so
    both accelerations are put on a uniform time grid (front at the time it was at x, rear at
    the time the FRONT was at x + wheelbase... i.e. ``a_2(t) = S2(x_f(t) - L)``), inverted
    through H(w) (Eqs. 1-4) once, high-passed by each ``(cutoff_hz, kind)`` of ``filters``
    (see :func:`highpass_gain`), and
    mapped back to distance. ``stamp_s[i]`` is the time the front axle was at grid point i
    (strictly increasing). The result covers [x0 + L, x_end - L] (one wheelbase lost each side).
    """
    s1 = np.asarray(front_mps2, float)
    s2 = np.asarray(rear_shifted_mps2, float)
    ts = np.asarray(stamp_s, float)
    n = len(s1)
    x = x0_m + step_m * np.arange(n)
    k = int(np.ceil(wheelbase_m / step_m - 1e-9))
    if n <= 2 * k + 16:
        raise ValueError("wheel_inputs_multi: window shorter than two wheelbases + 16 samples")
    if not np.all(np.diff(ts) > 0):
        raise ValueError("wheel_inputs_multi: stamps must increase strictly along the window")
    # time span where both axles are inside the window: front in [x0 + L, x_end]
    t_lo = float(np.interp(x0_m + wheelbase_m, x, ts))
    t_hi = ts[-1]
    v_max = float(np.max(step_m / np.diff(ts)))
    dt = min(step_m / max(v_max, 1e-6), 0.002)
    nt = int(np.floor((t_hi - t_lo) / dt)) + 1
    if nt > 4_000_000:
        raise ValueError("wheel_inputs_multi: window too long in time (vehicle nearly stopped)")
    t = t_lo + dt * np.arange(nt)
    xf = np.interp(t, ts, x)                       # front position at each instant
    from vbi_ros.dsp.spline import cubic_spline     # (scipy's CubicSpline, without its import)
    a1 = cubic_spline(x, s1)(xf)
    a2 = cubic_spline(x, s2)(xf - wheelbase_m)     # rear was at xf - L at time t
    xo = x[k:n - k]                                 # common own-position grid
    out = []
    for u1t, u2t in deconvolve_time(a1, a2, dt, vehicle, filters):
        out.append((np.interp(xo, xf, u1t), np.interp(xo, xf - wheelbase_m, u2t)))
    return float(xo[0]), out
