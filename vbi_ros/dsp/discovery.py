"""Bridge discovery without a reference: flag stretches where the axles' difference says "bridge".

Off a bridge both axles ride the same road, so what one axle feels the other feels a wheelbase
later; on a bridge the deck deflects differently under the two axles (Sec. II-C). Two
statistics of that difference are implemented (``DiscoveryConfig.method``):

``"wheel_inputs"`` (default). The half-car is time-invariant, not distance-invariant: both axle
accelerations are put on a uniform TIME grid and inverted through the 2x2 transfer matrix of
Eqs. 1-4 to the wheel inputs u_1, u_2 (Eqs. 8-9; :func:`vbi_ros.dsp.fingerprint.wheel_inputs_multi`,
zero-phase high-pass ``inversion_highpass_hz`` = 1 Hz to keep them finite), each mapped back to
its own axle's position. du(x) = u_1(x) - u_2(x) cancels the road whatever the speed profile
(braking, accelerating, stop-and-go) and is the bridge deflection difference y(x, t_1) - y(x, t_2)
on a deck, zero off it. Only then is du band-passed in TEMPORAL frequency (the front axle's time
at x; ``band_lo_hz``-``band_hi_hz`` = 5-20 Hz, where the bridge response stands highest above
the road residual and the IMU noise, and below 100 Hz sampling's Nyquist): band-passing u_1 and
u_2 in time separately would not cancel when the speed changes (the axles pass a point at
different speeds, so one temporal filter is two spatial filters): a bus braking at 2 m/s^2
then leaves the road 15-30 dB above the floor (the suite's bus_stop). The pass is cut where the grid
stamps jump by more than ``stand_gap_s`` (standing: the grid holds no sample of the standing
time, and a held value would ring through H^-1) and processed in blocks of ``block_m``
overlapping by ``overlap_m`` (the inversion's edge transients reach ~100 m); the first and
last wheelbase + ``edge_m`` of each moving stretch carry no statistic. A block the inversion
refuses (e.g. too long in time) carries none either (``DiscoveryInfo.blocks_failed``).

Real axles differ (20-45 % in mass and tyre stiffness): when du does not cancel the road with
the nominal vehicle (road residual of :func:`vbi_ros.alignment.road_residual`, du/u_1 power in
5-40 Hz, above ``max_residual``), the rear unsprung mass and tyre stiffness are fitted
(:func:`vbi_ros.alignment.identify_rear_axle`) on up to ``n_fit`` stretches of ``fit_m`` spread
along the pass, each with its ``fit_exclude_m`` of highest du energy left out (a bridge is short
compared with the stretch); the fit with the lowest median residual over all stretches is used
for the whole pass. An odometer scale error e shifts the rear by e x wheelbase in odometer
metres: the lag residual (front/rear road correlation on constant-speed road,
:func:`lag_residual_m`) re-shifts the rear grid and the wheelbase used — kept only when the
road cancels better with it (an axle mismatch biases the correlation by up to 0.2 m).

The statistic is the energy of the band-passed du averaged over ``window_m`` relative to a
robust floor, the running ``floor_quantile`` (30 %) over ``floor_m`` (a bridge may fill half of
a short recording):

    r(x) = 10 log10( E_W[du_band^2](x) / Q30_{floor}(E_W) )

Stretches with r > ``threshold_db`` for at least ``min_length_m`` are candidates (merged across
gaps shorter than ``merge_m``); each gives an approximate entry/exit (the stretch widened while
r > ``edge_db``, then narrowed by half the averaging window and by ``end_trim_s`` x speed, the
band-pass's smear) to seed a reference (``vbi-ros reference build --near-odom``). A candidate
whose threshold crossing follows a stretch without a statistic within ``window_m`` is dropped
(it cannot be located). Potholes and joints are seen by both wheels and cancel in du; what
remains of them is a short burst that ``min_length_m`` rejects. Below ``min_speed_mps`` there
is no statistic.

``"subtraction"`` (the earlier statistic, also used when an explicit ``subtraction`` such as
the FIR-equalised D of :mod:`vbi_ros.dsp.equalise` is passed): the energy of D = S1 - S2
(Eq. 12) low-passed to ``band_hi_cpm``. It only cancels the road at constant speed: noise-free,
55-65 dB of cancellation at 12 m/s fall to 0-8 dB while braking at 2 m/s^2, so stretches whose
relative speed change across the wheelbase exceeds ``max_speed_change`` carry no statistic.

Public API: :class:`DiscoveryConfig`, :class:`Candidate`, :class:`DiscoveryInfo`,
:func:`discover`, :func:`discover_with_info`, :func:`wheel_input_difference`,
:func:`energy_ratio_db`, :func:`lag_residual_m`, :func:`speed_unreliable`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, signal

from vbi_ros.dsp.peaks import parabolic_offset
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams
from vbi_ros.validation import require_non_negative, require_positive

METHODS = ("wheel_inputs", "subtraction")


@dataclass(frozen=True)
class DiscoveryConfig:
    method: str = "wheel_inputs"   # "wheel_inputs" (du of the inverted half-car) or "subtraction" (D)
    # --- wheel_inputs statistic
    band_lo_hz: float = 5.0        # du band-passed to this temporal band (Hz)
    band_hi_hz: float = 20.0
    inversion_highpass_hz: float = 1.0   # high-pass of the half-car inversion (keeps u finite)
    stand_gap_s: float = 0.25      # grid stamps further apart than this: standing, the pass is cut there
    block_m: float = 2000.0        # processed in blocks of this length ...
    overlap_m: float = 200.0       # ... overlapping by this much on each side (the inversion's
                                   #   edge transients reach ~100 m)
    edge_m: float = 15.0           # no statistic this close to the ends of a moving stretch (start-up
                                   #   transient of the inversion's 1 Hz high-pass, ~1.5 s)
    end_trim_s: float = 0.06       # candidate ends moved inwards by this x speed (the band-pass's
                                   #   smear of du beyond the bridge ends, ~1 / (3 band_lo_hz))
    fit_rear_axle: bool = True     # fit the rear axle's mass and tyre when the road does not cancel
    max_residual: float = 3e-3     # ... i.e. when du/u1 power off the bridge (5-40 Hz) exceeds this
    fit_m: float = 200.0           # fit stretch length
    n_fit: int = 3                 # fit stretches spread along the pass (best median residual wins)
    fit_exclude_m: float = 40.0    # the highest-du stretch of this length is left out of each fit
    vehicle: VehicleParams = field(default_factory=VehicleParams)   # nominal half-car (Table I)
    # --- subtraction statistic
    band_hi_cpm: float = 2.0       # D low-passed to this (cycles/m)
    highpass_hz: float = 0.0       # and high-passed at this temporal frequency (x median speed ->
                                   #   cycles/m): removes the body bounce/pitch (1-2 Hz) that long
                                   #   road waves leave in D; 0 = off
    road_normalise: bool = False   # divide by the local road (S1) energy (see energy_ratio_db)
    max_speed_change: float = 0.02 # |v(front at x) - v(rear at x)| / v above this: no statistic
                                   #   there (the distance-domain cancellation breaks down when the
                                   #   axles pass a point at different speeds; see module docstring)
    # --- both
    window_m: float = 4.0          # energy averaging length
    floor_m: float = 400.0         # running-median floor length
    floor_quantile: float = 0.3    # wheel_inputs: the floor is this running quantile (a bridge may
                                   #   fill half of a short recording; the subtraction uses the median)
    threshold_db: float = 14.0     # r above this ... (bridge-free suite road, 200 km: 0 false at 14 dB,
                                   #   1 at 12; weakest suite bridge 18 dB)
    edge_db: float = 10.0          # (a candidate's ends: where r falls back below this)
    min_length_m: float = 6.0      # ... for at least this long
    merge_m: float = 6.0           # candidates closer than this are one
    decimate_m: float = 0.1        # statistic computed on this grid
    wheelbase_m: float = 3.75
    min_speed_mps: float = 1.0     # no statistic below this speed
    max_lag_m: float = 0.25        # re-align S2 by the front/rear lag residual within +- this
                                   #   (odometer scale error x wheelbase; 0 = off)

    def validate(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"discovery.method must be one of {', '.join(METHODS)}, got {self.method!r}")
        require_positive(self, "discovery", ("band_hi_cpm", "window_m", "floor_m", "min_length_m",
                                             "decimate_m", "wheelbase_m", "max_speed_change", "min_speed_mps",
                                             "band_lo_hz", "band_hi_hz", "inversion_highpass_hz", "stand_gap_s",
                                             "block_m", "fit_m", "n_fit"))
        require_non_negative(self, "discovery", ("merge_m", "overlap_m", "edge_m", "max_residual", "end_trim_s",
                                                 "fit_exclude_m", "max_lag_m"))
        if not 0.0 < self.floor_quantile < 1.0:
            raise ValueError(f"discovery.floor_quantile must be in (0, 1), got {self.floor_quantile!r}")
        if not self.band_hi_hz > self.band_lo_hz:
            raise ValueError(f"discovery.band_hi_hz must be > band_lo_hz, got {self.band_hi_hz!r} "
                             f"<= {self.band_lo_hz!r}")


@dataclass(frozen=True)
class Candidate:
    """A stretch that looks like a bridge (odometer metres of the gridded pass; stamps: the
    FRONT axle at ``start_m`` / ``end_m``, int ns, or None when the window has no stamps there)."""

    start_m: float
    end_m: float
    peak_db: float
    mean_db: float
    start_stamp_ns: int | None = None
    end_stamp_ns: int | None = None

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m

    def to_dict(self) -> dict:
        return {"start_m": round(self.start_m, 3), "end_m": round(self.end_m, 3),
                "peak_db": round(self.peak_db, 2), "mean_db": round(self.mean_db, 2),
                "start_stamp_ns": self.start_stamp_ns, "end_stamp_ns": self.end_stamp_ns}


@dataclass
class DiscoveryInfo:
    """What :func:`discover_with_info` did (plain values, for logs and diagnostics)."""

    method: str = ""
    lag_m: float = 0.0                    # front/rear lag residual applied (odometer scale x wheelbase)
    residual_nominal: float = float("nan")   # road residual of du with the nominal vehicle
    residual: float = float("nan")           # ... with the vehicle used
    rear_mass_factor: float = 1.0         # fitted rear axle mass / nominal
    rear_tyre_factor: float = 1.0         # fitted rear tyre stiffness / nominal
    blocks: int = 0
    blocks_failed: int = 0                # blocks without a statistic (reason in ``notes``)
    covered_m: float = 0.0                # metres of the pass with a statistic
    filled_samples: int = 0               # non-finite grid samples filled (their surroundings carry none)
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _energy(a: np.ndarray, bad: np.ndarray, step_m: float, q: int, config: DiscoveryConfig,
            lo_cpm: float = 0.0) -> np.ndarray:
    """Band-passed energy averaged over ``window_m`` on the decimated grid (NaN where unknown)."""
    x = np.where(bad, 0.0, a)
    fs = 1.0 / step_m
    hi = min(config.band_hi_cpm, 0.45 * fs / q)
    if 0.0 < lo_cpm < 0.8 * hi:
        sos = signal.butter(4, [lo_cpm, hi], btype="band", fs=fs, output="sos")
    else:
        sos = signal.butter(4, hi, btype="low", fs=fs, output="sos")
    lp = signal.sosfiltfilt(sos, x) if x.size > 30 else x
    e = lp[::q] ** 2
    valid = ~bad[::q]
    w = max(1, int(round(config.window_m / (step_m * q))))
    num = ndimage.uniform_filter1d(np.where(valid, e, 0.0), w, mode="nearest")
    den = ndimage.uniform_filter1d(valid.astype(float), w, mode="nearest")
    return np.where(den > 0.5, num / np.maximum(den, 1e-12), np.nan)


def energy_ratio_db(d: np.ndarray, step_m: float, config: DiscoveryConfig = DiscoveryConfig(),
                    front: np.ndarray | None = None, speed_mps: float | None = None
                    ) -> tuple[np.ndarray, float]:
    """r(x) on a grid of ``config.decimate_m`` (and that step). NaN in ``d`` count as no energy
    and are excluded from the floor. With ``front`` (S1), the energy of D is first divided by
    ``1 + E[S1]/median E[S1]`` so that a rough stretch of road (a patch, where the imperfect
    cancellation leaves more D) does not look like a bridge."""
    config.validate()
    d = np.asarray(d, float)
    q = max(1, int(round(config.decimate_m / step_m)))
    bad = ~np.isfinite(d)
    step_q = step_m * q
    lo = config.highpass_hz / speed_mps if (config.highpass_hz > 0 and speed_mps) else 0.0
    ew = _energy(d, bad, step_m, q, config, lo)
    if front is not None:
        es = _energy(np.asarray(front, float), bad | ~np.isfinite(front), step_m, q, config, lo)
        ref = np.nanmedian(es) if np.isfinite(es).any() else 1.0
        ew = ew / (1.0 + np.nan_to_num(es, nan=ref) / max(ref, 1e-300))
    nf = max(3, int(round(config.floor_m / step_q)) | 1)
    filled = np.where(np.isfinite(ew), ew, np.nanmedian(ew) if np.isfinite(ew).any() else 1.0)
    floor = ndimage.median_filter(filled, size=nf, mode="nearest") if filled.size > nf else \
        np.full(filled.size, np.median(filled))
    r = 10.0 * np.log10(np.maximum(ew, 1e-300) / np.maximum(floor, 1e-300))
    return r, step_q


def lag_residual_m(front_mps2: np.ndarray, rear_mps2: np.ndarray, step_m: float, max_m: float,
                   mask: np.ndarray | None = None) -> float:
    """Shift r (m; parabolic sub-sample peak) maximising the correlation of S1(x) with S2(x + r).

    The grid puts S2 one odometer wheelbase behind S1; with an odometer scale error e the true
    lag differs by e x wheelbase, which the road alone reveals (the road dominates S1 and S2)."""
    f = np.asarray(front_mps2, float)
    r = np.asarray(rear_mps2, float)
    ok = np.isfinite(f) & np.isfinite(r)
    if mask is not None:
        ok &= ~mask
    f = np.where(ok, f, 0.0)
    r = np.where(ok, r, 0.0)
    k = int(round(max_m / step_m))
    if k < 1 or ok.sum() < 20 * k:
        return 0.0
    n = f.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    c = np.fft.irfft(np.fft.rfft(f, nfft) * np.conj(np.fft.rfft(r, nfft)), nfft)
    lags = np.arange(-k, k + 1)
    vals = c[lags % nfft]          # c[l] = sum_i f[i + l] r[i]  ->  S1(x) ~ S2(x - l)
    i = int(np.argmax(vals))
    return float(-(lags[i] + parabolic_offset(vals, i)) * step_m)


def _shifted(a: np.ndarray, s: float) -> np.ndarray:
    """out[i] = a[i + s] (linear interpolation; NaN outside)."""
    idx = np.arange(a.size, dtype=float)
    return np.interp(idx + s, idx, a, left=np.nan, right=np.nan)


def speed_unreliable(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig()) -> np.ndarray:
    """True where the axles passed x at speeds differing by more than ``max_speed_change``
    (relative) or slower than ``min_speed_mps`` (the rear passes x when the front is at x + L)."""
    v = np.asarray(window.speed_mps, float)
    k = int(round(config.wheelbase_m / window.step_m))
    vr = np.full(v.size, np.nan)
    if 0 < k < v.size:
        vr[:-k] = v[k:]
    elif k == 0:
        vr = v.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(v - vr) / np.maximum(v, config.min_speed_mps)
    bad = ~(rel <= config.max_speed_change) | ~(v >= config.min_speed_mps)
    # the statistic's averaging window must not reach into such a stretch either
    w = max(1, int(round(config.window_m / window.step_m)))
    return ndimage.maximum_filter1d(bad.astype(np.uint8), w, mode="nearest").astype(bool)




# ------------------------------------------------------------------------------------------
# wheel-input statistic
# ------------------------------------------------------------------------------------------
def _finite_copy(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a with non-finite runs filled linearly, mask of the filled samples)."""
    a = np.array(a, float)
    bad = ~np.isfinite(a)
    if bad.any():
        good = np.flatnonzero(~bad)
        if good.size < 2:
            return np.zeros_like(a), np.ones(a.size, bool)
        a[bad] = np.interp(np.flatnonzero(bad), good, a[good])
    return a, bad


def _strict_seconds(stamp_ns: np.ndarray) -> np.ndarray:
    """Stamps (s from the first) made strictly increasing (a standing vehicle repeats one)."""
    t = (np.asarray(stamp_ns, np.int64) - int(stamp_ns[0])).astype(float) * 1e-9
    dt = np.diff(t)
    if not np.all(dt > 0):
        t = t.copy()
        for i in np.flatnonzero(dt <= 0):
            t[i + 1] = max(t[i + 1], t[i] + 1e-6)
    return t


def _no_bridge(window: DistanceWindow) -> tuple[float, float]:
    """A 'bridge' interval outside the window (road_residual then uses all of it)."""
    return (window.x0_m - 1000.0, window.x0_m - 999.0)


def _fit_windows(window: DistanceWindow, config: DiscoveryConfig) -> list[DistanceWindow]:
    length = window.x_end_m - window.x0_m
    if length <= 2.0 * config.fit_m:
        return [window]
    n = int(config.n_fit)
    centres = window.x0_m + (np.arange(n) + 0.5) * length / n
    return [window.slice_m(c - 0.5 * config.fit_m, c + 0.5 * config.fit_m) for c in centres]


def _loudest(window: DistanceWindow, wheelbase_m: float, vehicle: VehicleParams,
             config: DiscoveryConfig) -> tuple[float, float]:
    """The ``fit_exclude_m`` stretch of highest band-passed du energy (a possible bridge)."""
    from vbi_ros.dsp.fingerprint import wheel_inputs_multi
    if config.fit_exclude_m <= 0:
        return _no_bridge(window)
    f, _ = _finite_copy(window.front_mps2)
    r, _ = _finite_copy(window.rear_mps2)
    x0, out = wheel_inputs_multi(window.x0_m, window.step_m, f, r, _strict_seconds(window.stamp_ns),
                                 wheelbase_m, vehicle, ((config.band_lo_hz, "zero"), (config.band_hi_hz, "zero")))
    du = (out[0][0] - out[0][1]) - (out[1][0] - out[1][1])
    w = max(1, int(round(config.fit_exclude_m / window.step_m)))
    if du.size <= w:
        return _no_bridge(window)
    e = ndimage.uniform_filter1d(du * du, w, mode="nearest")
    i = int(np.argmax(e[w // 2: du.size - w // 2])) + w // 2
    c = x0 + i * window.step_m
    return (c - 0.5 * config.fit_exclude_m, c + 0.5 * config.fit_exclude_m)


def fit_vehicle(window: DistanceWindow, wheelbase_m: float, config: DiscoveryConfig,
                info: DiscoveryInfo | None = None) -> VehicleParams:
    """The half-car to invert with: the nominal one, or with the rear axle's mass and tyre fitted
    (:func:`vbi_ros.alignment.identify_rear_axle`) when the road does not cancel in du."""
    from vbi_ros.alignment import AlignParams, identify_rear_axle, road_residual
    info = info if info is not None else DiscoveryInfo()
    veh0 = config.vehicle
    p = dataclasses.replace(AlignParams(), eq_max_residual=config.max_residual)
    wins = [w for w in _fit_windows(window, config) if len(w) * w.step_m > 2 * wheelbase_m + 40.0]
    if not wins:
        info.notes.append("pass too short to check the road cancellation")
        return veh0
    excl = []
    for w in wins:
        try:
            excl.append(_loudest(w, wheelbase_m, veh0, config))
        except ValueError as exc:
            excl.append(_no_bridge(w))
            info.notes.append(f"fit stretch: {exc}")

    def median_residual(veh: VehicleParams) -> float:
        vals = []
        for w, b in zip(wins, excl):
            try:
                vals.append(road_residual(w, wheelbase_m, veh, p, b))
            except ValueError:
                pass
        vals = [v for v in vals if np.isfinite(v)]
        return float(np.median(vals)) if vals else float("nan")

    res0 = median_residual(veh0)
    info.residual_nominal = info.residual = res0
    if not config.fit_rear_axle or not (res0 > config.max_residual):
        return veh0
    best, best_res = veh0, res0
    for w, b in zip(wins, excl):
        try:
            veh, _ = identify_rear_axle(w, wheelbase_m, veh0, p, b)
        except ValueError as exc:
            info.notes.append(f"rear-axle fit: {exc}")
            continue
        if veh == veh0:
            continue
        res = median_residual(veh)
        if res < best_res:
            best, best_res = veh, res
    info.residual = best_res
    info.rear_mass_factor = best.axle_mass_rear_kg / veh0.axle_mass_rear_kg
    info.rear_tyre_factor = best.tyre_stiffness_rear_npm / veh0.tyre_stiffness_rear_npm
    return best


def wheel_input_difference(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig(),
                           info: DiscoveryInfo | None = None) -> np.ndarray:
    """du(x) = u_1(x) - u_2(x) band-passed to ``band_lo_hz``-``band_hi_hz`` (temporal), on the
    window's own grid (NaN where there is none: the ends, unfilled gaps, failed blocks).

    Rear re-shifted by the front/rear lag residual (odometer scale); vehicle from
    :func:`fit_vehicle`; blocks of ``block_m`` with ``overlap_m`` each side."""
    from vbi_ros.dsp.fingerprint import wheel_inputs_multi
    config.validate()
    info = info if info is not None else DiscoveryInfo()
    n = len(window)
    step = window.step_m
    out = np.full(n, np.nan)
    front, fbad = _finite_copy(window.front_mps2)
    rear, rbad = _finite_copy(window.rear_mps2)
    bad = fbad | rbad
    info.filled_samples = int(np.count_nonzero(bad))
    if n < 16 or bad.all():
        info.notes.append("no finite samples" if n >= 16 else "window too short")
        return out
    ts = _strict_seconds(window.stamp_ns)
    speed = np.asarray(window.speed_mps, float)
    stamps = np.asarray(window.stamp_ns, np.int64)
    # the odometer-scale lag residual: S1/S2 correlation on constant-speed road (an axle mismatch
    # biases it, so it is kept only when the inverted road cancels better with it than without)
    lags = [0.0]
    if config.max_lag_m > 0:
        lag = lag_residual_m(front, rear, step, config.max_lag_m, bad | speed_unreliable(window, config))
        if abs(lag) >= 0.001:
            lags.append(lag)

    def trials(cfg: DiscoveryConfig):
        best = None
        for lag in lags:
            r = rear
            if lag != 0.0:
                r, rb2 = _finite_copy(_shifted(rear, lag / step))
                rb2 = rb2 | bad
            else:
                rb2 = bad
            trial = DiscoveryInfo(info.method, lag_m=lag)
            win = DistanceWindow(window.x0_m, step, front, r, speed, stamps)
            try:
                veh = fit_vehicle(win, cfg.wheelbase_m + lag, cfg, trial)
            except ValueError as exc:       # a fit stretch the inversion refuses: nominal vehicle
                trial.notes.append(f"vehicle fit: {exc}")
                veh = cfg.vehicle
            score = trial.residual if np.isfinite(trial.residual) else np.inf
            if best is None or score < best[0]:
                best = (score, lag, r, rb2, veh, trial)
        return best

    best = trials(dataclasses.replace(config, fit_rear_axle=False))     # cheap: nominal vehicle
    if config.fit_rear_axle and not (best[0] <= config.max_residual):
        best = trials(config)
    _, lag, rear, bad, vehicle, trial = best
    wheelbase = config.wheelbase_m + lag
    for f_ in ("lag_m", "residual_nominal", "residual", "rear_mass_factor", "rear_tyre_factor"):
        setattr(info, f_, getattr(trial, f_))
    info.notes += trial.notes
    filters = ((config.inversion_highpass_hz, "zero"),)
    bl = int(round(config.block_m / step))
    ov = int(round((config.overlap_m + wheelbase) / step))
    e = int(round(config.edge_m / step))
    k = int(math.ceil(wheelbase / step))
    # standing (or a recording gap): the inversion runs on each moving segment separately, since
    # the grid holds no samples of the standing time (a held value would ring through H^-1)
    cuts = np.flatnonzero(np.diff(ts) > config.stand_gap_s) + 1
    for s0, s1 in zip(np.r_[0, cuts], np.r_[cuts, n]):
        if s1 - s0 <= 2 * (k + e) + 16:
            continue
        nb = max(1, int(math.ceil((s1 - s0 - 1) / bl)))
        for j in range(nb):
            a, b = s0 + j * bl, min(s1, s0 + (j + 1) * bl)
            lo, hi = max(s0, a - ov), min(s1, b + ov)
            info.blocks += 1
            try:
                x0, res = wheel_inputs_multi(window.x0_m + lo * step, step, front[lo:hi], rear[lo:hi],
                                             ts[lo:hi], wheelbase, vehicle, filters)
                i0 = lo + int(round((x0 - (window.x0_m + lo * step)) / step))
                du = _temporal_band(res[0][0] - res[0][1], ts[i0:i0 + res[0][0].size], config)
            except ValueError as exc:
                info.blocks_failed += 1
                info.notes.append(f"block {window.x0_m + a * step:.0f}-{window.x0_m + b * step:.0f} m: {exc}")
                continue
            j0, j1 = max(a, i0), min(b, i0 + du.size)
            if j1 > j0:
                out[j0:j1] = du[j0 - i0:j1 - i0]
        out[s0:min(s1, s0 + k + e)] = np.nan
        out[max(s0, s1 - k - e):s1] = np.nan
    if bad.any():       # filled gaps reach a wheelbase (the other axle) and the filter's support
        w = int(round((wheelbase + config.window_m) / step))
        out[ndimage.maximum_filter1d(bad.astype(np.uint8), 2 * w + 1, mode="nearest").astype(bool)] = np.nan
    info.covered_m = float(np.count_nonzero(np.isfinite(out)) * step)
    return out


def _temporal_band(du: np.ndarray, t_s: np.ndarray, config: DiscoveryConfig) -> np.ndarray:
    """Band-pass du(x) to ``band_lo_hz``-``band_hi_hz`` in the time of the front axle at x.

    du cancels the road before any filtering; filtering u_1 and u_2 in time separately would not
    (the two axles pass a point at different speeds when the speed changes, so one temporal
    filter is two different spatial filters), hence du is formed first, then mapped to time."""
    n = du.size
    t = t_s[:n]
    if n < 16 or t.size < n:
        return np.full(n, np.nan)
    dt = min(0.001, max(float(np.min(np.diff(t))), 1e-5))
    nt = int(np.floor((t[-1] - t[0]) / dt)) + 1
    if nt > 8_000_000:
        raise ValueError("block too long in time (vehicle standing)")
    tt = t[0] + dt * np.arange(nt)
    y = np.interp(tt, t, du)
    pad = min(nt - 1, int(round(2.0 / dt)))
    ext = np.concatenate([y[pad:0:-1], y, y[-2:-pad - 2:-1]]) if pad > 0 else y
    from scipy.fft import next_fast_len
    nfft = next_fast_len(ext.size)
    f = np.fft.rfftfreq(nfft, dt)
    from vbi_ros.dsp.fingerprint import highpass_gain
    g = highpass_gain(f, config.band_lo_hz) - highpass_gain(f, config.band_hi_hz)
    yb = np.fft.irfft(np.fft.rfft(ext - ext.mean(), nfft) * g, nfft)[pad:pad + nt]
    return np.interp(t, tt, yb)


def _running_floor(e: np.ndarray, step_m: float, floor_m: float, quantile: float = 0.5) -> np.ndarray:
    """Running ``quantile`` of ``e`` over ``floor_m`` (NaN ignored), computed on a ~1 m grid
    (medians of 1 m cells); a stretch without data takes the overall median."""
    ok = np.isfinite(e)
    if not ok.any():
        return np.full(e.size, np.nan)
    q = max(1, int(round(1.0 / step_m)))
    m = e.size // q * q
    blocks = e[:m].reshape(-1, q) if m else np.empty((0, q))
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            coarse = np.nanmedian(blocks, axis=1) if m else np.empty(0)
            if m < e.size:
                coarse = np.append(coarse, np.nanmedian(e[m:]))
    good = np.isfinite(coarse)
    fill = float(np.median(coarse[good]))
    coarse = np.where(good, coarse, fill)
    nf = max(3, int(round(floor_m / (step_m * q))) | 1)
    if coarse.size > nf:
        fl = ndimage.percentile_filter(coarse, 100.0 * quantile, size=nf, mode="nearest")
    else:
        fl = np.full(coarse.size, float(np.quantile(coarse[good], quantile)))
    xc = (np.arange(coarse.size) + 0.5) * q - 0.5
    return np.interp(np.arange(e.size), xc, fl)


def wheel_input_ratio_db(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig(),
                         info: DiscoveryInfo | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """(r(x) on the ``decimate_m`` grid, that step, mask of samples without a statistic)."""
    du = wheel_input_difference(window, config, info)
    step = window.step_m
    q = max(1, int(round(config.decimate_m / step)))
    sp = np.nan_to_num(np.asarray(window.speed_mps, float))
    slow = sp < config.min_speed_mps
    w = max(1, int(round(config.window_m / step)))
    nobad = ~np.isfinite(du) | slow
    nobad = ndimage.maximum_filter1d(nobad.astype(np.uint8), w, mode="nearest").astype(bool)
    num = ndimage.uniform_filter1d(np.where(nobad, 0.0, np.nan_to_num(du) ** 2), w, mode="nearest")
    ew = np.where(nobad, np.nan, num)[::q]
    floor = _running_floor(ew, step * q, config.floor_m, config.floor_quantile)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = 10.0 * np.log10(np.maximum(ew, 1e-300) / np.maximum(floor, 1e-300))
    r[~np.isfinite(ew)] = np.nan
    return r, step * q, nobad[::q][:r.size]


# ------------------------------------------------------------------------------------------
# candidates
# ------------------------------------------------------------------------------------------
def _candidates(window: DistanceWindow, r: np.ndarray, sq: float, masked: np.ndarray,
                config: DiscoveryConfig, trim_s: float = 0.0) -> list[Candidate]:
    """Runs of r > threshold_db (>= min_length_m, merged within merge_m), widened to edge_db."""
    on = np.nan_to_num(r, nan=-np.inf) > config.threshold_db
    edges = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: list[list[int]] = []
    gap = int(round(config.merge_m / sq))
    for a, b in zip(starts.tolist(), stops.tolist()):
        if runs and a - runs[-1][1] <= gap:
            runs[-1][1] = b
        else:
            runs.append([a, b])
    half = 0.5 * config.window_m
    low = np.nan_to_num(r, nan=-np.inf) > min(config.edge_db, config.threshold_db)
    wide: list[list[int]] = []            # [start, stop, start of the first run above threshold]
    ctx = max(1, int(round(config.window_m / sq)))
    for a, b in runs:
        if (b - a) * sq < config.min_length_m:
            continue
        a_run = a
        while a > 0 and low[a - 1]:          # hysteresis: widen to the lower edge level
            a -= 1
        while b < low.size and low[b]:
            b += 1
        if wide and a <= wide[-1][1]:
            wide[-1][1] = max(wide[-1][1], b)
        else:
            wide.append([a, b, a_run])
    out = []
    for a, b, a_run in wide:
        if masked[max(0, a_run - ctx):a_run + 1].any():
            continue        # its rise is hidden in a stretch without a statistic: unlocatable
        seg = r[a:b]
        seg = seg[np.isfinite(seg)]
        x0 = window.x0_m + a * sq + half
        x1 = window.x0_m + (b - 1) * sq - half
        if trim_s > 0:          # the band-pass smears du by ~trim_s beyond each end
            x0 += trim_s * max(float(np.nan_to_num(window.speed_at(x0))), 0.0)
            x1 -= trim_s * max(float(np.nan_to_num(window.speed_at(x1))), 0.0)
        if x1 <= x0:
            x0 = x1 = window.x0_m + 0.5 * (a + b - 1) * sq
        x0 = float(min(max(x0, window.x0_m), window.x_end_m))
        x1 = float(min(max(x1, window.x0_m), window.x_end_m))
        stamps = []
        for xx in (x0, x1):
            try:
                stamps.append(int(window.stamp_at(xx)))
            except (ValueError, IndexError):
                stamps.append(None)
        out.append(Candidate(x0, x1, float(seg.max()), float(seg.mean()), stamps[0], stamps[1]))
    return out


def discover_with_info(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig(),
                       subtraction: np.ndarray | None = None) -> tuple[list[Candidate], DiscoveryInfo]:
    """:func:`discover` plus what it did (:class:`DiscoveryInfo`)."""
    config.validate()
    if len(window) < 2:
        return [], DiscoveryInfo(config.method, notes=["window too short"])
    if subtraction is not None or config.method == "subtraction":
        info = DiscoveryInfo("subtraction")
        r, sq, masked = _subtraction_ratio(window, config, subtraction, info)
    else:
        info = DiscoveryInfo("wheel_inputs")
        r, sq, masked = wheel_input_ratio_db(window, config, info)
    trim = config.end_trim_s if info.method == "wheel_inputs" else 0.0
    return _candidates(window, r, sq, masked, config, trim), info


def discover(window: DistanceWindow, config: DiscoveryConfig = DiscoveryConfig(),
             subtraction: np.ndarray | None = None) -> list[Candidate]:
    """Candidate bridges along a gridded pass (``window``: a whole pass from
    :func:`vbi_ros.detector.offline.gridded_pass`), in that pass's odometer metres.

    ``config.method`` "wheel_inputs" (default; any speed profile, mismatched axles fitted) or
    "subtraction"; an explicit ``subtraction`` (e.g. the equalised D, same length as the window)
    always uses the subtraction statistic. A window shorter than two wheelbases plus the edges
    has no statistic and gives no candidate."""
    return discover_with_info(window, config, subtraction)[0]


def _subtraction_ratio(window: DistanceWindow, config: DiscoveryConfig, subtraction, info: DiscoveryInfo):
    """The earlier statistic: energy of D (speed-change stretches masked)."""
    unreliable = speed_unreliable(window, config)
    if subtraction is None:
        rear = np.asarray(window.rear_mps2, float)
        if config.max_lag_m > 0:
            lag = lag_residual_m(window.front_mps2, rear, window.step_m, config.max_lag_m, unreliable)
            info.lag_m = lag
            if lag != 0.0:
                rear = _shifted(rear, lag / window.step_m)
        d = np.asarray(window.front_mps2, float) - rear
    else:
        d = np.asarray(subtraction, float)
    if d.size != len(window):
        raise ValueError(f"subtraction has {d.size} samples, the window {len(window)}")
    d = np.where(unreliable, np.nan, d)
    sp = np.asarray(window.speed_mps, float)
    sp = sp[np.isfinite(sp) & (sp > 0.5)]
    speed = float(np.median(sp)) if sp.size else None
    r, sq = energy_ratio_db(d, window.step_m, config, front=window.front_mps2 if config.road_normalise else None,
                            speed_mps=speed)
    q = max(1, int(round(config.decimate_m / window.step_m)))
    info.covered_m = float(np.count_nonzero(~unreliable) * window.step_m)
    return r, sq, unreliable[::q][:r.size]
