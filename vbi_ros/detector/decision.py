"""Deciding one pass: the window around the bridge taken from the ring, checked, aligned
(:mod:`vbi_ros.alignment`) within ``search_narrow_m`` then ``search_m`` (also when the narrow
search's ends lie within the kink search's reach of its edge), and turned into an entry and an
exit :class:`~vbi_ros.detector.events.BridgeEvent` (or a counted, logged reason)."""
from __future__ import annotations

import dataclasses
import math
import traceback
import uuid
from dataclasses import dataclass
from typing import Callable

import numpy as np

from vbi_ros.alignment import Alignment, WindowSettings, prepare_window, to_live
from vbi_ros.alignment.odometer import resynchronised
from vbi_ros.detector.confidence import Confidence
from vbi_ros.detector.confidence import assess as assess_confidence
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.diagnostics import StreamRecord
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.detector.passes import Pass
from vbi_ros.detector.signature import signature_align
from vbi_ros.dsp.indicators import IndicatorConfig, bridge_indicators
from vbi_ros.dsp.window import DistanceWindow

__all__ = ["Attempt", "PassDecider", "window_settings"]

_PASS_NS = uuid.UUID("1b3f0a51-9c3e-5d0e-8a41-7661692d7061")


def window_settings(c: DetectorConfig) -> WindowSettings:
    """What the alignment's window preparation needs of the detector configuration."""
    return WindowSettings(context_m=c.context_m, min_score=c.min_score, method=c.align_method,
                          wheelbase_m=c.wheelbase_m, vehicle=c.vehicle, max_window_gap_m=c.max_window_gap_m,
                          min_speed_mps=c.min_speed_mps, correct_wheelbase_lag=c.correct_wheelbase_lag,
                          params=c.align)


@dataclass(frozen=True)
class Attempt:
    """One alignment of a pass's window: convincing when ``reason`` is "", else why not.

    ``alignment`` is the aligner's result whenever it ran, convincing or not (a failed wide
    search's bridge envelope still tells :meth:`PassDecider._confirmed_wide` something);
    ``live`` (the window in live odometer metres) and ``confidence`` are set when convincing."""

    reason: str = ""
    alignment: Alignment | None = None
    live: DistanceWindow | None = None
    confidence: Confidence | None = None

    @property
    def ok(self) -> bool:
        return not self.reason

    def refused(self, reason: str) -> "Attempt":
        """The same attempt, not trusted for ``reason``."""
        return dataclasses.replace(self, reason=reason)


class PassDecider:
    """Decides passes (see the module docstring); writes its counters to ``record``."""

    def __init__(self, config: DetectorConfig, align: Callable, indicator: IndicatorConfig,
                 record: StreamRecord, log, vehicle_check=None) -> None:
        self.config, self.align, self.indicator_config, self.record, self.log = (
            config, align, indicator, record, log)
        self.vehicle_check = vehicle_check     # issue 14: configured vehicle vs the axles, or None
        self.settings = window_settings(config)

    def reject(self, p: Pass, reason: str) -> list[BridgeEvent]:
        self.record.count("passes_rejected")
        self.record.note(last_reason=reason)
        self.log.warning("bridge %s: no event: %s", p.ref.bridge_id, reason)
        return []

    def decide(self, p: Pass, end_m: float, ring) -> list[BridgeEvent]:
        """Decide ``p`` on the ring's data up to ``end_m``."""
        c = self.config
        ref = p.ref
        pred = p.pred_entry_m
        step = c.step_m
        lo_m = pred - c.search_m - c.context_m
        k0 = int(np.ceil(lo_m / step - 1e-9))
        k1 = int(np.floor(end_m / step + 1e-9)) + 1
        win = ring.window(k0, k1)
        margin = c.flush_min_after_m
        # (a recording may start or end inside the search range: the alignment looks within the
        # data; the window must hold at least the latest possible entry and earliest exit)
        if (win is None or win.x0_m > pred + c.search_m - margin
                or win.x_end_m < pred - c.search_m + ref.span_m + margin):
            return self.reject(p, "distance window around the bridge is incomplete")
        if self.vehicle_check is not None:
            self.vehicle_check.observe(win, (pred - c.search_m, pred + ref.span_m + c.search_m))
            self.vehicle_check.observe_reference(ref)
        why = self._track_check(p)
        if why:
            return self.reject(p, why)
        got, wide = self._align_narrow_then_wide(p, win, pred)
        if not got.ok:
            return self.reject(p, got.reason)
        if wide:
            self.record.count("passes_wide_search")
        al, live, conf = got.alignment, got.live, got.confidence
        if conf.abstain_reason:                         # issue 14: per-end sigma, score, abstention
            self.record.count("passes_abstained")
            return self.reject(p, f"abstained: {conf.abstain_reason}")
        return self._events(p, al, live, pred, conf)

    def _track_check(self, p: Pass) -> str:
        """Why the GPS track says the vehicle is not on the bridge's road, or ""."""
        odom = np.asarray(p.odom)
        if odom.size >= 3 and np.ptp(odom) > 10.0:
            slope = np.polyfit(odom, np.asarray(p.along), 1)[0]
            if abs(slope) < 0.5:   # along-track barely advances with the odometer: another road
                return (f"GPS track does not follow the bridge (along-track advances "
                        f"{slope:.2f} m per odometer metre)")
            if slope < 0:
                return "vehicle crosses the bridge in the opposite direction to the reference"
        return ""

    def _align_narrow_then_wide(self, p: Pass, win: DistanceWindow, pred: float) -> tuple[Attempt, bool]:
        """(The convincing attempt or, not ok, every search's reason; whether the wide search
        found it)."""
        c = self.config
        searches = [c.search_m]
        if 0 < c.search_narrow_m < c.search_m:
            searches.insert(0, c.search_narrow_m)
        reasons = []
        for search_m in searches:
            lo = pred - search_m - c.context_m
            hi = pred + p.ref.span_m + search_m + c.context_m
            sub = win if search_m == c.search_m else win.slice_m(max(win.x0_m, lo), min(win.x_end_m, hi))
            got = self._attempt(p, sub, pred, search_m)
            if got.ok and search_m != searches[-1]:
                got = _inside_search(got, pred, search_m, c)
                if got.ok and _needs_confirmation(got, c):
                    got = self._confirmed_wide(p, win, pred, got, search_m)
                    if not got.ok:
                        return got, False
            if got.ok and search_m != searches[0]:
                got = _new_to_the_wide_search(got, pred, searches[0], c)
            if got.ok:
                return got, search_m != searches[0]
            reasons.append(got.reason if len(searches) == 1 else f"within +-{search_m:g} m: {got.reason}")
            if got.reason.startswith("alignment failed"):
                break                 # an exception: do not retry the same data wider
        if any("data gap" in r for r in reasons):
            self.record.count("passes_rejected_gap")
        return Attempt("; ".join(reasons)), False

    def _confirmed_wide(self, p: Pass, win: DistanceWindow, pred: float, got: Attempt,
                        narrow_m: float) -> Attempt:
        """A narrow search's weakly supported result (:func:`_needs_confirmation`) checked by the
        wide search, which sees more of the road: other ends (further apart than 3 sigma of both,
        at least ``align.tr_rival_m``), or -- nothing convincing there -- a bridge envelope at
        least as strong as the narrow one's that puts the bridge beyond the kink search's reach
        of it, contradict it (a reason, counted); the same ends or no such envelope keep it."""
        c = self.config
        wide = self._attempt(p, win, pred, c.search_m)
        al, conf = got.alignment, got.confidence
        if wide.ok:
            apart = abs(float(wide.alignment.entry_m) - float(al.entry_m))
            tol = max(c.align.tr_rival_m, 3.0 * math.hypot(conf.entry_sigma_m, wide.confidence.entry_sigma_m))
            if apart <= tol:
                return got
            why = f"put the entry {apart:.2f} m apart (> {tol:.2f} m)"
        else:
            narrow_env = _envelope(al)
            wide_env = _envelope(wide.alignment)
            reach = _kink_reach_m(c)
            if wide_env is None or narrow_env is None or wide_env[1] < narrow_env[1] \
                    or abs(wide_env[0] - narrow_env[0]) <= reach:
                return got
            why = (f"disagree: the wide search's bridge envelope (peak {wide_env[1]:.2f}) lies "
                   f"{abs(wide_env[0] - narrow_env[0]):.1f} m from the narrow one's ({narrow_env[1]:.2f})")
        self.record.count("search_disagreements")
        return got.refused(f"kinks alone on a weak bridge envelope: the +-{narrow_m:g} m and "
                           f"+-{c.search_m:g} m searches {why}")

    def _events(self, p: Pass, al: Alignment, win: DistanceWindow, pred: float,
                conf: Confidence) -> list[BridgeEvent]:
        c = self.config
        ref = p.ref
        pass_id = str(uuid.uuid5(_PASS_NS, f"{c.vehicle_id}/{ref.bridge_id}/{p.first_stamp_ns}"))
        offset = float(al.entry_m - pred)
        indicator = self._indicator(win, al, ref.bridge_id)
        out = []
        for kind, x, lat, lon, sc, unc in (
                ("entry", al.entry_m, ref.entry_lat, ref.entry_lon, conf.entry_score, conf.entry_sigma_m),
                ("exit", al.exit_m, ref.exit_lat, ref.exit_lon, conf.exit_score, conf.exit_sigma_m)):
            out.append(BridgeEvent(
                bridge_id=ref.bridge_id, event=kind, stamp_ns=win.stamp_at(float(x)), odom_m=float(x),
                latitude=lat, longitude=lon, score=float(sc), method=al.method, uncertainty_m=float(unc),
                gps_offset_m=offset, vehicle_id=c.vehicle_id, speed_mps=win.speed_at(float(x)),
                ends_source=ref.ends_source, pass_id=pass_id,
                indicator=indicator if kind == "exit" else None))
        self.record.count("passes_detected")
        self.record.count("events", 2)
        self.record.note(last_reason="ok")
        self.log.info("bridge %s: entry at %.3f m, exit at %.3f m (score %.2f, %s, GPS offset %+.2f m, "
                      "road cancellation %.1f dB equalised / %.1f dB plain)", ref.bridge_id, al.entry_m,
                      al.exit_m, al.score, al.method, offset,
                      self.record.value("last_road_cancellation_db", float("nan")),
                      self.record.value("last_road_cancellation_plain_db", float("nan")))
        return out

    def _attempt(self, p: Pass, win: DistanceWindow, pred: float, search_m: float) -> Attempt:
        """Align ``win`` with the pass's reference searching +- ``search_m`` around ``pred``."""
        c = self.config
        ref = p.ref
        try:
            settings, win, adopted = self._synchronised(win)
        except Exception as exc:  # noqa: BLE001 - as an alignment failure: never kill the service
            return self._failed(ref, "re-synchronising with the adopted wheelbase", exc)
        prep = prepare_window(ref, win, pred, search_m, settings)
        if isinstance(prep, str):
            return Attempt(prep)
        if prep.mapping.lag_measured:          # (measured against, and a scale error of, this wheelbase)
            self.record.note(last_wheelbase_residual_m=prep.mapping.residual_m,
                             last_wheelbase_residual_of_m=float(settings.wheelbase_m))
        if prep.mapping.rear_shift_m != 0.0:
            self.record.count("wheelbase_lag_corrected")
        if prep.reason:
            return Attempt(prep.reason)
        win = prep.live
        try:
            al = self.align(ref, prep.window, prep.config)
            if not al.ok and c.align_method == "auto":    # issue 14: short recordings
                al = signature_align(ref, prep.window, prep.config, al)
            dw = self.vehicle_check.wheelbase_mismatch_m() if self.vehicle_check is not None else 0.0
            conf = (assess_confidence(al, ref, prep.window, c.confidence, wheelbase_mismatch_m=dw,
                                      wheelbase_adopted=adopted) if al.ok else None)
            al = to_live(al, prep, ref)
        except Exception as exc:  # a bug or a degenerate window must not kill the service
            return self._failed(ref, "alignment", exc)
        self.record.count("alignments")
        self.record.note(last_score=float(al.score), last_method=al.method, **_cancellation(al))
        if not al.ok:
            return Attempt(f"alignment not convincing ({al.method}): {al.reason}", al)
        if not (al.score >= c.min_score):
            return Attempt(f"alignment score {al.score:.3f} below {c.min_score} ({al.method})", al)
        if not (math.isfinite(al.entry_m) and math.isfinite(al.exit_m)
                and win.x0_m <= al.entry_m < al.exit_m <= win.x_end_m):
            return Attempt(f"aligned ends {al.entry_m:.2f}/{al.exit_m:.2f} m outside the window", al)
        return Attempt("", al, win, conf)

    def _failed(self, ref, what: str, exc: Exception) -> Attempt:
        """An exception while aligning: counted, logged with its traceback, the pass refused
        with "<what> failed: ..." (``_align_narrow_then_wide`` does not retry "alignment failed")."""
        self.record.count("alignment_errors")
        self.log.error("%s of bridge %s failed: %s", what, ref.bridge_id, traceback.format_exc(limit=4))
        return Attempt(f"{what} failed: {type(exc).__name__}: {exc}")

    def _synchronised(self, win: DistanceWindow) -> tuple[WindowSettings, DistanceWindow, bool]:
        """The settings and window the alignment uses: with the wheelbase the vehicle check
        adopted (``adopt_measured_wheelbase``), the window's rear re-synchronised from the ring's
        configured wheelbase W0 to it (:func:`~vbi_ros.alignment.odometer.resynchronised`), and
        whether it was adopted."""
        wa = self.vehicle_check.adopted_wheelbase_m() if self.vehicle_check is not None else None
        if wa is None:
            return self.settings, win, False
        self.record.count("alignments_wheelbase_adopted")
        return (dataclasses.replace(self.settings, wheelbase_m=float(wa)),
                resynchronised(win, self.config.wheelbase_m, float(wa)), True)

    def _indicator(self, win: DistanceWindow, al: Alignment, bridge_id: str) -> dict:
        """Bridge indicators of the exit event over the aligned on-bridge stretch of the live
        window (front-axle odometer metres), :func:`vbi_ros.dsp.indicators.bridge_indicators`."""
        try:
            return bridge_indicators(win, float(al.entry_m), float(al.exit_m), self.indicator_config)
        except Exception as exc:  # never lose the events over the indicator
            self.record.count("indicator_errors")
            self.log.error("indicator of bridge %s failed: %s", bridge_id, traceback.format_exc(limit=4))
            return {"ok": False, "reason": f"indicator failed: {type(exc).__name__}: {exc}"}


def _kink_reach_m(c: DetectorConfig) -> float:
    """How far from the envelope's shift the kink search reaches: (``tr_coarse_steps_weak`` + 1)
    x ``tr_search_coarse_m``."""
    return (c.align.tr_coarse_steps_weak + 1) * c.align.tr_search_coarse_m


def _inside_search(got: Attempt, pred: float, search_m: float, c: DetectorConfig) -> Attempt:
    """A narrow search's alignment, or why it is not trusted: ends found within the reach of the
    kink search of the range's edge ((``tr_coarse_steps_weak`` + 1) x ``tr_search_coarse_m``
    beyond the envelope's shift, which the range bounds) may belong to a bridge signal cut by the
    edge (a GPS error beyond ``search_narrow_m``): the wider search decides, with the whole of it."""
    reach = _kink_reach_m(c)
    off = float(got.alignment.entry_m) - pred
    if abs(off) > search_m - reach:
        return got.refused(f"ends {off:+.2f} m from the GPS prediction, within {reach:g} m of the "
                           f"search's edge: widened")
    return got


def _new_to_the_wide_search(got: Attempt, pred: float, narrow_m: float, c: DetectorConfig) -> Attempt:
    """A wide search's alignment, or why it is not trusted: ends on kinks alone, one of them no
    residual minimum at all (sharpness <= 0: the residual does not rise off it), well inside the narrow range
    (not within the kink search's reach of its edge) rest on road the narrow search saw and found
    nothing convincing on; the wider window adds no evidence there (envelope suite seed 51,
    resurfaced: GPS 4.2 m off, both ends 0.8 m off at score 0.93 from such a pair)."""
    al = got.alignment
    if al.method != "transient":
        return got
    reach = _kink_reach_m(c)
    off = float(al.entry_m) - pred
    d = al.details if isinstance(al.details, dict) else {}
    # a single end's carried end has no kink (nor key) of its own: it is no "no minimum"
    weakest = min(float(d.get("tr_entry_sharpness", math.inf)), float(d.get("tr_exit_sharpness", math.inf)))
    if abs(off) > narrow_m - reach or not weakest <= 0.0:
        return got
    return got.refused(f"kinks alone, one no minimum (sharpness {weakest:.4f}), {off:+.2f} m from the GPS "
                       f"prediction: inside the +-{narrow_m:g} m search, which found nothing convincing there")


def _needs_confirmation(got: Attempt, c: DetectorConfig) -> bool:
    """Whether a narrow search's event rests on kinks alone (no fingerprint) found around a weak
    bridge envelope (peak below ``align.env_veto_peak``): with the GPS error beyond the narrow
    range such kinks may lie on a part of the bridge signal the range cut (envelope suite seed
    31, mixed: GPS 39.4 m off, a 46 m span, both ends 14.8 m off at score 0.87-0.94)."""
    al, conf = got.alignment, got.confidence
    if al.method != "transient" or conf.abstain_reason:
        return False
    d = al.details if isinstance(al.details, dict) else {}
    peak = d.get("env_peak", 0.0)
    return not (isinstance(peak, (int, float)) and peak >= c.align.env_veto_peak)


def _envelope(al: Alignment | None) -> tuple[float, float] | None:
    """(shift m, peak) of an alignment's bridge envelope, None without one."""
    d = al.details if al is not None and isinstance(al.details, dict) else {}
    shift, peak = d.get("env_shift_m"), d.get("env_peak")
    if not (isinstance(shift, (int, float)) and isinstance(peak, (int, float))
            and math.isfinite(shift) and math.isfinite(peak)):
        return None
    return float(shift), float(peak)


def _cancellation(al: Alignment) -> dict:
    """The alignment's road-cancellation figures (dB) for the diagnostics."""
    det = al.details if isinstance(al.details, dict) else {}
    out = {}
    for key, name in (("road_cancellation_db", "last_road_cancellation_db"),
                      ("road_cancellation_plain_db", "last_road_cancellation_plain_db")):
        v = det.get(key)
        out[name] = float(v) if isinstance(v, (int, float)) and math.isfinite(v) else float("nan")
    return out
