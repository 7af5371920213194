"""Fleet outputs as a data team reads them: parquet with a UTC timestamp column that duckdb groups
by day, partitions by date, documented columns (schema metadata and README), GeoJSON ids and
rounded coordinates, and the Dask cluster's network exposure."""
from __future__ import annotations

import json
import re
import urllib.error
import urllib.request
from pathlib import Path

import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

REPO = Path(__file__).resolve().parents[1]
DAY_NS = 86_400 * 1_000_000_000
T0 = 1_767_225_600_000_000_000          # 2026-01-01T00:00:00Z


def _events():
    out = []
    for day, n in ((0, 3), (1, 2), (3, 1)):
        for k in range(n):
            stamp = T0 + day * DAY_NS + (k + 1) * 3_600_000_000_000 + 123_456_789
            out.append({"vehicle_id": "bus042", "trip": f"trip{day}", "bag_hash": "ab" * 32, "bridge_id": "B1",
                        "event": "entry" if k % 2 == 0 else "exit", "stamp_ns": stamp, "odom_m": 50.0 + k,
                        "latitude": 48.123456789012345, "longitude": 11.987654321098765, "score": 0.9,
                        "method": "fingerprint", "gps_offset_m": -3.0, "event_id": f"ev-{day}-{k}",
                        "indicator": {"ok": True, "peak_frequency_hz": 4.2}})
    return out


def test_parquet_time_is_utc_timestamp_and_duckdb_groups_it_by_day(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    from vbi_ros.fleet.writers import write_events_parquet
    n = write_events_parquet(_events(), tmp_path / "events.parquet", tmp_path / "events_by_date")
    assert n == 6
    schema = pq.read_schema(tmp_path / "events.parquet")
    assert schema.field("time").type == pa.timestamp("ns", tz="UTC")
    con = duckdb.connect()
    rows = con.execute(f"SELECT strftime(date_trunc('day', time), '%Y-%m-%d') AS d, count(*) FROM "
                       f"read_parquet('{tmp_path / 'events.parquet'}') GROUP BY d ORDER BY d").fetchall()
    assert rows == [("2026-01-01", 3), ("2026-01-02", 2), ("2026-01-04", 1)]
    # the instant is kept to the nanosecond and equals stamp_ns
    same = con.execute(f"SELECT count(*) FROM read_parquet('{tmp_path / 'events.parquet'}') "
                       f"WHERE epoch_ns(time) = stamp_ns").fetchone()[0]
    assert same == 6
    # hive partitions by UTC date
    parts = sorted(p.name for p in (tmp_path / "events_by_date").iterdir())
    assert parts == ["date=2026-01-01", "date=2026-01-02", "date=2026-01-04"]
    part = con.execute(f"SELECT date, count(*) FROM read_parquet('{tmp_path}/events_by_date/*/*.parquet', "
                       f"hive_partitioning=true) GROUP BY date ORDER BY date").fetchall()
    assert [(str(d), c) for d, c in part] == [("2026-01-01", 3), ("2026-01-02", 2), ("2026-01-04", 1)]
    # rewritten whole: a day that no longer has events disappears
    write_events_parquet(_events()[:3], tmp_path / "events.parquet", tmp_path / "events_by_date")
    assert sorted(p.name for p in (tmp_path / "events_by_date").iterdir()) == ["date=2026-01-01"]


def test_every_column_is_documented_in_the_schema_and_the_readme(tmp_path):
    from vbi_ros.fleet.writers import EVENT_COLUMNS, write_events_parquet
    write_events_parquet(_events(), tmp_path / "events.parquet")
    schema = pq.read_schema(tmp_path / "events.parquet")
    meta = json.loads(schema.metadata[b"vbi_ros"])
    assert set(meta["columns"]) == set(schema.names) == {c for c, _, _ in EVENT_COLUMNS}
    for f in schema:
        assert f.metadata and f.metadata[b"description"].strip(), f.name
    readme = (REPO / "README.md").read_text()
    table = readme.split("<!-- events.parquet columns -->")[1].split("<!-- end columns -->")[0]
    documented = re.findall(r"^\s*\| `([a-z_0-9]+)` \|", table, re.M)
    assert documented == [c for c, _, _ in EVENT_COLUMNS]
    assert "..." not in table


def test_geojson_feature_id_is_the_event_id_and_coordinates_are_rounded():
    from vbi_ros.fleet.writers import events_feature_collection
    fc = events_feature_collection(_events())
    f = fc["features"][0]
    assert f["id"] == "ev-0-0" == f["properties"]["event_id"]
    assert f["geometry"]["coordinates"] == [11.9876543, 48.1234568]
    assert json.dumps(fc).count("48.1234568") == len(fc["features"])


def _listening(pid_conns):
    return [(c.laddr.ip, c.laddr.port) for c in pid_conns if c.status == "LISTEN"]


@pytest.mark.parametrize("dashboard", [None, "127.0.0.1:0"])
def test_local_cluster_listens_on_loopback_and_serves_a_dashboard_only_when_asked(dashboard):
    psutil = pytest.importorskip("psutil")
    pytest.importorskip("distributed")
    from vbi_ros.fleet.runner import local_cluster
    proc = psutil.Process()
    before = set(_listening(proc.net_connections("tcp")))
    cluster = local_cluster(1, False, dashboard)
    try:
        opened = set(_listening(proc.net_connections("tcp"))) - before
        assert opened and all(ip == "127.0.0.1" for ip, _ in opened), opened
        port = cluster.scheduler.http_server.port if hasattr(cluster.scheduler.http_server, "port") else None
        ports = [p for _, p in opened] if port is None else [port]
        codes = []
        for p in ports:
            try:
                codes.append(urllib.request.urlopen(f"http://127.0.0.1:{p}/status", timeout=5).status)
            except urllib.error.HTTPError as exc:
                codes.append(exc.code)
            except (urllib.error.URLError, OSError):
                codes.append(None)
        if dashboard is None:
            assert 200 not in codes, codes
        else:
            assert 200 in codes, codes
    finally:
        cluster.close()
