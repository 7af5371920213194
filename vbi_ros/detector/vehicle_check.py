"""Does the configured vehicle match what the axles show? (issue 14: a detector not told the vehicle)

On every window the detector hands to the alignment, off the stretch where the bridge may be,
and once on each reference pass it aligns with (recorded with the same set-up, it often holds
more road than a snippet), the front/rear lag of the road response (and, when that road
lasted >= 8 s and gave a confident wheelbase, the axle-hop frequencies) are measured as ``vbi-ros vehicle identify`` does
(:mod:`vbi_ros.identify`) and compared with the configured ``wheelbase_m`` and the half-car's
axle-hop eigenfrequencies. The rear grid is already shifted by the configured wheelbase W0, so
the lag found is W - W0. Windows whose road is too smooth (correlation peak < ``min_peak``) give
no verdict. A window's wheelbase is *confident* when the road before and the road after the
bridge each give it (within 3 cm): a smooth road's body transients correlate too, at a lag that
differs from piece to piece (on the sweep's smooth cells they "showed" 1.9-6.8 m for the
half-car's 3.75 m). Only confident windows judge the wheelbase: a mismatch beyond the tolerances
(the median over the confident windows so far) is logged once as a warning and kept in the
diagnostics, ``vehicle_mismatch`` (the reason, "" when none), and enters
:meth:`VehicleCheck.wheelbase_mismatch_m`, which the confidence turns into uncertainty.
``vehicle_measured`` holds the median over all windows with a verdict and how many were
confident. With ``adopt_measured_wheelbase`` the confident mismatch is also what
:meth:`VehicleCheck.adopted_wheelbase_m` hands the alignment to synchronise with
(``wheelbase_adopted_m`` in the diagnostics).
"""
from __future__ import annotations

import math

import numpy as np

from vbi_ros.identify import (
    IdentifyConfig,
    IdentifyError,
    _wheelbase,
    fit_axle_hop,
    true_axle_hops_hz,
)

WHEELBASE_TOL = 0.02      # relative
HOP_TOL = 0.06            # relative (the axle-hop fit on ~10 s of data: a few %)
MIN_WINDOWS = 1
CONFIDENT_TOL_M = 0.03     # the lags of the road before and after the bridge agree this well
ADOPTED_HOLD_M = 0.01      # an adopted wheelbase is kept while the median stays this close


class VehicleCheck:
    def __init__(self, config, logger) -> None:
        self.config = config
        self.log = logger
        self.wheelbases: list[float] = []
        self.peaks: list[float] = []
        self.confident: list[bool] = []
        self.hops: list[tuple[float, float]] = []
        self.mismatch = ""
        self._warned = False
        self._announced_m: float | None = None   # the adopted wheelbase last logged
        self._adopted_m: float | None = None     # adopted wheelbase over the first ...
        self._adopted_seen = 0                   # ... this many confident wheelbases
        try:
            self.expected_hops = true_axle_hops_hz(config.vehicle)
        except (ValueError, np.linalg.LinAlgError):  # a degenerate vehicle: the config's problem
            self.expected_hops = (float("nan"), float("nan"))

    def observe(self, win, bridge_m: tuple[float, float] | None = None, hops: bool = True) -> None:
        """Measure one window off ``bridge_m`` (where the bridge may be: its vibration, felt by
        both axles, would fake a lag); ``hops``: also fit the axle hops (not on a reference pass:
        on its 13 s of class A road the paper's half-car's 10.2 Hz fitted as 10.8 Hz, beyond the
        6 % tolerance). Never raises (a check must not cost an event)."""
        try:
            self._observe(win, bridge_m, hops)
        except (IdentifyError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            return

    def _observe(self, win, bridge_m, hops: bool = True) -> None:
        cfg = IdentifyConfig()
        x = win.x_m
        f, r = np.asarray(win.front_mps2, float), np.asarray(win.rear_mps2, float)
        road = np.isfinite(f) & np.isfinite(r)
        if bridge_m is not None:
            road &= (x < bridge_m[0]) | (x > bridge_m[1])
        if np.count_nonzero(road) * win.step_m < 30.0:
            return
        v = float(np.nanmedian(np.asarray(win.speed_mps, float)[road]))
        if not v >= cfg.min_speed_mps:
            return
        t = np.asarray(win.stamp_ns, np.int64)
        dt = np.diff(t) * 1e-9
        fs_grid = min(1.0 / float(np.median(dt[dt > 0])), 1000.0) if np.any(dt > 0) else 0.0
        w0 = float(self.config.wheelbase_m)
        # road pieces, each detrended, separated by zeros longer than any lag (no cross terms)
        gap = np.zeros(round((cfg.wheelbase_range_m[1] + 3.0) / win.step_m))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], road.astype(int), [0]])))
        fp, rp, pieces = [], [], []
        for a, b in zip(edges[::2], edges[1::2]):
            if (b - a) * win.step_m >= 10.0:
                fp += [f[a:b] - f[a:b].mean(), gap]
                rp += [r[a:b] - r[a:b].mean(), gap]
                pieces.append((a, b))
        if not fp:
            return
        cfg_lag = IdentifyConfig(wheelbase_range_m=(cfg.wheelbase_range_m[0] - w0, cfg.wheelbase_range_m[1] - w0))
        lag, peak = _wheelbase(np.concatenate(fp), np.concatenate(rp), win.step_m, v, fs_grid, cfg_lag)
        if not (math.isfinite(lag) and peak >= cfg.min_peak):
            return                        # too smooth (or no road) for a verdict
        self.wheelbases.append(w0 + lag)
        self.peaks.append(float(peak))
        confident = self._pieces_agree(f, r, pieces, lag, win.step_m, v, fs_grid, cfg, cfg_lag)
        self.confident.append(confident)
        # axle hops on a uniform time grid (the grid's stamps) when the road lasted >= 8 s and
        # excites the axles (a confident wheelbase: on a smooth road the PSD fit finds the body's
        # transients, e.g. 2.1 Hz for the half-car's 10.2 Hz axle hop)
        if hops and confident and np.count_nonzero(road) * win.step_m / v > 8.0:
            ts = (t[road] - t[road][0]) * 1e-9
            keep = np.concatenate([[True], np.diff(ts) > 0])
            tu = np.arange(0.0, ts[keep][-1], 1.0 / 200.0)
            hf = fit_axle_hop(np.interp(tu, ts[keep], f[road][keep]), 200.0, cfg)[0]
            hr = fit_axle_hop(np.interp(tu, ts[keep], r[road][keep]), 200.0, cfg)[0]
            self.hops.append((hf, hr))
        self._verdict()

    @staticmethod
    def _pieces_agree(f, r, pieces, lag, step_m, v, fs_grid, cfg, cfg_lag) -> bool:
        """A confident lag: the road before and after the bridge (pieces >= 15 m) each give it,
        within CONFIDENT_TOL_M (a body transient on a smooth road correlates too, at a lag that
        differs from piece to piece)."""
        lags = []
        for a, b in pieces:
            if (b - a) * step_m < 15.0:
                continue
            lg, pk = _wheelbase(f[a:b] - f[a:b].mean(), r[a:b] - r[a:b].mean(), step_m, v, fs_grid, cfg_lag)
            if not (math.isfinite(lg) and pk >= cfg.min_peak):
                return False
            lags.append(lg)
        return len(lags) >= 2 and max(abs(lg - lag) for lg in lags) <= CONFIDENT_TOL_M

    def _verdict(self) -> None:
        why = []
        w0 = float(self.config.wheelbase_m)
        sure = self._confident_wheelbases()
        if len(sure) >= MIN_WINDOWS:
            wm = float(np.median(sure))
            if abs(wm - w0) > WHEELBASE_TOL * w0:
                why.append(f"the axles show a wheelbase of {wm:.2f} m, configured {w0:.2f} m")
        if len(self.hops) >= MIN_WINDOWS:
            hm = np.median(np.asarray(self.hops), axis=0)
            for name, got, exp in (("front", hm[0], self.expected_hops[0]), ("rear", hm[1], self.expected_hops[1])):
                if math.isfinite(exp) and abs(got - exp) > HOP_TOL * exp:
                    why.append(f"{name} axle hop {got:.1f} Hz, the configured half-car's {exp:.1f} Hz")
        self.mismatch = "; ".join(why)
        adopted = self.adopted_wheelbase_m()
        if self.mismatch and not self._warned:
            self._warned = True
            self._announced_m = adopted
            self.log.warning("vehicle mismatch: %s (%sset the detector up with --vehicle / vehicle_file, or "
                             "run vbi-ros vehicle identify)", self.mismatch,
                             f"synchronising with the measured {adopted:.2f} m; " if adopted is not None else "")
        elif self._warned and adopted != self._announced_m:
            # adopted after a first warning about the axle hops, moved beyond the hold, or given up
            self._announced_m = adopted
            self.log.warning("vehicle mismatch: %s", f"synchronising with the measured wheelbase {adopted:.3f} m"
                             if adopted is not None else f"synchronising with the configured "
                             f"{float(self.config.wheelbase_m):.2f} m again")

    @property
    def confident_windows(self) -> int:
        """Windows whose road before and after the bridge agreed on the wheelbase."""
        return int(sum(self.confident))

    def _confident_wheelbases(self) -> list[float]:
        return [w for w, ok in zip(self.wheelbases, self.confident) if ok]

    def wheelbase_mismatch_m(self) -> float:
        """Median measured minus configured wheelbase over the confident windows (road before
        and after the bridge agree) when it is a mismatch, else 0."""
        return self._mismatch_of(self._confident_wheelbases())

    def _mismatch_of(self, wheelbases: list[float]) -> float:
        """Median of ``wheelbases`` minus the configured wheelbase when beyond the tolerance, else 0."""
        if not wheelbases:
            return 0.0
        w0 = float(self.config.wheelbase_m)
        d = float(np.median(wheelbases)) - w0
        return d if abs(d) > WHEELBASE_TOL * w0 else 0.0

    def adopted_wheelbase_m(self) -> float | None:
        """The measured wheelbase the alignment synchronises with (``adopt_measured_wheelbase``),
        when the confident windows show a mismatch; else None (the configured one holds).

        Held: the first confident mismatch is adopted as measured, and a later median replaces
        it only when more than ``ADOPTED_HOLD_M`` (1 cm) away. Every new window moves the median
        by millimetres, and each new value would derive every reference again (its rear
        re-shifted, its rear axle fitted: about 1 s of CPU per reference) for a change far below
        the lag the alignment re-measures on each window's wheel inputs. A function of the
        sequence of confident windows only, so live and offline adopt the same values."""
        if not self.config.adopt_measured_wheelbase:
            return None
        sure = self._confident_wheelbases()
        w0 = float(self.config.wheelbase_m)
        for n in range(self._adopted_seen + 1, len(sure) + 1):
            d = self._mismatch_of(sure[:n])
            if d == 0.0:
                self._adopted_m = None
            elif self._adopted_m is None or abs(w0 + d - self._adopted_m) > ADOPTED_HOLD_M:
                self._adopted_m = w0 + d
        self._adopted_seen = len(sure)
        return self._adopted_m

    def diagnostics(self) -> dict:
        meas = {}
        if self.wheelbases:
            meas["wheelbase_m"] = float(np.median(self.wheelbases))
            meas["wheelbase_peak"] = float(np.median(self.peaks))
            meas["wheelbase_confident_windows"] = self.confident_windows
        if self.hops:
            hm = np.median(np.asarray(self.hops), axis=0)
            meas.update(hop_front_hz=float(hm[0]), hop_rear_hz=float(hm[1]))
        adopted = self.adopted_wheelbase_m()
        return {"vehicle_mismatch": self.mismatch, "vehicle_measured": meas,
                "wheelbase_adopted_m": adopted}
