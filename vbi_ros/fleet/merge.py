"""Rebuild a fleet output directory's merged files from its per-bag results (the ledger).

    OUT/events.parquet, OUT/events.geojson   one row / feature per event of every done bag
    OUT/events_by_date/date=YYYY-MM-DD/      the same rows partitioned by UTC date
    OUT/bridges.json, OUT/bridges.csv        per-bridge aggregation (:mod:`vbi_ros.fleet.aggregate`)
    OUT/failures.jsonl                       bags that failed and are not (since) done, with reasons
    OUT/summary.json                         counts

Idempotent: the same ledger always gives the same files, whatever runs produced it.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from vbi_ros.fleet.aggregate import CSV_FIELDS, AggregateConfig, aggregate, csv_row
from vbi_ros.fleet.ledger import Ledger, atomic_write_bytes
from vbi_ros.fleet.writers import write_events_geojson, write_events_parquet


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def collect_events(out_dir: str | Path) -> tuple[list[dict], list[dict]]:
    """(bag headers, events) of every done bag, events sorted by (vehicle, stamp)."""
    headers, events = [], []
    for header, evs in Ledger(out_dir).iter_results():
        headers.append(header)
        events.extend(evs)
    events.sort(key=lambda e: (str(e.get("vehicle_id")), int(e.get("stamp_ns") or 0), str(e.get("event_id"))))
    return headers, events


def current_failures(failures: list[dict], headers: list[dict]) -> list[dict]:
    """Failures still standing: the latest per bag path, unless that path has since produced a
    done result (e.g. the bag was re-copied intact under a new content hash)."""
    done_at: dict[str, float] = {}
    for h in headers:
        p = str(h.get("bag_path"))
        done_at[p] = max(done_at.get(p, 0.0), float(h.get("finished_unix_s") or 0.0))
    latest: dict[str, dict] = {}
    for f in failures:
        p = str(f.get("bag_path"))
        if done_at.get(p, -1.0) >= float(f.get("failed_unix_s") or 0.0):
            continue
        if p not in latest or float(f.get("failed_unix_s") or 0) > float(latest[p].get("failed_unix_s") or 0):
            latest[p] = f
    return [latest[p] for p in sorted(latest)]


def merge_outputs(out_dir: str | Path, aggregate_options: dict | None = None) -> dict:
    out = Path(out_dir)
    ledger = Ledger(out)
    headers, events = collect_events(out)
    n_rows = write_events_parquet(events, out / "events.parquet", out / "events_by_date")
    n_features = write_events_geojson(events, out / "events.geojson")
    bridges = aggregate(events, AggregateConfig.from_dict(aggregate_options))
    atomic_write_bytes(out / "bridges.json", json.dumps(
        {"version": 1, "bridges": _json_safe(bridges)}, indent=1, allow_nan=False).encode("utf-8"))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), lineterminator="\n")
    w.writeheader()
    for b in bridges:
        w.writerow({k: ("" if v is None else v) for k, v in csv_row(b).items()})
    atomic_write_bytes(out / "bridges.csv", buf.getvalue().encode("utf-8"))
    failures = current_failures(ledger.failures(), headers)
    atomic_write_bytes(out / "failures.jsonl",
                       "".join(json.dumps(f, sort_keys=True) + "\n" for f in failures).encode("utf-8"))
    summary = {"n_bags_done": len(headers), "n_events": n_rows, "n_features": n_features,
               "n_bridges": len(bridges), "n_failed": len(failures),
               "n_imu_msgs": sum(int(h.get("n_imu_msgs") or 0) for h in headers)}
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=1).encode("utf-8"))
    return summary
