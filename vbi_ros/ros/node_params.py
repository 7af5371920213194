"""detector_node's parameters: one table of descriptors (description, range, ``read_only``).

Ranges are enforced by rclpy itself on every set (the result says which range was broken);
``read_only`` ones are fixed at start-up (``--params-file`` / ``-p``) because changing them would
need a new detector (grid, vehicle, wheelbase, queues). The ``live`` ones are applied while the
node runs: the detection core's through :meth:`vbi_ros.detector.core.Detector.reconfigure` (which
validates the whole new DetectorConfig and gives a reason when it refuses), the node's own from the
next worker cycle.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)

from vbi_ros.ros import qos

_PTYPE = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``bounds`` (inclusive, None = no range) and whether it may change live."""

    text: str
    bounds: tuple[float, float] | None = None
    live: bool = False


# DetectorConfig fields (``detector_node`` parameter = field name). A field not listed here (added
# to DetectorConfig later) becomes a read-only parameter without a range.
CORE_PARAMS: dict[str, ParamSpec] = {
    "vehicle_id": ParamSpec("vehicle id written into every event"),
    "wheelbase_m": ParamSpec("front to rear axle distance, m (the references' vehicle)", (0.5, 30.0)),
    "step_m": ParamSpec("distance grid, m (the references' grid)", (0.001, 0.1)),
    "gravity_mps2": ParamSpec("gravity removed from the IMU specific force, m/s^2", (9.7, 9.9)),
    "search_m": ParamSpec("GPS distance within which a referenced bridge is looked for, m", (1.0, 500.0), True),
    "search_narrow_m": ParamSpec("first, narrower alignment search, m (0 = always search_m)", (0.0, 500.0), True),
    "context_m": ParamSpec("road context on both sides of the alignment window, m", (0.0, 200.0), True),
    "min_score": ParamSpec("no event below this alignment score", (0.0, 1.0), True),
    "align_method": ParamSpec("alignment method (auto or a method registered in vbi_ros.alignment)"),
    "max_imu_gap_s": ParamSpec("IMU stamp gap that splits the signal, s", (1e-4, 1.0)),
    "max_odom_gap_s": ParamSpec("odometry stamp gap that splits the signal, s", (0.01, 10.0)),
    "max_window_gap_m": ParamSpec("longest NaN run accepted in a signature window, m", (0.0, 10.0), True),
    "gps_dropout_timeout_s": ParamSpec("GPS silent this long (data time): proceed without it, s",
                                       (0.1, 600.0), True),
    "max_cross_track_m": ParamSpec("fixes farther than this from a bridge's road are ignored, m",
                                   (1.0, 1000.0), True),
    "approach_m": ParamSpec("dead-reckon the entry from fixes this far before the region, m", (0.0, 5000.0), True),
    "flush_min_after_m": ParamSpec("road needed after a bridge to decide it at the end of a drive, m",
                                   (0.0, 100.0), True),
    "min_speed_mps": ParamSpec("below this the vehicle counts as standing still, m/s", (0.0, 50.0), True),
    "stuck_samples": ParamSpec("drop runs of identical IMU readings longer than this (0 = off)", (0, 100_000)),
    "correct_wheelbase_lag": ParamSpec("re-shift the rear axle by the measured wheelbase lag residual",
                                       None, True),
    "adopt_measured_wheelbase": ParamSpec("synchronise with the wheelbase the axles show on the road when it "
                                          "differs from wheelbase_m by more than 2 %", None, True),
    "saturation_mps2": ParamSpec("drop IMU readings at or beyond this |specific force| (0 = off), m/s^2",
                                 (0.0, 1000.0)),
    "break_backjump_s": ParamSpec("stamps going back more than this break the stream, s (0 = off)",
                                  (0.0, 60.0), True),
    "break_gap_s": ParamSpec("an IMU/odometry hole longer than this breaks the stream, s (0 = off)",
                             (0.0, 600.0), True),
    "break_odom_drop_m": ParamSpec("the odometer going back more than this breaks the stream, m (0 = off)",
                                   (0.0, 1000.0), True),
    "break_catchup_s": ParamSpec("after a back-jump, other streams stay on the old clock at most this long, s",
                                 (0.0, 600.0), True),
    "break_wait_s": ParamSpec("after an odometer reset or a hole at T, wait this long past T for the "
                              "other streams' samples before T, s", (0.0, 600.0), True),
    "break_confirm_samples": ParamSpec("samples on the new clock that confirm a back-jump", (0, 100_000), True),
}

# the node's own parameters: (default, spec)
NODE_PARAMS: dict[str, tuple[Any, ParamSpec]] = {
    "imu_queue_depth": (qos.IMU_DEPTH, ParamSpec("IMU subscription depth (1 kHz: 0.1-1 s of samples)",
                                                 (1, 100_000))),
    "odom_queue_depth": (qos.ODOM_DEPTH, ParamSpec("odometry subscription depth", (1, 100_000))),
    "gps_queue_depth": (qos.GPS_DEPTH, ParamSpec("GPS subscription depth", (1, 100_000))),
    "events_depth": (qos.EVENTS_DEPTH, ParamSpec("bridge_events history kept for late subscribers", (1, 100_000))),
    "event_format": ("both", ParamSpec("bridge_events as: json (std_msgs/String), typed "
                                       "(vbi_ros_interfaces/BridgeEvent on bridge_events_typed) or both")),
    "process_period_s": (0.2, ParamSpec("decode + detect period away from a pass decision, s (within 10 m of "
                                        "one the worker runs at the 10 ms poll period)", (0.001, 1.0), True)),
    "input_mode": ("poll", ParamSpec("poll: the worker takes bursts from the middleware queues; "
                                     "callback: executor callbacks drain them")),
    "lossless": (False, ParamSpec("reliable + keep-all input subscriptions (with a lossless publisher, e.g. "
                                  "sim_node lossless:=true): a full queue makes the publisher wait instead of "
                                  "dropping; for playback and tests, not for a vehicle's sensors")),
    "max_pending_messages": (20_000, ParamSpec("messages waiting for the worker per topic before new ones "
                                                "are dropped (counted; lossless: left in the middleware "
                                                "queue, so the publisher waits)", (1000, 100_000_000))),
    "diagnostics_period_s": (1.0, ParamSpec("/diagnostics period, s", (0.1, 60.0), True)),
    "flush_after_silence_s": (2.0, ParamSpec("no input for this long = end of the drive: flush the core "
                                             "(0 = never), s", (0.0, 3600.0), True)),
    "silent_error_s": (1.0, ParamSpec("/diagnostics ERROR when an input that was flowing is silent this long "
                                      "while others still flow, s", (0.05, 3600.0), True)),
    "publish_tf": (True, ParamSpec("publish the sensor frames (front_axle, rear_axle, gps) relative to "
                                   "base_link on /tf_static")),
}


def descriptor(name: str, value: Any, spec: ParamSpec | None) -> ParameterDescriptor:
    """The ROS descriptor of a parameter whose default is ``value``."""
    spec = spec or ParamSpec("detection core parameter (fixed at start-up)")
    ptype = _PTYPE.get(type(value), ParameterType.PARAMETER_NOT_SET)
    d = ParameterDescriptor(name=name, type=ptype, read_only=not spec.live,
                            description=spec.text + ("" if spec.live else " [read-only: set at start-up]"))
    if spec.bounds is not None:
        lo, hi = spec.bounds
        if ptype == ParameterType.PARAMETER_INTEGER:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif ptype == ParameterType.PARAMETER_DOUBLE:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def core_spec(name: str) -> ParamSpec | None:
    return CORE_PARAMS.get(name)
