"""Identify the vehicle from ordinary driving (no bridge needed): ``vbi-ros vehicle identify``.

* **Wheelbase.** Both axles roll over the same road, the rear one wheelbase W later. Each axle's
  acceleration is put on a uniform grid of its own odometer distance (the odometer reading at
  every IMU stamp), so front(d) and rear(d + W) are the same road (Eqs. 8-9 off a bridge). W is
  the lag of the peak of their normalised cross-correlation: coarse in 1.5-25 Hz (a sharp,
  unambiguous peak), then refined in 1.5-7 Hz (below the axle hops, where both unsprung masses
  follow the road and axles of different make do not bias the lag).
* **Axle-hop frequency and damping** (per axle). With the body nearly still at the axle-hop
  frequency, each axle is a 2-DOF quarter car (Eqs. 1-4 with the body's share on that axle,
  typical mass and stiffness ratios, :func:`quarter_car_acc_gain`). Its acceleration PSD under a
  road of PSD ~ n^-w is A f^beta |z_u/u|^2 + N (N the sensor noise floor); the Welch PSD is
  fitted in log over 2.5-40 Hz (< 0.35 fs) for the hop frequency and its damping ratio.
* **Uncertainty.** Every figure is estimated again on K >= 4 consecutive stretches of the
  drive; its 1-sigma is the spread of those over sqrt(K) (floored by the grid step for W).

A drive shorter than ``min_distance_m`` of moving road, or whose road response is too weak
(correlation peak below ``min_peak``), identifies nothing: :class:`IdentifyError`.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from vbi_ros.dsp.iir import butter_band_sos, sos_filter, sos_initial_state
from vbi_ros.errors import UserError
from vbi_ros.params import VehicleParams


class IdentifyError(UserError):
    """The drive cannot identify the vehicle (too short, too smooth, ...)."""


@dataclass(frozen=True)
class IdentifyConfig:
    step_m: float = 0.01               # distance grid for the lag
    min_speed_mps: float = 3.0         # samples slower than this are not used
    min_distance_m: float = 600.0      # moving road needed
    wheelbase_range_m: tuple[float, float] = (1.0, 9.0)
    coarse_band_hz: tuple[float, float] = (1.5, 25.0)
    fine_band_hz: tuple[float, float] = (18.0, 40.0)   # above the axle hops (capped at 0.35 fs)
    min_peak: float = 0.5              # correlation peak below this: road too smooth / sensors unrelated
    hop_band_hz: tuple[float, float] = (2.5, 40.0)
    welch_s: float = 4.0
    segments: int = 4                  # stretches for the uncertainty


@dataclass(frozen=True)
class Estimate:
    value: float
    sigma: float

    def __str__(self) -> str:
        return f"{self.value:.4g} +- {self.sigma:.2g}"


@dataclass(frozen=True)
class Identification:
    wheelbase_m: Estimate
    hop_front_hz: Estimate
    hop_rear_hz: Estimate
    damping_front: Estimate            # zeta of the axle hop
    damping_rear: Estimate
    distance_m: float
    speed_mps: tuple[float, float]     # 5th / 95th percentile
    lag_peak: float

    def to_dict(self) -> dict:
        d = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            d[f.name] = {"value": v.value, "sigma": v.sigma} if isinstance(v, Estimate) else v
        return d


@dataclass
class DriveSeries:
    """Raw axle accelerations (gravity included or not: the mean is removed) and odometry."""

    front_t_s: np.ndarray
    front_mps2: np.ndarray
    rear_t_s: np.ndarray
    rear_mps2: np.ndarray
    odom_t_s: np.ndarray
    odom_m: np.ndarray
    speed_mps: np.ndarray


def series_from_batches(batches) -> DriveSeries:
    """Collect the detector topics of bag batches (DESIGN.md Batch contract) into arrays."""
    from vbi_ros.detector.offline import TOPIC_FRONT, TOPIC_ODOM, TOPIC_REAR
    parts: dict[str, list] = {TOPIC_FRONT: [], TOPIC_REAR: [], TOPIC_ODOM: []}
    for b in batches:
        if b.topic in parts:
            parts[b.topic].append(b)

    def cat(topic, key):
        bs = parts[topic]
        if not bs:
            raise IdentifyError(f"the drive has no {topic} messages")
        t = np.concatenate([np.asarray(b.stamp_ns, np.int64) for b in bs])
        v = np.concatenate([np.asarray(b.values[key], float) for b in bs])
        o = np.argsort(t, kind="stable")
        t, v = t[o], v[o]
        keep = np.concatenate([[True], np.diff(t) > 0]) & np.isfinite(v)
        return t[keep], v[keep]

    tf, af = cat(TOPIC_FRONT, "acc_z_mps2")
    tr, ar = cat(TOPIC_REAR, "acc_z_mps2")
    to, do = cat(TOPIC_ODOM, "distance_m")
    _, vo = cat(TOPIC_ODOM, "speed_mps")
    t0 = min(tf[0], tr[0], to[0])
    s = lambda t: (t - t0) * 1e-9
    n = min(len(to), len(vo))
    return DriveSeries(s(tf), af, s(tr), ar, s(to[:n]), do[:n], vo[:n])


# ------------------------------------------------------------------------------------------
# wheelbase
# ------------------------------------------------------------------------------------------
def _on_distance(t_s, acc, odom_t, odom_m, step_m, x0, n):
    d = np.interp(t_s, odom_t, odom_m)
    keep = np.concatenate([[True], np.diff(d) > 1e-6])
    d, a = d[keep], acc[keep] - np.mean(acc[keep])
    x = x0 + step_m * np.arange(n)
    return np.interp(x, d, a, left=np.nan, right=np.nan)


def _bandpass_m(sig, step_m, lo_cpm, hi_cpm):
    nyq = 0.5 / step_m
    hi = min(hi_cpm, 0.9 * nyq)
    return _filtfilt(_band(lo_cpm / nyq, hi / nyq), sig)


@dataclass(frozen=True)
class _Band:
    sos: np.ndarray        # sections of the 4th-order Butterworth band-pass (read-only)
    zi: np.ndarray         # sosfilt_zi(sos): the steady state of a unit step (read-only)
    edge: int              # odd-extension length, 3 x the filter's taps (as sosfiltfilt)


@functools.lru_cache(maxsize=32)
def _band(lo: float, hi: float) -> _Band:
    """The band-pass and its initial state, cached: a window's lag search filters both axles,
    the whole road and each piece with the same two bands, and designing the filter and its
    initial state (``butter``, ``sosfilt_zi``) for each of those 12 filterings was 80 % of the
    vehicle check on a decision's path."""
    sos = butter_band_sos(4, lo, hi)
    ntaps = 2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    zi = sos_initial_state(sos)
    sos.setflags(write=False)
    zi.setflags(write=False)
    return _Band(sos, zi, 3 * ntaps)


def _filtfilt(band: _Band, sig) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(band.sos, sig)`` of a 1-D signal (odd padding, default length)
    with the band's cached initial state, filtered by :func:`vbi_ros.dsp.iir.sos_filter` (SciPy's
    to rounding, without importing scipy.signal; test_lookahead checks it against SciPy)."""
    x = np.asarray(sig)
    n = band.edge
    if x.ndim != 1 or x.shape[0] <= n:
        raise ValueError(f"the length of the input vector x must be greater than padlen, which is {n}")
    ext = np.concatenate((2 * x[:1] - x[n:0:-1], x, 2 * x[-1:] - x[-2:-(n + 2):-1]))
    y = sos_filter(band.sos, ext, band.zi * ext[:1])
    y = sos_filter(band.sos, y[::-1], band.zi * y[-1:])
    return y[::-1][n:-n]


def _xcorr_peak(a, b, step_m, lo_m, hi_m):
    """Lag L in [lo_m, hi_m] maximising corr(a(d), b(d + L)); (L, peak)."""
    n = len(a)
    k0, k1 = int(np.floor(lo_m / step_m)), int(np.ceil(hi_m / step_m))
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    c = np.fft.irfft(np.conj(np.fft.rfft(a, nfft)) * np.fft.rfft(b, nfft), nfft)
    lags = np.arange(k0, k1 + 1)
    cc = c[lags % nfft] / max(n - np.abs(lags).mean(), 1)
    norm = np.sqrt(np.mean(a * a) * np.mean(b * b))
    cc = cc / norm if norm > 0 else cc * 0.0
    j = int(np.argmax(cc))
    frac = 0.0
    if 0 < j < len(cc) - 1:
        y0, y1, y2 = cc[j - 1], cc[j], cc[j + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return float((lags[j] + frac) * step_m), float(cc[j])


def _wheelbase(front, rear, step_m, v_med, fs_hz, cfg: IdentifyConfig):
    lo, hi = cfg.wheelbase_range_m
    cl, ch = (f / v_med for f in cfg.coarse_band_hz)
    fl, fh = (min(f, 0.35 * fs_hz) / v_med for f in cfg.fine_band_hz)
    if fh <= 1.2 * fl:
        fl, fh = cfg.coarse_band_hz[0] / v_med, 0.35 * fs_hz / v_med
    wc, peak = _xcorr_peak(_bandpass_m(front, step_m, cl, ch), _bandpass_m(rear, step_m, cl, ch), step_m, lo, hi)
    if not (lo < wc < hi):
        return float("nan"), peak
    half = min(0.3, 0.4 / fh)           # within less than half a period of the fine band
    wf, _ = _xcorr_peak(_bandpass_m(front, step_m, fl, fh), _bandpass_m(rear, step_m, fl, fh), step_m,
                        wc - half, wc + half)
    return (wf if abs(wf - wc) < half * 0.95 else wc), peak


# ------------------------------------------------------------------------------------------
# axle hop
# ------------------------------------------------------------------------------------------
HOP_MASS_RATIO = 0.15       # m_u / (body share on that axle), typical of buses, trucks and cars
HOP_STIFFNESS_RATIO = 0.10  # k_s / (k_s + k_u)


def quarter_car_acc_gain(f, fn, zeta, rho=HOP_STIFFNESS_RATIO, mu=HOP_MASS_RATIO):
    """|z_u'' / u|^2 / w^4 of a 2-DOF quarter car (Eqs. 1-4 with the body's share on one axle):
    axle-hop frequency fn = sqrt((k_u + k_s) / m_u) / 2 pi, zeta = c_s / (2 sqrt((k_u + k_s) m_u)),
    rho = k_s / (k_u + k_s), mu = m_u / m_body_share. The body's motion shifts the heavily damped
    axle hop of a light car by ~5 %: the 1-DOF form (body still) would miss that."""
    w = 2 * np.pi * np.asarray(f, float)
    wn = 2 * np.pi * fn
    cs = 2j * w * zeta * wn
    a11 = -w * w + mu * (rho * wn ** 2 + cs)
    a12 = -mu * (rho * wn ** 2 + cs)
    a21 = -(rho * wn ** 2 + cs)
    a22 = -w * w + wn ** 2 + cs
    zu = a11 * (1 - rho) * wn ** 2 / (a11 * a22 - a12 * a21)
    return np.abs(zu) ** 2


def _hop_model(p, f):
    log_a, beta, fn, zeta, log_n = p
    return np.log(np.exp(log_a) * f ** beta * quarter_car_acc_gain(f, fn, zeta) + np.exp(log_n))


def fit_axle_hop(acc: np.ndarray, fs_hz: float, cfg: IdentifyConfig = IdentifyConfig()) -> tuple[float, float]:
    """(f_hop in Hz, zeta) from the Welch PSD of one axle's acceleration."""
    from scipy.optimize import least_squares
    from scipy.signal import welch

    nper = int(min(len(acc), round(cfg.welch_s * fs_hz)))
    f, pxx = welch(acc - np.mean(acc), fs=fs_hz, nperseg=nper)
    band = (f >= cfg.hop_band_hz[0]) & (f <= min(cfg.hop_band_hz[1], 0.35 * fs_hz)) & (pxx > 0)
    f, y = f[band], np.log(pxx[band])
    if f.size < 20:
        raise IdentifyError("too few spectral lines for the axle-hop fit (IMU rate too low?)")
    sm = np.convolve(y - 2 * np.log(f), np.ones(9) / 9, mode="same")
    mid = (f > 4.0) & (f < min(25.0, f[-1]))
    fn0 = float(f[mid][np.argmax(sm[mid])]) if mid.any() else 10.0
    log_n0 = float(np.percentile(y, 5))
    p0 = [float(np.median(y - 2 * np.log(f))), 2.0, fn0, 0.2, log_n0]
    lo = [-60.0, -2.0, 2.0, 0.01, -60.0]
    hi = [60.0, 6.0, min(45.0, 0.45 * fs_hz), 1.5, 20.0]
    sol = least_squares(lambda p: _hop_model(p, f) - y, np.clip(p0, lo, hi), bounds=(lo, hi), loss="soft_l1")
    return float(sol.x[2]), float(sol.x[3])


# ------------------------------------------------------------------------------------------
def identify(series: DriveSeries, cfg: IdentifyConfig = IdentifyConfig()) -> Identification:
    """Wheelbase, axle-hop frequencies and dampings (each with its 1-sigma) of one drive."""
    ot, od, ov = series.odom_t_s, series.odom_m, series.speed_mps
    if len(ot) < 10:
        raise IdentifyError("the drive has too little odometry")
    moving = ov >= cfg.min_speed_mps
    dist = float(np.sum(np.diff(od)[moving[1:]])) if len(od) > 1 else 0.0
    if dist < cfg.min_distance_m:
        raise IdentifyError(f"drive too short to identify the vehicle: {dist:.0f} m of road at >= "
                            f"{cfg.min_speed_mps:g} m/s, needs >= {cfg.min_distance_m:g} m")
    v_med = float(np.median(ov[moving]))
    x0, x1 = float(od[0]), float(od[-1])
    n = int((x1 - x0) / cfg.step_m)
    front = _on_distance(series.front_t_s, series.front_mps2, ot, od, cfg.step_m, x0, n)
    rear = _on_distance(series.rear_t_s, series.rear_mps2, ot, od, cfg.step_m, x0, n)
    ok = np.isfinite(front) & np.isfinite(rear)
    front, rear = np.where(ok, front, 0.0), np.where(ok, rear, 0.0)
    fs = 1.0 / float(np.median(np.diff(series.front_t_s)))
    w_all, peak = _wheelbase(front, rear, cfg.step_m, v_med, fs, cfg)
    if not (math.isfinite(w_all) and peak >= cfg.min_peak):
        raise IdentifyError(f"road too smooth (or axles unrelated) to identify the vehicle: front/rear "
                            f"correlation peak {peak:.2f} < {cfg.min_peak:g}")
    seg = n // cfg.segments
    w_seg = [_wheelbase(front[i * seg:(i + 1) * seg], rear[i * seg:(i + 1) * seg], cfg.step_m, v_med, fs, cfg)[0]
             for i in range(cfg.segments)]
    w_sigma = _spread(w_seg, floor=cfg.step_m / 4)
    hops = []
    for t, a in ((series.front_t_s, series.front_mps2), (series.rear_t_s, series.rear_mps2)):
        sp = np.interp(t, ot, ov)
        a = a[sp >= cfg.min_speed_mps]
        full = fit_axle_hop(a, fs, cfg)
        m = len(a) // cfg.segments
        parts = [fit_axle_hop(a[i * m:(i + 1) * m], fs, cfg) for i in range(cfg.segments)]
        hops.append((Estimate(full[0], _spread([p[0] for p in parts])),
                     Estimate(full[1], _spread([p[1] for p in parts]))))
    p5, p95 = np.percentile(ov[moving], [5, 95])
    return Identification(Estimate(w_all, w_sigma), hops[0][0], hops[1][0], hops[0][1], hops[1][1],
                          dist, (float(p5), float(p95)), peak)


def _spread(vals, floor: float = 0.0) -> float:
    v = np.asarray([x for x in vals if math.isfinite(x)], float)
    if v.size < 2:
        return float("inf")
    return max(float(np.std(v, ddof=1) / math.sqrt(v.size)), floor)


def vehicle_from_identification(ident: Identification, template: VehicleParams | None = None
                                ) -> tuple[VehicleParams, dict[str, str]]:
    """A vehicle file's half-car: d1 = d2 = W / 2 (the CG position does not show in the axle
    signals), each unsprung mass m_u = (k_u + k_s) / (2 pi f_hop)^2 and suspension damping
    c_s = 2 zeta sqrt((k_u + k_s) m_u) with the template's tyre and suspension stiffnesses (the
    wheel-input inversion depends on these through f_hop and zeta); the body from the template.
    Returns (vehicle, comments per key)."""
    t = template if template is not None else VehicleParams()
    w = ident.wheelbase_m.value
    kf = t.tyre_stiffness_front_npm + t.suspension_stiffness_front_npm
    kr = t.tyre_stiffness_rear_npm + t.suspension_stiffness_rear_npm
    mf = kf / (2 * math.pi * ident.hop_front_hz.value) ** 2
    mr = kr / (2 * math.pi * ident.hop_rear_hz.value) ** 2
    veh = dataclasses.replace(t, d1_m=w / 2, d2_m=w / 2, axle_mass_front_kg=mf, axle_mass_rear_kg=mr,
                              suspension_damping_front_nspm=2 * ident.damping_front.value * math.sqrt(kf * mf),
                              suspension_damping_rear_nspm=2 * ident.damping_rear.value * math.sqrt(kr * mr))
    veh.validate()
    c = {"d1_m": f"identified wheelbase {ident.wheelbase_m.value:.4f} +- {ident.wheelbase_m.sigma:.4f} m (d1 = d2 = W/2)",
         "d2_m": "CG assumed midway",
         "axle_mass_front_kg": f"from the axle hop {ident.hop_front_hz} Hz and the template's stiffnesses",
         "axle_mass_rear_kg": f"from the axle hop {ident.hop_rear_hz} Hz and the template's stiffnesses",
         "suspension_damping_front_nspm": f"from the axle-hop damping ratio {ident.damping_front}",
         "suspension_damping_rear_nspm": f"from the axle-hop damping ratio {ident.damping_rear}"}
    return veh, c


def true_axle_hops_hz(v: VehicleParams) -> tuple[float, float]:
    """The half-car's two axle-hop eigenfrequencies (Hz), (front, rear): the modes dominated by
    z_u1 and z_u2 (for comparing an identification with a simulated vehicle)."""
    from vbi_ros.physics.eig import generalized_eigh
    from vbi_ros.physics.vehicle import vehicle_matrices
    M, _, K = vehicle_matrices(v)
    w2, phi = generalized_eigh(K, M)
    f = np.sqrt(np.clip(w2, 0, None)) / (2 * math.pi)
    front = int(np.argmax(np.abs(phi[2]) / np.linalg.norm(phi, axis=0)))
    rear = int(np.argmax(np.abs(phi[3]) / np.linalg.norm(phi, axis=0)))
    return float(f[front]), float(f[rear])
