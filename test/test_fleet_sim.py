"""End to end on simulated bags: simulator -> bags -> `vbi-ros fleet` -> bridges.json -> report.

Truth comes from the simulation (the true bridge chainages, the FEM first frequency); the
fleet's per-pass positions are the true chainage at each event's stamp (the ground-truth topic,
read only for evaluation).
"""
from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from vbi_ros.cli import main as cli_main
from vbi_ros.fleet.simfleet import FleetSpec, make_fleet, score_fleet


@pytest.mark.slow
def test_fleet_of_20_simulated_bags_smooth_road(tmp_path):
    spec = FleetSpec(n_bags=20, n_vehicles=4, road="smooth", seed=5)
    truth = make_fleet(tmp_path, spec)
    out = tmp_path / "out"
    rc = cli_main(["fleet", str(tmp_path / "bags"), "--references", str(tmp_path / "references"),
                   "-o", str(out), "--quiet"])
    assert rc == 0
    score = score_fleet(out, truth)
    for bid in ("B1", "B2"):
        s = score[bid]
        assert s["found"] and s["n_passes"] >= 16, s  # at most a few passes without a convincing alignment
        assert abs(s["entry_consensus_error_m"]) <= 0.10, s
        assert abs(s["exit_consensus_error_m"]) <= 0.10, s
        assert abs(s["frequency_error_rel"]) <= 0.05, s
    rows = pq.read_table(out / "events.parquet").to_pylist()
    assert {r["vehicle_id"] for r in rows} == {f"bus-{i:02d}" for i in range(4)}
    assert len({r["event_id"] for r in rows}) == len(rows)
    # the report renders both bridges with their figures
    assert cli_main(["report", str(out)]) == 0
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4 and "B2" in html
    # a rerun processes nothing and gives identical merged results
    before = json.loads((out / "bridges.json").read_text())
    assert cli_main(["fleet", str(tmp_path / "bags"), "--references", str(tmp_path / "references"),
                     "-o", str(out), "--quiet"]) == 0
    assert json.loads((out / "bridges.json").read_text()) == before


def test_fleet_cli_bad_input_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "refs").mkdir()
    assert cli_main(["fleet", str(tmp_path / "nothing"), "--references", str(tmp_path / "refs"),
                     "-o", str(tmp_path / "o")]) == 2
    assert "reference" in capsys.readouterr().err
    assert cli_main(["report", str(tmp_path / "o")]) == 2
    assert "bridges.json" in capsys.readouterr().err


def test_corrupt_and_foreign_bags_fail_alone(tmp_path):
    """A truncated bag and a bag without the IMU topics are reported with reasons; the good
    bag of the same run is processed."""
    import shutil

    truth = make_fleet(tmp_path, FleetSpec(n_bags=1, seed=2))
    good = tmp_path / "bags" / "bus-00" / "trip000"
    bad = tmp_path / "bags" / "bus-01" / "cut"
    bad.mkdir(parents=True)
    (mcap,) = good.glob("*.mcap")
    data = mcap.read_bytes()
    (bad / mcap.name).write_bytes(data[: len(data) // 3])  # truncated copy
    shutil.copy(good / "metadata.yaml", bad / "metadata.yaml")
    (tmp_path / "bags" / "bus-02").mkdir()
    (tmp_path / "bags" / "bus-02" / "notes.mcap").write_bytes(b"\x89MCAP0\r\n not really")
    out = tmp_path / "out"
    rc = cli_main(["fleet", str(tmp_path / "bags"), "--references", str(tmp_path / "references"),
                   "-o", str(out), "--quiet"])
    assert rc == 1  # some bags failed
    fails = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert sorted(f["bag_path"].rsplit("/", 1)[-1] for f in fails) == ["cut", "notes.mcap"]
    assert all(f["reason"] for f in fails)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_bags_done"] == 1 and summary["n_failed"] == 2
    assert score_fleet(out, truth)["B1"]["found"]


def test_indicator_from_captured_window_matches_whole_pass(tmp_path):
    """The exit event's indicator is computed on the window the detector aligned; without that
    hook the fleet falls back to the detector's gridding of the whole bag: same answer."""
    from vbi_ros.fleet.process import process_bag

    make_fleet(tmp_path, FleetSpec(n_bags=2, seed=5))
    opts = {"references": [str(tmp_path / "references")]}
    found = 0
    for bag in sorted((tmp_path / "bags").glob("*/*")):
        a = process_bag(str(bag), opts)
        b = process_bag(str(bag), dict(opts, capture_windows=False))
        assert [e["event_id"] for e in a["events"]] == [e["event_id"] for e in b["events"]]
        assert b["info"]["indicator_from_whole_pass"] == sum(e["event"] == "exit" for e in b["events"])
        for ea, eb in zip(a["events"], b["events"]):
            if ea["event"] == "exit":
                found += 1
                assert ea["indicator"]["ok"] and eb["indicator"]["ok"]
                assert ea["indicator"]["peak_frequency_hz"] == pytest.approx(eb["indicator"]["peak_frequency_hz"], abs=0.05)
                assert ea["indicator"]["raw_band_energy"] == pytest.approx(eb["indicator"]["raw_band_energy"], rel=1e-6)
    assert found >= 2


@pytest.mark.slow
def test_killed_cli_run_then_rerun_equals_a_clean_run(tmp_path):
    """`vbi-ros fleet` on real bags, SIGKILLed after a few bags, then rerun: the merged events
    are exactly those of an uninterrupted run (nothing lost, nothing duplicated)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    make_fleet(tmp_path, FleetSpec(n_bags=10, n_vehicles=2, seed=8))
    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(repo))

    def cmd(out):
        return [sys.executable, "-m", "vbi_ros.cli", "fleet", str(tmp_path / "bags"), "--references",
                str(tmp_path / "references"), "-o", str(out), "--quiet"]

    clean = tmp_path / "clean"
    subprocess.run(cmd(clean), env=env, check=True, timeout=300, capture_output=True)
    out = tmp_path / "out"
    p = subprocess.Popen(cmd(out), env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and p.poll() is None:
        if (out / "bags").is_dir() and len(list((out / "bags").glob("*.done"))) >= 3:
            break
        time.sleep(0.02)
    assert p.poll() is None, "the run finished before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(10)
    n_done = len(list((out / "bags").glob("*.done")))
    assert 3 <= n_done < 10
    r = subprocess.run(cmd(out), env=env, timeout=300, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["processed"] == 10 - n_done
    key = lambda r: r["event_id"]  # noqa: E731
    a = sorted(pq.read_table(clean / "events.parquet").to_pylist(), key=key)
    b = sorted(pq.read_table(out / "events.parquet").to_pylist(), key=key)
    assert len(a) == len(b) > 0 and len({r["event_id"] for r in b}) == len(b)
    assert [(r["event_id"], r["stamp_ns"], r["bag_hash"]) for r in a] == [(r["event_id"], r["stamp_ns"], r["bag_hash"]) for r in b]


def test_short_bag_read_once_equals_the_streaming_reads(tmp_path):
    """A bag read once, whole (the fleet's fast path for short bags) gives exactly the events,
    truth columns and info of the streaming reads (detect_bag + bag_info + the truth read)."""
    from vbi_ros.fleet.process import process_bag

    make_fleet(tmp_path, FleetSpec(n_bags=2, seed=6))
    opts = {"references": [str(tmp_path / "references")]}
    n = 0
    for bag in sorted((tmp_path / "bags").glob("*/*")):
        a = process_bag(str(bag), opts)
        b = process_bag(str(bag), dict(opts, read_once=False))
        strip = [{k: v for k, v in e.items() if k != "indicator"} for e in a["events"]]
        assert strip == [{k: v for k, v in e.items() if k != "indicator"} for e in b["events"]]
        assert all("truth_chainage_m" in e for e in a["events"])
        assert (a["n_imu_msgs"], a["info"]["duration_s"]) == (b["n_imu_msgs"], b["info"]["duration_s"])
        assert a["info"]["truth_bridges"] == b["info"]["truth_bridges"]
        n += len(a["events"])
    assert n >= 4
