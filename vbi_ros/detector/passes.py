"""The GPS pass state machine: which referenced bridge the vehicle is approaching, from the fixes.

A fix in a bridge's search region ([entry - search - context, exit + search] along-track) opens
a *pass* of an armed bridge; each fix there predicts the entry in odometer metres (odom at the
fix minus its along-track distance from the surveyed entry; the pass uses their median). When
none lands there (a dropout, 1 Hz fixes at speed) the fixes within ``approach_m`` before it (and
after it) dead-reckon the entry by the odometer; GPS then placing the vehicle off the bridge axis
drops such a pass. A bridge is re-armed once the vehicle is far from it.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.diagnostics import StreamRecord
from vbi_ros.detector.reference import ReferenceSignature

__all__ = ["Pass", "PassTracker"]

_MAX_ESTIMATES = 2000


def _estimates() -> collections.deque:
    return collections.deque(maxlen=_MAX_ESTIMATES)


@dataclass
class Pass:
    """One approach to a referenced bridge, until its window is decided."""

    ref: ReferenceSignature
    first_stamp_ns: int
    estimates: collections.deque = field(default_factory=_estimates)
    along: collections.deque = field(default_factory=_estimates)
    odom: collections.deque = field(default_factory=_estimates)
    # fixes outside the search region, each (distance to the bridge m, entry estimate m): used
    # only when no fix landed in the region (dead reckoning by the odometer across a dropout)
    dead_reckoned: collections.deque = field(default_factory=_estimates)

    _median: tuple[int, float] | None = field(default=None, repr=False, compare=False)
    _n_fixes: int = field(default=0, repr=False, compare=False)

    @property
    def pred_entry_m(self) -> float:
        if self.estimates:
            # asked per consumed piece and per open pass: the median is kept until the next fix
            if self._median is None or self._median[0] != self._n_fixes:
                self._median = (self._n_fixes, float(np.median(np.asarray(self.estimates))))
            return self._median[1]
        return float(min(self.dead_reckoned)[1])

    def add_fix(self, odom_m: float, along_m: float) -> None:
        self._n_fixes += 1
        self.estimates.append(odom_m - along_m)
        self.along.append(along_m)
        self.odom.append(odom_m)


def _distance_to_span_m(along_m: float, span_m: float) -> float:
    """How far an along-track position lies outside the bridge [0, span] (0 on it)."""
    return max(-along_m, along_m - span_m, 0.0)


class PassTracker:
    """Open passes per reference, from GPS fixes and odometry (see the module docstring)."""

    def __init__(self, references: list[ReferenceSignature], config: DetectorConfig, record: StreamRecord,
                 log) -> None:
        self.references, self.config, self.record, self.log = references, config, record, log
        self.passes: dict[str, Pass | None] = {r.bridge_id: None for r in references}
        self._armed: dict[str, bool] = {r.bridge_id: True for r in references}
        # fixes on the approach (within approach_m before the search region) of an armed bridge
        # with no pass: dead-reckoning estimates should no fix land in the region (dropout)
        self._approach: dict[str, collections.deque] = {   # (stamp, (distance m, entry estimate m))
            r.bridge_id: _estimates() for r in references}

    def open_passes(self) -> list[Pass]:
        return [p for p in self.passes.values() if p is not None]

    def close(self, p: Pass) -> None:
        self.passes[p.ref.bridge_id] = None

    def decision_m(self, p: Pass) -> float:
        """Odometer metres at which the pass's signature window is complete."""
        c = self.config
        return p.pred_entry_m + p.ref.span_m + c.search_m + c.context_m

    def region_m(self, span_m: float) -> tuple[float, float]:
        """A bridge's GPS search region, along-track metres from its surveyed entry."""
        c = self.config
        return -c.search_m - c.context_m, span_m + c.search_m

    def zone(self, along_m: float, span_m: float) -> str:
        """"before" / "after" when within ``approach_m`` of the search region, else ""."""
        c = self.config
        lo, hi = self.region_m(span_m)
        if c.approach_m <= 0:
            return ""
        if lo - c.approach_m <= along_m < lo:
            return "before"
        if hi < along_m <= hi + c.approach_m:
            return "after"
        return ""

    def fix_geometry(self, lat: np.ndarray, lon: np.ndarray) -> list:
        """Per fix: (per-reference (along_m, cross_m, in_region), near any region). A fix near
        a region (within ``approach_m``, or in it) is applied in stamp order with the grid; the
        others only (re)arm bridges and need no sync."""
        c = self.config
        per_ref = []
        near = np.zeros(np.size(lat), bool)
        for ref in self.references:
            with np.errstate(invalid="ignore"):
                along, cross = ref.along_cross_m(lat, lon)
                on_road = np.abs(cross) <= c.max_cross_track_m
                lo, hi = self.region_m(ref.span_m)
                inr = (along >= lo) & (along <= hi) & on_road
                near |= (along >= lo - c.approach_m - 5.0) & (along <= hi + c.approach_m + c.context_m + 5.0)
            per_ref.append((np.asarray(along, float), np.asarray(cross, float), np.asarray(inr, bool)))
        out = []
        for i in range(np.size(lat)):
            g = tuple((float(a[i]), float(x[i]), bool(r[i])) for a, x, r in per_ref)
            out.append((g, bool(near[i])))
        return out

    def apply_fix(self, stamp_ns: int, odom_m: float, lat: float, lon: float, geo=None) -> None:
        """One GPS fix, per reference: in the search region it opens a pass (armed bridge) or
        adds an entry estimate; within ``approach_m`` before or after the region it is kept for
        dead reckoning (a fix after the region with no fix in it opens the pass retroactively)."""
        if not (math.isfinite(lat) and math.isfinite(lon)):
            self.record.count("gps_no_fix")
            return
        for ref, (along, cross, in_region) in zip(self.references, geo[0]):
            if self.passes[ref.bridge_id] is not None:
                self._update_pass(ref, odom_m, along, cross, in_region)
            else:
                self._update_armed(ref, stamp_ns, odom_m, along, cross, in_region)

    def _update_pass(self, ref: ReferenceSignature, odom_m: float, along: float, cross: float,
                     in_region: bool) -> None:
        c = self.config
        bid = ref.bridge_id
        p = self.passes[bid]
        on_road = abs(cross) <= c.max_cross_track_m
        lo, hi = self.region_m(ref.span_m)
        zone = self.zone(along, ref.span_m) if on_road else ""
        if in_region:
            p.add_fix(odom_m, along)
        elif p.estimates:
            return                    # the region's own fixes decide
        elif zone:
            p.dead_reckoned.append((_distance_to_span_m(along, ref.span_m), odom_m - along))
        elif not on_road and lo <= along <= hi:
            # opened by dead reckoning, but GPS puts the vehicle on another road
            self.passes[bid] = None
            self.record.count("passes_abandoned")
            self.log.info("bridge %s: GPS %.0f m off the bridge axis: the pass opened by dead "
                          "reckoning is dropped", bid, abs(cross))

    def _update_armed(self, ref: ReferenceSignature, stamp_ns: int, odom_m: float, along: float, cross: float,
                      in_region: bool) -> None:
        c = self.config
        bid = ref.bridge_id
        on_road = abs(cross) <= c.max_cross_track_m
        zone = self.zone(along, ref.span_m) if on_road else ""
        estimate = (_distance_to_span_m(along, ref.span_m), odom_m - along)
        approach = self._approach[bid]
        if in_region and self._armed[bid]:
            p = self._open(ref, approach[0][0] if approach else stamp_ns)
            p.add_fix(odom_m, along)
            self.log.info("approaching bridge %s (GPS: %.1f m to the entry)", bid, -along)
        elif zone == "before" and self._armed[bid]:
            approach.append((stamp_ns, estimate))
        elif zone == "after" and self._armed[bid] and approach:
            p = self._open(ref, approach[0][0])
            p.dead_reckoned.append(estimate)
            self.record.count("passes_dead_reckoned")
            self.log.warning("bridge %s: no GPS fix in its search region; entry dead-reckoned by the "
                             "odometer from the fixes before and after it", bid)
        elif not in_region:
            approach.clear()          # left the approach without reaching the region
            far = (along < -c.search_m - c.context_m - 5.0 or along > ref.span_m + c.search_m +
                   c.context_m + 5.0 or not on_road)
            if far:
                self._armed[bid] = True

    def _open(self, ref: ReferenceSignature, first_stamp_ns: int) -> Pass:
        """Open a pass; the approach fixes seen so far become its dead-reckoning estimates."""
        p = Pass(ref, first_stamp_ns)
        approach = self._approach[ref.bridge_id]
        p.dead_reckoned.extend(e for _, e in approach)
        approach.clear()
        self.passes[ref.bridge_id] = p
        self._armed[ref.bridge_id] = False
        self.record.count("passes_opened")
        return p

    def open_dead_reckoned(self, end_m: float) -> None:
        """An armed bridge whose approach was seen by GPS but whose search region got no fix
        (a dropout): open the pass when the grid (at ``end_m``) passes the region by odometry,
        while the ring still holds the window."""
        c = self.config
        for ref in self.references:
            bid = ref.bridge_id
            approach = self._approach[bid]
            if not approach or self.passes[bid] is not None or not self._armed[bid]:
                continue
            dist_m, entry_m = min(e for _, e in approach)
            if end_m >= entry_m + ref.span_m + c.search_m:
                self._open(ref, approach[0][0])
                self.record.count("passes_dead_reckoned")
                self.log.warning("bridge %s: no GPS fix in its search region; entry dead-reckoned by the "
                                 "odometer from a fix %.0f m before it", bid, dist_m)
