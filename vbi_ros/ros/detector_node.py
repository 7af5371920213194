"""detector_node: the streaming detection core, live on the contract topics (issue 4).

Subscribes by relative names (``vehicle/front_axle/imu``, ``vehicle/rear_axle/imu``,
``vehicle/odom``, ``gps/fix``; remap them or move the node with ``-r __ns:=/bus042``) with raw
(serialized) best-effort subscriptions and deep queues. Each callback drains every message already
waiting on its subscription, so the executor wakes once per burst, not once per sample; a timer
decodes what arrived with the bag reader's numpy CDR decode and feeds the unchanged
:class:`vbi_ros.detector.core.Detector`. Events go out on ``bridge_events`` (std_msgs/String, the
JSON line of ``vbi-ros detect``; reliable + transient local), ``/diagnostics`` about once a second.

A break in the input (stamps or odometer jumping back, a long hole in the stamps: the sensor
publisher restarted) is handled by the core as offline (``DetectorConfig.break_*``): the broken pass
is dropped with a logged reason and the next one detected. No input for ``flush_after_silence_s``
ends the drive (the core is flushed, as at the end of a bag).

Usage: ``detector_node --ros-args --params-file config/detector.yaml [-r __ns:=/bus042]``
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from vbi_ros.ros.env import ensure_ament_prefix

ensure_ament_prefix()

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult  # noqa: E402
from rclpy.callback_groups import CallbackGroup  # noqa: E402
from rclpy.exceptions import ParameterException, ParameterUninitializedException  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from vbi_ros.contract import TopicMap  # noqa: E402
from vbi_ros.errors import UserError  # noqa: E402
from vbi_ros.vehicle_file import with_vehicle_file  # noqa: E402
from vbi_ros.ros import node_params, qos, tf_frames, typed_events  # noqa: E402
from vbi_ros.ros.health import Health  # noqa: E402
from vbi_ros.ros.msg_codec import decode_batch  # noqa: E402
from vbi_ros.ros.runtime import shutdown, spin_in_thread  # noqa: E402
from vbi_ros.ros.streams import StreamMonitor  # noqa: E402
from vbi_ros.ros.topics import DIAGNOSTICS_TOPIC, EVENTS_TOPIC, FRONT_IMU, GPS, ODOM, REAR_IMU, msg_class  # noqa: E402

_STREAMS = {"front": FRONT_IMU, "rear": REAR_IMU, "odom": ODOM, "gps": GPS}
HOT_M = 10.0      # within this of a pass's decision point the worker runs at the poll period
IDLE_POLL_S = 0.05  # the poller's longest period (the worker polls at 10 ms near a decision)
_SCALARS = (bool, int, float, str)


def _core():
    """The detection core (imported late so a missing core is a clear error, not an ImportError)."""
    from vbi_ros.detector import core, reference
    return core, reference


def _drain(sub) -> list[bytes]:
    """Every serialized message waiting in a raw subscription's queue (rclpy's own take call)."""
    out: list[bytes] = []
    take = sub.handle.take_message
    with sub.handle:
        while True:
            got = take(sub.msg_type, True)
            if got is None:
                return out
            out.append(got[0])


def config_fields(config_cls) -> list[dataclasses.Field]:
    """The scalar fields of DetectorConfig that become ROS parameters (``core.<name>``)."""
    out = []
    defaults = config_cls()
    for f in dataclasses.fields(config_cls):
        value = getattr(defaults, f.name)
        if type(value) in _SCALARS:
            out.append(f)
    return out


def warm_up(config) -> None:
    """Pay the one-off costs of the first input at start-up, not on the first live samples: a
    throw-away core without references (same configuration) is fed two seconds of a synthetic
    2 x 1 kHz drive, which loads the compiled per-sample kernels (numba's cache) for the types the
    live input has; the rosbags typestore with the decode's slow path for each input type (its
    (de)serialisers are generated on first use) and the scipy modules the alignment imports late
    are loaded too."""
    import importlib

    from vbi_ros.bag.typestore import IMU, NAVSATFIX, ODOMETRY, get_typestore
    core, _ = _core()
    store = get_typestore()
    for msgtype in (IMU, ODOMETRY, NAVSATFIX):   # the decode's slow path compiles its (de)serialisers
        store.get_msgdef(msgtype)                 # on first use: ~0.1 s, once, not in the live stream
    # what the alignment and the indicator import on their first call (late imports keep one-shot
    # commands fast): the first bridge's attempt ahead must not pay for them
    for name in ("scipy.fft", "scipy.interpolate", "scipy.ndimage", "scipy.optimize", "scipy.signal"):
        importlib.import_module(name)
    det = core.Detector([], config, logger=_Quiet())
    t_imu = np.arange(2000, dtype=np.int64) * 1_000_000
    t_odom = t_imu[::10]
    speed = 10.0
    for lo, hi in ((0, 1000), (1000, 2000)):        # two batches: the kernels' carried state too
        sel = slice(lo // 10, hi // 10)
        det.feed_gps(t_odom[sel][::10], np.full(t_odom[sel][::10].size, np.nan),
                     np.full(t_odom[sel][::10].size, np.nan))
        det.feed_odom(t_odom[sel], t_odom[sel] * 1e-9 * speed, np.full(t_odom[sel].size, speed))
        for axle in ("front", "rear"):
            det.feed_imu(axle, t_imu[lo:hi], np.full(hi - lo, config.gravity_mps2))
    det.flush()


class _Quiet:
    """A logger that says nothing (the warm-up's synthetic drive)."""

    def info(self, *args) -> None:
        pass

    warning = warn = debug = error = info


class _TakenByWorker(CallbackGroup):
    """Callback group of the input subscriptions in poll mode: the executor never waits on or
    runs them (``can_execute`` is False, as the ROS 2 examples' custom_callback_group.py gates its
    entities); the node's poller takes their queues in bursts, so the executor does not wake once
    per message and no helper node is needed: one node per name."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class DetectorNode(Node):
    """Live bridge detection for one vehicle."""

    def __init__(self, *, detector_factory: Callable[[], Any] | None = None, **kwargs) -> None:
        super().__init__("detector_node", **kwargs)
        self._core_lock = threading.RLock()
        self._declare(node_params.NODE_PARAMS)
        self.declare_parameter("references", Parameter.Type.STRING_ARRAY,
                               ParameterDescriptor(description="reference signature files or directories "
                                                   "(a library) [read-only: set at start-up]",
                                                   type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True))
        g = lambda name: self.get_parameter(name).value  # noqa: E731
        self.flush_after_silence_s = float(g("flush_after_silence_s"))
        self._last_input_mono = time.monotonic()
        self._fed_since_flush = False
        self.config = None
        if detector_factory is None:
            detector_factory, self.references_loaded = self._core_factory()
        else:
            self.references_loaded = -1
        self._factory = detector_factory
        if self.config is not None:
            t_warm = time.monotonic()
            warm_up(self.config)
            self.get_logger().info(f"detection core warmed up in {time.monotonic() - t_warm:.2f} s")
        self.detector = detector_factory()
        t_prep = time.monotonic()
        n_prep = self.detector.prepare() if hasattr(self.detector, "prepare") else 0
        if n_prep:
            self.get_logger().info(f"{n_prep} reference(s) prepared for alignment in "
                                   f"{time.monotonic() - t_prep:.2f} s")

        self.monitors = {name: StreamMonitor(spec.kind if name in ("odom", "gps") else f"{name} imu")
                         for name, spec in _STREAMS.items()}
        self._pending: dict[str, list[bytes]] = {name: [] for name in _STREAMS}
        self._last_arrival: dict[str, float | None] = {name: None for name in _STREAMS}
        self._first_arrival: float | None = None
        self._subs = {}
        depths = {"front": g("imu_queue_depth"), "rear": g("imu_queue_depth"), "odom": g("odom_queue_depth"),
                  "gps": g("gps_queue_depth")}
        self.input_mode = str(g("input_mode"))
        if self.input_mode not in ("poll", "callback"):
            raise UserError(f"detector_node parameter input_mode must be 'poll' or 'callback', got {self.input_mode!r}")
        self.input_group = _TakenByWorker() if self.input_mode == "poll" else None
        self.lossless = bool(g("lossless"))
        if self.lossless and self.input_mode != "poll":
            raise UserError("detector_node parameter lossless needs input_mode 'poll' (the poller holds back "
                            "when the worker lags)")

        def profile(stream: str):
            return qos.lossless_qos() if self.lossless else qos.sensor_qos(int(depths[stream]))
        for name, spec in _STREAMS.items():
            # the topic map (detector.yaml topics:, as offline --topic): contract stream -> topic
            self.declare_parameter(f"topics.{spec.key}", spec.name, ParameterDescriptor(
                description=f"topic of the {spec.key} stream (relative names in this namespace) "
                            "[read-only: set at start-up]", type=ParameterType.PARAMETER_STRING, read_only=True))
            topic = TopicMap({spec.key: str(g(f"topics.{spec.key}"))}).name(spec.key)
            self._subs[name] = self.create_subscription(msg_class(spec.type_name), topic,
                                                        self._make_callback(name),
                                                        profile(name), raw=True,
                                                        callback_group=self.input_group)
        self.events_pub = self.create_publisher(String, EVENTS_TOPIC, qos.events_qos(int(g("events_depth"))))
        self.event_format, self.typed_pub, self._typed_cls = self._typed_events(str(g("event_format")),
                                                                               int(g("events_depth")))
        self.tf_pub = self._publish_static_tf() if bool(g("publish_tf")) else None
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos.reliable_qos(10))
        self.events_published = 0
        self.detector_restarts = 0
        self.last_restart_reason = ""
        self.decode_rejected = 0
        self.last_score = math.nan
        self.newest_stamp_ns = 0
        self.last_latency_s = math.nan        # publication - arrival of the data that completed the window
        self.last_stamp_latency_s = math.nan  # publication - stamp of the newest sample fed (real time)
        self.latencies_s: list[float] = []
        self.last_compute_s = math.nan
        self._diag_period = float(g("diagnostics_period_s"))
        self._diag_t = time.monotonic()
        self.health = Health(silent_error_s=float(g("silent_error_s")))
        self._process_period = float(g("process_period_s"))
        self._lock = threading.Lock()
        self._take_lock = threading.Lock()
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self._poller: threading.Thread | None = None
        self._imu_depth = int(depths["front"])
        self._set_periods()
        self.overflow_dropped = 0
        self.held_back = 0     # lossless: polls that left a full topic in the middleware queue
        self._max_pending = int(g("max_pending_messages"))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"listening on {', '.join(s.topic_name for s in self._subs.values())}; "
                               f"events on {self.events_pub.topic_name}")

    # -- set-up ---------------------------------------------------------------------------------
    def _declare(self, table: dict[str, tuple[Any, node_params.ParamSpec | None]]) -> None:
        """Declare parameters with their descriptors; a start-up value outside a range or of the
        wrong type is a one-line error (exit 2), not a traceback."""
        for name, (default, spec) in table.items():
            try:
                self.declare_parameter(name, default, node_params.descriptor(name, default, spec))
            except (ParameterException, TypeError) as exc:   # out of range, wrong type, ...
                raise UserError(f"detector_node parameter {name}: {exc}") from None

    def _core_factory(self) -> tuple[Callable[[], Any], int]:
        core, reference = _core()
        from vbi_ros.dsp import sync
        sync.compile_kernels()       # a long-running process: the compiled per-sample kernels pay off
        cfg_cls = core.DetectorConfig
        from vbi_ros.detector.config import SECTIONS
        defaults = cfg_cls()
        table = {f.name: (getattr(defaults, f.name), node_params.core_spec(f.name)) for f in config_fields(cfg_cls)}
        # the alignment's thresholds and the confidence model's constants (DetectorConfig.align,
        # .confidence) as align.<name>, confidence.<name>
        for section in SECTIONS:
            values = getattr(defaults, section)
            table.update({f"{section}.{f.name}": (getattr(values, f.name), None)
                          for f in dataclasses.fields(values) if type(getattr(values, f.name)) in _SCALARS})
        names = list(table)
        self._core_names = set(names)
        self._declare(table)
        try:
            self.config = cfg_cls.from_dict({n: self.get_parameter(n).value for n in names})
        except ValueError as exc:
            raise UserError(f"detector_node parameters: {exc}") from None
        self.declare_parameter("vehicle_file", "", ParameterDescriptor(
            description="vehicle file (YAML, vbi_ros.vehicle_file): the half-car; wheelbase_m = its d1_m + d2_m",
            type=ParameterType.PARAMETER_STRING))
        self.config = with_vehicle_file(self.config, self.get_parameter("vehicle_file").value or "",
                                        "detector_node parameter vehicle_file")
        try:
            paths = list(self.get_parameter("references").value or [])
        except ParameterUninitializedException:
            paths = []
        if paths:
            references = reference.load_library([Path(p) for p in paths])
        else:
            references = []
            self.get_logger().warn("no references loaded (parameter 'references' is empty): no events")
        self.get_logger().info(f"{len(references)} reference(s) loaded"
                               + (f": {', '.join(r.bridge_id for r in references)}" if references else ""))
        logger = _LoggerAdapter(self.get_logger())
        # the current config (live parameter changes included) for every detector made later
        return (lambda: core.Detector(references, self.config, logger=logger)), len(references)

    def _typed_events(self, fmt: str, depth: int):
        """(format in effect, typed publisher or None, message class or None); typed events need
        vbi_ros_interfaces: without it the node falls back to JSON and says so once."""
        if fmt not in typed_events.FORMATS:
            raise UserError(f"detector_node parameter event_format must be one of {', '.join(typed_events.FORMATS)}, "
                            f"got {fmt!r}")
        if fmt == "json":
            return fmt, None, None
        cls = typed_events.bridge_event_type()
        if cls is None:
            self.get_logger().warn(f"event_format {fmt}: vbi_ros_interfaces is not installed (build it: "
                                   ".ci/build_interfaces); publishing the JSON line only")
            return "json", None, None
        return fmt, self.create_publisher(cls, typed_events.TYPED_TOPIC, qos.events_qos(depth)), cls

    def _publish_static_tf(self):
        """front_axle, rear_axle, gps relative to base_link on /tf_static, once (transient local)."""
        msg_cls = tf_frames.tf_message_type()
        if msg_cls is None:
            self.get_logger().warn("tf2_msgs is not installed (build it: .ci/build_interfaces): no /tf_static")
            return None
        from vbi_ros.params import VehicleParams
        vehicle = getattr(self.config, "vehicle", None) or VehicleParams()
        pub = self.create_publisher(msg_cls, tf_frames.TF_STATIC_TOPIC, tf_frames.tf_static_qos())
        pub.publish(tf_frames.static_transforms(msg_cls, vehicle, self.get_clock().now().to_msg()))
        return pub

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a parameter change (rclpy checked types, ranges and read_only already) and apply
        it: the core's through ``Detector.reconfigure`` (its reason when it refuses), the node's own
        from the next cycle."""
        core_changes = {p.name: p.value for p in params if p.name in getattr(self, "_core_names", ())}
        if core_changes and not hasattr(self.detector, "reconfigure"):
            return SetParametersResult(successful=False, reason="this detector takes no live changes")
        try:
            if core_changes:
                with self._core_lock:
                    self.config = self.detector.reconfigure(core_changes)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        for p in params:
            if p.name == "process_period_s":
                self._process_period = float(p.value)
                self._set_periods()
            elif p.name == "diagnostics_period_s":
                self._diag_period = float(p.value)
            elif p.name == "flush_after_silence_s":
                self.flush_after_silence_s = float(p.value)
            elif p.name == "silent_error_s":
                self.health.silent_error_s = float(p.value)
        if params:
            self.get_logger().info("parameters changed: " + ", ".join(f"{p.name}={p.value!r}" for p in params))
        return SetParametersResult(successful=True)

    def _make_callback(self, name: str):
        def callback(raw: bytes) -> None:
            self._append(name, [raw] + _drain(self._subs[name]))
        return callback

    def _append(self, name: str, msgs: list[bytes]) -> None:
        with self._lock:
            if self._first_arrival is None:
                self._first_arrival = time.monotonic()
            self._last_arrival[name] = time.monotonic()
            pending = self._pending[name]
            # lossless: never dropped here; the poller stops taking at the bound (one drain, at most the
            # middleware's history, may overshoot it)
            if not self.lossless and len(pending) + len(msgs) > self._max_pending:
                self.overflow_dropped += len(msgs)
                return
            pending.extend(msgs)

    # -- worker thread --------------------------------------------------------------------------
    def start_worker(self) -> None:
        """Decode/detect/publish in a thread of its own, so the executor only drains DDS queues
        and a slow alignment never leaves samples waiting in the (bounded) reader history."""
        self._stop.clear()
        self._worker = threading.Thread(target=self._work, name="detector-worker", daemon=True)
        self._worker.start()
        if self.input_group is not None:
            # its own thread: a long alignment in the worker must not stop the queues being emptied
            self._poller = threading.Thread(target=self._poll_loop, name="detector-poller", daemon=True)
            self._poller.start()

    def destroy_node(self) -> None:
        self.stop_worker()
        super().destroy_node()

    def poll_inputs(self) -> None:
        """Take everything waiting in the input subscriptions' queues (poll mode). Lossless: a topic
        whose pending list is full is not taken (back-pressure: its reliable keep-all queue fills and
        the publisher waits), so the backlog is bounded by max_pending_messages + the middleware's
        history, and nothing is dropped."""
        with self._take_lock:          # the poller and (near a decision) the worker
            for name, sub in self._subs.items():
                if self.lossless:
                    with self._lock:
                        full = len(self._pending[name]) >= self._max_pending
                    if full:
                        self.held_back += 1
                        continue
                got_all = _drain(sub)
                if got_all:
                    self._append(name, got_all)

    def _set_periods(self) -> None:
        """The worker's period near a decision (``_poll_period``, 10 ms: it then takes the queues
        itself) and the poller's (``_idle_poll_period``). Best effort, the poller only keeps the
        keep-last queues from overflowing while the worker is busy, so it wakes at most every
        ``IDLE_POLL_S`` and at least twice per IMU queue depth at 1 kHz (a depth of 20 needs
        10 ms); each wake-up costs four takes that find nothing new (about 2 % of a core at
        10 ms). Lossless, the poller paces the reliable keep-all queues (the publisher waits on
        them), so it stays at 10 ms: at 50 ms a fast playback fills them past Fast DDS's
        5 000-sample history and one drain overshoots ``max_pending_messages`` by more than it."""
        self._poll_period = min(0.01, self._process_period)
        idle = self._poll_period if self.lossless else min(IDLE_POLL_S, self._process_period,
                                                            0.5 * self._imu_depth / 1000.0)
        self._idle_poll_period = max(self._poll_period, idle)

    def _poll_loop(self) -> None:
        while not self._stop.wait(self._idle_poll_period):
            try:
                self.poll_inputs()
            except Exception as exc:  # e.g. the context shut down under us
                if not self.context.ok():
                    return
                self.get_logger().error(f"taking input failed: {type(exc).__name__}: {exc}")

    def stop_worker(self) -> None:
        self._stop.set()
        if self._poller is not None:
            self._poller.join(timeout=5.0)
            self._poller = None
        if self._worker is not None:
            self._worker.join(timeout=10.0)
            self._worker = None

    def _period_s(self) -> float:
        """The worker's period: ``process_period_s``, or the poll period while a pass is within
        ``HOT_M`` of its decision point (the event then leaves within ~10 ms of the data that
        completes its window, not up to a whole period later)."""
        due = getattr(self.detector, "next_decision_in_m", None)
        try:
            near = due is not None and (d := due()) is not None and d <= HOT_M
        except Exception:  # noqa: BLE001 - a period hint must never stop the worker
            near = False
        return self._poll_period if near else self._process_period

    def _work(self) -> None:
        next_diag = time.monotonic() + self._diag_period
        period = self._process_period
        while not self._stop.wait(period):
            try:
                if period < self._process_period and self.input_group is not None:
                    self.poll_inputs()        # take what arrived now rather than at the poller's next turn
                self.process()
                period = self._period_s()
                if time.monotonic() >= next_diag:
                    next_diag += self._diag_period
                    self.publish_diagnostics()
            except Exception as exc:  # a bug in a pass must not kill the node: log, drop, go on
                import traceback
                self.get_logger().error(f"processing failed ({type(exc).__name__}: {exc}); dropping the pass\n"
                                        + traceback.format_exc())
                self._restart_detector(f"processing error {type(exc).__name__}")

    # -- processing -------------------------------------------------------------------------------
    def process(self) -> None:
        """Decode what arrived, check for breaks, feed the core, publish its events."""
        with self._core_lock:
            self._process()

    def _process(self) -> None:
        with self._lock:
            idle = not any(self._pending.values())
        if idle:
            if (self._fed_since_flush and self.flush_after_silence_s > 0
                    and time.monotonic() - self._last_input_mono > self.flush_after_silence_s):
                self._fed_since_flush = False
                self.get_logger().info(f"no input for {self.flush_after_silence_s:g} s: end of drive, flushing")
                self.finish()
                self.detector = self._factory()
                for mon in self.monitors.values():
                    mon.reset()
            return
        self._last_input_mono = time.monotonic()
        self._fed_since_flush = True
        with self._lock:
            arrival = self._first_arrival
            self._first_arrival = None
            taken = {name: self._pending[name] for name in _STREAMS}
            self._pending = {name: [] for name in _STREAMS}
        batches = {}
        for name in _STREAMS:
            raw = taken[name]
            # the callbacks hold the old list object: rebind them to the new one
            batches[name] = decode_batch(_STREAMS[name].kind, raw) if raw else None
        # breaks in the streams (a restarted publisher: stamps or odometer jumping back, long holes)
        # are the core's to handle, exactly as offline: it ends the stream, decides complete passes,
        # drops the others with a logged reason and starts afresh (DetectorConfig.break_*)
        for dec in batches.values():
            if dec is not None:
                self.decode_rejected += dec.n_rejected
        events = []
        t_compute = time.monotonic()
        for name in ("odom", "gps", "front", "rear"):
            dec = batches[name]
            if dec is None or len(dec) == 0:
                continue
            mon = self.monitors[name]
            if name in ("front", "rear"):
                acc = dec.values["acc_z_mps2"]
                mon.account(dec.stamp_ns, acc)
                events += self.detector.feed_imu(name, dec.stamp_ns, acc)
            elif name == "odom":
                mon.account(dec.stamp_ns, dec.values["distance_m"], distance_m=dec.values["distance_m"])
                events += self.detector.feed_odom(dec.stamp_ns, dec.values["distance_m"], dec.values["speed_mps"])
            else:
                lat, lon = dec.values["latitude_deg"], dec.values["longitude_deg"]
                nofix = np.asarray(dec.values["status"]) < 0      # NavSatStatus.STATUS_NO_FIX
                if nofix.any():
                    lat, lon = np.where(nofix, np.nan, lat), np.where(nofix, np.nan, lon)
                mon.account(dec.stamp_ns, lat)
                events += self.detector.feed_gps(dec.stamp_ns, lat, lon)
            self.newest_stamp_ns = max(self.newest_stamp_ns, int(dec.stamp_ns.max()))
        self.last_compute_s = time.monotonic() - t_compute
        for event in events:
            self._publish_event(event, arrival)
        if events and hasattr(self.detector, "run_deferred"):
            self.detector.run_deferred()      # off the decision path: after the events are out

    def _restart_detector(self, reason: str) -> None:
        self.detector_restarts += 1
        self.last_restart_reason = reason
        self.get_logger().warn(f"{reason}: dropping the pass in progress, restarting the detector")
        for mon in self.monitors.values():
            mon.reset()
        self.detector = self._factory()

    def _publish_event(self, event, arrival: float | None) -> None:
        line = event.to_json()
        if self.event_format in ("json", "both"):
            self.events_pub.publish(String(data=line))
        if self.typed_pub is not None:
            self.typed_pub.publish(typed_events.to_message(self._typed_cls, event))
        now_mono, now_wall = time.monotonic(), time.time_ns()
        self.events_published += 1
        self.last_latency_s = (now_mono - arrival) if arrival is not None else math.nan
        self.last_stamp_latency_s = (now_wall - self.newest_stamp_ns) / 1e9
        if arrival is not None and len(self.latencies_s) < 10_000:
            self.latencies_s.append(self.last_latency_s)
        score = getattr(event, "score", None)
        if score is not None:
            self.last_score = float(score)
        self.get_logger().info(f"event: {line}")
        if arrival is None:   # decided by the flush at the end of the drive, not by arriving data
            self.get_logger().info("event decided at the flush (end of input): no arrival latency")
        else:
            self.get_logger().info(f"event latency {self.last_latency_s:.3f} s (arrival of the data that "
                                   f"completed the window -> publication; detection compute "
                                   f"{self.last_compute_s:.3f} s)")

    def finish(self) -> list:
        """End of input (shutdown): flush the core and publish what it still had."""
        events = self.detector.flush()
        for e in events:
            self._publish_event(e, None)
        return events

    # -- diagnostics ----------------------------------------------------------------------------
    def diagnostics_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, mon in self.monitors.items():
            for k, v in mon.as_dict().items():
                out[f"{name}.{k}"] = v
        out.update({"references_loaded": self.references_loaded, "events_published": self.events_published,
                    "event_format": self.event_format, "tf_static": self.tf_pub is not None,
                    "detector_restarts": self.detector_restarts, "last_restart_reason": self.last_restart_reason,
                    "decode_rejected": self.decode_rejected, "overflow_dropped": self.overflow_dropped,
                    "lossless": self.lossless, "held_back": self.held_back,
                    "pending_messages": sum(len(v) for v in self._pending.values()), "last_score": self.last_score,
                    "last_event_latency_s": self.last_latency_s, "last_event_compute_s": self.last_compute_s,
                    "last_event_stamp_latency_s": self.last_stamp_latency_s})
        try:
            core_diag = self.detector.diagnostics()
        except Exception as exc:  # diagnostics must never take the node down
            core_diag = {"error": repr(exc)}
        for k, v in _flatten(core_diag).items():
            out[f"core.{k}"] = v
        if "core.last_score" in out and not math.isfinite(float(out["last_score"])):
            try:
                out["last_score"] = float(out["core.last_score"])
            except (TypeError, ValueError):
                pass
        return out

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        window = now - self._diag_t
        self._diag_t = now
        for mon in self.monitors.values():
            mon.close_window(window)
        values = self.diagnostics_dict()
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: bridge detector"
        status.hardware_id = self.get_fully_qualified_name()
        with self._lock:
            silent = {k: (None if t is None else now - t) for k, t in self._last_arrival.items()}
        level, status.message = self.health.assess(values, silent, self.references_loaded)
        status.level = bytes([level])
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        self.diag_pub.publish(msg)


class _LoggerAdapter:
    """Python-logging-like methods over an rclpy logger (the core logs reasons through it)."""

    def __init__(self, logger) -> None:
        self._l = logger

    def info(self, msg, *args) -> None:
        self._l.info(str(msg) % args if args else str(msg))

    def warning(self, msg, *args) -> None:
        self._l.warn(str(msg) % args if args else str(msg))

    warn = warning

    def debug(self, msg, *args) -> None:
        self._l.debug(str(msg) % args if args else str(msg))

    def error(self, msg, *args) -> None:
        self._l.error(str(msg) % args if args else str(msg))


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix.rstrip("."): d} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return json.dumps(np.asarray(v).tolist())
    return str(v)


def main(args: list[str] | None = None) -> int:
    """Run the node; SIGINT/SIGTERM flush the core, publish its last events and exit 0."""
    import signal
    import threading

    from rclpy.signals import SignalHandlerOptions

    from vbi_ros._scipy_startup import skip_docstring_notes
    skip_docstring_notes()      # before the warm-up imports scipy.signal: ~0.3 s of the start-up
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = executor = spinner = None
    code = 0
    try:
        node = DetectorNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = spin_in_thread(executor)
        node.start_worker()
        while not stop.is_set() and rclpy.ok() and spinner.is_alive():
            stop.wait(0.2)
        node.stop_worker()
        if stop.is_set() and rclpy.ok():
            executor.shutdown(timeout_sec=2.0)   # the spin thread returns; nothing runs concurrently now
            spinner.join(timeout=2.0)
            if node.input_group is not None:
                node.poll_inputs()
            node.process()
            if node.finish():
                time.sleep(0.3)                  # let reliable subscribers fetch the last events
            node.get_logger().info("shutting down (signal)")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except UserError as exc:
        print(f"detector_node: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        shutdown(executor, spinner, [node])
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


if __name__ == "__main__":
    sys.exit(main())
