"""``vbi-ros reference build/info``, ``vbi-ros detect`` and ``vbi-ros plot`` end to end."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vbi_ros.cli import main
from vbi_ros.detector.events import SCHEMA, BridgeEvent, read_jsonl
from vbi_ros.detector.reference import load_reference


@pytest.fixture(scope="module")
def drives(reference_data):
    return reference_data / "drives"


@pytest.fixture(scope="module")
def smooth_ref(drives, tmp_path_factory):
    out = tmp_path_factory.mktemp("refs") / "P30.npz"
    tr = json.loads((drives / "smooth_ref_v10_X1.truth.json").read_text())
    rc = main(["reference", "build", str(drives / "smooth_ref_v10_X1"), "-o", str(out), "--bridge-id", "P30",
               "--entry-odom", str(tr["entry_odom_m"]), "--exit-odom", str(tr["exit_odom_m"])])
    assert rc == 0
    return out


def test_reference_build_and_info(smooth_ref, capsys):
    r = load_reference(smooth_ref)
    assert r.bridge_id == "P30" and r.ends_source == "surveyed" and r.span_m == pytest.approx(30.0)
    assert r.meta["fs_hz"] == pytest.approx(1000.0) and r.meta["wheelbase_m"] == 3.75
    assert r.meta["vehicle"]["axle_mass_front_kg"] == 1100.0
    # ends' geo-coordinates from that pass's GPS (offset 0, 0.3 m noise): chainage 1000/1030 m east
    from vbi_ros.geo import chainage_to_latlon, distance_m
    lat, lon = chainage_to_latlon(np.array([1000.0, 1030.0]), 36.08, 140.11)
    assert distance_m(r.entry_lat, r.entry_lon, lat[0], lon[0]) < 0.3
    assert distance_m(r.exit_lat, r.exit_lon, lat[1], lon[1]) < 0.3
    assert main(["reference", "info", str(smooth_ref)]) == 0
    assert "P30" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["smooth_ref_v10_X1", "roadA2D_ref_v10"])
def test_reference_build_estimated_ends(drives, tmp_path, name):
    """Without surveyed ends the signal gives them (align.estimate_ends, else the paper's max/min
    rule, which is ~0.26 m late on the smooth drive): at least as good as that baseline."""
    out = tmp_path / "est.npz"
    assert main(["reference", "build", str(drives / name), "-o", str(out), "--bridge-id", "P30"]) == 0
    r = load_reference(out)
    tr = json.loads((drives / f"{name}.truth.json").read_text())
    assert r.ends_source.startswith("estimated:")
    assert abs(r.entry_m - tr["entry_odom_m"]) < 0.3 and abs(r.exit_m - tr["exit_odom_m"]) < 0.3, \
        (r.ends_source, r.entry_m, r.exit_m)


def test_detect_writes_schema_json_lines(drives, smooth_ref, tmp_path):
    out = tmp_path / "ev.jsonl"
    bag = drives / "smooth_v13_X2.5_gps+8" / "smooth_v13_X2.5_gps+8.mcap"   # a bare .mcap
    assert main(["detect", str(bag), "--references", str(smooth_ref.parent), "-o", str(out),
                 "--min-score", "0", "--vehicle-id", "bus042"]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 2
    for line in lines:
        d = json.loads(line)
        assert d["schema"] == SCHEMA and d["bridge_id"] == "P30" and d["vehicle_id"] == "bus042"
        assert isinstance(d["stamp_ns"], int) and d["event"] in ("entry", "exit")
        for k in ("odom_m", "latitude", "longitude", "score", "gps_offset_m", "event_id", "method"):
            assert k in d
        assert BridgeEvent.from_json(line).to_json() == line
    ev = read_jsonl(out)
    assert ev[0].event == "entry" and ev[1].event == "exit" and ev[0].stamp_ns < ev[1].stamp_ns


def test_detect_smooth_drive_against_truth(drives, smooth_ref, capsys):
    assert main(["detect", str(drives / "smooth_v13_X2.5_gps+8"), "-r", str(smooth_ref)]) == 0
    ev = [BridgeEvent.from_json(line) for line in capsys.readouterr().out.splitlines()]
    tt = json.loads((drives / "smooth_v13_X2.5_gps+8.truth.json").read_text())
    tab = np.asarray(tt["table"]["rows"], float)
    errs = {e.event: np.interp(e.stamp_ns, tab[:, 0], tab[:, 1]) - tt["bridge"][f"{e.event}_chainage_m"]
            for e in ev}
    assert set(errs) == {"entry", "exit"} and max(map(abs, errs.values())) <= 0.10, errs
    assert ev[0].gps_offset_m == pytest.approx(8.0, abs=0.5)


def _copy_without(src: Path, dst: Path, drop: str) -> Path:
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    with AnyReader([src]) as r, Writer(dst, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for c in r.connections:
            if c.topic != drop:
                conns[c.id] = w.add_connection(c.topic, c.msgtype, typestore=r.typestore)
        for c, t, raw in r.messages():
            if c.id in conns:
                w.write(conns[c.id], t, raw)
    return dst


def test_bad_inputs_exit_2_with_a_clear_message(drives, smooth_ref, tmp_path, capsys):
    assert main(["detect", str(tmp_path / "nope"), "-r", str(smooth_ref)]) == 2
    assert "no such bag" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(smooth_ref.read_bytes()[:1000])
    assert main(["detect", str(drives / "smooth_v13_X2.5_gps+8"), "-r", str(bad)]) == 2
    assert "corrupt" in capsys.readouterr().err
    nogps = _copy_without(drives / "smooth_v13_X2.5_gps+8", tmp_path / "nogps", "/gps/fix")
    assert main(["detect", str(nogps), "-r", str(smooth_ref)]) == 2
    assert "/gps/fix" in capsys.readouterr().err
    assert main(["reference", "build", str(drives / "smooth_ref_v10_X1"), "-o", str(tmp_path / "x.npz"),
                 "--bridge-id", "P", "--entry-odom", "40"]) == 2
    assert "--exit-odom" in capsys.readouterr().err
    assert main(["reference", "build", str(drives / "smooth_ref_v10_X1"), "-o", str(tmp_path / "x.npz"),
                 "--bridge-id", "P", "--entry-odom", "400", "--exit-odom", "430"]) == 2
    assert "outside the recorded pass" in capsys.readouterr().err


def test_truncated_bag_is_a_clear_error(drives, smooth_ref, tmp_path, capsys):
    src = drives / "smooth_v13_X2.5_gps+8" / "smooth_v13_X2.5_gps+8.mcap"
    raw = src.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(raw[: len(raw) // 2])
    assert main(["detect", str(bad), "-r", str(smooth_ref)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and ("truncated" in err or "corrupt" in err or "cannot open" in err)


def test_plot_writes_png(drives, smooth_ref, tmp_path):
    out = tmp_path / "p.png"
    assert main(["plot", str(drives / "smooth_v13_X2.5_gps+8"), "--reference", str(smooth_ref),
                 "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
