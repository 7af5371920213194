"""Bridge indicators from the on-bridge subtraction D = S1 - S2 (Eq. 12).

While the vehicle is on a bridge, D carries the bridge's response seen through the axles: the
first mode y_1(x, t) = q_1(t) sin(pi x / L) sampled at the axle, i.e. a component at the
bridge frequency f_1 modulated by the mode shape (sidebands f_1 +- v/(2L) of a half-sine
window of duration L/v, whose spectrum is centred on f_1). One pass gives a coarse peak
(resolution ~ v/L); averaging the normalised spectra of many passes at different speeds
(:func:`combine_spectra`) and refining the peak gives the fleet's estimate of f_1, the
on-going-monitoring indicator of the paper's refs [2]-[3].

:func:`bridge_indicators` is what the detector attaches to an exit event and what the fleet
aggregates: a small JSON-able dict (peak frequency, band energy, rms, a compact normalised
spectrum). Everything is computed in *time* (the on-bridge stretch of D re-sampled uniformly
in the front axle's time), so passes at different speeds share one frequency axis.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from vbi_ros.dsp.peaks import parabolic_offset
from vbi_ros.dsp.window import DistanceWindow

INDICATOR_VERSION = 1


@dataclass(frozen=True)
class IndicatorConfig:
    """Parameters of the on-bridge spectrum.

    ``f_min_hz``/``f_max_hz``: band searched for the bridge peak and stored in the spectrum.
    ``spectrum_df_hz``: grid of the stored (compact) spectrum; the peak itself is refined on a
    finer zero-padded grid ``fine_df_hz``. ``exclude_hz``: bands (lo, hi) never taken as the
    bridge peak (e.g. the vehicle's axle-hop mode). ``taper``: "none" (the mode shape already
    tapers the bridge part) or "hann". ``min_duration_s``/``min_valid_fraction``: below these
    the pass yields ``ok=False`` with a reason instead of a number. ``detrend_order``: a
    polynomial of this order in time is removed first (the quasi-static response of the beam
    under the axle loads, well below f_1), -1 for none. ``off_bridge``: subtract the power
    spectrum of D on the road either side of the bridge (stretches of the span's length, from
    ``off_bridge_margin_m`` beyond each end -- more than a wheelbase, so neither axle is on the
    bridge -- up to ``off_bridge_max_m``), i.e. what the road and the sensor noise leave in D,
    so the peak is the bridge's own (excess) content. ``first_peak_rel``: the *first* bridge
    frequency is the lowest local maximum of the band spectrum reaching this fraction of the
    band's largest (a stronger higher mode, e.g. mode 2 at 4 f_1 excited by a rough road, does
    not hide mode 1) and the largest within one main-lobe width (1/duration for one pass,
    ``combined_lobe_hz`` for the fleet average), so a side lobe is not taken; 1.0 = argmax.
    """

    f_min_hz: float = 1.0
    f_max_hz: float = 20.0
    spectrum_df_hz: float = 0.05
    fine_df_hz: float = 0.005
    exclude_hz: tuple[tuple[float, float], ...] = ()
    taper: str = "none"
    detrend_order: int = 2
    off_bridge: bool = True
    off_bridge_margin_m: float = 6.0
    off_bridge_max_m: float = 60.0
    max_resample_hz: float = 2000.0
    min_duration_s: float = 0.5
    min_valid_fraction: float = 0.9
    first_peak_rel: float = 0.3
    combined_lobe_hz: float = 0.25
    include_spectrum: bool = True
    spectrum_digits: int = 4

    def validate(self) -> None:
        if not (0.0 <= self.f_min_hz < self.f_max_hz):
            raise ValueError(f"IndicatorConfig.f_min_hz/f_max_hz must satisfy 0 <= f_min < f_max, "
                             f"got {self.f_min_hz!r}, {self.f_max_hz!r}")
        for name in ("spectrum_df_hz", "fine_df_hz", "max_resample_hz"):
            if not (getattr(self, name) > 0.0):
                raise ValueError(f"IndicatorConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not (0.0 < self.first_peak_rel <= 1.0):
            raise ValueError(f"IndicatorConfig.first_peak_rel must be in (0, 1], got {self.first_peak_rel!r}")
        if self.taper not in ("none", "hann"):
            raise ValueError(f"IndicatorConfig.taper must be 'none' or 'hann', got {self.taper!r}")


def vehicle_exclusion_bands(frequencies_hz, rel_lo: float = 0.8, rel_hi: float = 1.25,
                            body_rel: tuple[float, float] = (0.6, 1.4), split_hz: float = 4.0
                            ) -> tuple[tuple[float, float], ...]:
    """Bands around the vehicle's own modes (body bounce/pitch below ``split_hz``, axle hop
    above), where D's peaks belong to the vehicle, not the bridge."""
    f = np.sort(np.asarray(frequencies_hz, dtype=float))
    body, hop = f[f < split_hz], f[f >= split_hz]
    bands = []
    if body.size:
        bands.append((float(body.min() * body_rel[0]), float(body.max() * body_rel[1])))
    if hop.size:
        bands.append((float(hop.min() * rel_lo), float(hop.max() * rel_hi)))
    return tuple(bands)


def _failed(reason: str, **extra) -> dict:
    out = {"version": INDICATOR_VERSION, "ok": False, "reason": reason}
    out.update(extra)
    return out


def _band_mask(f_hz: np.ndarray, config: IndicatorConfig) -> np.ndarray:
    mask = (f_hz >= config.f_min_hz) & (f_hz <= config.f_max_hz)
    for lo, hi in config.exclude_hz:
        mask &= ~((f_hz >= lo) & (f_hz <= hi))
    return mask


def _running_max(a: np.ndarray, w: int) -> np.ndarray:
    """max(a[i - w .. i + w]), zero outside ``a``: ``scipy.ndimage.maximum_filter1d(a, 2 w + 1,
    mode="constant")`` without importing scipy.ndimage."""
    padded = np.concatenate((np.zeros(w), a, np.zeros(w)))
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * w + 1).max(axis=1)


def refine_peak(f_hz: np.ndarray, power: np.ndarray, mask: np.ndarray | None = None,
                first_rel: float = 1.0, lobe_hz: float = 0.0) -> tuple[float, int]:
    """Frequency of the peak of ``power`` (within ``mask``), refined by a parabola through the
    log-power at the peak bin and its neighbours (exact for a Gaussian lobe). Returns (f, index).

    With ``first_rel < 1`` the peak is the lowest-frequency local maximum whose power is at
    least ``first_rel`` times the largest in the mask (the first mode, not the strongest) and
    the largest within +-``lobe_hz`` (a side lobe of a stronger peak does not count)."""
    p = np.asarray(power, dtype=float)
    candidates = np.flatnonzero(mask) if mask is not None else np.arange(len(p))
    if len(candidates) == 0 or not np.any(p[candidates] > 0):
        return float("nan"), -1
    k = int(candidates[np.argmax(p[candidates])])
    if first_rel < 1.0:
        inside = np.zeros(len(p), dtype=bool)
        inside[candidates] = True
        left = np.concatenate(([-np.inf], p[:-1]))
        right = np.concatenate((p[1:], [-np.inf]))
        local = inside & (p >= left) & (p > right) & (p >= first_rel * p[k])
        # a maximum at the edge of an excluded band is leakage from outside, not a peak
        edge = np.zeros(len(p), dtype=bool)
        edge[1:] |= inside[1:] & ~inside[:-1]
        edge[:-1] |= inside[:-1] & ~inside[1:]
        local &= ~edge
        w = int(round(lobe_hz / (f_hz[1] - f_hz[0]))) if lobe_hz > 0 and len(f_hz) > 1 else 0
        if w > 0:
            local &= p >= _running_max(np.where(inside, p, 0.0), w)
        if np.any(local):
            k = int(np.flatnonzero(local)[0])
    if 0 < k < len(p) - 1 and p[k - 1] > 0 and p[k + 1] > 0:
        delta = parabolic_offset(np.log(p[k - 1:k + 2]), 1)
    else:
        delta = 0.0
    step = f_hz[1] - f_hz[0] if len(f_hz) > 1 else 0.0
    return float(f_hz[k] + delta * step), k


def on_bridge_series(window: DistanceWindow, entry_m: float, exit_m: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The on-bridge stretch of D as (t_s, d_mps2, speed_mps, valid_fraction), t from the front
    axle's stamps at each grid point (valid samples only, strictly increasing times)."""
    sub = window.slice_m(entry_m, exit_m)
    n = len(sub)
    if n == 0:
        return np.empty(0), np.empty(0), np.empty(0), 0.0
    d = np.asarray(sub.subtraction, dtype=float)
    stamps = np.asarray(sub.stamp_ns, dtype=np.int64)
    ok = sub.valid & np.isfinite(d)
    t = (stamps - stamps[0]).astype(float) * 1e-9
    t, d, v = t[ok], d[ok], np.asarray(sub.speed_mps, dtype=float)[ok]
    if len(t) > 1:  # a standing vehicle repeats stamps; keep time strictly increasing
        keep = np.concatenate(([True], np.diff(t) > 0))
        t, d, v = t[keep], d[keep], v[keep]
    return t, d, v, float(np.count_nonzero(ok)) / n


def spectrum_of_series(t_s: np.ndarray, d: np.ndarray, config: IndicatorConfig
                       ) -> tuple[np.ndarray, np.ndarray, float]:
    """Energy spectrum |X(f)|^2 of a (possibly non-uniformly sampled) series on a fine grid.

    The series is re-sampled uniformly in time (linear interpolation at the median sampling
    rate, capped), a low-order polynomial (``detrend_order``) removed, optionally Hann-tapered,
    and transformed on the band [f_min, f_max] (+ one stored step) at ``fine_df_hz`` by a zoom
    DFT. X(f) approximates the continuous Fourier transform (units of d times seconds).
    Returns (f_hz, energy, dt_s)."""
    duration = float(t_s[-1] - t_s[0])
    dt = float(np.median(np.diff(t_s)))
    dt = max(dt, 1.0 / config.max_resample_hz)
    n = int(np.floor(duration / dt)) + 1
    tu = t_s[0] + dt * np.arange(n)
    du = np.interp(tu, t_s, d)
    if config.detrend_order >= 0:
        tt = (tu - tu[0]) / max(duration, 1e-12) * 2.0 - 1.0
        du = du - np.polynomial.legendre.legval(tt, np.polynomial.legendre.legfit(tt, du, config.detrend_order))
    if config.taper == "hann":
        du = du * np.hanning(n) * np.sqrt(8.0 / 3.0)  # energy-preserving on white input
    # the band only, on the fine grid: a chirp-z (zoom) DFT instead of a huge zero-padded FFT
    f_lo = max(0.0, config.f_min_hz - config.spectrum_df_hz)
    f_hi = min(config.f_max_hz + config.spectrum_df_hz, 0.5 / dt)
    m = int(np.floor((f_hi - f_lo) / config.fine_df_hz)) + 1
    f = f_lo + config.fine_df_hz * np.arange(m)
    from vbi_ros.dsp.fftconv import zoom_dft   # (scipy.signal's zoom_fft, without its import)
    X = zoom_dft(du, f_lo, f_lo + config.fine_df_hz * m, m, 1.0 / dt) * dt
    return f, np.abs(X) ** 2, dt


def bridge_indicators(window: DistanceWindow, entry_m: float, exit_m: float,
                      config: IndicatorConfig = IndicatorConfig()) -> dict:
    """Indicators of the bridge from D over the on-bridge stretch [entry_m, exit_m] (front-axle
    odometer metres of ``window``), Eq. 12.

    Returns a JSON-able dict: ``ok``; ``peak_frequency_hz`` (refined spectral peak of D in the
    band, the first bridge frequency on a pass of a simply supported span); ``peak_to_mean``
    (peak energy / mean band energy, a quality measure); ``band_energy`` (integral of |D|^2 dt
    in the band, (m/s^2)^2 s, Parseval); ``rms_mps2`` of D on the bridge; ``duration_s``;
    ``mean_speed_mps``; ``raw_band_energy`` (before the off-bridge part is subtracted) and
    ``off_bridge_segments``; and, if ``config.include_spectrum``, ``spectrum`` = {f0_hz, df_hz,
    density} the band energy spectrum (zero in ``exclude_hz``) normalised to unit integral (for
    :func:`combine_spectra`), and ``exclude_hz``.
    A pass too short or too gappy gives ``ok=False`` and a ``reason``, never a number.
    """
    config.validate()
    if not (np.isfinite(entry_m) and np.isfinite(exit_m) and exit_m > entry_m):
        return _failed(f"bad on-bridge stretch entry_m={entry_m!r} exit_m={exit_m!r}")
    t, d, v, valid_fraction = on_bridge_series(window, entry_m, exit_m)
    base = {"version": INDICATOR_VERSION, "entry_m": float(entry_m), "exit_m": float(exit_m)}
    if valid_fraction < config.min_valid_fraction:
        return _failed(f"only {valid_fraction:.0%} of D valid on the bridge", **base)
    if len(t) < 8 or (t[-1] - t[0]) < config.min_duration_s:
        dur = float(t[-1] - t[0]) if len(t) else 0.0
        return _failed(f"on-bridge stretch too short ({dur:.3f} s < {config.min_duration_s} s)", **base)
    f, raw_energy, dt = spectrum_of_series(t, d, config)
    if 0.5 / dt < config.f_max_hz:
        return _failed(f"sampling {1 / dt:.1f} Hz too low for f_max_hz={config.f_max_hz}", **base)
    duration = float(t[-1] - t[0])
    mask = _band_mask(f, config)
    df = f[1] - f[0]
    raw_band_energy = float(2.0 * raw_energy[mask].sum() * df)
    n_off = 0
    energy = raw_energy
    if config.off_bridge:
        p_off, n_off = off_bridge_power(window, entry_m, exit_m, f, config)
        if n_off:
            energy = np.maximum(raw_energy - p_off * duration, 0.0)
    band = energy[mask]
    band_energy = float(2.0 * band.sum() * df)  # one-sided: both signs of f
    f_peak, k = refine_peak(f, energy, mask, config.first_peak_rel, lobe_hz=1.0 / duration)
    out: dict[str, object] = dict(base)
    out.update({
        "raw_band_energy": raw_band_energy,
        "off_bridge_segments": int(n_off),
        "ok": bool(np.isfinite(f_peak) and band_energy > 0.0),
        "peak_frequency_hz": f_peak,
        "peak_to_mean": float(energy[k] / band.mean()) if k >= 0 and band.mean() > 0 else 0.0,
        "band_hz": [config.f_min_hz, config.f_max_hz],
        "exclude_hz": [list(b) for b in config.exclude_hz],
        "band_energy": band_energy,
        "rms_mps2": float(np.sqrt(np.mean(d ** 2))),
        "duration_s": duration,
        "mean_speed_mps": float((exit_m - entry_m) / duration) if duration > 0 else float(np.mean(v)),
        "n_samples": int(len(t)),
    })
    if not out["ok"]:
        out["reason"] = "no energy in the band"
    if config.include_spectrum:
        grid = spectrum_grid(config)
        inband = (f >= config.f_min_hz) & (f <= config.f_max_hz)
        dens = np.interp(grid, f[inband], energy[inband])
        dens = np.where(_band_mask(grid, config), dens, 0.0)  # excluded bands carry nothing
        total = dens.sum() * config.spectrum_df_hz
        dens = dens / total if total > 0 else dens
        out["spectrum"] = {
            "f0_hz": float(grid[0]), "df_hz": float(config.spectrum_df_hz),
            "density": [float(f"{x:.{config.spectrum_digits}g}") for x in dens],
        }
    return out


def off_bridge_power(window: DistanceWindow, entry_m: float, exit_m: float, f_hz: np.ndarray,
                     config: IndicatorConfig) -> tuple[np.ndarray, int]:
    """Mean power spectrum (energy per second, on ``f_hz``) of D over road stretches of the
    span's length beside the bridge; returns (power, number of stretches used)."""
    span = exit_m - entry_m
    starts: list[float] = []
    lo = max(window.x0_m, entry_m - config.off_bridge_margin_m - config.off_bridge_max_m)
    a = entry_m - config.off_bridge_margin_m - span
    while a >= lo - 1e-9:
        starts.append(a)
        a -= span
    hi = min(window.x_end_m, exit_m + config.off_bridge_margin_m + config.off_bridge_max_m)
    a = exit_m + config.off_bridge_margin_m
    while a + span <= hi + 1e-9:
        starts.append(a)
        a += span
    acc = np.zeros_like(f_hz)
    n = 0
    for a in starts:
        t, d, _, valid = on_bridge_series(window, a, a + span)
        if valid < config.min_valid_fraction or len(t) < 8 or (t[-1] - t[0]) < config.min_duration_s:
            continue
        fo, eo, _ = spectrum_of_series(t, d, config)
        acc += np.interp(f_hz, fo, eo) / (t[-1] - t[0])
        n += 1
    return (acc / n if n else acc), n


def spectrum_grid(config: IndicatorConfig) -> np.ndarray:
    n = int(np.floor((config.f_max_hz - config.f_min_hz) / config.spectrum_df_hz + 1e-9)) + 1
    return config.f_min_hz + config.spectrum_df_hz * np.arange(n)


@dataclass(frozen=True)
class CombinedSpectrum:
    """Average of normalised per-pass spectra (:func:`combine_spectra`)."""

    ok: bool
    frequency_hz: float = float("nan")
    n_passes: int = 0
    f_hz: np.ndarray = field(default_factory=lambda: np.empty(0))
    density: np.ndarray = field(default_factory=lambda: np.empty(0))
    reason: str = ""

    def to_dict(self) -> dict:
        return {"ok": self.ok, "frequency_hz": self.frequency_hz, "n_passes": self.n_passes,
                "reason": self.reason}


def combine_spectra(indicators: Iterable[Mapping], config: IndicatorConfig = IndicatorConfig(),
                    weights: Sequence[float] | None = None) -> CombinedSpectrum:
    """Fleet estimate of the bridge frequency: average the normalised spectra of many passes
    (each counts equally unless ``weights``), then take the refined peak in the band.

    Passes at different speeds move the mode-shape sidebands (f_1 +- v/2L) and the speed-
    dependent road/quasi-static content, but not f_1, so the average sharpens it."""
    grid = spectrum_grid(config)
    acc = np.zeros_like(grid)
    total_w = 0.0
    n = 0
    items = list(indicators)
    ws = list(weights) if weights is not None else [1.0] * len(items)
    if len(ws) != len(items):
        raise ValueError(f"combine_spectra: {len(ws)} weights for {len(items)} indicators")
    for ind, w in zip(items, ws):
        spec = ind.get("spectrum") if ind.get("ok") else None
        if not spec or not spec.get("density"):
            continue
        dens = np.asarray(spec["density"], dtype=float)
        f = float(spec["f0_hz"]) + float(spec["df_hz"]) * np.arange(len(dens))
        if not np.all(np.isfinite(dens)):
            continue
        acc += w * np.interp(grid, f, dens, left=0.0, right=0.0)
        total_w += w
        n += 1
    if n == 0 or total_w <= 0:
        return CombinedSpectrum(ok=False, reason="no pass with a spectrum")
    dens = acc / total_w
    f_peak, _ = refine_peak(grid, dens, _band_mask(grid, config), config.first_peak_rel, lobe_hz=config.combined_lobe_hz)
    return CombinedSpectrum(ok=bool(np.isfinite(f_peak)), frequency_hz=f_peak, n_passes=n,
                            f_hz=grid, density=dens)
