"""The streaming bridge detector (issue 3 steps 1-5): feed samples, get BridgeEvents.

A facade over three parts: :mod:`.routing` (stream breaks; each piece of input goes to the
:class:`~.stream.StreamState` it belongs to), :mod:`.passes` (the GPS pass state machine) with
:mod:`.decision` (a complete window aligned by :mod:`vbi_ros.alignment` -> entry and exit
events), and :mod:`.diagnostics` (one record per part, merged once for ``diagnostics()``).

Data flow: :class:`vbi_ros.dsp.subtraction.SpatialPipeline` turns IMU + odometry into joined
distance-grid samples (S1, S2 wheelbase-shifted, speed, stamp); the stream state *consumes*
them in stamp order interleaved with the GPS fixes, so every decision depends only on data
stamps and distances, never on how the input was chunked:

* A grid sample with stamp t is consumed only once every GPS fix with stamp <= t is known (a
  later fix has been resolved), or GPS has been silent for ``gps_dropout_timeout_s`` of input
  time (counted as a GPS dropout), or at ``flush()``.
* A fix within ``search_m`` (+ ``context_m`` before) of a referenced bridge opens a *pass*;
  each fix in that region predicts the bridge entry in odometer metres; the pass uses their
  median.
* When the grid reaches predicted exit + ``search_m`` + ``context_m`` (the signature window is
  past), the window is checked, handed to the alignment and, if convincing, an ``entry`` and an
  ``exit`` event are emitted with the stamps at which the FRONT axle was at the aligned ends.
  Otherwise the pass is dropped with a logged, counted reason.

Deterministic ordering requires only that the streams be fed with a skew smaller than the GPS
dropout timeout (true live and for time-ordered bag batches), or GPS before the other streams.
Diagnostics stay cumulative over stream breaks and restarts.
"""
from __future__ import annotations

import dataclasses
import logging
import math

from vbi_ros import alignment
from vbi_ros.alignment import AlignConfig, ReferenceCache, prepare_reference
from vbi_ros.detector.config import SECTIONS, DetectorConfig
from vbi_ros.detector.diagnostics import pipeline_counters, render_diagnostics
from vbi_ros.detector.events import BridgeEvent
from vbi_ros.detector.lookahead import DeferredCheck
from vbi_ros.detector.reference import ReferenceSignature
from vbi_ros.detector.routing import StreamRouter
from vbi_ros.detector.stream import StreamState
from vbi_ros.detector.vehicle_check import VehicleCheck
from vbi_ros.dsp.indicators import IndicatorConfig, vehicle_exclusion_bands
from vbi_ros.errors import ReferenceFileError

__all__ = ["Detector", "check_compatible"]


def check_compatible(ref: ReferenceSignature, config: DetectorConfig) -> None:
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


def _with_recorded_wheelbase(ref, wheelbase_m: float):
    """``ref``, or a copy of it whose ``meta["wheelbase_m"]`` says the configured wheelbase when it
    has none (a reference built through the Python API): check_compatible takes such a reference
    as recorded with it, and re-synchronising its rear to an adopted wheelbase starts from it."""
    meta = getattr(ref, "meta", None)
    if not isinstance(meta, dict) or isinstance(meta.get("wheelbase_m"), (int, float)):
        return ref
    if not dataclasses.is_dataclass(ref) or isinstance(ref, type):
        return ref
    return dataclasses.replace(ref, meta={**meta, "wheelbase_m": float(wheelbase_m)})


class Detector:
    """Streaming detector; see the module docstring. API as in DESIGN.md."""

    def __init__(self, references: list[ReferenceSignature], config: DetectorConfig | None = None,
                 logger=None, align=None, indicator: IndicatorConfig | None = None,
                 reference_cache: ReferenceCache | None = None) -> None:
        """``align``: an ``align_window``-compatible callable ``(reference, window, AlignConfig)``
        (default: :func:`vbi_ros.alignment.align_window` with ``reference_cache``, default the
        process's :func:`vbi_ros.alignment.shared_cache`).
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
            check_compatible(r, config)
        self.references = [_with_recorded_wheelbase(r, config.wheelbase_m) for r in refs]
        # derived signals of the references (shared by the process's detectors unless given)
        self.reference_cache = reference_cache if reference_cache is not None else alignment.shared_cache()
        self._default_align = align is None
        self._align = align if align is not None else (
            lambda r, w, cfg: alignment.align_window(r, w, cfg, self.reference_cache))
        if indicator is None:
            from vbi_ros.physics.vehicle import vehicle_frequencies_hz
            indicator = IndicatorConfig(exclude_hz=vehicle_exclusion_bands(vehicle_frequencies_hz(config.vehicle)))
        indicator.validate()
        self.indicator_config = indicator
        self.vehicle_check = VehicleCheck(config, self.log)     # issue 14: configured vehicle vs data
        self._deferred_check = DeferredCheck(self.vehicle_check)  # run after a pass's events are out
        self._router = StreamRouter(config, self._new_state, self.log)

    def _new_state(self) -> StreamState:
        return StreamState(self.references, self.config, self._align, self.indicator_config, self.log,
                           vehicle_check=self._deferred_check,
                           prepare=self._prepare_reference if self._default_align else None)

    def reconfigure(self, changes: dict) -> DetectorConfig:
        """Apply ``DetectorConfig`` changes live (the ROS node's parameter updates): the new config
        is validated whole and used from the next sample on, by this stream and the one it is still
        finishing. Fields that shape the stream state (grid, vehicle, filters) and a search larger
        than the history buffer was sized for are refused with ``ValueError`` giving the reason."""
        changes = dict(changes)
        for section in SECTIONS:
            items = {k[len(section) + 1:]: changes.pop(k) for k in list(changes) if k.startswith(f"{section}.")}
            if items:
                changes[section] = dataclasses.replace(getattr(self.config, section), **items)
        fixed = {"vehicle_id", "vehicle", "wheelbase_m", "step_m", "gravity_mps2", "max_imu_gap_s",
                 "max_odom_gap_s", "stuck_samples", "saturation_mps2"} & set(changes)
        if fixed:
            raise ValueError(f"{', '.join(sorted(fixed))}: fixed while the detector runs (restart it)")
        new = dataclasses.replace(self.config, **changes)
        new.validate()
        longest = max([r.span_m for r in self.references] + [30.0])
        history_m = longest + 2 * (new.search_m + new.context_m) + 40.0
        if history_m > self._router.current.ring.capacity * new.step_m + 1e-9:
            raise ValueError(f"search_m + context_m = {new.search_m + new.context_m:g} m needs more history "
                             f"than the buffer sized at start-up holds (restart the detector)")
        self.config = new
        self._router.reconfigure(new)
        self.vehicle_check.config = new          # adopt_measured_wheelbase is live too
        return new

    def prepare(self) -> int:
        """Warm the default alignment's reference cache (see
        :func:`vbi_ros.alignment.prepare_reference`) so a bridge's first event does not pay for
        it; the live node calls this at start-up. Returns the number of references prepared (0
        with another ``align``, or a library larger than the cache)."""
        if not self._default_align or len(self.references) > self.reference_cache.capacity:
            return 0
        for ref in self.references:
            try:
                self._prepare_reference(ref, self.config.wheelbase_m)
            except ValueError as exc:        # a degenerate reference: its alignments will say so
                self.log.warning("reference %s: not prepared: %s", ref.bridge_id, exc)
        return len(self.references)

    def _prepare_reference(self, ref, wheelbase_m: float) -> None:
        """Derive ``ref``'s signals for ``wheelbase_m`` into the cache: at start-up the configured
        wheelbase (:meth:`prepare`), and once a pass opens the one the vehicle check adopted
        (:meth:`~vbi_ros.detector.lookahead.LookaheadDecider.run_ahead`)."""
        c = self.config
        acfg = AlignConfig(search_m=c.search_m, context_m=c.context_m, min_score=c.min_score,
                           method=c.align_method, wheelbase_m=float(wheelbase_m), vehicle=c.vehicle, params=c.align)
        prepare_reference(ref, acfg, self.reference_cache)

    # -- feeding ------------------------------------------------------------------------------
    def feed_imu(self, axle: str, stamp_ns, acc_z_mps2) -> list[BridgeEvent]:
        """IMU samples of one axle ("front"|"rear"), specific force with gravity."""
        self._check_open()
        if axle not in ("front", "rear"):
            raise ValueError(f"axle must be 'front' or 'rear', got {axle!r}")
        return self._router.route(axle, stamp_ns, (acc_z_mps2,))

    def feed_odom(self, stamp_ns, distance_m, speed_mps) -> list[BridgeEvent]:
        self._check_open()
        return self._router.route("odom", stamp_ns, (distance_m, speed_mps))

    def feed_gps(self, stamp_ns, latitude_deg, longitude_deg) -> list[BridgeEvent]:
        """GPS fixes (NaN = no fix)."""
        self._check_open()
        return self._router.route("gps", stamp_ns, (latitude_deg, longitude_deg))

    def next_decision_in_m(self) -> float | None:
        """Odometer metres until the nearest open pass's signature window is complete (None:
        no pass open); the live node processes its input more often when this is small."""
        cur = self._router.current
        end_m = cur.end_m
        passes = cur.tracker.open_passes()
        if end_m is None or not passes:
            return None
        return min(cur.tracker.decision_m(p) for p in passes) - end_m

    def wheelbase_mismatch_m(self) -> float:
        """Measured minus configured wheelbase the confidence uses (the vehicle check, its pending
        windows run first; 0 when the data match the configured vehicle)."""
        return self._deferred_check.wheelbase_mismatch_m()

    def adopted_wheelbase_m(self) -> float | None:
        """The measured wheelbase the alignment synchronises with, or None (see
        ``DetectorConfig.adopt_measured_wheelbase``)."""
        return self._deferred_check.adopted_wheelbase_m()

    def run_deferred(self) -> None:
        """Run the work kept off the decision path (the vehicle check of decided windows); the
        live node calls it after publishing a cycle's events, ``flush()`` and ``diagnostics()``
        call it, and feeding does once a few windows are waiting."""
        self._deferred_check.run_pending()

    def _check_open(self) -> None:
        if self._deferred_check.pending >= 4:
            self._deferred_check.run_pending()
        if self._router.current.finished:   # input after flush(): a new drive, only counters carried
            self._router.record.count("streams_restarted")
            self.log.info("input after flush(): starting a fresh stream")
            self._router.restart()

    def flush(self) -> list[BridgeEvent]:
        """End of input: consume everything and decide the passes still open."""
        router = self._router
        if router.current.finished:
            return []
        events = router.release_held()
        events += router.finish_old()
        events += router.current.finish()
        self.run_deferred()
        return events

    # -- diagnostics --------------------------------------------------------------------------
    def diagnostics(self) -> dict:
        """Counters for logs and the ROS /diagnostics topic (plain JSON-able values); cumulative
        over stream breaks and restarts."""
        self.run_deferred()
        router, cur = self._router, self._router.current
        end_m = cur.end_m
        d = render_diagnostics(
            router.snapshot(), pipeline_counters(cur.pipe).keys(), streams_lagging=router.lagging,
            buffer_samples=len(cur.ring), buffer_capacity=cur.ring.capacity, pending_samples=cur.pending_samples,
            references_loaded=len(self.references), passes_open=len(cur.tracker.open_passes()),
            wheelbase_m=self.config.wheelbase_m, odometer_m=end_m)
        d.update(self.vehicle_check.diagnostics())
        return d
