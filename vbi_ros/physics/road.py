"""Road elevation R(x) of Eqs. 8-9: smooth, ISO 8608 random (a 2-D isotropic surface), or measured CSV.

ISO 8608 displacement PSD (one-sided, m^3 = m^2 per cycle/m)::

    Gd(n) = Gd(n0) (n / n0)^-w,   n0 = 0.1 cycles/m,  n_min <= n <= n_max

with the classes' geometric-mean values Gd(n0) = 16, 64, 256, 1024, 4096 x 1e-6 m^3 (A-E),
waviness w = 2, band 0.01-10 cycles/m by default.

Isotropic 2-D surface (road variation between passes)
-----------------------------------------------------
Let s(k) be the two-sided 2-D PSD of an isotropic field, k = |(n, m)| (n along the road, m
across it, cycles/m). The profile along any longitudinal line then has the one-sided PSD

    Gd(n) = 2 * Integral_{-inf..inf} s(sqrt(n^2 + m^2)) dm                         (Abel transform)

and the inverse (Abel) transform gives the 2-D spectrum that reproduces a band-limited Gd::

    s(k) = -1/(2 pi) Integral_k^{n_max} Gd'(n) / sqrt(n^2 - k^2) dn + Gd(n_max) / (2 pi sqrt(n_max^2 - k^2))
         = 1/(2 pi) [ (w/k) Gd(k) * 1/2 B(1 - k^2/n_max^2; 1/2, (w+1)/2) + Gd(n_max) / sqrt(n_max^2 - k^2) ]

for n_min <= k <= n_max (B the incomplete beta function; the second term comes from the cut-off
at n_max). Gd(n) on [n_min, n_max] depends only on s(k >= n), so this s (zero above n_max)
reproduces the ISO PSD exactly along every line in the band, and nothing above n_max. Along-road
wavenumbers below n_min are left out (a strictly isotropic field with this s would put a little
power there, at wavelengths > 1/n_min).

Construction (spectral representation, periodic along the road with ``period_m``): along-road
wavenumbers on the FFT grid n_i = i / P inside the band; for each, ``lateral_waves`` components
with complex Gaussian amplitudes and lateral wavenumbers m_il drawn from the conditional density
p(m | n_i) = 2 s(sqrt(n_i^2 + m^2)) / Gd(n_i) by importance sampling (m = n tan(theta),
sin(theta) = sin(theta_max) sin(psi), psi uniform: this follows the k^-3 law and cancels the
cut-off singularity, so the weights are bounded; they keep it exact in expectation)::

    z(x, y) = Re sum_i sum_l A_il exp(2 pi i (n_i x + m_il y)),  E|A_il|^2 = 2 Gd(n_i) dn w_il / L

Hence E[cross-spectrum of lines dy apart] = Gd(n) E_p[cos(2 pi m dy)] exactly, and the
(magnitude-squared) coherence is ``line_coherence(n, dy)``. For the unbounded power law with
w = 2 it is (z K1(z))^2 with z = 2 pi n dy (0.25 at 1 cycle/m, 4e-4 at 4 cycles/m for dy = 0.2 m).
The band-limited line spectra make the field isotropic only for along-road wavenumbers >= n_min:
across the road it varies slightly less than along it (``structure_functions_m2``: -3 % at 0.25 m).
Each line is one inverse FFT over the period (grid ``grid_step_m``) plus 4-point cubic
interpolation, so ~10^6 points cost a fraction of a second.

A drive is faded in with a raised cosine over its first ``fade_in_m`` metres (from the front
axle's start), and the road is zero behind that start, so both axles begin on a flat road.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from vbi_ros.errors import ScenarioError

N0_CPM = 0.1
ISO_CLASSES_M3: dict[str, float] = {
    "A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6,
}


class Road(Protocol):
    """A road surface; ``elevation_m(x, y)`` is R at chainage x along the line y to the side."""

    def elevation_m(self, x_m: np.ndarray, y_m: float = 0.0) -> np.ndarray: ...


def iso_psd_m3(n_cpm, gd_n0_m3: float, waviness: float = 2.0):
    """ISO 8608 displacement PSD Gd(n) (one-sided, m^3), unbounded power law."""
    return gd_n0_m3 * (np.asarray(n_cpm, dtype=float) / N0_CPM) ** (-waviness)


def iso_rms_m(gd_n0_m3: float, waviness: float = 2.0, n_min_cpm: float = 0.01,
              n_max_cpm: float = 10.0) -> float:
    """RMS elevation of the band-limited ISO profile, sqrt(Integral Gd dn)."""
    a = gd_n0_m3 * N0_CPM ** waviness
    if abs(waviness - 1.0) < 1e-12:
        var = a * np.log(n_max_cpm / n_min_cpm)
    else:
        var = a * (n_min_cpm ** (1 - waviness) - n_max_cpm ** (1 - waviness)) / (waviness - 1)
    return float(np.sqrt(var))


def isotropic_spectrum_2d(k_cpm, gd_n0_m3: float, waviness: float = 2.0,
                          n_max_cpm: float = 10.0) -> np.ndarray:
    """Two-sided 2-D PSD s(k) (m^4) whose line profiles have the band-limited ISO PSD (Abel inverse)."""
    k = np.asarray(k_cpm, dtype=float)
    inside = (k > 0) & (k < n_max_cpm)
    kk = np.where(inside, k, 0.5 * n_max_cpm)
    s = _s_regular(kk, gd_n0_m3, waviness, n_max_cpm) + _s_edge(kk, gd_n0_m3, waviness, n_max_cpm)
    return np.where(inside, s, 0.0)


def _s_regular(k, gd, w, n2):
    from scipy.special import beta as beta_fn   # late: only the 2-D road surface needs it
    from scipy.special import betainc

    x = np.clip(1.0 - (k / n2) ** 2, 0.0, 1.0)
    incomplete = 0.5 * betainc(0.5, (w + 1) / 2, x) * beta_fn(0.5, (w + 1) / 2)
    return (w / k) * iso_psd_m3(k, gd, w) * incomplete / (2 * np.pi)


def _s_edge(k, gd, w, n2):
    return iso_psd_m3(n2, gd, w) / (2 * np.pi * np.sqrt(np.maximum(n2 ** 2 - k ** 2, 1e-300)))


def _lateral_sample(n, psi, w, n2):
    """Map psi in [0, pi/2] to (k, |m|, importance weight) for along-road wavenumber n.

    Proposal: psi ~ U(0, pi/2), sin(theta) = sin(theta_max) sin(psi), k = n / cos(theta),
    m = n tan(theta), cos(theta_max) = n / n2. For the power law p(m|n) is ~ cos(theta) d(sin theta)
    and the cut-off term ~ 1/cos(psi), so the weight p(m|n)/q(m) stays bounded (<= ~pi/2 for w = 2).
    It does not depend on Gd(n0) (the spectrum scales out).
    """
    sin_max = np.sqrt(np.clip(1.0 - (n / n2) ** 2, 0.0, 1.0))
    sin_t = sin_max * np.sin(psi)
    cos_t = np.sqrt(1.0 - sin_t ** 2)
    k = np.minimum(n / cos_t, n2)
    m = n * sin_t / cos_t
    gd_n = iso_psd_m3(n, 1.0, w)
    s_reg = _s_regular(k, 1.0, w, n2)
    edge = iso_psd_m3(n2, 1.0, w) * cos_t / (2 * np.pi * n2)
    weight = (2 * np.pi / gd_n) * n / cos_t ** 3 * (s_reg * sin_max * np.cos(psi) + edge)
    return k, m, weight


def _mean_cos(n_cpm, dy_m: float, waviness: float, n_max_cpm: float, n_quad: int = 400) -> np.ndarray:
    """E_p[cos(2 pi m dy)] over the lateral wavenumber density p(m | n)."""
    n = np.atleast_1d(np.asarray(n_cpm, dtype=float))[:, None]
    t, wq = np.polynomial.legendre.leggauss(n_quad)
    psi = (t + 1) * np.pi / 4
    _, m, weight = _lateral_sample(n, psi[None, :], waviness, n_max_cpm)
    return (weight * np.cos(2 * np.pi * m * dy_m)) @ (wq * np.pi / 4) * (2 / np.pi)


def line_coherence(n_cpm, dy_m: float, waviness: float = 2.0, n_max_cpm: float = 10.0,
                   n_quad: int = 400) -> np.ndarray:
    """Theoretical magnitude-squared coherence between two longitudinal lines dy apart.

    gamma^2(n) = (E_p[cos(2 pi m dy)])^2 = (2/Gd(n) Integral s(sqrt(n^2+m^2)) cos(2 pi m dy) dm)^2.
    """
    return _mean_cos(n_cpm, dy_m, waviness, n_max_cpm, n_quad) ** 2


def structure_functions_m2(d_m: float, gd_n0_m3: float, waviness: float = 2.0, n_min_cpm: float = 0.01,
                           n_max_cpm: float = 10.0, n_quad: int = 400) -> tuple[float, float]:
    """Expected E[(z(x+d, y) - z(x, y))^2] (along the road) and E[(z(x, y+d) - z(x, y))^2] (across)
    of :class:`IsoSurface`. A strictly isotropic field has both equal; leaving out along-road
    wavenumbers below n_min removes waves travelling almost sideways, so the lateral one is lower
    by about 2 n_min d (ln(1/(2 pi n_min d)) + 0.9) (1 % at 0.06 m, 3 % at 0.25 m, 7 % at 1 m)."""
    t, wq = np.polynomial.legendre.leggauss(n_quad)
    u0, u1 = np.log(n_min_cpm), np.log(n_max_cpm)
    n = np.exp(u0 + (t + 1) * (u1 - u0) / 2)
    w = wq * (u1 - u0) / 2 * n * iso_psd_m3(n, gd_n0_m3, waviness)
    along = 2 * np.sum(w * (1 - np.cos(2 * np.pi * n * d_m)))
    across = 2 * np.sum(w * (1 - _mean_cos(n, d_m, waviness, n_max_cpm, n_quad)))
    return float(along), float(across)


class SmoothRoad:
    """A perfectly smooth road, R = 0."""

    def elevation_m(self, x_m, y_m: float = 0.0) -> np.ndarray:
        return np.zeros(np.shape(x_m))


class IsoSurface:
    """ISO 8608 random road as a 2-D isotropic surface (see the module docstring); seedable."""

    def __init__(self, gd_n0_m3: float, *, waviness: float = 2.0, n_min_cpm: float = 0.01,
                 n_max_cpm: float = 10.0, seed: int = 0, period_m: float = 16384.0,
                 grid_step_m: float = 1.0 / 64.0, lateral_waves: int = 4):
        if not (gd_n0_m3 > 0 and 0 < n_min_cpm < n_max_cpm and waviness > 0):
            raise ValueError("IsoSurface needs gd_n0_m3 > 0, 0 < n_min_cpm < n_max_cpm, waviness > 0")
        nfft = int(round(period_m / grid_step_m))
        if nfft % 2 or n_max_cpm > 0.5 / grid_step_m:
            raise ValueError("IsoSurface: period/grid_step must be even and n_max below the grid Nyquist")
        self.gd_n0_m3 = float(gd_n0_m3)
        self.waviness = float(waviness)
        self.n_min_cpm = float(n_min_cpm)
        self.n_max_cpm = float(n_max_cpm)
        self.period_m = float(period_m)
        self.nfft = nfft
        self.grid_step_m = self.period_m / nfft
        dn = 1.0 / self.period_m
        self._index = np.arange(int(np.ceil(n_min_cpm * period_m)), int(np.floor(n_max_cpm * period_m)) + 1)
        n = self._index * dn
        rng = np.random.default_rng(seed)
        shape = (n.size, int(lateral_waves))
        amp = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2.0)
        psi = rng.uniform(0.0, np.pi / 2, shape)
        sign = np.where(rng.random(shape) < 0.5, -1.0, 1.0)
        _, m, weight = _lateral_sample(n[:, None], psi, self.waviness, self.n_max_cpm)
        var = 2.0 * iso_psd_m3(n, self.gd_n0_m3, self.waviness)[:, None] * dn * weight / shape[1]
        self._coef = amp * np.sqrt(var)
        self._m_cpm = sign * m
        self._cache: dict[float, np.ndarray] = {}

    def line_grid(self, y_m: float = 0.0) -> np.ndarray:
        """Elevation along the line y on the periodic grid x_j = j * grid_step_m (one inverse FFT)."""
        key = float(y_m)
        grid = self._cache.get(key)
        if grid is None:
            c = (self._coef * np.exp(2j * np.pi * self._m_cpm * key)).sum(axis=1)
            spec = np.zeros(self.nfft // 2 + 1, dtype=complex)
            spec[self._index] = c * (self.nfft / 2.0)
            grid = np.fft.irfft(spec, n=self.nfft)
            if len(self._cache) >= 2:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = grid
        return grid

    def elevation_m(self, x_m, y_m: float = 0.0) -> np.ndarray:
        """R(x, y) by 4-point cubic (Lagrange) interpolation of the line grid; vectorised, chunked."""
        grid = self.line_grid(y_m)
        x = np.asarray(x_m, dtype=float)
        out = np.empty(x.shape)
        flat_x, flat_out = x.reshape(-1), out.reshape(-1)
        chunk = 1 << 18
        for s in range(0, flat_x.size, chunk):
            u = np.mod(flat_x[s:s + chunk], self.period_m) / self.grid_step_m
            j = np.floor(u).astype(np.int64)
            t = u - j
            p = [grid[np.mod(j + o, self.nfft)] for o in (-1, 0, 1, 2)]
            flat_out[s:s + chunk] = (
                -t * (t - 1) * (t - 2) / 6 * p[0] + (t + 1) * (t - 1) * (t - 2) / 2 * p[1]
                - (t + 1) * t * (t - 2) / 2 * p[2] + (t + 1) * t * (t - 1) / 6 * p[3])
        return out


class CsvRoad:
    """Measured profile from a CSV file ``x_m,elevation_m`` (header optional), linear interpolation.

    The same profile is used for every lateral offset y.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.x_m, self.z_m = read_profile_csv(self.path)

    def elevation_m(self, x_m, y_m: float = 0.0) -> np.ndarray:
        x = np.asarray(x_m, dtype=float)
        if x.size and (x.min() < self.x_m[0] - 1e-9 or x.max() > self.x_m[-1] + 1e-9):
            raise ScenarioError(
                f"road.csv {self.path}: profile covers {self.x_m[0]:g}..{self.x_m[-1]:g} m but the drive "
                f"needs {x.min():g}..{x.max():g} m")
        return np.interp(x, self.x_m, self.z_m)


def read_profile_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read and check ``x_m,elevation_m``; ScenarioError naming the file for any defect."""
    where = f"road.csv {path}"
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{where}: cannot read ({exc.__class__.__name__}: {exc})") from None
    rows: list[list[float]] = []
    first = True
    for lineno, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        try:
            values = [float(p) for p in text.split(",")]
        except ValueError:
            if first:
                first = False
                continue  # header line
            raise ScenarioError(f"{where}: line {lineno}: not numbers: {text[:60]!r}") from None
        first = False
        if len(values) < 2:
            raise ScenarioError(f"{where}: line {lineno}: expected 2 columns x_m,elevation_m")
        rows.append(values[:2])
    if len(rows) < 2:
        raise ScenarioError(f"{where}: needs at least 2 data rows x_m,elevation_m")
    data = np.asarray(rows, dtype=float)
    if not np.all(np.isfinite(data)):
        bad = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0])
        raise ScenarioError(f"{where}: non-finite value (NaN/inf) in data row {bad + 1}")
    x, z = data[:, 0], data[:, 1]
    if not np.all(np.diff(x) > 0):
        bad = int(np.flatnonzero(np.diff(x) <= 0)[0])
        raise ScenarioError(f"{where}: x_m must increase strictly (data rows {bad + 1}-{bad + 2}: "
                            f"{x[bad]:g} then {x[bad + 1]:g})")
    return x, z


@dataclass(frozen=True)
class FadedLine:
    """R(x) along one line y of a road, faded in from ``x_start_m`` with a raised cosine over
    ``fade_in_m`` (zero before ``x_start_m``); what the simulator evaluates under both axles."""

    road: Road
    y_m: float = 0.0
    x_start_m: float = 0.0
    fade_in_m: float = 0.0

    def __call__(self, x_m) -> np.ndarray:
        x = np.asarray(x_m, dtype=float)
        z = self.road.elevation_m(x, self.y_m)
        if self.fade_in_m > 0:
            u = np.clip((x - self.x_start_m) / self.fade_in_m, 0.0, 1.0)
            z = z * (0.5 - 0.5 * np.cos(np.pi * u))
        return z


def cosine_dip_m(x_m, at_m: float, length_m: float, depth_m: float) -> np.ndarray:
    """A pothole or joint: -depth * (1 - cos(2 pi (x - at) / length)) / 2 on [at, at + length]."""
    u = (np.asarray(x_m, dtype=float) - at_m) / length_m
    out = np.zeros(u.shape)
    inside = (u >= 0) & (u <= 1)
    out[inside] = -depth_m * 0.5 * (1 - np.cos(2 * np.pi * u[inside]))
    return out


def taper_window(x_m, from_m: float, to_m: float, taper_m: float = 1.0) -> np.ndarray:
    """1 on [from + taper, to - taper], raised-cosine tapers to 0 at ``from_m`` and ``to_m``."""
    x = np.asarray(x_m, dtype=float)
    taper = min(taper_m, 0.5 * (to_m - from_m))
    up = np.clip((x - from_m) / taper, 0, 1)
    down = np.clip((to_m - x) / taper, 0, 1)
    return (0.5 - 0.5 * np.cos(np.pi * up)) * (0.5 - 0.5 * np.cos(np.pi * down))


@dataclass(frozen=True)
class Dip:
    at_m: float
    length_m: float
    depth_m: float


@dataclass(frozen=True)
class Patch:
    surface: Road
    from_m: float
    to_m: float
    taper_m: float = 1.0


class RoadWithFeatures:
    """A base road plus local features (``Dip`` potholes/joints, rough ``Patch`` surfaces)."""

    def __init__(self, base: Road, features: list):
        self.base = base
        self.features = list(features)

    def elevation_m(self, x_m, y_m: float = 0.0) -> np.ndarray:
        x = np.asarray(x_m, dtype=float)
        z = np.array(self.base.elevation_m(x, y_m), dtype=float)
        for f in self.features:
            if isinstance(f, Dip):
                z += cosine_dip_m(x, f.at_m, f.length_m, f.depth_m)
            else:
                inside = (x > f.from_m) & (x < f.to_m)
                if np.any(inside):
                    z[inside] += (f.surface.elevation_m(x[inside], y_m)
                                  * taper_window(x[inside], f.from_m, f.to_m, f.taper_m))
        return z
