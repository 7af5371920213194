"""The streaming bridge detector (issue 3 steps 1-5): feed samples, get BridgeEvents.

Data flow: :class:`vbi_ros.dsp.subtraction.SpatialPipeline` turns IMU + odometry into joined
distance-grid samples (S1, S2 wheelbase-shifted, speed, stamp); the detector *consumes* them in
stamp order interleaved with the GPS fixes, so every decision depends only on data stamps and
distances, never on how the input was chunked:

* A grid sample with stamp t is consumed only once every GPS fix with stamp <= t is known (a
  later fix has been resolved), or GPS has been silent for ``gps_dropout_timeout_s`` of input
  time (counted as a GPS dropout), or at ``flush()``.
* A fix within ``search_m`` (+ ``context_m`` before) of a referenced bridge opens a *pass*;
  each fix in that region predicts the bridge entry in odometer metres (odom at the fix minus
  the fix's along-track distance from the surveyed entry); the pass uses their median.
* When the grid reaches predicted exit + ``search_m`` + ``context_m`` (the signature window is
  past), the window is checked (coverage, gaps, speed, direction), handed to the alignment
  (``vbi_ros.dsp.align.align_window``, contract in :mod:`vbi_ros.dsp.window`) and, if convincing,
  an ``entry`` and an ``exit`` event are emitted with the stamps at which the FRONT axle was at
  the aligned ends. Otherwise the pass is dropped with a logged, counted reason.

Deterministic ordering requires only that the streams be fed with a skew smaller than the GPS
dropout timeout (true live and for time-ordered bag batches), or GPS before the other streams.

Stream breaks (the same offline and live; ``DetectorConfig.break_*``): a stream's stamps
jumping back (confirmed over ``break_confirm_samples`` samples), an IMU/odometry hole, or the
odometer dropping between consecutive messages end the current stream state like ``flush()``
(complete passes decided, the others dropped with a counted reason) and start a fresh one.
After a back-jump the other streams keep feeding the old state until they jump as well (or
``break_catchup_s`` of their stamps passed), so each state sees only its own clock's samples.
Diagnostics stay cumulative over breaks.
"""
from __future__ import annotations

import collections
import dataclasses
import logging
import math
import traceback
import uuid
from dataclasses import dataclass, field

import numpy as np

from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.confidence import assess as assess_confidence
from vbi_ros.detector.signature import signature_align
from vbi_ros.detector.vehicle_check import VehicleCheck
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.detector.reference import ReferenceSignature, fill_short_gaps
from vbi_ros.dsp.indicators import IndicatorConfig, bridge_indicators, vehicle_exclusion_bands
from vbi_ros.dsp.peaks import parabolic_offset
from vbi_ros.dsp.subtraction import DistanceRing, JoinedChunk, SpatialPipeline, wheelbase_residual_m
from vbi_ros.dsp.window import AlignConfig, Alignment, DistanceWindow
from vbi_ros.errors import ReferenceFileError

_PASS_NS = uuid.UUID("1b3f0a51-9c3e-5d0e-8a41-7661692d7061")
_MAX_ESTIMATES = 2000


def _align_function():
    """The alignment engineer's ``align_window`` if present, else the placeholder below."""
    try:
        from vbi_ros.dsp.align import align_window  # type: ignore
        return align_window
    except ImportError:
        return placeholder_align


def placeholder_align(reference, window: DistanceWindow, config: AlignConfig) -> Alignment:
    """PLACEHOLDER (replaced by ``vbi_ros.dsp.align.align_window`` when present).

    The paper's method: normalised cross-correlation of the live D(x) with the reference's D
    over [entry - 5 m, exit + 5 m], shifts within ``prior_shift_m +- search_m``;
    entry = reference entry + shift (paper Sec. III-C). Score = peak correlation.
    """
    rw = reference.window
    step = window.step_m
    if abs(rw.step_m - step) > 1e-12:
        return Alignment(False, method="xcorr-placeholder", reason="reference grid step differs")
    seg = rw.slice_m(reference.entry_m - 5.0, reference.exit_m + 5.0)
    r = seg.subtraction
    d = window.subtraction
    n = r.size
    if d.size < n + 2:
        return Alignment(False, method="xcorr-placeholder", reason="window shorter than the signature")
    # live index of seg sample 0 for shift s: (seg.x0 + s - window.x0)/step
    base = (seg.x0_m + config.prior_shift_m - window.x0_m) / step
    lo = int(np.floor(base - config.search_m / step))
    hi = int(np.ceil(base + config.search_m / step))
    lo, hi = max(lo, 0), min(hi, d.size - n)
    if hi <= lo:
        return Alignment(False, method="xcorr-placeholder", reason="search range outside the window")
    from scipy.signal import correlate
    rz = (r - r.mean()) / (np.linalg.norm(r - r.mean()) + 1e-30)
    num = correlate(d, rz, mode="valid", method="fft")
    cs = np.concatenate(([0.0], np.cumsum(d)))
    cs2 = np.concatenate(([0.0], np.cumsum(d * d)))
    s1 = cs[n:] - cs[:-n]
    s2 = cs2[n:] - cs2[:-n]
    var = np.maximum(s2 - s1 * s1 / n, 1e-30)
    ncc = num / np.sqrt(var)
    ncc = ncc[lo:hi + 1]
    i = int(np.argmax(ncc))
    idx = lo + i + parabolic_offset(ncc, i)
    shift = window.x0_m + idx * step - seg.x0_m
    score = float(np.clip(ncc[i], 0.0, 1.0))
    return Alignment(True, reference.entry_m + shift, reference.exit_m + shift, shift, score,
                     "xcorr-placeholder", "")


def _to_ref(win: DistanceWindow, scale: float, x_m: float) -> float:
    """Live odometer metres -> the reference's scale (anchored at the window start)."""
    return win.x0_m + (x_m - win.x0_m) / scale


def _rescaled(win: DistanceWindow, scale: float):
    """The window resampled onto the reference pass's odometer scale (live = scale x ref)."""
    step = win.step_m
    n = int(np.floor((win.x_end_m - win.x0_m) / scale / step)) + 1
    u = win.x0_m + step * np.arange(n)
    x = win.x0_m + (u - win.x0_m) * scale           # where each new sample lies on the live grid
    xs = win.x_m
    out = DistanceWindow(win.x0_m, step, np.interp(x, xs, win.front_mps2), np.interp(x, xs, win.rear_mps2),
                         np.interp(x, xs, win.speed_mps) / scale,
                         np.round(np.interp(x, xs, win.stamp_ns.astype(float))).astype(np.int64))
    return out, (lambda um: win.x0_m + (um - win.x0_m) * scale)


def _check_compatible(ref: ReferenceSignature, config: DetectorConfig) -> None:
    """A reference recorded with another grid, wheelbase or vehicle is refused (clear reason)."""
    where = f"reference {ref.bridge_id}"
    src = ref.meta.get("source_bag")
    if src:
        where += f" (from {src})"
    if abs(ref.window.step_m - config.step_m) > 1e-12:
        raise ReferenceFileError(f"{where} has grid step {ref.window.step_m} m but the detector uses "
                                 f"{config.step_m} m")
    wb = ref.meta.get("wheelbase_m")
    if isinstance(wb, (int, float)) and abs(float(wb) - config.wheelbase_m) > 1e-6:
        raise ReferenceFileError(f"{where} was recorded with wheelbase {wb} m but this vehicle's "
                                 f"wheelbase_m is {config.wheelbase_m} m: record a reference with it, or set the "
                                 f"detector up for that vehicle (--vehicle FILE.yaml)")
    veh = ref.meta.get("vehicle")
    if isinstance(veh, dict):
        mine = dataclasses.asdict(config.vehicle)
        differ = [k for k, v in mine.items() if isinstance(veh.get(k), (int, float))
                  and not math.isclose(float(veh[k]), float(v), rel_tol=1e-9, abs_tol=1e-12)]
        if differ:
            raise ReferenceFileError(f"{where} was recorded with another vehicle ({', '.join(differ[:4])} "
                                     f"differ): record a reference with this vehicle, or set the detector up for "
                                     f"the reference's (--vehicle FILE.yaml)")


_STREAMS = ("front", "rear", "odom", "gps")


@dataclass
class _Clock:
    """Stream-break state of one input stream (stamps and odometer as they arrive)."""

    last_ns: int | None = None          # newest stamp so far
    last_dist_m: float | None = None    # last finite odometer distance (odom only)
    lag_until_ns: int | None = None     # not None: still sending samples of the old stream
    jump_from_ns: int | None = None     # not None: stamps jumped back from here, not yet confirmed
    jump_reason: str = ""
    held: list = field(default_factory=list)   # (stamps, cols) since the unconfirmed jump
    held_n: int = 0

    def take_held(self) -> tuple[np.ndarray, tuple]:
        t = np.concatenate([h[0] for h in self.held])
        cols = tuple(np.concatenate([h[1][i] for h in self.held]) for i in range(len(self.held[0][1])))
        self.held, self.held_n, self.jump_from_ns = [], 0, None
        return t, cols


@dataclass
class _Pass:
    ref: ReferenceSignature
    first_stamp_ns: int
    estimates: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_MAX_ESTIMATES))
    along: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_MAX_ESTIMATES))
    odom: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_MAX_ESTIMATES))
    # fixes outside the search region, each (distance to the bridge m, entry estimate m): used
    # only when no fix landed in the region (dead reckoning by the odometer across a dropout)
    dead_reckoned: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_MAX_ESTIMATES))

    @property
    def pred_entry_m(self) -> float:
        if self.estimates:
            return float(np.median(np.asarray(self.estimates)))
        return float(min(self.dead_reckoned)[1])


def _distance_to_span_m(along_m: float, span_m: float) -> float:
    """How far an along-track position lies outside the bridge [0, span] (0 on it)."""
    return max(-along_m, along_m - span_m, 0.0)


LAG_STEADY_SPEED_FRAC = 0.05   # lag residual only over a stretch within 5 % of the last speed


def _steady_tail(win: DistanceWindow) -> DistanceWindow:
    """The end of ``win`` driven at a steady speed (within LAG_STEADY_SPEED_FRAC of its last
    speed). The front/rear lag in distance measures the odometer scale only at constant speed:
    while accelerating the two axles cross each road point at different speeds (the half-car is
    time-, not distance-invariant) and the apparent lag moved by 1.2-1.8 % of the wheelbase
    (suite scenario stop_and_go), read as an odometer scale error."""
    sp = np.asarray(win.speed_mps, float)
    fin = np.flatnonzero(np.isfinite(sp))
    if fin.size == 0:
        return win
    v_end = sp[fin[-1]]
    tol = LAG_STEADY_SPEED_FRAC * max(abs(v_end), 1e-6)
    off = np.flatnonzero(np.isfinite(sp) & (np.abs(sp - v_end) > tol))
    if off.size == 0:
        return win
    return win.slice_m(win.x_m[off[-1] + 1] if off[-1] + 1 < len(win) else win.x_m[-1], win.x_m[-1])


class Detector:
    """Streaming detector; see the module docstring. API as in DESIGN.md."""

    def __init__(self, references: list[ReferenceSignature], config: DetectorConfig | None = None,
                 logger=None, align=None, indicator: IndicatorConfig | None = None) -> None:
        """``align``: an ``align_window``-compatible callable (default: vbi_ros.dsp.align).
        ``indicator``: the exit event's bridge-indicator settings (default: IndicatorConfig with
        the bands of this vehicle's own modes excluded)."""
        self.config = config = config or DetectorConfig()
        config.validate()
        # any object with info/warning/error(msg, *args) (logging.Logger, the ROS node's adapter)
        self.log = logger if logger is not None else logging.getLogger("vbi_ros.detector")
        refs = list(references)
        ids = [r.bridge_id for r in refs]
        if len(set(ids)) != len(ids):
            raise ReferenceFileError(f"duplicate bridge ids in references: {ids}")
        for r in refs:
            _check_compatible(r, config)
        self.references = refs
        self._align = align if align is not None else _align_function()
        if indicator is None:
            from vbi_ros.physics.vehicle import vehicle_frequencies_hz
            indicator = IndicatorConfig(exclude_hz=vehicle_exclusion_bands(vehicle_frequencies_hz(config.vehicle)))
        indicator.validate()
        self.indicator_config = indicator
        self.counts = collections.Counter()
        self.vehicle_check = VehicleCheck(config, self.log)     # issue 14: configured vehicle vs data
        self.last_score = float("nan")
        self.last_reason = ""
        self.last_method = ""
        self._still_ns = 0
        self.last_wheelbase_residual_m = float("nan")
        # road cancellation off the bridge in the last aligned window (alignment details), dB:
        # after the axle equalisation the alignment uses, and of the plain D = S1 - S2
        self.last_road_cancellation_db = float("nan")
        self.last_road_cancellation_plain_db = float("nan")
        self.last_break_reason = ""
        self._end_reason = "recording ends before the bridge signature is complete"
        self._clocks = {name: _Clock() for name in _STREAMS}
        self._old: Detector | None = None     # the stream before a back-jump, until all streams jumped
        self._carried: collections.Counter = collections.Counter()   # counters of ended streams
        self._carried_max: dict[str, float] = {}
        self._hole: tuple[int, int] | None = None   # (last stamp before, first after) of the last gap break
        self._new_stream()

    def _new_stream(self) -> None:
        """Fresh stream state (at construction and when input resumes after flush())."""
        config, refs = self.config, self.references
        self.pipe = SpatialPipeline(step_m=config.step_m, wheelbase_m=config.wheelbase_m,
                                    gravity_mps2=config.gravity_mps2, max_imu_gap_s=config.max_imu_gap_s,
                                    max_odom_gap_s=config.max_odom_gap_s,
                                    stuck_samples=config.stuck_samples, saturation_mps2=config.saturation_mps2)
        longest = max([r.span_m for r in refs] + [30.0])
        history_m = longest + 2 * (config.search_m + config.context_m) + 40.0
        self.ring = DistanceRing(int(np.ceil(history_m / config.step_m)), config.step_m)
        self._staged: list[JoinedChunk] = []
        self._fixes: collections.deque = collections.deque()
        self._passes: dict[str, _Pass | None] = {r.bridge_id: None for r in refs}
        self._armed: dict[str, bool] = {r.bridge_id: True for r in refs}
        # fixes on the approach (within approach_m before the search region) of an armed bridge
        # with no pass: dead-reckoning estimates should no fix land in the region (dropout)
        self._approach: dict[str, collections.deque] = {   # (stamp, (distance m, entry estimate m))
            r.bridge_id: collections.deque(maxlen=_MAX_ESTIMATES) for r in refs}
        self._in_dropout = False
        self._flushed = False
        self._last_consumed: tuple[int, float] | None = None

    def reconfigure(self, changes: dict) -> DetectorConfig:
        """Apply ``DetectorConfig`` changes live (the ROS node's parameter updates): the new config
        is validated whole and used from the next sample on, by this stream and the one it is still
        finishing. Fields that shape the stream state (grid, vehicle, filters) and a search larger
        than the history buffer was sized for are refused with ``ValueError`` giving the reason."""
        fixed = {"vehicle_id", "vehicle", "wheelbase_m", "step_m", "gravity_mps2", "max_imu_gap_s",
                 "max_odom_gap_s", "stuck_samples", "saturation_mps2"} & set(changes)
        if fixed:
            raise ValueError(f"{', '.join(sorted(fixed))}: fixed while the detector runs (restart it)")
        new = dataclasses.replace(self.config, **changes)
        new.validate()
        longest = max([r.span_m for r in self.references] + [30.0])
        history_m = longest + 2 * (new.search_m + new.context_m) + 40.0
        if history_m > self.ring.capacity * new.step_m + 1e-9:
            raise ValueError(f"search_m + context_m = {new.search_m + new.context_m:g} m needs more history "
                             f"than the buffer sized at start-up holds (restart the detector)")
        for det in (self, self._old):
            if det is not None:
                det.config = new
        return new

    def prepare(self) -> int:
        """Warm the default alignment's per-reference cache (see
        :func:`vbi_ros.dsp.align.prepare_reference`) so a bridge's first event does not pay for
        it; the live node calls this at start-up. Returns the number of references prepared (0
        with another ``align``, or a library larger than the cache)."""
        from vbi_ros.dsp import align as _align_mod
        if self._align is not _align_mod.align_window or len(self.references) > _align_mod.CACHE_REFERENCES:
            return 0
        c = self.config
        acfg = AlignConfig(search_m=c.search_m, context_m=c.context_m, min_score=c.min_score,
                           method=c.align_method, wheelbase_m=c.wheelbase_m, vehicle=c.vehicle)
        for ref in self.references:
            try:
                _align_mod.prepare_reference(ref, acfg)
            except ValueError as exc:        # a degenerate reference: its alignments will say so
                self.log.warning("reference %s: not prepared: %s", ref.bridge_id, exc)
        return len(self.references)

    # -- feeding ------------------------------------------------------------------------------
    def feed_imu(self, axle: str, stamp_ns, acc_z_mps2) -> list[BridgeEvent]:
        self._check_open()
        if axle not in ("front", "rear"):
            raise ValueError(f"axle must be 'front' or 'rear', got {axle!r}")
        return self._route(axle, stamp_ns, (acc_z_mps2,))

    def feed_odom(self, stamp_ns, distance_m, speed_mps) -> list[BridgeEvent]:
        self._check_open()
        return self._route("odom", stamp_ns, (distance_m, speed_mps))

    def feed_gps(self, stamp_ns, latitude_deg, longitude_deg) -> list[BridgeEvent]:
        self._check_open()
        return self._route("gps", stamp_ns, (latitude_deg, longitude_deg))

    def _check_open(self) -> None:
        if self._flushed:   # input after flush(): a new drive, nothing carried over but counters
            self.counts["streams_restarted"] += 1
            self.log.info("input after flush(): starting a fresh stream")
            self._carry(self)
            self._new_stream()
            self._clocks = {name: _Clock() for name in _STREAMS}

    def _raw(self, name: str, t: np.ndarray, cols: tuple) -> list[BridgeEvent]:
        """Samples of one stream into this stream state (no break detection)."""
        if name == "odom":
            self.pipe.add_odom(t, cols[0], cols[1])
        elif name == "gps":
            self.pipe.add_gps(t, cols[0], cols[1])
        else:
            self.pipe.add_imu(name, t, cols[0])
        return self._advance()

    # -- stream breaks --------------------------------------------------------------------------
    def _route(self, name: str, stamp_ns, cols: tuple) -> list[BridgeEvent]:
        """Split a batch at stream breaks; feed each piece to the stream state it belongs to.

        A back-jump is confirmed only once ``break_confirm_samples`` samples stay below the old
        clock (a few late, re-delivered samples are out-of-order drops, not a restart); until
        then they are held back."""
        t = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        cols = tuple(np.atleast_1d(np.asarray(c, dtype=float)) for c in cols)
        if t.ndim != 1 or t.size == 0 or any(c.shape != t.shape for c in cols):
            return self._raw(name, t, cols)          # the pipeline names the problem
        clock = self._clocks[name]
        c = self.config
        events: list[BridgeEvent] = []
        i, n = 0, t.size
        while i < n:
            if clock.jump_from_ns is not None:       # after an unconfirmed back-jump
                rest = t[i:]
                back = np.flatnonzero(rest >= clock.jump_from_ns - int(c.break_backjump_s * 1e9))
                need = c.break_confirm_samples - clock.held_n
                m = min(need, int(back[0]) if back.size else rest.size)
                clock.held.append((t[i:i + m], tuple(x[i:i + m] for x in cols)))
                clock.held_n += m
                i += m
                if back.size and int(back[0]) < need:       # back on the old clock: late samples
                    ht, hc = clock.take_held()
                    events += self._feed_piece(name, clock, ht, hc)
                elif clock.held_n >= c.break_confirm_samples:
                    events += self._on_break(name, "backjump", clock.jump_reason)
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
            events += self._on_break(name, kind, reason)
        return events

    def _same_hole(self, a_ns: int | None, b_ns: int) -> bool:
        """True if the hole (a, b) overlaps the outage that caused the last gap break."""
        if self._hole is None or a_ns is None:
            return False
        return a_ns < self._hole[1] and self._hole[0] < b_ns

    def _feed_piece(self, name: str, clock: _Clock, t: np.ndarray, cols: tuple) -> list[BridgeEvent]:
        """Feed to the old stream while this stream still lags behind a back-jump, else to the
        current one; keep the stream's newest stamp and last odometer reading."""
        lagging = clock.lag_until_ns is not None and self._old is not None
        events = (self._old if lagging else self)._raw(name, t, cols)
        top = int(t.max())
        clock.last_ns = top if clock.last_ns is None else max(clock.last_ns, top)
        if name == "odom":
            fin = np.flatnonzero(np.isfinite(cols[0]))
            if fin.size:
                clock.last_dist_m = float(cols[0][fin[-1]])
        return events

    def _release_held(self) -> list[BridgeEvent]:
        """Unconfirmed back-jumps at the end of input: late samples after all."""
        events: list[BridgeEvent] = []
        for name, clock in self._clocks.items():
            if clock.held:
                ht, hc = clock.take_held()
                events += self._feed_piece(name, clock, ht, hc)
        return events

    def _next_break(self, name: str, clock: _Clock, t: np.ndarray, cols: tuple, i: int):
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
            if k.size:
                cands.append((int(k[0]), 3, "adopt", f"{name} did not jump back within "
                              f"{c.break_catchup_s:g} s: taken into the new stream"))
        if not cands:
            return t.size, None, ""
        j, _, kind, reason = min(cands)
        return i + j, kind, reason

    def _on_break(self, name: str, kind: str, reason: str) -> list[BridgeEvent]:
        """A (confirmed) break of stream ``name``; its held samples go to the new stream."""
        clock = self._clocks[name]
        events: list[BridgeEvent] = []
        if clock.lag_until_ns is not None and kind in ("backjump", "adopt"):
            # a stream still on the old clock joins the new one
            clock.lag_until_ns = None
            if kind == "adopt":
                self.counts["streams_adopted_without_jump"] += 1
                self.log.warning("stream break: %s", reason)
            if all(k.lag_until_ns is None for k in self._clocks.values()):
                events += self._finish_old()
            if clock.held:
                clock.last_ns = clock.last_dist_m = None
                ht, hc = clock.take_held()
                events += self._feed_piece(name, clock, ht, hc)
            return events
        events += self._finish_old()
        self.counts["stream_breaks"] += 1
        self.last_break_reason = reason
        open_passes = sum(p is not None for p in self._passes.values())
        self.log.warning("stream break (%s): %s; starting a fresh stream", reason,
                         f"{open_passes} pass(es) in progress end here" if open_passes else "no pass in progress")
        old = object.__new__(Detector)
        old.__dict__.update(self.__dict__)
        old._old = None
        old._clocks = {}
        old._end_reason = f"stream break ({reason})"
        self._new_stream()
        self._old = old
        catch = int(self.config.break_catchup_s * 1e9)
        jumped = [name] + [o for o, k in self._clocks.items() if o != name and k.held]
        for other, k in self._clocks.items():
            if other not in jumped and kind == "backjump" and k.last_ns is not None:
                k.lag_until_ns = k.last_ns + catch      # still on the old clock
        if all(k.lag_until_ns is None for k in self._clocks.values()):
            events += self._finish_old()
        for other in jumped:                           # these are on the new clock already
            k = self._clocks[other]
            k.last_ns = k.last_dist_m = None
            if k.held:
                ht, hc = k.take_held()
                events += self._feed_piece(other, k, ht, hc)
        return events

    def _finish_old(self) -> list[BridgeEvent]:
        """End the stream before a break like flush(): complete passes decided, others dropped."""
        old, self._old = self._old, None
        if old is None:
            return []
        for k in self._clocks.values():
            k.lag_until_ns = None
        n_align = self.counts["alignments"]
        events = old.flush()
        if self.counts["alignments"] != n_align:
            self.last_score, self.last_method = old.last_score, old.last_method
            self.last_road_cancellation_db = old.last_road_cancellation_db
            self.last_road_cancellation_plain_db = old.last_road_cancellation_plain_db
        if old.last_reason != self.last_reason and old.last_reason:
            self.last_reason = old.last_reason
        self._carry(old)
        return events

    def _carry(self, det: "Detector") -> None:
        """Keep the counters of an ended stream state (diagnostics stay cumulative)."""
        for k, v in det._stream_counters().items():
            if k.endswith("longest_gap_s"):
                self._carried_max[k] = max(self._carried_max.get(k, 0.0), float(v))
            else:
                self._carried[k] += v

    def flush(self) -> list[BridgeEvent]:
        """End of input: consume everything and decide the passes still open."""
        if self._flushed:
            return []
        events = self._release_held()
        events += self._finish_old()
        self._flushed = True
        events += self._advance(final=True)
        end_m = None if self.ring.k_next is None else (self.ring.k_next - 1) * self.config.step_m
        for bid, p in list(self._passes.items()):
            if p is None:
                continue
            # end of the recording: the bridge can be anywhere within +- search_m of the
            # prediction, so decide once the data reaches the earliest possible exit (GPS behind
            # on a short recording). At a stream break the drive goes on in the fresh stream:
            # only a window complete around the prediction is decided here.
            slack = 0.0 if self._end_reason.startswith("stream break") else self.config.search_m
            need = p.pred_entry_m - slack + p.ref.span_m + self.config.flush_min_after_m
            if end_m is None or end_m < need:
                if self._end_reason.startswith("stream break"):
                    self.counts["passes_dropped_at_break"] += 1
                self._reject(p, self._end_reason)
            else:
                events += self._decide(p, end_m)
            self._passes[bid] = None
        return events

    # -- consumption --------------------------------------------------------------------------
    def _advance(self, final: bool = False) -> list[BridgeEvent]:
        joined = self.pipe.process(final=final)
        if len(joined):
            self._staged.append(joined)
        t, o, la, lo = self.pipe.take_gps()
        if t.size:
            geo = self._fix_geometry(la, lo)
            for i in range(t.size):
                self._fixes.append((int(t[i]), float(o[i]), float(la[i]), float(lo[i]), geo[i]))
        if not self._staged and not self._fixes:
            return []
        if final:
            limit = np.iinfo(np.int64).max
        else:
            h = self.pipe.gps_resolved_until_ns
            newest = self.pipe.newest_input_ns
            limit = np.iinfo(np.int64).min if h is None else h
            if newest is not None:
                limit = max(limit, newest - int(self.config.gps_dropout_timeout_s * 1e9))
        events: list[BridgeEvent] = []
        staged = JoinedChunk.concat(self._staged)
        self._staged = []
        pos = 0
        h = self.pipe.gps_resolved_until_ns
        fixes = self._fixes
        while True:
            # fixes far from every bridge region only (re)arm bridges: no need to sync the grid
            while fixes and fixes[0][0] <= limit and not fixes[0][4][1]:
                self._apply_fix(*fixes.popleft())
            tf = fixes[0][0] if fixes else None
            upto = limit if tf is None or tf > limit else tf
            n_ok = int(np.searchsorted(staged.stamp_ns, upto, side="right")) if len(staged) else 0
            if n_ok > pos:
                if not final and (h is None or int(staged.stamp_ns[n_ok - 1]) > h):
                    if not self._in_dropout:
                        self.counts["gps_dropouts"] += 1
                        self.log.warning("GPS silent for more than %.1f s: proceeding without it",
                                         self.config.gps_dropout_timeout_s)
                    self._in_dropout = True
                else:
                    self._in_dropout = False
                events += self._consume_until(staged, pos, n_ok)
                pos = n_ok
            if tf is not None and tf <= limit:
                self._apply_fix(*fixes.popleft())
                events += self._check_decisions()
                continue
            break
        if pos < len(staged):
            self._staged = [staged.slice(pos, len(staged))]
        return events

    def _fix_geometry(self, lat: np.ndarray, lon: np.ndarray) -> list:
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
                lo, hi = self._region_m(ref.span_m)
                inr = (along >= lo) & (along <= hi) & on_road
                near |= (along >= lo - c.approach_m - 5.0) & (along <= hi + c.approach_m + c.context_m + 5.0)
            per_ref.append((np.asarray(along, float), np.asarray(cross, float), np.asarray(inr, bool)))
        out = []
        for i in range(np.size(lat)):
            g = tuple((float(a[i]), float(x[i]), bool(r[i])) for a, x, r in per_ref)
            out.append((g, bool(near[i])))
        return out

    def _consume_until(self, staged: JoinedChunk, pos: int, stop: int) -> list[BridgeEvent]:
        """Consume staged[pos:stop], splitting at decision points so the ring never drops a
        window before its decision (and in pieces of at most a quarter of the ring)."""
        events: list[BridgeEvent] = []
        step = self.config.step_m
        max_piece = max(1, self.ring.capacity // 4)
        while pos < stop:
            end = min(stop, pos + max_piece)
            k_pos = staged.k0 + pos
            for p in self._passes.values():
                if p is not None:
                    k_dec = int(np.ceil(self._decision_m(p) / step - 1e-9))
                    if k_pos <= k_dec < staged.k0 + end:
                        end = min(end, k_dec - staged.k0 + 1)
            self._consume(staged.slice(pos, end))
            pos = end
            events += self._check_decisions()
        return events

    def _decision_m(self, p: _Pass) -> float:
        c = self.config
        return p.pred_entry_m + p.ref.span_m + c.search_m + c.context_m

    def _consume(self, block: JoinedChunk) -> None:
        self.ring.push(block)
        # standing-still time: grid advances are distance-driven, so measure by stamps
        if self._last_consumed is not None:
            t_prev, _ = self._last_consumed
            dt = np.diff(np.concatenate(([t_prev], block.stamp_ns)))
            slow = dt > int(1e9 * self.config.step_m / max(self.config.min_speed_mps, 1e-3))
            self._still_ns += int(dt[slow].sum())
        self._last_consumed = (int(block.stamp_ns[-1]), 0.0)

    def _apply_fix(self, stamp_ns: int, odom_m: float, lat: float, lon: float, geo=None) -> None:
        """One GPS fix, per reference: in the search region it opens a pass (armed bridge) or
        adds an entry estimate; within ``approach_m`` before or after the region it is kept for
        dead reckoning (a fix after the region with no fix in it opens the pass retroactively)."""
        if not (math.isfinite(lat) and math.isfinite(lon)):
            self.counts["gps_no_fix"] += 1
            return
        c = self.config
        for ref, (along, cross, in_region) in zip(self.references, geo[0]):
            bid = ref.bridge_id
            p = self._passes[bid]
            on_road = abs(cross) <= c.max_cross_track_m
            lo, hi = self._region_m(ref.span_m)
            zone = self._zone(along, ref.span_m) if on_road else ""
            estimate = (_distance_to_span_m(along, ref.span_m), odom_m - along)
            if p is not None:
                if in_region:
                    p.estimates.append(odom_m - along)
                    p.along.append(along)
                    p.odom.append(odom_m)
                elif p.estimates:
                    continue                  # the region's own fixes decide
                elif zone:
                    p.dead_reckoned.append(estimate)
                elif not on_road and lo <= along <= hi:
                    # opened by dead reckoning, but GPS puts the vehicle on another road
                    self._passes[bid] = None
                    self.counts["passes_abandoned"] += 1
                    self.log.info("bridge %s: GPS %.0f m off the bridge axis: the pass opened by dead "
                                  "reckoning is dropped", bid, abs(cross))
                continue
            approach = self._approach[bid]
            if in_region and self._armed[bid]:
                p = self._open(ref, approach[0][0] if approach else stamp_ns)
                p.estimates.append(odom_m - along)
                p.along.append(along)
                p.odom.append(odom_m)
                self.log.info("approaching bridge %s (GPS: %.1f m to the entry)", bid, -along)
            elif zone == "before" and self._armed[bid]:
                approach.append((stamp_ns, estimate))
            elif zone == "after" and self._armed[bid] and approach:
                p = self._open(ref, approach[0][0])
                p.dead_reckoned.append(estimate)
                self.counts["passes_dead_reckoned"] += 1
                self.log.warning("bridge %s: no GPS fix in its search region; entry dead-reckoned by the "
                                 "odometer from the fixes before and after it", bid)
            elif not in_region:
                approach.clear()          # left the approach without reaching the region
                far = (along < -c.search_m - c.context_m - 5.0 or along > ref.span_m + c.search_m +
                       c.context_m + 5.0 or not on_road)
                if far:
                    self._armed[bid] = True

    def _region_m(self, span_m: float) -> tuple[float, float]:
        """A bridge's GPS search region, along-track metres from its surveyed entry."""
        c = self.config
        return -c.search_m - c.context_m, span_m + c.search_m

    def _zone(self, along_m: float, span_m: float) -> str:
        """"before" / "after" when within ``approach_m`` of the search region, else ""."""
        c = self.config
        lo, hi = self._region_m(span_m)
        if c.approach_m <= 0:
            return ""
        if lo - c.approach_m <= along_m < lo:
            return "before"
        if hi < along_m <= hi + c.approach_m:
            return "after"
        return ""

    def _open(self, ref: ReferenceSignature, first_stamp_ns: int) -> _Pass:
        """Open a pass; the approach fixes seen so far become its dead-reckoning estimates."""
        p = _Pass(ref, first_stamp_ns)
        approach = self._approach[ref.bridge_id]
        p.dead_reckoned.extend(e for _, e in approach)
        approach.clear()
        self._passes[ref.bridge_id] = p
        self._armed[ref.bridge_id] = False
        self.counts["passes_opened"] += 1
        return p

    def _open_dead_reckoned(self) -> None:
        """An armed bridge whose approach was seen by GPS but whose search region got no fix
        (a dropout): open the pass when the grid passes the region by odometry, while the ring
        still holds the window."""
        if self.ring.k_next is None:
            return
        c = self.config
        end_m = (self.ring.k_next - 1) * c.step_m
        for ref in self.references:
            bid = ref.bridge_id
            approach = self._approach[bid]
            if not approach or self._passes[bid] is not None or not self._armed[bid]:
                continue
            dist_m, entry_m = min(e for _, e in approach)
            if end_m >= entry_m + ref.span_m + c.search_m:
                self._open(ref, approach[0][0])
                self.counts["passes_dead_reckoned"] += 1
                self.log.warning("bridge %s: no GPS fix in its search region; entry dead-reckoned by the "
                                 "odometer from a fix %.0f m before it", bid, dist_m)

    def _check_decisions(self) -> list[BridgeEvent]:
        if self.ring.k_next is None:
            return []
        self._open_dead_reckoned()
        c = self.config
        end_m = (self.ring.k_next - 1) * c.step_m
        events: list[BridgeEvent] = []
        for bid, p in list(self._passes.items()):
            if p is None:
                continue
            dec = self._decision_m(p)
            if end_m >= dec:
                events += self._decide(p, dec)
                self._passes[bid] = None
        return events

    # -- decision -----------------------------------------------------------------------------
    def _reject(self, p: _Pass, reason: str) -> list[BridgeEvent]:
        self.counts["passes_rejected"] += 1
        self.last_reason = reason
        self.log.warning("bridge %s: no event: %s", p.ref.bridge_id, reason)
        return []

    def _decide(self, p: _Pass, end_m: float) -> list[BridgeEvent]:
        c = self.config
        ref = p.ref
        pred = p.pred_entry_m
        step = c.step_m
        lo_m = pred - c.search_m - c.context_m
        k0 = int(np.ceil(lo_m / step - 1e-9))
        k1 = int(np.floor(end_m / step + 1e-9)) + 1
        win = self.ring.window(k0, k1)
        margin = c.flush_min_after_m
        # (a recording may start or end inside the search range: the alignment looks within the
        # data; the window must hold at least the latest possible entry and earliest exit)
        if (win is None or win.x0_m > pred + c.search_m - margin
                or win.x_end_m < pred - c.search_m + ref.span_m + margin):
            return self._reject(p, "distance window around the bridge is incomplete")
        self.vehicle_check.observe(win, (pred - c.search_m, pred + ref.span_m + c.search_m))
        odom = np.asarray(p.odom)
        if odom.size >= 3 and np.ptp(odom) > 10.0:
            slope = np.polyfit(odom, np.asarray(p.along), 1)[0]
            if abs(slope) < 0.5:   # along-track barely advances with the odometer: another road
                return self._reject(p, f"GPS track does not follow the bridge (along-track advances "
                                       f"{slope:.2f} m per odometer metre)")
            if slope < 0:
                return self._reject(p, "vehicle crosses the bridge in the opposite direction to the "
                                       "reference")
        searches = [c.search_m]
        if 0 < c.search_narrow_m < c.search_m:
            searches.insert(0, c.search_narrow_m)
        reasons = []
        for search_m in searches:
            lo = pred - search_m - c.context_m
            hi = pred + ref.span_m + search_m + c.context_m
            sub = win if search_m == c.search_m else win.slice_m(max(win.x0_m, lo), min(win.x_end_m, hi))
            got = self._attempt(p, sub, pred, search_m)
            if not isinstance(got, str):
                break
            reasons.append(got if len(searches) == 1 else f"within +-{search_m:g} m: {got}")
            if got.startswith("alignment failed"):
                break                 # an exception: do not retry the same data wider
        if isinstance(got, str):
            if any("data gap" in r for r in reasons):
                self.counts["passes_rejected_gap"] += 1
            return self._reject(p, "; ".join(reasons))
        al, win, conf = got
        if conf.abstain_reason:                         # issue 14: per-end sigma, score, abstention
            self.counts["passes_abstained"] += 1
            return self._reject(p, f"abstained: {conf.abstain_reason}")
        if len(searches) > 1 and search_m != searches[0]:
            self.counts["passes_wide_search"] += 1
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
        self.counts["passes_detected"] += 1
        self.counts["events"] += 2
        self.last_reason = "ok"
        self.log.info("bridge %s: entry at %.3f m, exit at %.3f m (score %.2f, %s, GPS offset %+.2f m, "
                      "road cancellation %.1f dB equalised / %.1f dB plain)", ref.bridge_id, al.entry_m,
                      al.exit_m, al.score, al.method, offset, self.last_road_cancellation_db,
                      self.last_road_cancellation_plain_db)
        return out

    def _attempt(self, p: _Pass, win: DistanceWindow, pred: float, search_m: float):
        """Align ``win`` with the pass's reference searching +- ``search_m`` around ``pred``:
        (Alignment, window) when convincing, else the reason (str)."""
        c = self.config
        ref = p.ref
        win = self._fill_or_trim_gaps(win, pred, ref.span_m, search_m)
        if isinstance(win, str):
            return win
        win, resid, scale, applied = self._lag_and_scale(win, ref, pred, search_m)
        sp = win.speed_mps[np.isfinite(win.speed_mps)]
        if sp.size == 0 or float(np.median(sp)) < c.min_speed_mps:
            return "vehicle too slow over the bridge window"
        rescale = abs(scale - 1.0) > 2e-4
        awin, to_live = _rescaled(win, scale) if rescale else (win, lambda u: u)
        prior = _to_ref(win, scale, pred) if rescale else pred
        acfg = AlignConfig(search_m=search_m, context_m=c.context_m, prior_shift_m=prior - ref.entry_m,
                           min_score=c.min_score, method=c.align_method, wheelbase_m=c.wheelbase_m,
                           vehicle=c.vehicle, extra={"wheelbase_residual_m": resid, "odometer_scale": scale,
                                                     "wheelbase_residual_applied_m": applied})
        try:
            al = self._align(ref, awin, acfg)
            if not al.ok and c.align_method == "auto":    # issue 14: short recordings
                al = signature_align(ref, awin, acfg, al)
            conf = assess_confidence(al, ref, awin) if al.ok else None   # in the reference's metres
            if awin is not win and al.ok:
                e, x = float(to_live(al.entry_m)), float(to_live(al.exit_m))
                al = dataclasses.replace(al, entry_m=e, exit_m=x, shift_m=e - ref.entry_m)
        except Exception as exc:  # a bug or a degenerate window must not kill the service
            self.counts["alignment_errors"] += 1
            self.log.error("alignment of bridge %s failed: %s", ref.bridge_id,
                           traceback.format_exc(limit=4))
            return f"alignment failed: {type(exc).__name__}: {exc}"
        self.counts["alignments"] += 1
        self.last_score = float(al.score)
        self.last_method = al.method
        self._note_cancellation(al)
        if not al.ok:
            return f"alignment not convincing ({al.method}): {al.reason}"
        if not (al.score >= c.min_score):
            return f"alignment score {al.score:.3f} below {c.min_score} ({al.method})"
        if not (math.isfinite(al.entry_m) and math.isfinite(al.exit_m)
                and win.x0_m <= al.entry_m < al.exit_m <= win.x_end_m):
            return f"aligned ends {al.entry_m:.2f}/{al.exit_m:.2f} m outside the window"
        return al, win, conf

    def _note_cancellation(self, al: Alignment) -> None:
        """Keep the alignment's road-cancellation figures (dB) for the diagnostics."""
        det = al.details if isinstance(al.details, dict) else {}
        for key, attr in (("road_cancellation_db", "last_road_cancellation_db"),
                          ("road_cancellation_plain_db", "last_road_cancellation_plain_db")):
            v = det.get(key)
            setattr(self, attr, float(v) if isinstance(v, (int, float)) and math.isfinite(v) else float("nan"))

    def _indicator(self, win: DistanceWindow, al: Alignment, bridge_id: str) -> dict:
        """Bridge indicators of the exit event over the aligned on-bridge stretch of the live
        window (front-axle odometer metres), :func:`vbi_ros.dsp.indicators.bridge_indicators`."""
        try:
            return bridge_indicators(win, float(al.entry_m), float(al.exit_m), self.indicator_config)
        except Exception as exc:  # never lose the events over the indicator
            self.counts["indicator_errors"] += 1
            self.log.error("indicator of bridge %s failed: %s", bridge_id, traceback.format_exc(limit=4))
            return {"ok": False, "reason": f"indicator failed: {type(exc).__name__}: {exc}"}

    def _fill_or_trim_gaps(self, win: DistanceWindow, pred: float, span_m: float, search_m: float):
        """Fill NaN runs <= max_window_gap_m; a longer one inside [pred - search, pred + span +
        search] -> the rejection reason (str); further out -> the window is trimmed."""
        c = self.config
        step = win.step_m
        max_fill = max(1, int(round(c.max_window_gap_m / step)))
        front, lf = fill_short_gaps(win.front_mps2, max_fill)
        rear, lr = fill_short_gaps(win.rear_mps2, max_fill)
        speed, _ = fill_short_gaps(win.speed_mps, max_fill)
        if not (lf or lr):
            return DistanceWindow(win.x0_m, step, front, rear, speed, win.stamp_ns)
        finite = np.isfinite(front) & np.isfinite(rear)
        x = win.x_m
        core = (x >= pred - search_m) & (x <= pred + span_m + search_m)
        if not finite[core].all():
            bad_x = x[core & ~finite]
            return (f"data gap of {max(lf, lr) * step:.2f} m near x={bad_x[0]:.2f} m inside the "
                    f"signature window")
        ic = np.flatnonzero(core)
        a, b = ic[0], ic[-1]
        while a > 0 and finite[a - 1]:
            a -= 1
        while b < finite.size - 1 and finite[b + 1]:
            b += 1
        return DistanceWindow(win.x0_m + a * step, step, front[a:b + 1], rear[a:b + 1],
                              speed[a:b + 1], win.stamp_ns[a:b + 1])

    def _lag_and_scale(self, win: DistanceWindow, ref: ReferenceSignature, pred: float, search_m: float):
        """Wheelbase-lag residual r on the road before the bridge (S2(x) = S1(x + r)); when clear,
        re-shift the rear by r. Returns (window, r, odometer scale relative to the reference pass,
        the re-shift applied: r or 0)."""
        c = self.config
        step = win.step_m
        pre = _steady_tail(win.slice_m(win.x0_m, pred - search_m - 2.0))
        resid, peak = float("nan"), 0.0
        if len(pre) >= 1000:
            resid, peak = wheelbase_residual_m(pre.front_mps2, pre.rear_mps2, step)
            self.last_wheelbase_residual_m = resid
        clear = c.correct_wheelbase_lag and math.isfinite(resid) and peak >= 0.8
        if not c.correct_wheelbase_lag:
            return win, resid, 1.0, 0.0
        applied = 0.0
        if clear and abs(resid) >= step / 2:
            applied = resid
            x = win.x_m
            win = DistanceWindow(win.x0_m, step, win.front_mps2, np.interp(x - resid, x, win.rear_mps2),
                                 win.speed_mps, win.stamp_ns)
            self.counts["wheelbase_lag_corrected"] += 1
        e_live = -resid / c.wheelbase_m if clear else 0.0
        e_ref = ref.meta.get("odometer_scale_error_est", 0.0)
        e_ref = float(e_ref) if isinstance(e_ref, (int, float)) and math.isfinite(e_ref) else 0.0
        return win, resid, (1.0 + e_live) / (1.0 + e_ref), applied

    # -- diagnostics --------------------------------------------------------------------------
    def _stream_counters(self) -> dict:
        """Cumulative counters of this stream state's pipeline (summed over stream breaks)."""
        d: dict = {}
        for name, q in self.pipe.axles.items():
            c = q.counters
            d[f"{name}_samples_in"] = c.samples_in
            d[f"{name}_nonfinite_dropped"] = c.nonfinite_dropped
            d[f"{name}_out_of_order_dropped"] = c.out_of_order_dropped
            d[f"{name}_duplicate_dropped"] = c.duplicate_dropped
            d[f"{name}_no_odometry_dropped"] = c.no_odometry_dropped
            d[f"{name}_stuck_dropped"] = c.stuck_dropped
            d[f"{name}_saturated_dropped"] = c.saturated_dropped
            d[f"{name}_missing_samples"] = c.missing_samples
            d[f"{name}_gaps"] = q.resampler.counters["gaps"]
            d[f"{name}_longest_gap_s"] = q.resampler.counters["longest_gap_s"]
            d[f"{name}_collapsed"] = q.resampler.counters["collapsed"]
        oc = self.pipe.odometer.counters
        d.update(odom_samples_in=oc.samples_in, odom_nonfinite_dropped=oc.nonfinite_dropped,
                 odom_out_of_order_dropped=oc.out_of_order_dropped,
                 odom_duplicate_dropped=oc.duplicate_dropped, odom_backwards_clamped=oc.backwards_clamped,
                 odom_integrated_from_speed=oc.integrated_from_speed, odom_gaps=oc.gaps,
                 odom_longest_gap_s=oc.longest_gap_s)
        g = self.pipe.gps_counters
        d.update(gps_samples_in=g.samples_in, gps_invalid=g.nonfinite_dropped,
                 gps_out_of_order_dropped=g.out_of_order_dropped, gps_duplicate_dropped=g.duplicate_dropped,
                 gps_missing_samples=g.missing_samples, rear_unpaired=self.pipe.joiner.rear_missing, front_unpaired=self.pipe.joiner.front_missing)
        return d

    def diagnostics(self) -> dict:
        """Counters for logs and the ROS /diagnostics topic (plain JSON-able values); cumulative
        over stream breaks and restarts."""
        d = self._stream_counters()
        if self._old is not None:
            for k, v in self._old._stream_counters().items():
                d[k] = max(d[k], v) if k.endswith("longest_gap_s") else d[k] + v
        for k, v in self._carried.items():
            d[k] += v
        for k, v in self._carried_max.items():
            d[k] = max(d[k], v)
        d.update(gps_dropouts=self.counts["gps_dropouts"], gps_no_fix=self.counts["gps_no_fix"],
                 stream_breaks=self.counts["stream_breaks"],
                 passes_dropped_at_break=self.counts["passes_dropped_at_break"],
                 streams_lagging=sum(k.lag_until_ns is not None for k in self._clocks.values()),
                 streams_adopted_without_jump=self.counts["streams_adopted_without_jump"],
                 last_break_reason=self.last_break_reason, indicator_errors=self.counts["indicator_errors"])
        d.update(standing_still_s=self._still_ns * 1e-9, buffer_samples=len(self.ring),
                 buffer_capacity=self.ring.capacity, pending_samples=self.pipe.pending_samples +
                 sum(len(s) for s in self._staged), references_loaded=len(self.references),
                 passes_open=sum(p is not None for p in self._passes.values()),
                 passes_opened=self.counts["passes_opened"], passes_detected=self.counts["passes_detected"],
                 passes_dead_reckoned=self.counts["passes_dead_reckoned"],
                 passes_wide_search=self.counts["passes_wide_search"],
                 passes_abandoned=self.counts["passes_abandoned"],
                 streams_restarted=self.counts["streams_restarted"],
                 wheelbase_lag_corrected=self.counts["wheelbase_lag_corrected"],
                 passes_rejected=self.counts["passes_rejected"], events=self.counts["events"],
                 passes_abstained=self.counts["passes_abstained"], **self.vehicle_check.diagnostics(),
                 alignment_errors=self.counts["alignment_errors"], last_score=self.last_score,
                 last_method=self.last_method, last_reason=self.last_reason,
                 last_wheelbase_residual_m=self.last_wheelbase_residual_m,
                 last_road_cancellation_db=self.last_road_cancellation_db,
                 last_road_cancellation_plain_db=self.last_road_cancellation_plain_db,
                 odometer_scale_error_est=-self.last_wheelbase_residual_m / self.config.wheelbase_m,
                 odometer_m=None if self.ring.k_next is None else (self.ring.k_next - 1) * self.config.step_m)
        return d
