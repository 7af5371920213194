"""Merged fleet outputs for telematics back ends: events.parquet and events.geojson (RFC 7946).

``events.parquet``: one row per event, every column in :data:`EVENT_COLUMNS` (type and meaning;
the README's table is this list), ``time`` as ``timestamp[ns, UTC]`` so SQL engines group by day
(``date_trunc('day', time)``), the column descriptions and the producer in the schema metadata.
``events_by_date/date=YYYY-MM-DD/events.parquet``: the same rows partitioned by UTC date (hive
layout; ``read_parquet('events_by_date/*/*.parquet', hive_partitioning=true)``).
``events.geojson``: Features with ``id`` = ``event_id``, coordinates rounded to 1e-7 degree (1 cm).
All are rebuilt from the per-bag results and written atomically.
"""
from __future__ import annotations

import datetime as _dt
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from vbi_ros.fleet.ledger import atomic_write_bytes

# (column, arrow type, meaning). One row per event; null where a bag did not provide a value.
EVENT_COLUMNS: tuple[tuple[str, pa.DataType, str], ...] = (
    ("vehicle_id", pa.string(), "vehicle (the directory holding the bag, or the bag's custom_data)"),
    ("trip", pa.string(), "trip name (the bag's directory name)"),
    ("bag_hash", pa.string(), "SHA-256 of the bag's MCAP bytes (the fleet run's key)"),
    ("bridge_id", pa.string(), "bridge of the reference signature that matched"),
    ("event", pa.string(), "entry or exit (front axle at the bridge end)"),
    ("stamp_ns", pa.int64(), "time of the event: ROS stamp, ns since the Unix epoch (UTC)"),
    ("time", pa.timestamp("ns", tz="UTC"), "the same instant as timestamp[ns, UTC]"),
    ("time_iso", pa.string(), "the same instant as ISO 8601 UTC text (microseconds, 'Z')"),
    ("odom_m", pa.float64(), "odometer reading at the event, m since the start of the bag"),
    ("latitude", pa.float64(), "event position, WGS 84 degrees (from GPS and the odometer)"),
    ("longitude", pa.float64(), "event position, WGS 84 degrees"),
    ("score", pa.float64(), "alignment score in [0, 1] (higher = surer; README 'score')"),
    ("method", pa.string(), "name of the alignment method that decided the match (e.g. fingerprint)"),
    ("gps_offset_m", pa.float64(), "GPS along-road error the alignment measured, m"),
    ("event_id", pa.string(), "stable event id (duplicates across reruns share it)"),
    ("speed_mps", pa.float64(), "vehicle speed at the event, m/s"),
    ("pass_id", pa.string(), "id shared by the entry and exit of one pass"),
    ("ends_source", pa.string(), "surveyed (reference ends) or estimated:<method>"),
    ("peak_frequency_hz", pa.float64(), "exit events: first bridge frequency of the pass, Hz"),
    ("truth_chainage_m", pa.float64(), "evaluation only: true front-axle chainage at stamp_ns, m"),
)
EVENT_SCHEMA = pa.schema([pa.field(n, t, metadata={"description": d}) for n, t, d in EVENT_COLUMNS],
                         metadata={"vbi_ros": json.dumps({
                             "table": "bridge events", "schema_version": 2, "crs": "WGS 84 (EPSG:4326)",
                             "time": "time = stamp_ns as timestamp[ns, UTC]",
                             "columns": {n: d for n, _, d in EVENT_COLUMNS}})})
COORD_DIGITS = 7        # GeoJSON: 1e-7 degree is about 1 cm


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
    row = {name: _clean(event.get(name)) for name, _, _ in EVENT_COLUMNS}
    if row["time_iso"] is None and row["stamp_ns"] is not None:
        row["time_iso"] = iso_utc(row["stamp_ns"])
    row["time"] = row["stamp_ns"]       # int ns -> timestamp[ns, UTC] in the table
    ind = event.get("indicator")
    if row["peak_frequency_hz"] is None and isinstance(ind, dict) and ind.get("ok"):
        row["peak_frequency_hz"] = _clean(ind.get("peak_frequency_hz"))
    return row


def events_table(events: Iterable[dict]) -> pa.Table:
    return pa.Table.from_pylist([event_row(e) for e in events], schema=EVENT_SCHEMA)


def _parquet_bytes(table: pa.Table) -> bytes:
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return buf.getvalue()


def write_events_parquet(events: Iterable[dict], path: str | Path,
                         by_date_dir: str | Path | None = None) -> int:
    """Write ``events.parquet`` (schema :data:`EVENT_SCHEMA`) and, with ``by_date_dir``, the same
    rows partitioned by UTC date (``date=YYYY-MM-DD/events.parquet``, replaced whole, atomically).
    Returns the number of rows."""
    table = events_table(events)
    atomic_write_bytes(Path(path), _parquet_bytes(table))
    if by_date_dir is not None:
        _write_partitions(table, Path(by_date_dir))
    return table.num_rows


def _write_partitions(table: pa.Table, out: Path) -> None:
    """``out/date=YYYY-MM-DD/events.parquet`` per UTC date (rows without a time: date=unknown)."""
    days: dict[str, list[int]] = {}
    for i, ns in enumerate(table.column("stamp_ns").to_pylist()):
        day = "unknown" if ns is None else iso_utc(ns)[:10]
        days.setdefault(day, []).append(i)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        staged = tmp / out.name
        for day, idx in sorted(days.items()):
            (staged / f"date={day}").mkdir(parents=True)
            (staged / f"date={day}" / "events.parquet").write_bytes(_parquet_bytes(table.take(idx)))
        staged.mkdir(exist_ok=True)
        old = tmp / (out.name + ".old")
        if out.exists():
            os.replace(out, old)
        os.replace(staged, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def events_feature_collection(events: Iterable[dict]) -> dict:
    """RFC 7946 FeatureCollection of Points ([lon, lat], WGS 84); properties = the event fields.

    Events without a finite position are left out (they are still in events.parquet)."""
    features = []
    for e in events:
        row = event_row(e)
        lat, lon = row["latitude"], row["longitude"]
        if lat is None or lon is None:
            continue
        props = {k: v for k, v in row.items() if k not in ("latitude", "longitude", "time")}
        feature = {"type": "Feature",
                   "geometry": {"type": "Point", "coordinates": [round(float(lon), COORD_DIGITS),
                                                                 round(float(lat), COORD_DIGITS)]},
                   "properties": props}
        if row["event_id"]:
            feature = {"type": "Feature", "id": row["event_id"], **{k: v for k, v in feature.items()
                                                                   if k != "type"}}
        features.append(feature)
    return {"type": "FeatureCollection", "features": features}


def write_events_geojson(events: Iterable[dict], path: str | Path) -> int:
    fc = events_feature_collection(events)
    atomic_write_bytes(Path(path), json.dumps(fc, allow_nan=False).encode("utf-8"))
    return len(fc["features"])
