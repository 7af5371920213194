"""Bridge events: the one JSON line of ``vbi-ros detect``, the ROS topic and telematics.

Schema ``vbi_ros/bridge_event/1`` (one JSON object per line)::

    {"schema": "vbi_ros/bridge_event/1", "bridge_id": str, "event": "entry"|"exit",
     "stamp_ns": int (time the FRONT axle crossed that end), "odom_m": float (odometer there),
     "latitude": float, "longitude": float (the reference's surveyed coordinates of that end),
     "score": float in [0, 1] (the probability that the end is within 0.3 m, calibrated on the
     envelope suite), "method": str, "gps_offset_m": float (true minus GPS-predicted
     position along the road), "event_id": str (uuid5 of vehicle/bridge/end/stamp),
     "vehicle_id": str, "speed_mps": float, "ends_source": str, "pass_id": str,
     "uncertainty_m": float (1-sigma of that end's position, m; absent in older events),
     "indicator": {...} (exit events only, when computed: ``vbi_ros.dsp.indicators.bridge_indicators``
     on the aligned on-bridge stretch; the key is omitted when absent, null is read as absent)}
"""
from __future__ import annotations

import json
import math
import uuid
from dataclasses import asdict, dataclass, fields

import numpy as np

SCHEMA = "vbi_ros/bridge_event/1"
_NAMESPACE = uuid.UUID("6f1c1d2e-6a0b-5b8e-9a57-7662692d726f")


def event_uuid(vehicle_id: str, bridge_id: str, event: str, stamp_ns: int) -> str:
    """Stable id: the same pass seen twice (live and offline) gets the same id."""
    return str(uuid.uuid5(_NAMESPACE, f"{vehicle_id}/{bridge_id}/{event}/{int(stamp_ns)}"))


@dataclass(frozen=True)
class BridgeEvent:
    bridge_id: str
    event: str
    stamp_ns: int
    odom_m: float
    latitude: float
    longitude: float
    score: float
    method: str
    gps_offset_m: float
    vehicle_id: str = "vehicle"
    speed_mps: float = float("nan")
    ends_source: str = ""
    pass_id: str = ""
    event_id: str = ""
    schema: str = SCHEMA
    indicator: dict | None = None
    uncertainty_m: float = float("nan")    # 1-sigma of this end's position (m), issue 14

    def __post_init__(self) -> None:
        if self.event not in ("entry", "exit"):
            raise ValueError(f"BridgeEvent.event must be 'entry' or 'exit', got {self.event!r}")
        if self.indicator is not None and not isinstance(self.indicator, dict):
            raise ValueError(f"BridgeEvent.indicator must be a dict or None, got {type(self.indicator).__name__}")
        if not self.event_id:
            object.__setattr__(self, "event_id",
                               event_uuid(self.vehicle_id, self.bridge_id, self.event, self.stamp_ns))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["stamp_ns"] = int(d["stamp_ns"])
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None                  # JSON has no NaN
        if d["indicator"] is None:
            del d["indicator"]
        else:
            d["indicator"] = _json_safe(d["indicator"])
        return d

    def to_json(self) -> str:
        """One line of JSON (keys in a fixed order, no NaN)."""
        d = self.to_dict()
        order = ["schema", "bridge_id", "event", "stamp_ns", "odom_m", "latitude", "longitude",
                 "score", "method", "gps_offset_m", "event_id", "vehicle_id", "speed_mps",
                 "ends_source", "pass_id", "uncertainty_m", "indicator"]
        return json.dumps({k: d[k] for k in order if k in d}, separators=(", ", ": "), allow_nan=False)

    @classmethod
    def from_json(cls, line: str) -> "BridgeEvent":
        """Parse one line; ``ValueError`` naming the problem on a bad line or schema."""
        try:
            d = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not a JSON bridge event: {exc}") from None
        if not isinstance(d, dict):
            raise ValueError("bridge event JSON must be an object")
        if d.get("schema") != SCHEMA:
            raise ValueError(f"unknown bridge event schema {d.get('schema')!r} (expected {SCHEMA})")
        names = {f.name for f in fields(cls)}
        missing = [n for n in ("bridge_id", "event", "stamp_ns", "odom_m", "latitude", "longitude",
                               "score", "method", "gps_offset_m") if n not in d]
        if missing:
            raise ValueError(f"bridge event lacks field(s): {', '.join(missing)}")
        kw = {k: v for k, v in d.items() if k in names}
        for k in ("odom_m", "latitude", "longitude", "score", "gps_offset_m", "speed_mps", "uncertainty_m"):
            if k in kw:
                kw[k] = float("nan") if kw[k] is None else float(kw[k])
        kw["stamp_ns"] = int(kw["stamp_ns"])
        if kw.get("indicator") is not None and not isinstance(kw["indicator"], dict):
            raise ValueError(f"bridge event indicator must be an object or null, got "
                             f"{type(kw['indicator']).__name__}")
        return cls(**kw)


def _json_safe(v):
    """Nested copy with non-finite floats as None and numpy scalars as Python numbers."""
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return _json_safe(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_jsonl(events, stream) -> int:
    n = 0
    for ev in events:
        stream.write(ev.to_json() + "\n")
        n += 1
    return n


def read_jsonl(path) -> list[BridgeEvent]:
    out = []
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, 1):
            if line.strip():
                try:
                    out.append(BridgeEvent.from_json(line))
                except ValueError as exc:
                    raise ValueError(f"{path}:{i}: {exc}") from None
    return out
