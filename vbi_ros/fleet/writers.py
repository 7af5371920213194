"""Merged fleet outputs for telematics back ends: events.parquet and events.geojson (RFC 7946).

Both are rebuilt from the per-bag results and written atomically.
"""
from __future__ import annotations

import datetime as _dt
import io
import json
import math
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from vbi_ros.fleet.ledger import atomic_write_bytes

# (column, arrow type). One row per event; null where a bag did not provide a value.
EVENT_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("vehicle_id", pa.string()),
    ("trip", pa.string()),
    ("bag_hash", pa.string()),
    ("bridge_id", pa.string()),
    ("event", pa.string()),
    ("stamp_ns", pa.int64()),
    ("time_iso", pa.string()),
    ("odom_m", pa.float64()),
    ("latitude", pa.float64()),
    ("longitude", pa.float64()),
    ("score", pa.float64()),
    ("method", pa.string()),
    ("gps_offset_m", pa.float64()),
    ("event_id", pa.string()),
    ("speed_mps", pa.float64()),
    ("pass_id", pa.string()),
    ("ends_source", pa.string()),
    ("peak_frequency_hz", pa.float64()),   # exit events carrying a bridge indicator
    ("truth_chainage_m", pa.float64()),    # evaluation only: true front-axle chainage at stamp_ns
)
EVENT_SCHEMA = pa.schema([pa.field(n, t) for n, t in EVENT_COLUMNS])


def iso_utc(stamp_ns: int | None) -> str | None:
    """ISO 8601 UTC time of a ROS stamp (ns since the epoch), microsecond precision."""
    if stamp_ns is None:
        return None
    s, ns = divmod(int(stamp_ns), 1_000_000_000)
    t = _dt.datetime.fromtimestamp(s, tz=_dt.timezone.utc) + _dt.timedelta(microseconds=ns // 1000)
    return t.isoformat().replace("+00:00", "Z")


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def event_row(event: dict) -> dict:
    """One parquet row from a stored event record (missing fields -> null)."""
    row = {name: _clean(event.get(name)) for name, _ in EVENT_COLUMNS}
    if row["time_iso"] is None and row["stamp_ns"] is not None:
        row["time_iso"] = iso_utc(row["stamp_ns"])
    ind = event.get("indicator")
    if row["peak_frequency_hz"] is None and isinstance(ind, dict) and ind.get("ok"):
        row["peak_frequency_hz"] = _clean(ind.get("peak_frequency_hz"))
    return row


def write_events_parquet(events: Iterable[dict], path: str | Path) -> int:
    """Write ``events.parquet`` (schema :data:`EVENT_SCHEMA`); returns the number of rows."""
    rows = [event_row(e) for e in events]
    table = pa.Table.from_pylist(rows, schema=EVENT_SCHEMA)
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    atomic_write_bytes(Path(path), buf.getvalue())
    return len(rows)


def events_feature_collection(events: Iterable[dict]) -> dict:
    """RFC 7946 FeatureCollection of Points ([lon, lat], WGS 84); properties = the event fields.

    Events without a finite position are left out (they are still in events.parquet)."""
    features = []
    for e in events:
        row = event_row(e)
        lat, lon = row["latitude"], row["longitude"]
        if lat is None or lon is None:
            continue
        props = {k: v for k, v in row.items() if k not in ("latitude", "longitude")}
        features.append({"type": "Feature",
                         "geometry": {"type": "Point", "coordinates": [float(lon), float(lat)]},
                         "properties": props})
    return {"type": "FeatureCollection", "features": features}


def write_events_geojson(events: Iterable[dict], path: str | Path) -> int:
    fc = events_feature_collection(events)
    atomic_write_bytes(Path(path), json.dumps(fc, allow_nan=False).encode("utf-8"))
    return len(fc["features"])
