"""Detector parameters (one frozen dataclass; the ROS node and the CLI build it)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields

from vbi_ros.alignment.params import AlignParams
from vbi_ros.detector.confidence import ConfidenceConfig
from vbi_ros.params import GRAVITY_MPS2, VehicleParams
from vbi_ros.validation import require_non_negative, require_positive


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of :class:`vbi_ros.detector.core.Detector`; SI units in the names.

    Geometry: ``wheelbase_m`` (front to rear axle), ``step_m`` (distance grid).
    Search: a referenced bridge is looked for when GPS puts the vehicle within ``search_m`` of
    it (consumer GNSS errors reach 10-40 m, plus speed x fix lag; 45 m covers +-40 m offsets);
    the alignment first searches +- ``search_narrow_m`` (the usual GPS error; fewer rivals) and
    widens to ``search_m`` only when that finds nothing convincing (0 = always ``search_m``); the window handed to the alignment extends
    ``context_m`` further on both sides (road fingerprint context). When no fix lands in that
    search region (a dropout, 1 Hz fixes at speed), the last fix within ``approach_m`` before it
    dead-reckons the entry by the odometer (a fix within ``approach_m`` after the region, while
    the window is still undecided, may refine it); 0 = only fixes in the region open a pass.
    Robustness: IMU stamp gaps > ``max_imu_gap_s`` split the signal (never interpolated);
    a NaN run longer than ``max_window_gap_m`` inside the signature window rejects the pass;
    GPS silent for ``gps_dropout_timeout_s`` (in data time) lets the detector proceed without it;
    ``stuck_samples`` > 0 drops readings of a stuck sensor (runs of identical values longer than
    that; 0 = off, noise-free simulations repeat values), ``saturation_mps2`` > 0 drops
    readings at or beyond the sensor's range (|specific force|, gravity included).
    ``correct_wheelbase_lag``: when the front/rear correlation on the road before the bridge
    shows the wheelbase shift off by r (odometer scale error x wheelbase), re-shift the rear
    by r in the window handed to the alignment.
    ``adopt_measured_wheelbase``: when the vehicle check (:mod:`.vehicle_check`) finds, on the road
    before and after a bridge, a wheelbase that differs from ``wheelbase_m`` by more than 2 %,
    the alignment synchronises the front and rear with the measured one instead (the ring keeps
    ``wheelbase_m``; the window's rear is re-shifted by the difference, the reference's likewise)
    and the events' uncertainty carries ``confidence.adopted_wheelbase_sigma_m``; False keeps
    ``wheelbase_m`` and widens the uncertainty by the mismatch instead (issue 14: a detector
    not told the vehicle).
    Stream breaks (a sensor or clock restarted; 0 turns a rule off): a stream's stamps going
    back by more than ``break_backjump_s``, an IMU or odometry hole longer than ``break_gap_s``
    (GPS dropouts are not breaks), the odometer going back by more than ``break_odom_drop_m``
    end the current stream: its passes are decided if complete, else dropped with a counted
    reason, and a fresh stream starts. After a back-jump, the other streams' samples go to the
    old stream until they jump back themselves, or for at most ``break_catchup_s`` of their stamps.
    After a break forward in time at stamp T (an odometer reset, a hole), the other streams'
    samples stamped before T go to the old stream, until each reaches T or another stream is
    ``break_wait_s`` past it (more than the offline feed's 20 s slices).
    A back-jump counts once ``break_confirm_samples`` samples stay on the new clock (fewer late
    samples are out-of-order drops).
    """

    vehicle_id: str = "vehicle"
    wheelbase_m: float = 3.75
    step_m: float = 0.01
    gravity_mps2: float = GRAVITY_MPS2
    search_m: float = 45.0
    search_narrow_m: float = 30.0
    context_m: float = 20.0
    min_score: float = 0.5
    align_method: str = "auto"
    max_imu_gap_s: float = 0.005
    max_odom_gap_s: float = 0.5
    max_window_gap_m: float = 0.2
    gps_dropout_timeout_s: float = 5.0
    max_cross_track_m: float = 50.0
    approach_m: float = 250.0
    flush_min_after_m: float = 5.0
    min_speed_mps: float = 0.5
    stuck_samples: int = 0
    correct_wheelbase_lag: bool = True
    adopt_measured_wheelbase: bool = True
    saturation_mps2: float = 0.0
    break_backjump_s: float = 0.5
    break_gap_s: float = 2.0
    break_odom_drop_m: float = 1.0
    break_catchup_s: float = 5.0
    break_wait_s: float = 30.0
    break_confirm_samples: int = 16
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    align: AlignParams = field(default_factory=AlignParams)
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid field."""
        require_positive(self, "detector", ("wheelbase_m", "step_m", "search_m", "max_imu_gap_s",
                                            "max_odom_gap_s", "gps_dropout_timeout_s", "max_cross_track_m"))
        require_non_negative(self, "detector", ("context_m", "max_window_gap_m", "flush_min_after_m",
                                                "min_speed_mps", "approach_m", "search_narrow_m", "stuck_samples", "saturation_mps2",
                                                "break_backjump_s", "break_gap_s", "break_odom_drop_m",
                                                "break_catchup_s", "break_wait_s", "break_confirm_samples"))
        if not (0.0 <= self.min_score <= 1.0):
            raise ValueError(f"detector.min_score must be in [0, 1], got {self.min_score!r}")
        if self.step_m > 0.1:
            raise ValueError(f"detector.step_m must be <= 0.1 m, got {self.step_m!r}")
        if not self.vehicle_id or not isinstance(self.vehicle_id, str):
            raise ValueError(f"detector.vehicle_id must be a non-empty string, got {self.vehicle_id!r}")
        self.confidence.validate()

    @classmethod
    def from_dict(cls, values: dict) -> "DetectorConfig":
        """Build from a mapping (YAML/ROS parameters); unknown keys are an error. The alignment's
        thresholds and the confidence model's constants come as nested ``align`` / ``confidence``
        mappings or as flat ``align.<name>`` / ``confidence.<name>`` keys."""
        values = dict(values)
        sections = {name: _section(values, name, kind) for name, kind in SECTIONS.items()}
        known = {f.name for f in fields(cls)} - {"vehicle", *SECTIONS}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown detector parameter(s): {', '.join(unknown)}")
        cfg = cls(**values, **sections)
        cfg.validate()
        return cfg


SECTIONS = {"align": AlignParams, "confidence": ConfidenceConfig}


def _section(values: dict, name: str, kind: type):
    """Pop the ``name`` section (a nested mapping and/or ``name.<field>`` keys) from ``values`` as
    a ``kind`` dataclass over its defaults; unknown fields and wrong types are a ValueError."""
    items = dict(values.pop(name, None) or {})
    for k in [k for k in values if k.startswith(f"{name}.")]:
        items[k[len(name) + 1:]] = values.pop(k)
    bad = sorted(set(items) - {f.name for f in fields(kind)})
    if bad:
        raise ValueError(f"unknown {name} parameter(s): {', '.join(bad)}")
    defaults = kind()
    for k, v in items.items():
        want = type(getattr(defaults, k))
        if want is float and isinstance(v, int) and not isinstance(v, bool):
            items[k] = float(v)
        elif not isinstance(v, want) or (want is not bool and isinstance(v, bool)):
            raise ValueError(f"detector.{name}.{k} must be {want.__name__}, got {v!r}")
    return dataclasses.replace(defaults, **items)


def load_detector_config(path) -> DetectorConfig:
    """A :class:`DetectorConfig` from a YAML file: the node's parameters file
    (``vbi_ros/config/detector.yaml``: ``<node>: ros__parameters: {...}``, whose keys that are not
    detector fields are the node's own and ignored) or a plain mapping of detector fields (unknown
    keys refused). The alignment's thresholds go in an ``align:`` section, the confidence model's
    constants in a ``confidence:`` one. ValueError naming the
    problem."""
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping of detector parameters")
    ros = [v["ros__parameters"] for v in doc.values() if isinstance(v, dict) and "ros__parameters" in v]
    if ros:
        known = {f.name for f in fields(DetectorConfig)}
        doc = {k: v for k, v in (ros[0] or {}).items()
               if k in known or k.split(".", 1)[0] in SECTIONS}
    doc = {k: v for k, v in doc.items() if k != "topics"}   # the topic map (vbi_ros.contract.TopicMap)
    try:
        return DetectorConfig.from_dict(doc)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None
