"""Bridge ends from the stack of many aligned passes when no single pass resolves them.

On a rough road (and at speed, and over long spans) the single-pass kink fit declines in most
passes: the kink of du = u_1 - u_2 at a support is small against the residual of the road's
cancellation (the vehicle is only approximately the detector's half-car). That residual differs
from pass to pass (speed, vehicle, wheel path) while the kink stays at the same road position,
so the wheel-input signals of n passes, mapped into the seed pass's metres by their road
fingerprint link (:func:`vbi_ros.bootstrap.consensus.link_pass`) and averaged with weights
1 / (road-side du variance), raise the kink's SNR by up to sqrt(n). The ends of the stack are
found with the single-pass estimate's own rules (:func:`vbi_ros.alignment.ends.ends_from_signals`:
activity stretch, kink fit, bridge side active, road side quiet).

Where the estimate's kink at an end is not accepted (blunt, or its road side busy), that end is
scanned (:func:`scan_end`): every candidate within +-``stack_scan_m`` of the estimate is fitted on
its OWN short interval (one fixed interval over metres of candidates lets the deck's vibration
inside the span outweigh the kink), and the end is the locally sharpest kink of the bridge's
sign with a quiet road side and an active bridge side, if no other is nearly as sharp. Why: on
rough roads the deck vibrates through the crossing (driven by the axles' dynamic loads), so du
on the span near the EXIT carries an oscillation several times the entry's (the deck is at rest
when the front axle enters) and the stacked exit kink is a third of the entry's; a kink fit on
one interval reaching metres into the span then prefers a lobe of that oscillation 0.5-2 m inside
the deck, while the only point with a quiet road side, an active span and a local kink is the
support (README, bootstrap bench). The activity estimate can also put an end on the road before
the deck; the old outward-only search then went further onto the road.

Uncertainty: leave-one-pass-out jackknife of the stacked ends (the same procedure on each
stack of n-1 passes), se^2 = (n-1)/n sum (e_i - mean)^2; floored at the full stack's kink-fit
sigma. The stated uncertainty adds the consensus's systematic term and
coverage factor (:mod:`vbi_ros.bootstrap.consensus`).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vbi_ros.alignment import AlignConfig
from vbi_ros.alignment.checks import activity_ratio, road_side_uniformity
from vbi_ros.alignment.ends import ends_from_signals
from vbi_ros.alignment.kinks import kink_fit
from vbi_ros.alignment.wheel_inputs import WindowSignals, window_signals
from vbi_ros.dsp.window import DistanceWindow

if TYPE_CHECKING:
    from vbi_ros.bootstrap.consensus import PassInFrame

_FIELDS = ("profile", "du_env", "u1_env", "du_entry", "du_exit")
SCAN_STEP_M = 0.02              # candidates of the two-sided scan of an unresolved end
SCAN_FIT_M = 0.1                # each candidate's own kink fit: +- this
_log = logging.getLogger(__name__)


@dataclass
class StackedEnds:
    ok: bool
    entry_m: float = math.nan      # seed metres
    exit_m: float = math.nan
    entry_se_m: float = math.nan   # jackknife standard error (>= the kink fit's sigma)
    exit_se_m: float = math.nan
    n_passes: int = 0
    reason: str = ""


class PassStack:
    """Weighted sums of the passes' wheel-input signals on the seed's grid."""

    def __init__(self, seed_sig: WindowSignals, exclude_m: tuple[float, float]):
        self.seed = seed_sig
        self.x = seed_sig.x
        x = self.x
        edge = 10.0
        self._road = ((x < exclude_m[0]) | (x > exclude_m[1])) & (x > x[0] + edge) & (x < x[-1] - edge)
        self.parts: list[tuple[float, dict, np.ndarray]] = []     # (weight, fields, covered)

    def add(self, sig: WindowSignals, own_x: np.ndarray) -> bool:
        """Add one pass (``own_x``: the seed grid in that pass's metres); False if it has no
        road on both sides to weigh it by."""
        ok = (own_x >= sig.x[0]) & (own_x <= sig.x[-1])
        vals = {f: np.interp(own_x, sig.x, getattr(sig, f)) for f in _FIELDS}
        road = ok & self._road
        if np.count_nonzero(road) < 50:
            return False
        var = float(np.mean(vals["du_env"][road] ** 2))
        if not (math.isfinite(var) and var > 0):
            return False
        self.parts.append((1.0 / var, vals, ok))
        return True

    def signals(self, leave_out: int | None = None) -> WindowSignals | None:
        """The weighted mean where every pass covers the grid (None: no common stretch)."""
        parts = [p for i, p in enumerate(self.parts) if i != leave_out]
        if not parts:
            return None
        cover = np.logical_and.reduce([ok for _, _, ok in parts])
        if np.count_nonzero(cover) < 100:
            return None
        i0, i1 = np.flatnonzero(cover)[[0, -1]]
        w = sum(wt for wt, _, _ in parts)
        mean = {f: sum(wt * v[f] for wt, v, _ in parts)[i0:i1 + 1] / w for f in _FIELDS}
        s = self.seed
        return WindowSignals(float(self.x[i0]), s.step_m, mean["profile"], mean["du_env"], mean["u1_env"],
                             mean["du_entry"], mean["du_exit"], s.speed_x[i0:i1 + 1], s.speed_mps,
                             s.tr_highpass_cpm)


def _quiet_side_ok(sig: WindowSignals, side: str, pos: float, acfg: AlignConfig) -> bool:
    p = acfg.params
    u = road_side_uniformity(sig, pos, side, p)
    return (math.isfinite(u) and u <= p.road_side_max_ratio
            and activity_ratio(sig, pos, side, p) >= acfg.ends.rough_min_activity)


def scan_end(sig: WindowSignals, side: str, guess_m: float, acfg: AlignConfig, half_m: float,
             min_ratio: float):
    """The end within ``guess_m`` +- ``half_m``: the kink of the bridge's sign that is sharpest on
    its own interval (:func:`kink_fit` +- ``SCAN_FIT_M`` around every candidate ``SCAN_STEP_M``
    apart, kept where that fit has its optimum inside its range; an optimum found from several
    candidates counts with its sharpest fit) with a quiet road side and an active bridge side.
    None when there is none, or when another one (> 0.1 m away) is within ``min_ratio`` of its
    sharpness (two ends alike: ambiguous)."""
    sign = 1.0 if side == "entry" else -1.0
    found = []
    for c in np.arange(guess_m - half_m, guess_m + half_m + 1e-9, SCAN_STEP_M):
        f = kink_fit(sig, side, float(c), SCAN_FIT_M, acfg.params)
        if f is None or abs(f.position_m - c) > SCAN_FIT_M - 0.015:       # at its fit's edge: no optimum
            continue
        if f.slope_jump * sign > 0 and f.sharpness > 0 and _quiet_side_ok(sig, side, f.position_m, acfg):
            found.append(f)
    if not found:
        return None
    found.sort(key=lambda f: -f.sharpness)
    best = found[0]
    rival = next((f for f in found[1:] if abs(f.position_m - best.position_m) > 0.1), None)
    if rival is not None and best.sharpness < min_ratio * rival.sharpness:
        return None
    return best


def ends_of_stack(sig: WindowSignals, acfg: AlignConfig, scan_m: float = 3.0,
                  scan_ratio: float = 2.0) -> tuple[float, float, float, float, str]:
    """(entry, exit, entry sigma, exit sigma, reason) of a stacked signal: each end scanned
    (:func:`scan_end`, ``scan_m``, ``scan_ratio``) around the single-pass rules' estimate
    (:func:`~vbi_ros.alignment.ends.ends_from_signals`: its kinks and activity stretch say where
    to look). A unique scanned kink wins over the estimate's own verdict (on a stack the estimate
    has accepted a quiet-sided kink 1.2 m before a deck whose entry kink is 16 times sharper);
    where the scan finds none or two alike, the estimate's kink stands if the single-pass rules
    accept it (the whole estimate, or that end sharp with a quiet road side)."""
    est = ends_from_signals(sig, acfg)
    if not (math.isfinite(est.entry_m) and math.isfinite(est.exit_m)):
        return math.nan, math.nan, math.nan, math.nan, est.reason
    ends = {}
    for side, pos in (("entry", est.entry_m), ("exit", est.exit_m)):
        g = scan_end(sig, side, pos, acfg, scan_m, scan_ratio)
        if g is not None:
            ends[side] = (g.position_m, g.sigma_m)
            continue
        f = kink_fit(sig, side, pos, 0.05, acfg.params)
        if f is not None and (est.ok or (f.sharpness >= acfg.params.tr_min_sharpness
                                         and _quiet_side_ok(sig, side, pos, acfg))):
            ends[side] = (pos, f.sigma_m)
            continue
        why = f" ({est.reason})" if est.reason else ""
        return math.nan, math.nan, math.nan, math.nan, f"{side}: no unique quiet-sided kink within +-{scan_m:g} m{why}"
    (e, se), (x, sx) = ends["entry"], ends["exit"]
    return e, x, se, sx, ""


def _jackknife_se(values: list[float]) -> float:
    v = np.asarray([x for x in values if math.isfinite(x)], float)
    n = v.size
    if n < 3:
        return math.inf
    return float(math.sqrt((n - 1) / n * np.sum((v - v.mean()) ** 2)))


def stacked_ends(seed_window: DistanceWindow, linked: list[tuple[DistanceWindow, PassInFrame]],
                 exclude_m: tuple[float, float], detector_config, acfg: AlignConfig,
                 scan: tuple[float, float] = (3.0, 2.0)) -> StackedEnds:
    """Ends in the seed's metres from the stack of the seed and ``linked`` = [(window, rec)]
    (rec: a fingerprint-linked :class:`~vbi_ros.bootstrap.consensus.PassInFrame`)."""
    wb, veh, p = float(detector_config.wheelbase_m), detector_config.vehicle, acfg.params
    try:
        seed_sig = window_signals(seed_window, wb, veh, p)
    except ValueError as exc:
        return StackedEnds(False, reason=f"seed pass: {exc}")
    stack = PassStack(seed_sig, exclude_m)
    stack.add(seed_sig, seed_sig.x)
    for window, rec in linked:
        try:
            sig = window_signals(window, wb, veh, p)
        except ValueError:
            continue
        stack.add(sig, rec.own_from_seed(stack.x))  # type: ignore[arg-type]  # affine: works on arrays
    n = len(stack.parts)
    full = stack.signals()
    if full is None:
        return StackedEnds(False, n_passes=n, reason="the passes share no common stretch")
    e, x, se, sx, why = ends_of_stack(full, acfg, *scan)
    if why:
        return StackedEnds(False, n_passes=n, reason=f"stack of {n} passes: {why}")
    # the same procedure on each leave-one-out stack (a consistent jackknife); one that finds
    # another kink counts as it is: it widens the error, as it should
    jk = [ends_of_stack(sj, acfg, *scan) if sj is not None else (math.nan,) * 4 + ("",)
          for sj in (stack.signals(leave_out=i) for i in range(n))]
    je = _jackknife_se([v[0] for v in jk])
    jx = _jackknife_se([v[1] for v in jk])
    fin = lambda v: v if math.isfinite(v) else 0.0  # noqa: E731
    return StackedEnds(True, e, x, max(je, fin(se)), max(jx, fin(sx)), n)


def stack_consensus(seed_m, seed_win, others, records, stretch, config, detector_config):
    """(records, :class:`~vbi_ros.bootstrap.consensus.Ends` in mode "stacked") from the stack of
    the seed and its fingerprint-linked passes, or None (too few links, no ends in the stack).
    ``records``: the passes already linked to the seed (else they are linked here to the seed's
    discovered stretch); ``stretch``: (entry, exit, {pass_key: prior shift}) of the passes'
    discovered bridge responses in the seed's metres."""
    import dataclasses

    from vbi_ros.bootstrap.consensus import Ends, link_pass, seed_record

    if not records:
        seed_ref = dataclasses.replace(seed_win, entry_m=seed_m.entry_m, exit_m=seed_m.exit_m)
        records = [seed_record(seed_m)] + [link_pass(seed_ref, m, w, config, detector_config,
                                                     prior_shift_m=stretch[2].get(m.pass_key))
                                           for m, w in others]
    windows = {m.pass_key: w for m, w in others}
    linked = [r for r in records if r.link == "fingerprint" and r.pass_key in windows]
    if len(linked) + 1 < config.min_passes:
        return None
    lo, hi = stretch[0], stretch[1]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = seed_m.entry_m, seed_m.exit_m
    acfg = AlignConfig(search_m=config.window_search_m, context_m=config.window_context_m,
                       wheelbase_m=detector_config.wheelbase_m, vehicle=detector_config.vehicle)
    st = stacked_ends(seed_win.window, [(windows[r.pass_key].window, r) for r in linked],
                      (lo - 8.0, hi + 8.0), detector_config, acfg, (config.stack_scan_m, config.stack_scan_ratio))
    if not st.ok:
        _log.info("bootstrap %s: %s", seed_m.bridge_id, st.reason)
        return None
    k = config.coverage_factor
    in_stack = {r.pass_key for r in linked}
    out = []
    for r in records:
        r = dataclasses.replace(r)
        if r.link == "seed" or r.pass_key in in_stack:
            r.used, r.reason = True, ""
        else:
            r.used, r.reason = False, r.reason or "no road fingerprint link to the seed: not in the stack"
        out.append(r)
    ends = Ends(st.entry_m, st.exit_m, k * math.hypot(st.entry_se_m, config.systematic_m),
                k * math.hypot(st.exit_se_m, config.systematic_m), "stacked", st.n_passes,
                st.exit_m - st.entry_m, math.hypot(st.entry_se_m, st.exit_se_m),
                [f"no pass resolved its ends alone: the kinks of the stack of {st.n_passes} aligned passes "
                 f"(jackknife standard errors {st.entry_se_m:.3f} / {st.exit_se_m:.3f} m)"])
    return out, ends
