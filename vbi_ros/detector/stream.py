"""One stream state: the spatial pipeline, the distance ring, the GPS passes, consumed in stamp
order. The detector keeps one (two across a back-jump, see :mod:`.routing`); a fresh one after a
stream break or after ``flush()``."""
from __future__ import annotations

import collections

import numpy as np

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.diagnostics import StreamRecord, pipeline_counters
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.detector.lookahead import LookaheadDecider
from vbi_ros.detector.passes import PassTracker
from vbi_ros.dsp.subtraction import DistanceRing, JoinedChunk, SpatialPipeline

__all__ = ["END_OF_RECORDING", "StreamState"]

END_OF_RECORDING = "recording ends before the bridge signature is complete"


class StreamState:
    """Everything one stream's samples build up, with its own diagnostics ``record``.

    Ordering: a grid sample with stamp t is consumed only once every GPS fix with stamp <= t is
    known, or GPS has been silent for ``gps_dropout_timeout_s`` of input time, or at the end."""

    def __init__(self, references: list, config: DetectorConfig, align, indicator, log,
                 vehicle_check=None, prepare=None) -> None:
        self.config, self.log = config, log
        self.record = StreamRecord()
        self.pipe = SpatialPipeline(step_m=config.step_m, wheelbase_m=config.wheelbase_m,
                                    gravity_mps2=config.gravity_mps2, max_imu_gap_s=config.max_imu_gap_s,
                                    max_odom_gap_s=config.max_odom_gap_s,
                                    stuck_samples=config.stuck_samples, saturation_mps2=config.saturation_mps2)
        longest = max([r.span_m for r in references] + [30.0])
        history_m = longest + 2 * (config.search_m + config.context_m) + 40.0
        self.ring = DistanceRing(int(np.ceil(history_m / config.step_m)), config.step_m)
        self.tracker = PassTracker(references, config, self.record, log)
        self.decider = LookaheadDecider(config, align, indicator, self.record, log, vehicle_check, prepare=prepare)
        self._staged: list[JoinedChunk] = []
        self._fixes: collections.deque = collections.deque()
        self._in_dropout = False
        self._last_consumed_ns: int | None = None
        self.finished = False
        self.end_reason = END_OF_RECORDING

    def reconfigure(self, config: DetectorConfig) -> None:
        """New detection parameters (the pipeline's grid and filters stay: the caller refuses them)."""
        from vbi_ros.detector.decision import window_settings
        self.config = self.tracker.config = self.decider.config = config
        self.decider.settings = window_settings(config)

    # -- input --------------------------------------------------------------------------------
    def feed(self, name: str, t: np.ndarray, cols: tuple) -> list[BridgeEvent]:
        """Samples of one stream (no break detection)."""
        if name == "odom":
            self.pipe.add_odom(t, cols[0], cols[1])
        elif name == "gps":
            self.pipe.add_gps(t, cols[0], cols[1])
        else:
            self.pipe.add_imu(name, t, cols[0])
        return self.advance()

    def finish(self) -> list[BridgeEvent]:
        """End of this stream: consume everything and decide the passes still open (a window
        complete enough for ``end_reason``), dropping the others with that reason."""
        if self.finished:
            return []
        self.finished = True
        events = self.advance(final=True)
        end_m = self.end_m
        broken = self.end_reason.startswith("stream break")
        for p in self.tracker.open_passes():
            # end of the recording: the bridge can be anywhere within +- search_m of the
            # prediction, so decide once the data reaches the earliest possible exit (GPS behind
            # on a short recording). At a stream break the drive goes on in the fresh stream:
            # only a window complete around the prediction is decided here.
            slack = 0.0 if broken else self.config.search_m
            need = p.pred_entry_m - slack + p.ref.span_m + self.config.flush_min_after_m
            if end_m is None or end_m < need:
                if broken:
                    self.record.count("passes_dropped_at_break")
                self.decider.reject(p, self.end_reason)
            else:
                events += self.decider.decide(p, end_m, self.ring)
            self._close(p)
        return events

    @property
    def end_m(self) -> float | None:
        """Odometer metres of the newest consumed grid sample."""
        return None if self.ring.k_next is None else (self.ring.k_next - 1) * self.config.step_m

    def snapshot(self) -> StreamRecord:
        """This state's record with its pipeline's counters."""
        out = self.record.merged()
        out.add_totals(pipeline_counters(self.pipe))
        return out

    @property
    def pending_samples(self) -> int:
        return self.pipe.pending_samples + sum(len(s) for s in self._staged)

    # -- consumption --------------------------------------------------------------------------
    def _consume_limit(self, final: bool) -> int:
        """Grid samples up to this stamp may be consumed."""
        if final:
            return np.iinfo(np.int64).max
        h = self.pipe.gps_resolved_until_ns
        newest = self.pipe.newest_input_ns
        limit = np.iinfo(np.int64).min if h is None else h
        if newest is not None:
            limit = max(limit, newest - int(self.config.gps_dropout_timeout_s * 1e9))
        return limit

    def advance(self, final: bool = False) -> list[BridgeEvent]:
        joined = self.pipe.process(final=final)
        if len(joined):
            self._staged.append(joined)
        t, o, la, lo = self.pipe.take_gps()
        if t.size:
            geo = self.tracker.fix_geometry(la, lo)
            for i in range(t.size):
                self._fixes.append((int(t[i]), float(o[i]), float(la[i]), float(lo[i]), geo[i]))
        if not self._staged and not self._fixes:
            return []
        limit = self._consume_limit(final)
        events: list[BridgeEvent] = []
        staged = JoinedChunk.concat(self._staged)
        self._staged = []
        pos = 0
        h = self.pipe.gps_resolved_until_ns
        fixes = self._fixes
        while True:
            # fixes far from every bridge region only (re)arm bridges: no need to sync the grid
            while fixes and fixes[0][0] <= limit and not fixes[0][4][1]:
                self.tracker.apply_fix(*fixes.popleft())
            tf = fixes[0][0] if fixes else None
            upto = limit if tf is None or tf > limit else tf
            n_ok = int(np.searchsorted(staged.stamp_ns, upto, side="right")) if len(staged) else 0
            if n_ok > pos:
                self._note_dropout(not final and (h is None or int(staged.stamp_ns[n_ok - 1]) > h))
                events += self._consume_until(staged, pos, n_ok)
                pos = n_ok
            if tf is not None and tf <= limit:
                self.tracker.apply_fix(*fixes.popleft())
                events += self._check_decisions()
                continue
            break
        if pos < len(staged):
            self._staged = [staged.slice(pos, len(staged))]
        return events

    def _note_dropout(self, silent: bool) -> None:
        """Consuming without GPS resolving the stamps: a GPS dropout (counted once per dropout)."""
        if silent and not self._in_dropout:
            self.record.count("gps_dropouts")
            self.log.warning("GPS silent for more than %.1f s: proceeding without it",
                             self.config.gps_dropout_timeout_s)
        self._in_dropout = silent

    def _consume_until(self, staged: JoinedChunk, pos: int, stop: int) -> list[BridgeEvent]:
        """Consume staged[pos:stop], splitting at decision points so the ring never drops a
        window before its decision (and in pieces of at most a quarter of the ring)."""
        events: list[BridgeEvent] = []
        step = self.config.step_m
        max_piece = max(1, self.ring.capacity // 4)
        while pos < stop:
            end = min(stop, pos + max_piece)
            k_pos = staged.k0 + pos
            for p in self.tracker.open_passes():
                # split at the decision point and where the narrow attempt can run ahead of it
                ahead_m = self.decider.narrow_end_m(p)
                for x_m in (self.tracker.decision_m(p),) + (() if ahead_m is None else (ahead_m,)):
                    k_dec = int(np.ceil(x_m / step - 1e-9))
                    if k_pos <= k_dec < staged.k0 + end:
                        end = min(end, k_dec - staged.k0 + 1)
            self._consume(staged.slice(pos, end))
            pos = end
            events += self._check_decisions()
        return events

    def _consume(self, block: JoinedChunk) -> None:
        self.ring.push(block)
        # standing-still time: grid advances are distance-driven, so measure by stamps
        if self._last_consumed_ns is not None:
            dt = np.diff(np.concatenate(([self._last_consumed_ns], block.stamp_ns)))
            slow = dt > int(1e9 * self.config.step_m / max(self.config.min_speed_mps, 1e-3))
            self.record.count("still_ns", int(dt[slow].sum()))
        self._last_consumed_ns = int(block.stamp_ns[-1])

    def _check_decisions(self) -> list[BridgeEvent]:
        end_m = self.end_m
        if end_m is None:
            return []
        self.tracker.open_dead_reckoned(end_m)
        events: list[BridgeEvent] = []
        open_passes = self.tracker.open_passes()
        self.decider.keep_only(open_passes)
        for p in open_passes:
            dec = self.tracker.decision_m(p)
            if end_m >= dec:
                events += self.decider.decide(p, dec, self.ring)
                self._close(p)
            else:
                self.decider.run_ahead(p, end_m, self.ring)   # the narrow attempt, ahead of dec
        return events

    def _close(self, p) -> None:
        self.tracker.close(p)
        self.decider.forget(p)
