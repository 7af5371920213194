"""Work done ahead of (or after) a pass's decision point, so the event leaves right after the
signature window is complete (issue 12: latency) while every decision stays the same.

* :class:`LookaheadDecider` is the :class:`~.decision.PassDecider` with the *narrow* attempt
  (``search_narrow_m``) computed as soon as its sub-window is complete: the grid reaches the
  predicted exit + ``search_narrow_m`` + ``context_m``, ``search_m - search_narrow_m`` metres before
  the full window (at 10 m/s 1.5 s ahead). At the decision the same attempt is looked up, and used
  only if its inputs are identical (the same pass, predicted entry, configuration and bit-equal
  window data; otherwise it is computed again), with its counters and log lines replayed then,
  so events, scores and diagnostics are those of deciding everything at the decision point.
* :class:`DeferredCheck` runs the vehicle check (:class:`~.vehicle_check.VehicleCheck`) of a
  decided window when its wheelbase mismatch is asked for (the confidence of the next attempt,
  issue 14), else after the pass's events have been handed out (at the next input, at
  ``diagnostics()`` or ``flush()``). An attempt computed ahead records the mismatch it used and
  is computed again at the decision when what it used of the check has changed since: the
  adopted wheelbase when one is adopted (held against millimetre moves, so an untold vehicle's
  later passes reuse their attempt), else the wheelbase mismatch.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vbi_ros.detector.decision import PassDecider
from vbi_ros.detector.diagnostics import StreamRecord
from vbi_ros.detector.passes import Pass
from vbi_ros.dsp.window import DistanceWindow

__all__ = ["DeferredCheck", "LookaheadDecider"]

MAX_AHEAD_PER_PASS = 2      # attempts ahead per pass (a new predicted entry after the first)
REFERENCE_BRIDGE_MARGIN_M = 5.0   # a reference's road for the vehicle check: this far off its ends


class _CallLog:
    """Stands in for a record or a logger while an attempt runs ahead: calls are kept (and, for a
    record, applied to a scratch record so reads still work) and replayed on the real one."""

    def __init__(self, scratch: StreamRecord | None = None) -> None:
        self.calls: list[tuple[str, tuple, dict]] = []
        self._scratch = scratch

    def __getattr__(self, name: str):
        scratch = self.__dict__.get("_scratch")
        target = getattr(scratch, name, None) if scratch is not None else None
        if target is not None and not callable(target):
            return target

        def call(*args, **kwargs):
            if name in ("count", "note", "add_totals") or scratch is None:
                self.calls.append((name, args, kwargs))
            return target(*args, **kwargs) if target is not None else None
        return call

    def replay(self, real) -> None:
        for name, args, kwargs in self.calls:
            getattr(real, name)(*args, **kwargs)


@dataclass
class _Ahead:
    """One attempt computed ahead: its inputs (to check at the decision) and outcome."""

    pass_id: int
    pred_m: float
    search_m: float
    config: object
    window: DistanceWindow
    result: object
    record: _CallLog
    log: _CallLog
    indicator: tuple | None = None     # (live window, alignment, indicator dict, record, log)
    check_state: tuple = (None, 0.0)   # what the attempt used of the vehicle check (_check_state)

    def matches(self, p: Pass, win: DistanceWindow, pred: float, search_m: float, config,
                check_state: tuple) -> bool:
        w = self.window
        return (self.pass_id == id(p) and self.pred_m == pred and self.search_m == search_m
                and self.config is config and self.check_state == check_state
                and w.x0_m == win.x0_m and w.step_m == win.step_m
                and len(w) == len(win)
                and all(np.array_equal(a, b, equal_nan=True) for a, b in (
                    (w.front_mps2, win.front_mps2), (w.rear_mps2, win.rear_mps2),
                    (w.speed_mps, win.speed_mps))) and np.array_equal(w.stamp_ns, win.stamp_ns))


class LookaheadDecider(PassDecider):
    """A PassDecider whose narrow attempt is computed ahead (see the module docstring).

    ``prepare(reference, wheelbase_m)`` (the detector's reference cache, or None): called once a
    pass is open and the vehicle check has adopted a wheelbase, so that the reference's signals
    for it are derived on the approach (about 1 s of CPU), not at the narrow attempt or the
    decision; the configured wheelbase's were derived at start-up."""

    def __init__(self, *args, prepare: Callable | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._prepare = prepare
        self._prepared: dict[int, float] = {}       # pass -> adopted wheelbase prepared for
        self._ahead: dict[int, _Ahead] = {}
        self._indicators: dict[int, _Ahead] = {}    # until the pass's events are made
        self._tries: dict[int, int] = {}
        self.ahead_used = self.ahead_recomputed = 0

    def narrow_end_m(self, p: Pass) -> float | None:
        """Odometer metres at which the narrow attempt's window is complete (None: no narrow step)."""
        c = self.config
        if not 0 < c.search_narrow_m < c.search_m:
            return None
        return p.pred_entry_m + p.ref.span_m + c.search_narrow_m + c.context_m + c.step_m

    def run_ahead(self, p: Pass, end_m: float, ring) -> None:
        """Compute ``p``'s narrow attempt now if its window is complete and it is not yet known
        for the current predicted entry (never raises: the decision computes it again)."""
        c = self.config
        self._prepare_adopted(p)
        end_narrow = self.narrow_end_m(p)
        if end_narrow is None or end_m < end_narrow:
            return
        pred = p.pred_entry_m
        key = id(p)
        got = self._ahead.get(key)
        if got is not None and got.pred_m == pred and got.config is c:
            return
        if self._tries.get(key, 0) >= MAX_AHEAD_PER_PASS:
            return
        self._tries[key] = self._tries.get(key, 0) + 1
        step = c.step_m
        k0 = int(np.ceil((pred - c.search_m - c.context_m) / step - 1e-9))
        win = ring.window(k0, int(np.floor(end_m / step + 1e-9)) + 1)
        if win is None:
            return
        search = c.search_narrow_m
        sub = win.slice_m(max(win.x0_m, pred - search - c.context_m),
                          min(win.x_end_m, pred + p.ref.span_m + search + c.context_m))
        state = self._check_state()     # without this pass's window: the decision, with it,
        # uses this attempt only when that is still the same (a told vehicle: no mismatch both times)
        record, log = _CallLog(StreamRecord()), _CallLog()
        real_record, real_log = self.record, self.log
        self.record, self.log = record, log  # type: ignore[assignment]  # (replayed at the decision)
        try:
            result = super()._attempt(p, sub, pred, search)
        except Exception:      # noqa: BLE001 - the decision will compute (and report) it itself
            return
        finally:
            self.record, self.log = real_record, real_log
        ahead = _Ahead(key, pred, search, c, sub, result, record, log, check_state=state)
        if result.ok and not result.confidence.abstain_reason:   # the exit event's indicator too
            al, live = result.alignment, result.live
            irec, ilog = _CallLog(StreamRecord()), _CallLog()
            self.record, self.log = irec, ilog  # type: ignore[assignment]
            try:
                ahead.indicator = (live, al, super()._indicator(live, al, p.ref.bridge_id), irec, ilog)
            finally:
                self.record, self.log = real_record, real_log
        self._ahead[key] = ahead
        self._indicators[key] = ahead

    def _attempt(self, p: Pass, win: DistanceWindow, pred: float, search_m: float):
        got = self._ahead.pop(id(p), None)
        if got is not None and got.matches(p, win, pred, search_m, self.config, self._check_state()):
            self.ahead_used += 1
            self.record.count("alignments_ahead_used")
            got.record.replay(self.record)
            got.log.replay(self.log)
            return got.result
        if got is not None:            # the inputs changed since: computed again
            self.ahead_recomputed += 1
            self.record.count("alignments_ahead_redone")
        return super()._attempt(p, win, pred, search_m)

    def _prepare_adopted(self, p: Pass) -> None:
        """The reference's signals for the adopted wheelbase, once per pass and wheelbase (a
        cache fill only: no decision depends on when it happens)."""
        if self._prepare is None or self.vehicle_check is None:
            return
        w = self.vehicle_check.adopted_wheelbase_m()
        if w is None or self._prepared.get(id(p)) == w:
            return
        self._prepared[id(p)] = w
        try:
            self._prepare(p.ref, float(w))
        except ValueError:           # a degenerate reference: its alignment will say so
            return

    def _check_state(self) -> tuple[float | None, float]:
        """What an attempt uses of the vehicle check: (the adopted wheelbase, 0) when one is
        adopted (the confidence then ignores the mismatch), else (None, the wheelbase mismatch)."""
        if self.vehicle_check is None:
            return None, 0.0
        adopted = self.vehicle_check.adopted_wheelbase_m()
        if adopted is not None:
            return float(adopted), 0.0
        return None, float(self.vehicle_check.wheelbase_mismatch_m())

    def keep_only(self, passes: list[Pass]) -> None:
        """Drop what was computed ahead for passes no longer open (abandoned, dropped)."""
        ids = {id(p) for p in passes}
        for key in [k for k in self._ahead if k not in ids]:
            del self._ahead[key]
        for key in [k for k in self._tries if k not in ids]:
            del self._tries[key]
        for key in [k for k in self._indicators if k not in ids]:
            del self._indicators[key]
        for key in [k for k in self._prepared if k not in ids]:
            del self._prepared[key]

    def _indicator(self, win: DistanceWindow, al, bridge_id: str) -> dict:
        for key, got in list(self._indicators.items()):
            if got.indicator is not None and got.indicator[0] is win and got.indicator[1] is al:
                del self._indicators[key]            # the very window and alignment used ahead
                _, _, indicator, record, log = got.indicator
                record.replay(self.record)
                log.replay(self.log)
                return indicator
        return super()._indicator(win, al, bridge_id)

    def forget(self, p: Pass) -> None:
        """The pass is decided or dropped: its attempt ahead (if unused) goes."""
        self._ahead.pop(id(p), None)
        self._indicators.pop(id(p), None)
        self._tries.pop(id(p), None)
        self._prepared.pop(id(p), None)


class DeferredCheck:
    """The vehicle check, run after the decision (see the module docstring)."""

    def __init__(self, check) -> None:
        self.check = check
        self._pending: list[tuple] = []
        self._references_seen: dict[int, object] = {}   # (held, so that no id is reused)

    def observe(self, win, bridge_m=None) -> None:
        self._pending.append((win, bridge_m, False))

    def observe_reference(self, ref) -> None:
        """The reference pass's road too, once per reference, while the live road has given no
        confident wheelbase: it was recorded with this set-up (the detector refuses a reference
        of another wheelbase) and usually holds more road around the bridge than a snippet does."""
        if id(ref) in self._references_seen:
            return
        self._references_seen[id(ref)] = ref
        margin = REFERENCE_BRIDGE_MARGIN_M
        self._pending.append((ref.window, (float(ref.entry_m) - margin, float(ref.exit_m) + margin), True))

    def wheelbase_mismatch_m(self) -> float:
        """The check's wheelbase mismatch over every window observed so far (the pending ones are
        checked first: the confidence of a decision needs its own window's road, issue 14). Asked
        by every decision, so the check is deferred only for what no decision needs."""
        self.run_pending()
        return float(self.check.wheelbase_mismatch_m())

    def adopted_wheelbase_m(self) -> float | None:
        """The check's adopted wheelbase over every window observed so far (pending ones first)."""
        self.run_pending()
        return self.check.adopted_wheelbase_m()

    def run_pending(self) -> None:
        pending, self._pending = self._pending, []
        for win, bridge_m, reference in pending:
            if reference and self.check.confident_windows > 0:
                continue                 # a reference pass, not needed: the live road has spoken
            self.check.observe(win, bridge_m, hops=not reference)

    @property
    def pending(self) -> int:
        return len(self._pending)
