"""Fleet runner, ledger, merged outputs and aggregation with a pluggable per-bag task.

The bags here are small files named *.mcap whose content is a JSON description of the events
the fake task returns (the runner only hashes bags; reading them is the task's job), so these
tests exercise Dask scheduling, failure isolation, atomic per-bag results and kill/rerun without
depending on the simulator. The end-to-end run on simulated bags is test_fleet_sim.py.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from vbi_ros.errors import UserError
from vbi_ros.fleet.aggregate import AggregateConfig, aggregate, pair_passes, robust
from vbi_ros.fleet.bags import content_hash, discover_bags, vehicle_id_for
from vbi_ros.fleet.ledger import Ledger
from vbi_ros.fleet.runner import run_fleet
from vbi_ros.geo import chainage_to_latlon

REPO = Path(__file__).resolve().parents[1]
LAT0, LON0 = 36.08, 140.11
T0_NS = 1_767_225_600_000_000_000


def fake_events(bag_index: int, entry_c: float, exit_c: float) -> list[dict]:
    evs = []
    for k, (name, c) in enumerate((("entry", entry_c), ("exit", exit_c))):
        lat, lon = chainage_to_latlon(c, LAT0, LON0)
        evs.append({"bridge_id": "B1", "event": name, "stamp_ns": T0_NS + bag_index * 10**12 + k * 3 * 10**9,
                    "odom_m": 40.0 + c, "latitude": float(lat), "longitude": float(lon), "score": 0.9,
                    "method": "fake", "gps_offset_m": 1.5, "truth_chainage_m": c})
    return evs


def fake_task(bag_path: str, options: dict) -> dict:
    spec = json.loads(Path(bag_path).read_text())
    if options.get("log"):
        with open(options["log"], "a") as fh:
            fh.write(bag_path + "\n")
    time.sleep(float(options.get("sleep_s", 0.0)))
    if spec.get("fail"):
        raise RuntimeError(spec["fail"])
    return {"events": spec["events"], "n_imu_msgs": spec.get("n_imu", 1000)}


def make_bags(root: Path, n: int, fail: set[int] = frozenset(), vehicles: int = 3) -> list[dict]:
    specs = []
    for i in range(n):
        d = root / f"bus-{i % vehicles:02d}"
        d.mkdir(parents=True, exist_ok=True)
        entry_c = 1000.0 + 0.01 * ((i * 7) % 11 - 5)
        spec = {"i": i, "events": fake_events(i, entry_c, entry_c + 30.0), "n_imu": 1000 + i}
        if i in fail:
            spec = {"i": i, "fail": f"corrupt bag {i}"}
        (d / f"trip{i:03d}.mcap").write_text(json.dumps(spec))
        specs.append(spec)
    return specs


def test_discovery_hash_and_vehicle_ids(tmp_path):
    make_bags(tmp_path, 4)
    bags = discover_bags([str(tmp_path)])
    assert len(bags) == 4
    assert {vehicle_id_for(b, "dirname") for b in bags} == {"bus-00", "bus-01", "bus-02"}
    # same content at another path -> same key; glob expansion; missing path -> a clear error
    twin = tmp_path / "copy.mcap"
    twin.write_bytes(Path(bags[0].path).read_bytes())
    assert content_hash(discover_bags([str(twin)])[0]) == content_hash(bags[0])
    assert len(discover_bags([str(tmp_path / "bus-0*" / "*.mcap")])) == 4
    with pytest.raises(UserError, match="no bag"):
        discover_bags([str(tmp_path / "nope")])
    # rosbag2 directory with custom_data.vehicle_id in metadata.yaml
    rb = tmp_path / "dirs" / "run1"
    rb.mkdir(parents=True)
    (rb / "run1.mcap").write_text("x")
    (rb / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  custom_data:\n    vehicle_id: bus-42\n")
    bag = discover_bags([str(tmp_path / "dirs")])[0]
    assert bag.path == str(rb) and bag.trip == "run1"
    assert vehicle_id_for(bag, "metadata") == "bus-42"
    assert vehicle_id_for(bag, "dirname") == "dirs"
    # fleet storage by links: bags found through symlinked directories, named as linked
    (tmp_path / "links" / "bus-99").mkdir(parents=True)
    os.symlink(rb, tmp_path / "links" / "bus-99" / "monday")
    linked = discover_bags([str(tmp_path / "links")])
    assert [b.trip for b in linked] == ["monday"] and vehicle_id_for(linked[0], "dirname") == "bus-99"
    assert content_hash(linked[0]) == content_hash(bag)


def test_fleet_run_outputs_failures_and_rerun(tmp_path):
    bags_root = tmp_path / "bags"
    specs = make_bags(bags_root, 9, fail={4})
    out = tmp_path / "out"
    log = tmp_path / "calls.log"
    opts = {"log": str(log)}
    bags = discover_bags([str(bags_root)])
    s = run_fleet(bags, str(out), opts, task=fake_task, workers=2, progress_stream=None)
    assert (s.n_processed, s.n_failed, s.n_skipped) == (8, 1, 0)
    assert s.n_imu_msgs == sum(sp["n_imu"] for sp in specs if "n_imu" in sp)
    # failure recorded with its reason, others went on
    fails = [json.loads(line) for line in (out / "failures.jsonl").read_text().splitlines()]
    assert len(fails) == 1 and "corrupt bag 4" in fails[0]["reason"] and fails[0]["bag_path"].endswith("trip004.mcap")
    # parquet: one row per event, typed columns, unique event ids
    table = pq.read_table(out / "events.parquet")
    assert table.num_rows == 16
    rows = table.to_pylist()
    assert len({r["event_id"] for r in rows}) == 16
    assert table.schema.field("stamp_ns").type == "int64"
    assert {r["vehicle_id"] for r in rows} == {"bus-00", "bus-01", "bus-02"}
    assert all(r["time_iso"].startswith("2026-01-01T") and r["time_iso"].endswith("Z") for r in rows)
    # geojson: RFC 7946 points, [lon, lat]
    gj = json.loads((out / "events.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == 16
    f0 = gj["features"][0]
    assert f0["geometry"]["type"] == "Point"
    lon, lat = f0["geometry"]["coordinates"]
    elat, elon = chainage_to_latlon(1000.0, LAT0, LON0)  # every event is within 31 m of chainage 1000
    assert abs(lon - float(elon)) < 4e-4 and abs(lat - float(elat)) < 1e-6
    assert f0["properties"]["bridge_id"] == "B1"
    # rerun: nothing done twice, the failing bag retried (and still failing)
    n_calls = len(log.read_text().splitlines())
    s2 = run_fleet(bags, str(out), opts, task=fake_task, workers=1, progress_stream=None)
    assert (s2.n_processed, s2.n_skipped, s2.n_failed) == (0, 8, 1)
    assert len(log.read_text().splitlines()) == n_calls + 1
    # fixing the bag: the next run picks it up, the failure disappears
    (Path(bags[4].path)).write_text(json.dumps({"events": fake_events(4, 1000.0, 1030.0)}))
    s3 = run_fleet(discover_bags([str(bags_root)]), str(out), opts, task=fake_task, progress_stream=None)
    assert s3.n_processed == 1 and (out / "failures.jsonl").read_text() == ""
    assert pq.read_table(out / "events.parquet").num_rows == 18
    # bridges.json: consensus ends (truth medians) and pass count
    br = json.loads((out / "bridges.json").read_text())["bridges"]
    assert len(br) == 1 and br[0]["n_passes"] == 9
    assert br[0]["entry"]["truth_chainage_m"]["median"] == pytest.approx(1000.0, abs=1e-9)
    assert br[0]["span_m"] == pytest.approx(30.0, abs=0.02)


def test_ledger_rejects_torn_results(tmp_path):
    led = Ledger(tmp_path)
    h = "ab" * 32
    led.write_result(h, {"bag_path": "x"}, [{"bridge_id": "B", "event": "entry", "stamp_ns": 1}])
    assert led.is_done(h)
    p = tmp_path / "bags" / f"{h}.jsonl"
    p.write_text(p.read_text()[:-5])  # torn / edited after the marker: not done any more
    assert not led.is_done(h)
    assert led.done_hashes() == []


KILL_SCRIPT = textwrap.dedent("""
    import sys, json, time
    from pathlib import Path
    sys.path.insert(0, {repo!r})
    sys.path.insert(0, {testdir!r})
    from test_fleet import fake_task
    from vbi_ros.fleet.bags import discover_bags
    from vbi_ros.fleet.runner import run_fleet
    run_fleet(discover_bags([sys.argv[1]]), sys.argv[2], {{"log": sys.argv[3], "sleep_s": float(sys.argv[4])}},
              task=fake_task, workers=1, progress_stream=None)
""")


def test_kill_midway_and_rerun_loses_and_duplicates_nothing(tmp_path):
    bags_root = tmp_path / "bags"
    make_bags(bags_root, 12)
    out = tmp_path / "out"
    log = tmp_path / "calls.log"
    script = tmp_path / "run.py"
    script.write_text(KILL_SCRIPT.format(repo=str(REPO), testdir=str(REPO / "test")))
    proc = subprocess.Popen([sys.executable, str(script), str(bags_root), str(out), str(log), "0.4"],
                            start_new_session=True)
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            if len(list((out / "bags").glob("*.done"))) >= 3 if (out / "bags").is_dir() else False:
                break
            assert proc.poll() is None, "the fleet run ended before it could be killed"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(10)
    done_first = {p.stem for p in (out / "bags").glob("*.done")}
    assert 3 <= len(done_first) < 12
    assert not (out / "events.parquet").exists()  # killed before the merge
    first_calls = log.read_text().splitlines()
    # rerun to completion
    subprocess.run([sys.executable, str(script), str(bags_root), str(out), str(log), "0"], check=True, timeout=120)
    second_calls = log.read_text().splitlines()[len(first_calls):]
    bags = discover_bags([str(bags_root)])
    done_paths = {b.path for b in bags if content_hash(b) in done_first}
    assert not done_paths & set(second_calls), "a bag finished before the kill was processed again"
    assert len(second_calls) == 12 - len(done_first)
    rows = pq.read_table(out / "events.parquet").to_pylist()
    assert len(rows) == 24 and len({r["event_id"] for r in rows}) == 24
    assert sorted({r["trip"] for r in rows}) == [f"trip{i:03d}" for i in range(12)]


def test_aggregation_consensus_is_robust(tmp_path):
    rng = np.random.default_rng(3)
    events = []
    true_entry, true_exit = 500.0, 530.0
    errs = rng.normal(0.0, 0.03, size=(15, 2))
    errs[3] = [7.0, -9.0]  # one grossly wrong pass must not move the consensus
    for i, (ee, ex) in enumerate(errs):
        for k, (name, c) in enumerate((("entry", true_entry + ee), ("exit", true_exit + ex))):
            lat, lon = chainage_to_latlon(c, LAT0, LON0, heading_deg=30.0)
            events.append({"bag_hash": f"{i:064x}", "vehicle_id": f"v{i % 4}", "trip": f"t{i}", "bridge_id": "K",
                           "event": name, "stamp_ns": T0_NS + i * 86400 * 10**9 + k * 10**9,
                           "latitude": float(lat), "longitude": float(lon), "truth_chainage_m": c})
    # an exit without an entry (bag started on the bridge) is a one-ended pass
    lat, lon = chainage_to_latlon(true_exit, LAT0, LON0, heading_deg=30.0)
    events.append({"bag_hash": "f" * 64, "bridge_id": "K", "event": "exit", "stamp_ns": T0_NS,
                   "latitude": float(lat), "longitude": float(lon)})
    passes = pair_passes(events)
    assert len(passes) == 16 and sum(1 for p in passes if p.entry and p.exit) == 15
    (b,) = aggregate(events, AggregateConfig())
    assert b["n_passes"] == 16 and b["n_complete_passes"] == 15
    med_entry = float(np.median(errs[:, 0]))
    assert b["entry"]["truth_chainage_m"]["median"] == pytest.approx(true_entry + med_entry, abs=1e-9)
    # along-road: heading 30 deg is recovered from the positions; span ~ 30 m
    assert b["span_m"] == pytest.approx(30.0 + np.median(errs[:, 1]) - med_entry, abs=0.03)
    assert b["frame"]["axis_east"] == pytest.approx(math.sin(math.radians(30.0)), abs=1e-3)
    assert b["entry"]["along_m"]["mad"] == pytest.approx(robust(errs[:, 0])["mad"], abs=0.005)
    assert b["entry"]["along_m"]["mad"] < 0.05  # the outlier does not inflate the spread
    clat, clon = chainage_to_latlon(true_entry + med_entry, LAT0, LON0, heading_deg=30.0)
    assert b["entry"]["latitude"] == pytest.approx(float(clat), abs=2e-7)
    assert b["entry"]["longitude"] == pytest.approx(float(clon), abs=2e-7)


def test_existing_scheduler_is_used(tmp_path):
    from dask.distributed import LocalCluster

    make_bags(tmp_path / "bags", 3)
    with LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster:
        s = run_fleet(discover_bags([str(tmp_path / "bags")]), str(tmp_path / "out"), {}, task=fake_task,
                      scheduler=cluster.scheduler_address, progress_stream=None)
    assert s.n_processed == 3
    with pytest.raises(UserError, match="scheduler"):
        run_fleet(discover_bags([str(tmp_path / "bags")]), str(tmp_path / "out2"), {}, task=fake_task,
                  scheduler="tcp://127.0.0.1:9", progress_stream=None, scheduler_timeout_s=1.0)


def test_indicator_trend_follows_a_stiffness_loss():
    """Passes over 30 days while the bridge frequency drops 1 %/10 days: the per-day combined
    estimate tracks it and the fitted trend has the right slope (synthetic D, known truth)."""
    from test_indicators import ENTRY_M, SPAN_M, synthetic_window
    from vbi_ros.dsp.indicators import bridge_indicators

    events = []
    f0 = 4.0
    for i in range(30):
        day = i
        f = f0 * (1.0 - 0.001 * day)
        w = synthetic_window(10.0 + (i % 7), f1_hz=f, noise=0.1, seed=i, phase=0.7 * i)
        ind = bridge_indicators(w, ENTRY_M, ENTRY_M + SPAN_M)
        stamp = T0_NS + day * 86400 * 10**9
        events += [{"bag_hash": f"{i:064x}", "bridge_id": "K", "event": "entry", "stamp_ns": stamp},
                   {"bag_hash": f"{i:064x}", "bridge_id": "K", "event": "exit", "stamp_ns": stamp + 3 * 10**9,
                    "indicator": ind}]
    (b,) = aggregate(events, AggregateConfig())
    ind = b["indicator"]
    assert ind["n_passes"] == 30
    assert ind["trend_hz_per_day"] == pytest.approx(-0.004, rel=0.25)
    bins = ind["bins"]
    assert len(bins) == 30
    assert bins[0]["frequency_hz"] == pytest.approx(4.0, abs=0.05)
    assert bins[-1]["frequency_hz"] == pytest.approx(4.0 * (1 - 0.029), abs=0.05)
    assert ind["frequency_hz"] == pytest.approx(4.0 * (1 - 0.0145), abs=0.06)


def keyed_task(bag_path: str, options: dict) -> dict:
    from distributed import get_worker
    with open(options["log"], "a") as fh:
        fh.write(f"{get_worker().get_current_task()} {bag_path}\n")
    return fake_task(bag_path, {})


def test_short_bags_share_dask_tasks_and_results_are_per_bag(tmp_path, monkeypatch):
    """Short bags go several per Dask task (its ~15 ms of overhead per task would dominate
    them); every bag still gets its own result or failure, identical to one task per bag."""
    import vbi_ros.fleet.runner as runner

    make_bags(tmp_path / "bags", 12, fail={5})
    bags = discover_bags([str(tmp_path / "bags")])
    rows = {}
    for label, max_batch in (("batched", runner.MAX_BATCH), ("one per task", 1)):
        monkeypatch.setattr(runner, "MAX_BATCH", max_batch)
        log = tmp_path / f"{label}.log"
        out = tmp_path / label
        s = run_fleet(bags, str(out), {"log": str(log)}, task=keyed_task, workers=1, progress_stream=None)
        assert (s.n_processed, s.n_failed) == (11, 1)
        keys = [line.split()[0] for line in log.read_text().splitlines()]
        assert len(keys) == 12
        rows[label] = sorted((r["trip"], r["event"], r["stamp_ns"]) for r in pq.read_table(out / "events.parquet").to_pylist())
        if max_batch > 1:
            assert len(set(keys)) == 4          # 12 short bags, 1 worker: 4 tasks of 3 bags
        else:
            assert len(set(keys)) == 12
    assert rows["batched"] == rows["one per task"] and len(rows["batched"]) == 22
