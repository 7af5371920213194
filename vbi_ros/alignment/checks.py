"""Checks of fitted ends: bridge activity on the bridge side, a quiet road side, bridge energy
on the span (no reference needed)."""
from __future__ import annotations

import numpy as np

from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import WindowSignals
from vbi_ros.dsp.fingerprint import bandpass

__all__ = ["activity_ratio", "check_ends", "road_side_uniformity", "span_energy_ratio"]


def activity_ratio(sig: WindowSignals, end_m: float, side: str, p: AlignParams) -> float:
    """RMS of du on the bridge side of an end over that on the road side (each detrended).

    Off the bridge du is only sensor noise; on it, the bridge's deflection difference. A true
    end has an active bridge side and a quiet road side; a guess inside or beyond a bridge does
    not. The causal (entry) / anti-causal (exit) du keeps the road side free of bridge signal."""
    x = sig.x
    du = sig.du_entry if side == "entry" else sig.du_exit
    w0, w1 = p.act_gap_m, p.act_len_m
    after = (x > end_m + w0) & (x < end_m + w1)
    before = (x < end_m - w0) & (x > end_m - w1)
    inner, outer = (after, before) if side == "entry" else (before, after)
    if np.count_nonzero(inner) < 10 or np.count_nonzero(outer) < 10:
        return 0.0

    def rms(m):
        xs, ys = x[m] - end_m, du[m]
        c = np.polyfit(xs, ys, 1)
        return float(np.sqrt(np.mean((ys - np.polyval(c, xs)) ** 2)))

    return rms(inner) / max(rms(outer), 1e-300)


def span_energy_ratio(sig: WindowSignals, entry_m: float, exit_m: float, margin_m: float = 3.0,
                      band_hz: tuple[float, float] = (6.0, 30.0), edge_m: float = 10.0) -> float:
    """RMS of du (zero-phase high-pass) on the span over that on the road around it: about 1
    where no bridge is, well above 1 on a bridge (the road cancels in du, the bridge does not)."""
    x = sig.x
    on = (x > entry_m + 1.0) & (x < exit_m - 1.0)
    off = ((x < entry_m - margin_m) | (x > exit_m + margin_m)) & (x > x[0] + edge_m) & (x < x[-1] - edge_m)
    if np.count_nonzero(on) < 50 or np.count_nonzero(off) < 50:
        return float("nan")
    v = max(sig.speed_mps, 0.5)
    d = bandpass(sig.du_env, sig.step_m, band_hz[0] / v, min(band_hz[1] / v, 0.4 / sig.step_m))
    return float(np.sqrt(np.mean(d[on] ** 2) / max(np.mean(d[off] ** 2), 1e-300)))


def road_side_uniformity(sig: WindowSignals, end_m: float, side: str, p: AlignParams) -> float:
    """du energy just off the bridge (0.05-1.5 m from the end) over that further out
    (2.5-4 m): about 1 at a true end (both road); above 1 when the "end" lies inside the
    bridge, whose first metre then sits on the road side."""
    x = sig.x
    du = sig.du_entry if side == "entry" else sig.du_exit
    sg = -1.0 if side == "entry" else 1.0       # direction from the end towards the road
    d = (x - end_m) * sg
    near = (d > 0.05) & (d < 1.5)
    far = (d > 2.5) & (d < 4.0)
    if np.count_nonzero(near) < 10 or np.count_nonzero(far) < 10:
        return float("nan")

    def rms(m):
        xs, ys = x[m] - end_m, du[m]
        c = np.polyfit(xs, ys, 1)
        return float(np.sqrt(np.mean((ys - np.polyval(c, xs)) ** 2)))

    return rms(near) / max(rms(far), 1e-300)


def check_ends(test: WindowSignals, fits: dict, road_rms: float, p: AlignParams, d: dict):
    """Activity and road-side checks of fitted ends: (fits or None, reason); a refusal names its
    check in ``d["end_check"]`` (``activity`` or ``road_side``)."""
    acts = {side: activity_ratio(test, f.position_m, side, p) for side, f in fits.items()}
    d.update(act_entry=acts["entry"], act_exit=acts["exit"])
    weak = [f"{k} {v:.1f}" for k, v in acts.items() if not (v >= p.act_min_ratio)]
    unif = {side: road_side_uniformity(test, f.position_m, side, p) for side, f in fits.items()}
    d.update(unif_entry=unif["entry"], unif_exit=unif["exit"])
    # (on a rough road only: on a smooth one the road side is nearly noise-free and the
    #  filtered kink's own tail dominates it)
    busy = ([f"{k} {v:.1f}" for k, v in unif.items() if v > p.road_side_max_ratio]
            if road_rms >= p.fp_min_road_rms_m else [])
    if weak:
        d["end_check"] = "activity"
        return None, "no bridge activity on the bridge side of the fitted end(s) (" + ", ".join(weak) + ")"
    if busy:
        d["end_check"] = "road_side"
        return None, "the road side of the fitted end(s) is not quiet (" + ", ".join(busy) + ")"
    return fits, ""
