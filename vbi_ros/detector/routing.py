"""Stream-break routing (the same offline and live; ``DetectorConfig.break_*``).

A stream's stamps jumping back (confirmed over ``break_confirm_samples`` samples), an IMU or
odometry hole (one outage seen on several streams is one break), or the odometer dropping
between consecutive messages end the current :class:`~.stream.StreamState` (its complete passes
decided, the others dropped with a counted reason) and start a fresh one. After a back-jump the
other streams keep feeding the old state until they jump as well (or ``break_catchup_s`` of
their stamps passed), so each state sees only its own clock's samples. After a break forward in
time (an odometer reset, a hole) at stamp T, the other streams feed the old state with their
samples stamped before T, whatever order the topics arrive in (a live backlog delivers the
odometer's reset before the IMU samples that precede it), and the samples stamped at or after T
that arrived ahead of the break and still wait for odometry move to the new state
(:meth:`~vbi_ros.dsp.subtraction.SpatialPipeline.hand_over`); the old state ends once each of them
sent a sample stamped at or after T, or once another stream is ``break_wait_s`` past T (those
still silent are counted in ``streams_silent_at_break``). ``break_wait_s`` exceeds the offline
feed's slice (``offline.FEED_SLICE_S``), so a bag gives the events of a live run.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.diagnostics import StreamRecord
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.detector.stream import StreamState

__all__ = ["STREAMS", "StreamClock", "StreamRouter"]

STREAMS = ("front", "rear", "odom", "gps")


@dataclass
class StreamClock:
    """Stream-break state of one input stream (stamps and odometer as they arrive)."""

    last_ns: int | None = None          # newest stamp so far
    last_dist_m: float | None = None    # last finite odometer distance (odom only)
    lag_until_ns: int | None = None     # not None: still sending samples of the old stream
    lag_forward: bool = False           # the lag is behind a break forward in time (stamp < T)
    jump_from_ns: int | None = None     # not None: stamps jumped back from here, not yet confirmed
    jump_reason: str = ""
    held: list = field(default_factory=list)   # (stamps, cols) since the unconfirmed jump
    held_n: int = 0

    def take_held(self) -> tuple[np.ndarray, tuple]:
        t = np.concatenate([h[0] for h in self.held])
        cols = tuple(np.concatenate([h[1][i] for h in self.held]) for i in range(len(self.held[0][1])))
        self.held, self.held_n, self.jump_from_ns = [], 0, None
        return t, cols


class StreamRouter:
    """Splits each batch at stream breaks and feeds every piece to the stream state it belongs to:
    ``current``, or ``old`` (the state before a back-jump, until every stream jumped). Ended
    states are folded into ``retired``; the router's own counters are in ``record``."""

    def __init__(self, config: DetectorConfig, new_state: Callable[[], StreamState], log) -> None:
        self.config, self.new_state, self.log = config, new_state, log
        self.record = StreamRecord()
        self.retired = StreamRecord()       # counters of ended stream states
        self.current = new_state()
        self.old: StreamState | None = None
        self.clocks = {name: StreamClock() for name in STREAMS}
        self._hole: tuple[int, int] | None = None   # (last stamp before, first after) of the last gap break
        self._forward_at_ns: int | None = None      # T of a forward break some streams lag behind

    def reconfigure(self, config: DetectorConfig) -> None:
        """Use ``config`` from now on, in the current stream and the one still finishing."""
        self.config = config
        for state in (self.current, self.old):
            if state is not None:
                state.reconfigure(config)

    def restart(self) -> None:
        """Input after the end: a fresh state and fresh clocks (counters carried)."""
        self.retire(self.current)
        self.current = self.new_state()
        self.clocks = {name: StreamClock() for name in STREAMS}

    def retire(self, state: StreamState) -> None:
        self.retired = self.retired.merged(state.snapshot())

    def snapshot(self) -> StreamRecord:
        """All counters so far (retired, router, old and current state): the one merge."""
        parts = [self.record] + ([self.old.snapshot()] if self.old is not None else []) + [self.current.snapshot()]
        return self.retired.merged(*parts)

    @property
    def lagging(self) -> int:
        return sum(k.lag_until_ns is not None for k in self.clocks.values())

    def route(self, name: str, stamp_ns, cols: tuple) -> list[BridgeEvent]:
        """Split a batch at stream breaks; feed each piece to the stream state it belongs to.

        A back-jump is confirmed only once ``break_confirm_samples`` samples stay below the old
        clock (a few late, re-delivered samples are out-of-order drops, not a restart); until
        then they are held back."""
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        cols = tuple(np.atleast_1d(np.asarray(c, dtype=float)) for c in cols)
        if t.ndim != 1 or t.size == 0 or any(c.shape != t.shape for c in cols):
            return self.current.feed(name, t, cols)          # the pipeline names the problem
        clock = self.clocks[name]
        c = self.config
        events: list[BridgeEvent] = []
        i, n = 0, t.size
        while i < n:
            if clock.jump_from_ns is not None:       # after an unconfirmed back-jump
                i, got = self._hold(name, clock, t, cols, i)
                events += got
                continue
            j, kind, reason = self._next_break(name, clock, t, cols, i)
            if j > i:
                events += self._feed_piece(name, clock, t[i:j], tuple(x[i:j] for x in cols))
            if kind is None:
                break
            i = j
            if kind == "backjump" and c.break_confirm_samples > 1:
                clock.jump_from_ns, clock.jump_reason = clock.last_ns, reason
                continue
            if kind == "gap" and self._same_hole(clock.last_ns, int(t[j])):
                clock.last_ns = None               # the same outage seen on another stream
                continue
            if kind == "gap":
                self._hole = (clock.last_ns, int(t[j]))
            events += self._on_break(name, kind, reason, int(t[j]))
        if clock.lag_until_ns is None:
            events += self._expire_forward_lag(clock)
        return events

    def _expire_forward_lag(self, clock: StreamClock) -> list[BridgeEvent]:
        """End the old stream once this (caught-up) stream is ``break_wait_s`` past a forward
        break that others still lag behind: they sent nothing since (silent), counted."""
        at = self._forward_at_ns
        if (at is None or self.old is None or clock.last_ns is None
                or clock.last_ns <= at + int(self.config.break_wait_s * 1e9)):
            return []
        silent = [n for n, k in self.clocks.items() if k.lag_forward]
        self.record.count("streams_silent_at_break", len(silent))
        self.log.warning("stream break: %s sent nothing for %g s after it; the stream before it ends "
                         "without them", ", ".join(silent), self.config.break_wait_s)
        return self.finish_old()

    def _hold(self, name: str, clock: StreamClock, t: np.ndarray, cols: tuple, i: int):
        """Samples after an unconfirmed back-jump: held until confirmed (a break) or back on the
        old clock (late samples). Returns (next index, events)."""
        c = self.config
        rest = t[i:]
        back = np.flatnonzero(rest >= clock.jump_from_ns - int(c.break_backjump_s * 1e9))
        need = c.break_confirm_samples - clock.held_n
        m = min(need, int(back[0]) if back.size else rest.size)
        clock.held.append((t[i:i + m], tuple(x[i:i + m] for x in cols)))
        clock.held_n += m
        if back.size and int(back[0]) < need:       # back on the old clock: late samples
            ht, hc = clock.take_held()
            return i + m, self._feed_piece(name, clock, ht, hc)
        if clock.held_n >= c.break_confirm_samples:
            return i + m, self._on_break(name, "backjump", clock.jump_reason)
        return i + m, []

    def _same_hole(self, a_ns: int | None, b_ns: int) -> bool:
        """True if the hole (a, b) overlaps the outage that caused the last gap break."""
        if self._hole is None or a_ns is None:
            return False
        return a_ns < self._hole[1] and self._hole[0] < b_ns

    def _feed_piece(self, name: str, clock: StreamClock, t: np.ndarray, cols: tuple) -> list[BridgeEvent]:
        """Feed to the old stream while this stream still lags behind a back-jump, else to the
        current one; keep the stream's newest stamp and last odometer reading."""
        lagging = clock.lag_until_ns is not None and self.old is not None
        events = (self.old if lagging else self.current).feed(name, t, cols)
        top = int(t.max())
        clock.last_ns = top if clock.last_ns is None else max(clock.last_ns, top)
        if name == "odom":
            fin = np.flatnonzero(np.isfinite(cols[0]))
            if fin.size:
                clock.last_dist_m = float(cols[0][fin[-1]])
        return events

    def release_held(self) -> list[BridgeEvent]:
        """Unconfirmed back-jumps at the end of input: late samples after all."""
        events: list[BridgeEvent] = []
        for name, clock in self.clocks.items():
            if clock.held:
                ht, hc = clock.take_held()
                events += self._feed_piece(name, clock, ht, hc)
        return events

    def _next_break(self, name: str, clock: StreamClock, t: np.ndarray, cols: tuple, i: int):
        """(index, kind, reason) of the first break in t[i:] ((len(t), None, "") if none)."""
        c = self.config
        s = t[i:]
        first = clock.last_ns if clock.last_ns is not None else int(s[0])
        prev = np.maximum.accumulate(np.concatenate(([first], s[:-1])))
        dt = s - prev
        cands = []
        if c.break_backjump_s > 0:
            k = np.flatnonzero(dt < -int(c.break_backjump_s * 1e9))
            if k.size:
                cands.append((int(k[0]), 0, "backjump", f"{name} stamps jumped back by {-dt[k[0]] / 1e9:.3f} s"))
        if c.break_gap_s > 0 and name != "gps":
            k = np.flatnonzero(dt > int(c.break_gap_s * 1e9))
            if k.size:
                cands.append((int(k[0]), 1, "gap", f"{name} stamps jumped ahead by {dt[k[0]] / 1e9:.3f} s"))
        if name == "odom" and c.break_odom_drop_m > 0:
            d = cols[0][i:]
            fin = np.flatnonzero(np.isfinite(d))
            if fin.size:
                df = d[fin]
                p0 = clock.last_dist_m if clock.last_dist_m is not None else float(df[0])
                dp = np.concatenate(([p0], df[:-1]))
                k = np.flatnonzero(df < dp - c.break_odom_drop_m)
                if k.size:
                    cands.append((int(fin[k[0]]), 2, "odometer",
                                  f"odometer went back from {dp[k[0]]:.2f} m to {df[k[0]]:.2f} m"))
        if clock.lag_until_ns is not None:
            k = np.flatnonzero(s > clock.lag_until_ns)
            if k.size and clock.lag_forward:
                cands.append((int(k[0]), 3, "caughtup", f"{name} reached the break"))
            elif k.size:
                cands.append((int(k[0]), 3, "adopt", f"{name} did not jump back within "
                              f"{c.break_catchup_s:g} s: taken into the new stream"))
        if not cands:
            return t.size, None, ""
        j, _, kind, reason = min(cands)
        return i + j, kind, reason

    def _on_break(self, name: str, kind: str, reason: str, at_ns: int | None = None) -> list[BridgeEvent]:
        """A (confirmed) break of stream ``name`` (at stamp ``at_ns``, the first sample after a
        break forward in time); its held samples go to the new stream."""
        clock = self.clocks[name]
        if clock.lag_until_ns is not None and kind in ("backjump", "adopt", "caughtup"):
            return self._rejoin(name, clock, kind, reason)
        events = self.finish_old()
        self.record.count("stream_breaks")
        self.record.note(last_break_reason=reason)
        open_passes = len(self.current.tracker.open_passes())
        self.log.warning("stream break (%s): %s; starting a fresh stream", reason,
                         f"{open_passes} pass(es) in progress end here" if open_passes else "no pass in progress")
        self.old = self.current
        self.old.end_reason = f"stream break ({reason})"
        self.current = self.new_state()
        catch = int(self.config.break_catchup_s * 1e9)
        jumped = [name] + [o for o, k in self.clocks.items() if o != name and k.held]
        for other, k in self.clocks.items():
            if other in jumped:
                continue
            if kind == "backjump" and k.last_ns is not None:
                k.lag_until_ns = k.last_ns + catch      # still on the old clock
            elif kind != "backjump" and at_ns is not None and (k.last_ns is None or k.last_ns < at_ns):
                k.lag_until_ns, k.lag_forward = at_ns - 1, True   # its samples before T are the old stream's
        self._forward_at_ns = at_ns if any(k.lag_forward for k in self.clocks.values()) else None
        if kind != "backjump" and at_ns is not None:    # what arrived ahead of the break is the new stream's
            self.old.pipe.hand_over(self.current.pipe, at_ns)
        if all(k.lag_until_ns is None for k in self.clocks.values()):
            events += self.finish_old()
        for other in jumped:                           # these are on the new clock already
            k = self.clocks[other]
            k.last_ns = k.last_dist_m = None
            if k.held:
                ht, hc = k.take_held()
                events += self._feed_piece(other, k, ht, hc)
        return events

    def _rejoin(self, name: str, clock: StreamClock, kind: str, reason: str) -> list[BridgeEvent]:
        """A stream still on the old clock joins the new one (it jumped too, or was adopted)."""
        events: list[BridgeEvent] = []
        clock.lag_until_ns, clock.lag_forward = None, False
        if kind == "adopt":
            self.record.count("streams_adopted_without_jump")
            self.log.warning("stream break: %s", reason)
        if all(k.lag_until_ns is None for k in self.clocks.values()):
            events += self.finish_old()
        if clock.held:
            clock.last_ns = clock.last_dist_m = None
            ht, hc = clock.take_held()
            events += self._feed_piece(name, clock, ht, hc)
        return events

    def finish_old(self) -> list[BridgeEvent]:
        """End the stream before a break like the end of input: complete passes decided, others
        dropped."""
        old, self.old = self.old, None
        if old is None:
            return []
        for k in self.clocks.values():
            k.lag_until_ns, k.lag_forward = None, False
        self._forward_at_ns = None
        events = old.finish()
        self.retire(old)
        return events
