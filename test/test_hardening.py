"""Issue 11: the cases a hostile or unlucky user found, each a test (numbers as in the issue).

The bag twins are written by the independent libraries (mcap's Writer, rosbags' Writer), from
the sample drive, so the events of every twin must equal those of the original bag.
"""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from bag_twins import (
    write_modified_mcap,
    write_restamped_mcap,
    write_rosbag2,
    write_unchunked_mcap,
)

from vbi_ros.contract import (
    DETECTOR_TOPICS,
    FRONT_IMU_TOPIC,
    GPS_TOPIC,
    Batch,
    TopicMap,
)
from vbi_ros.detector.config import DetectorConfig
from vbi_ros.detector.core import Detector
from vbi_ros.detector.offline import _feed, detect_bag
from vbi_ros.detector.reference import load_library, load_reference
from vbi_ros.errors import BagError, ReferenceFileError

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "sample_drive"
REFS = REPO / "bags" / "references"
T0_NS = 1_767_225_600_000_000_000
EVENTS = [("B1", "entry"), ("B1", "exit"), ("B2", "entry"), ("B2", "exit")]


def cli_subprocess(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """``vbi-ros ARGS`` in a fresh interpreter (the timeout only catches a hang)."""
    return subprocess.run([sys.executable, "-m", "vbi_ros.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO, check=False)


def cli(*args) -> subprocess.CompletedProcess:
    """``vbi-ros ARGS`` in this process (stdout/stderr captured), as a CompletedProcess."""
    import contextlib
    import io

    from vbi_ros.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:   # argparse errors
            rc = int(exc.code or 0)
    return subprocess.CompletedProcess(list(args), rc, out.getvalue(), err.getvalue())


def one_line_error(p: subprocess.CompletedProcess) -> str:
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return lines[0]


@pytest.fixture(scope="module")
def sample_events() -> list[dict]:
    refs = load_library(REFS)
    evs = [e.to_dict() for e in detect_bag(SAMPLE, refs, DetectorConfig())]
    assert [(e["bridge_id"], e["event"]) for e in evs] == EVENTS
    return evs


@pytest.fixture(scope="module")
def twins(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("twins")
    rename = {FRONT_IMU_TOPIC: "/imu_front/data", GPS_TOPIC: "/ublox/fix"}
    return {"unchunked": write_unchunked_mcap(SAMPLE, d / "unchunked.mcap"),
            "sqlite3": write_rosbag2(SAMPLE, d / "sqlite3_bag", storage="sqlite3"),
            "remapped": write_rosbag2(SAMPLE, d / "remapped", storage="mcap", rename=rename)}


def cli_events(p: subprocess.CompletedProcess) -> list[dict]:
    assert p.returncode == 0, p.stderr
    return [json.loads(line) for line in p.stdout.splitlines()]


# ---------------------------------------------------------------------------------------------
# case 1 and the bags real users have


def test_1_unchunked_bare_mcap_gives_the_events_of_its_chunked_twin(twins, sample_events):
    """Before: a quadratic scan (a 21 s drive did not finish in 300 s) and the CLI refused a bare
    .mcap without metadata.yaml. The timeout only catches the hang (the read takes ~1 s)."""
    p = cli_subprocess("detect", twins["unchunked"], "-r", REFS, timeout=240)
    assert cli_events(p) == sample_events


def test_sqlite3_bag_gives_the_events_of_its_mcap_twin(twins, sample_events):
    assert (twins["sqlite3"] / "sqlite3_bag.db3").is_file()
    assert cli_events(cli("detect", twins["sqlite3"], "-r", REFS)) == sample_events


def test_remapped_topics_through_one_topic_map(twins, sample_events, tmp_path):
    bag = twins["remapped"]
    err = one_line_error(cli("detect", bag, "-r", REFS))
    assert "missing topics" in err and "/imu_front/data" in err
    p = cli("detect", bag, "-r", REFS, "--topic", "front_imu=/imu_front/data", "--topic", "gps=/ublox/fix")
    assert cli_events(p) == sample_events
    # the same map as the topics: section of a detector.yaml (the node's params file layout)
    cfg = tmp_path / "detector.yaml"
    cfg.write_text("/**/detector_node:\n  ros__parameters:\n    topics:\n"
                   "      front_imu: /imu_front/data\n      gps: ublox/fix\n")
    assert cli_events(cli("detect", bag, "-r", REFS, "--detector-config", cfg)) == sample_events
    # a mapped topic of the wrong type is refused by name
    err = one_line_error(cli("detect", bag, "-r", REFS, "--topic", "front_imu=/vehicle/odom",
                             "--topic", "gps=/ublox/fix", "--topic", "odom=/imu_front/data"))
    assert "has type" in err
    assert TopicMap.parse(["front_imu=imu_front/data"]).bag_topic(FRONT_IMU_TOPIC) == "/imu_front/data"


def test_reference_build_and_discover_take_the_topic_map(twins, tmp_path):
    out = tmp_path / "B1.npz"
    common = ["--topic", "front_imu=/imu_front/data", "--topic", "gps=/ublox/fix"]
    p = cli("reference", "build", twins["remapped"], "-o", out, "--bridge-id", "B1",
            "--entry-odom", "50", "--exit-odom", "80", *common)
    assert p.returncode == 0, p.stderr
    ref_twin = load_reference(out)
    p = cli("reference", "build", SAMPLE, "-o", tmp_path / "orig.npz", "--bridge-id", "B1",
            "--entry-odom", "50", "--exit-odom", "80")
    assert p.returncode == 0, p.stderr
    np.testing.assert_array_equal(ref_twin.window.front_mps2, load_reference(tmp_path / "orig.npz").window.front_mps2)
    p = cli("discover", twins["remapped"], "--json", *common)
    assert p.returncode == 0, p.stderr
    assert p.stdout == cli("discover", SAMPLE, "--json").stdout.replace(str(SAMPLE), str(twins["remapped"]))


# ---------------------------------------------------------------------------------------------
# case 3: a header-stamp clock jump, offline as live


def test_3_clock_jump_offline_equals_live(tmp_path):
    """Stamps jump back 3 s at t = 9 s (between the bridges), log time monotonic. Before: the
    offline feed gave 0 events, feeding the same messages in log order gave the 4."""
    bag = write_restamped_mcap(SAMPLE, tmp_path / "jump.mcap",
                               lambda topic, t: -3_000_000_000 if t >= T0_NS + 9_000_000_000 else 0)
    refs = load_library(REFS)
    offline = [e.to_dict() for e in detect_bag(bag, refs, DetectorConfig())]
    from vbi_ros.bag.reader import read_bag
    data = read_bag(bag, DETECTOR_TOPICS)
    order = sorted((int(data[t].log_time_ns[i]), k, i) for k, t in enumerate(DETECTOR_TOPICS)
                   for i in range(len(data[t])))
    det = Detector(refs, DetectorConfig())
    live = []
    def message(b, i):
        vals = {k: (v[i:i + 1] if isinstance(v, np.ndarray) else v) for k, v in b.values.items()}
        return Batch(b.topic, b.kind, b.stamp_ns[i:i + 1], vals)
    for g in range(0, len(order), 100):   # 100 messages at a time, as they arrived
        for _, k, i in order[g:g + 100]:
            live += _feed(det, message(data[DETECTOR_TOPICS[k]], i))
    live += det.flush()
    live = [e.to_dict() for e in live]
    assert [(e["bridge_id"], e["event"]) for e in live] == EVENTS
    assert offline == live


# ---------------------------------------------------------------------------------------------
# cases 4 and 5: outputs never half-written, output-path errors one line with exit 2


@pytest.fixture(scope="module")
def corrupt_bag(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("bad") / "corrupt.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    return p


def test_4_detect_output_is_replaced_only_after_every_bag(corrupt_bag, tmp_path):
    out = tmp_path / "events.jsonl"
    out.write_text("previous run\n")
    one_line_error(cli("detect", SAMPLE, corrupt_bag, "-r", REFS, "-o", out))
    assert out.read_text() == "previous run\n"   # before: overwritten with the first bag's events
    fresh = tmp_path / "fresh.jsonl"
    one_line_error(cli("detect", corrupt_bag, SAMPLE, "-r", REFS, "-o", fresh))
    assert not fresh.exists()                    # before: a 0-byte file
    assert sorted(os.listdir(tmp_path)) == ["events.jsonl"]   # no temporary left behind
    p = cli("detect", SAMPLE, "-r", REFS, "-o", out)
    assert p.returncode == 0 and len(out.read_text().splitlines()) == 4


@pytest.mark.parametrize("target", ["missing_dir/x", "a_directory", "/proc/vbi_ros_out"])
def test_5_output_path_errors_are_one_line_exit_2(tmp_path, target):
    (tmp_path / "a_directory").mkdir()
    t = target if target.startswith("/") else str(tmp_path / target)
    for args in (["detect", SAMPLE, "-r", REFS, "-o", t + ".jsonl"],
                 ["reference", "build", SAMPLE, "-o", t + ".npz", "--bridge-id", "B1",
                  "--entry-odom", "50", "--exit-odom", "80"],
                 ["simulate", "--plot", t + ".png"],
                 ["simulate", "-o", t + "_bag"] if target != "a_directory" else ["simulate", "-o", t],
                 ["plot", SAMPLE, "-o", t + ".png"]):
        if target == "a_directory":
            args = [t if str(a).startswith(t + ".") else a for a in args]
        err = one_line_error(cli(*args))
        assert "error" in err, err
    assert not (tmp_path / "missing_dir").exists()   # never created silently
    assert os.listdir(tmp_path / "a_directory") == []


def test_5_broken_pipe_exits_quietly():
    """``vbi-ros detect ... | head -1`` with the reader gone before the first line."""
    p = subprocess.Popen([sys.executable, "-m", "vbi_ros.cli", "detect", str(SAMPLE), "-r", str(REFS)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(600) == 141 and err == "", err


# ---------------------------------------------------------------------------------------------
# cases 6 and 9: references that lie or are broken


def _npz_with(tmp_path: Path, name: str, edit) -> Path:
    """A copy of the sample reference B1 with some members replaced: ``edit(dict name->bytes)``."""
    members = {}
    with zipfile.ZipFile(REFS / "B1.npz") as z:
        for n in z.namelist():
            members[n] = z.read(n)
    edit(members)
    out = tmp_path / name
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for n, data in members.items():
            z.writestr(n, data)
    return out


def _npy_header(shape: tuple, descr: str = "<f4") -> bytes:
    d = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode("latin1")
    pad = 64 - (10 + len(d) + 1) % 64
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(d) + pad + 1) + d + b" " * pad + b"\n"


def test_6_reference_declaring_a_huge_array_is_refused_before_allocating(tmp_path):
    bomb = _npz_with(tmp_path, "bomb.npz",
                     lambda m: m.update({"front_mps2.npy": _npy_header((200_000_000,)) + bytes(1 << 20)}))
    assert bomb.stat().st_size < 2 << 20
    tracemalloc.start()
    try:
        with pytest.raises(ReferenceFileError, match="declares"):
            load_reference(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20, peak   # before: numpy allocated the declared 800 MB first


def _one_chunk_mcap(compression: bytes, payload: bytes, declared: int) -> bytes:
    """A minimal MCAP: header, one Chunk record (declared uncompressed size ``declared``),
    DataEnd, Footer."""
    body = (struct.pack("<QQQI", 0, 0, declared, 0) + struct.pack("<I", len(compression)) + compression
            + struct.pack("<Q", len(payload)) + payload)
    rec = lambda op, b: bytes([op]) + struct.pack("<Q", len(b)) + b
    magic = b"\x89MCAP0\r\n"
    return (magic + rec(0x01, struct.pack("<II", 0, 0)) + rec(0x06, body) + rec(0x0F, struct.pack("<I", 0))
            + rec(0x02, struct.pack("<QQI", 0, 0, 0)) + magic)


def test_6_lz4_chunk_expanding_beyond_its_declared_size_is_bounded(tmp_path):
    """An lz4 chunk of < 1 MB that inflates to 200 MiB while declaring 1 MiB. Before: inflated
    in full (200 MiB allocated) and only then refused."""
    import lz4.frame

    from vbi_ros.bag.reader import read_bag
    p = tmp_path / "lz4_bomb.mcap"
    p.write_bytes(_one_chunk_mcap(b"lz4", lz4.frame.compress(bytes(200 << 20)), 1 << 20))
    assert p.stat().st_size < 2 << 20
    tracemalloc.start()
    try:
        with pytest.raises(BagError, match="lz4"):
            read_bag(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20, peak


def test_6_chunk_declaring_an_impossible_size_is_refused(tmp_path):
    """A chunk header may claim any uncompressed size: refused by its bound, not allocated."""
    from vbi_ros.bag.reader import _scan_file, read_bag
    mcap = next(SAMPLE.glob("*.mcap"))
    at = _scan_file(mcap).chunks[0].record_offset   # the first Chunk record
    src = mcap.read_bytes()
    assert src[at] == 0x06
    bomb = bytearray(src)
    struct.pack_into("<Q", bomb, at + 9 + 16, 400 << 20)   # its uncompressed_size field
    p = tmp_path / "bomb.mcap"
    p.write_bytes(bytes(bomb))
    p2 = tmp_path / "zstd_unknown_size.mcap"
    import zstandard
    frame = zstandard.ZstdCompressor(write_content_size=False).compress(bytes(50 << 20))
    p2.write_bytes(_one_chunk_mcap(b"zstd", frame, 400 << 20))   # no content size in the frame
    tracemalloc.start()
    try:
        for bag in (p, p2):
            with pytest.raises(BagError, match="decompression bomb|corrupt"):
                read_bag(bag)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20, peak


@pytest.mark.parametrize("value", [None, "3.75"])
def test_9_reference_without_a_numeric_wheelbase_is_refused(tmp_path, value):
    def edit(m):
        meta = json.loads(np.lib.format.read_array(__import__("io").BytesIO(m["meta.npy"])).tobytes())
        if value is None:
            meta.pop("wheelbase_m")
        else:
            meta["wheelbase_m"] = value
        buf = __import__("io").BytesIO()
        np.save(buf, np.frombuffer(json.dumps(meta).encode(), np.uint8))
        m["meta.npy"] = buf.getvalue()
    with pytest.raises(ReferenceFileError, match="wheelbase_m"):
        load_reference(_npz_with(tmp_path, "wb.npz", edit))


def test_9_random_bytes_as_a_reference(tmp_path):
    p = tmp_path / "random.npz"
    p.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(ReferenceFileError) as err:
        load_reference(p)
    assert "allow_pickle" not in str(err.value) and "not an .npz" in str(err.value)


def test_9_all_nan_front_imu_is_reported_as_such(tmp_path):
    nan = struct.pack("<d", float("nan"))

    def kill_front(topic, t, data):
        if topic == FRONT_IMU_TOPIC:
            data[-80:-72] = nan
    bag = write_modified_mcap(SAMPLE, tmp_path / "dead_front.mcap", kill_front)
    err = one_line_error(cli("detect", bag, "-r", REFS))
    assert "NaN" in err and FRONT_IMU_TOPIC in err, err


def test_fleet_takes_the_topic_map_and_sqlite3_bags(twins, sample_events, tmp_path):
    pytest.importorskip("distributed")
    import shutil

    import pyarrow.parquet as pq
    bags = tmp_path / "bags" / "bus-01"
    bags.mkdir(parents=True)
    shutil.copytree(twins["remapped"], bags / "remapped")
    p = cli("fleet", bags, "--references", REFS, "-o", tmp_path / "out", "--quiet",
            "--topic", "front_imu=/imu_front/data", "--topic", "gps=/ublox/fix")
    assert p.returncode == 0, p.stderr
    shutil.copytree(twins["sqlite3"], tmp_path / "bags2" / "bus-02" / "sqlite3_bag")
    p = cli("fleet", tmp_path / "bags2", "--references", REFS, "-o", tmp_path / "out2", "--quiet")
    assert p.returncode == 0, p.stderr
    want = [(e["bridge_id"], e["event"], e["stamp_ns"]) for e in sample_events]
    for out in ("out", "out2"):
        rows = pq.read_table(tmp_path / out / "events.parquet").to_pylist()
        assert sorted((r["bridge_id"], r["event"], r["stamp_ns"]) for r in rows) == sorted(want), out
