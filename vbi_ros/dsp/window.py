"""The contract between the streaming detector and the alignment (:mod:`vbi_ros.alignment`).

The detector (``vbi_ros.detector.core``) resamples both axle accelerometers onto one uniform
odometer-distance grid (front-axle coordinate; the rear already shifted by the wheelbase) and
hands a :class:`DistanceWindow` around a bridge to the alignment::

    align_window(reference: ReferenceLike, window: DistanceWindow, config: AlignConfig) -> Alignment
    estimate_ends(window: DistanceWindow, config: AlignConfig, span_m: float | None = None) -> EndEstimate

(:mod:`vbi_ros.alignment`, with ``AlignConfig``, ``Alignment``, ``EndEstimate``, ``ReferenceLike``).
``reference`` is a :class:`vbi_ros.detector.reference.ReferenceSignature`; the alignment only
uses the attributes listed in ``ReferenceLike`` (``reference.window`` is the reference
pass gridded exactly like a live window; ``entry_m``/``exit_m`` are in *that* window's
odometer coordinate). ``Alignment.entry_m``/``exit_m`` are in the *live* window's odometer
coordinate; the detector turns them into stamps with ``window.stamp_at(x)``.

Coordinates: everything is in front-axle odometer metres. ``front_mps2[i]`` is S1 when the
FRONT axle was at ``x_m[i]``; ``rear_mps2[i]`` is S2 when the REAR axle was at ``x_m[i]`` (it
was recorded ``wheelbase/speed`` seconds later). Gravity is removed. Grid samples the
detector could not fill (IMU gaps, NaN input) are NaN in the ring buffer; before calling the
alignment it fills runs up to ``max_window_gap_m`` (0.2 m) linearly, refuses passes with a
longer gap within [predicted entry - search_m, predicted exit + search_m], and trims longer
gaps further out, so the arrays handed over are finite (``valid`` stays for other users).

Odometer scale: when the front/rear correlation on the road before the bridge shows the
wheelbase shift off by r (S2(x) = S1(x + r), an odometer reading (1 + e) x the true distance
gives r = -e * wheelbase), the detector re-shifts the rear by r and resamples the live window
to the reference pass's metres before calling ``align_window`` (and maps the ends back);
``config.odometer`` (an ``OdometerMapping``) then says what was applied.

Window extent: the live window nominally covers [reference entry - search_m - context_m,
reference exit + search_m + context_m] in GPS-predicted odometer metres, with
``AlignConfig.search_m`` (default 30 m) and ``context_m`` (default 20 m); a reference stores the
same extent around its ends, so every shift |s - prior| <= search_m keeps the whole signature
inside. Near the start/end of a recording the window may be shorter (clipped to the data; the
detector guarantees at least [predicted entry - search_m - 2 m, predicted exit + search_m... or
the data end, >= true exit + 2 m when the prior is right]); the alignment must cope with that.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_STEP_M = 0.01


@dataclass(frozen=True)
class DistanceWindow:
    """Both axles' vertical accelerations on one uniform odometer-distance grid."""

    x0_m: float                  # odometer distance (front-axle coordinate) of sample 0
    step_m: float                # grid step (default 0.01 m)
    front_mps2: np.ndarray       # S1(x): front axle accel (gravity removed) when the FRONT axle was at x
    rear_mps2: np.ndarray        # S2(x): rear axle accel when the REAR axle was at x (wheelbase-shifted)
    speed_mps: np.ndarray        # speed when the front axle was at x
    stamp_ns: np.ndarray         # int64 time the FRONT axle was at x

    def __post_init__(self) -> None:
        n = len(self.front_mps2)
        for name in ("rear_mps2", "speed_mps", "stamp_ns"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"DistanceWindow.{name} has {len(getattr(self, name))} samples, "
                                 f"front_mps2 has {n}")
        if not (self.step_m > 0.0):
            raise ValueError(f"DistanceWindow.step_m must be > 0, got {self.step_m!r}")

    def __len__(self) -> int:
        return len(self.front_mps2)

    @property
    def x_m(self) -> np.ndarray:
        """The grid: ``x0_m + i * step_m``."""
        return self.x0_m + self.step_m * np.arange(len(self.front_mps2))

    @property
    def x_end_m(self) -> float:
        return self.x0_m + self.step_m * (len(self.front_mps2) - 1)

    @property
    def subtraction(self) -> np.ndarray:
        """D(x) = S1(x) - S2(x), Eq. 12."""
        return np.asarray(self.front_mps2) - np.asarray(self.rear_mps2)

    @property
    def valid(self) -> np.ndarray:
        """True where both axles have a finite sample."""
        return np.isfinite(self.front_mps2) & np.isfinite(self.rear_mps2)

    def index_of(self, x_m: float) -> float:
        """Fractional grid index of odometer position ``x_m``."""
        return (x_m - self.x0_m) / self.step_m

    def stamp_at(self, x_m: float) -> int:
        """Time (ns) the FRONT axle was at ``x_m`` (linear interpolation on the grid)."""
        x = self.x_m
        t = np.asarray(self.stamp_ns, dtype=np.int64)
        if not (x[0] <= x_m <= x[-1]):
            raise ValueError(f"x={x_m:.3f} m outside the window [{x[0]:.3f}, {x[-1]:.3f}] m")
        f = self.index_of(x_m)
        i = min(int(np.floor(f)), len(x) - 2)
        frac = f - i
        return int(t[i] + np.round(frac * float(t[i + 1] - t[i])))

    def speed_at(self, x_m: float) -> float:
        return float(np.interp(x_m, self.x_m, self.speed_mps))

    def slice_m(self, start_m: float, stop_m: float) -> "DistanceWindow":
        """Sub-window covering [start_m, stop_m] (clipped to the window)."""
        i0 = max(0, int(np.ceil(self.index_of(start_m) - 1e-9)))
        i1 = max(i0, min(len(self), int(np.floor(self.index_of(stop_m) + 1e-9)) + 1))   # empty, never wrapped
        return DistanceWindow(self.x0_m + i0 * self.step_m, self.step_m, self.front_mps2[i0:i1],
                              self.rear_mps2[i0:i1], self.speed_mps[i0:i1], self.stamp_ns[i0:i1])
