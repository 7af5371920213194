"""rosbag2 MCAP I/O: numpy CDR codec vs rosbags, Drive round trip, rosbags/mcap readers on our
bags, the shared sample drives, and bad input (missing, not a bag, truncated, corrupt, topics)."""
from __future__ import annotations

import json
import os
import shutil
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from vbi_ros.bag import cdr
from vbi_ros.bag.reader import (DETECTOR_TOPICS, ReadStats, bag_info, iter_batches, read_bag)
from vbi_ros.bag.typestore import IMU, NAVSATFIX, ODOMETRY, STRING, get_typestore
from vbi_ros.bag.writer import (CONTRACT_TOPICS, FRONT_IMU_TOPIC, GPS_TOPIC, ODOM_TOPIC,
                                REAR_IMU_TOPIC, TRUTH_TOPIC, write_drive_bag, write_encoded_bag)
from vbi_ros.drive import (BridgeSite, Drive, GpsSeries, ImuSeries, OdomSeries, SimulationTrace,
                           TruthSeries)
from vbi_ros.errors import BagError
from vbi_ros.geo import chainage_to_latlon

T0_NS = 1_767_225_600_000_000_000
G = 9.81
DRIVES = ["smooth_ref_v10_X1", "smooth_v13_X2.5_gps+8", "roadA2D_ref_v10",
          "roadA2D_v16_wander0.15_gps-12"]


def make_drive(duration_s: float = 4.0, fs_hz: float = 1000.0, speed_mps: float = 10.0,
               seed: int = 0) -> Drive:
    """A synthetic drive made directly with numpy (irrational sample times on purpose)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * fs_hz)) + 1
    t = np.arange(n) / fs_hz
    acc_f = 0.05 * np.sin(2 * np.pi * 1.5 * t) + rng.normal(0, 0.01, n)
    acc_r = 0.05 * np.sin(2 * np.pi * 1.5 * t - 0.3) + rng.normal(0, 0.012, n)
    t_odom = np.arange(0, duration_s + 1e-9, 0.01)
    t_gps = np.arange(0, duration_s + 1e-9, 0.1) + 0.0037
    lat, lon = chainage_to_latlon(speed_mps * t_gps + 8.0 + rng.normal(0, 0.3, t_gps.size),
                                  36.08, 140.11)
    empty = np.zeros(0)
    trace = SimulationTrace(t, speed_mps * t, speed_mps * t - 3.75, acc_f, acc_r, *([empty] * 5))
    return Drive(
        t0_ns=T0_NS, fs_hz=fs_hz, imu=ImuSeries(t, acc_f, acc_r, 0.01, 0.012),
        odom=OdomSeries(t_odom, 1.002 * speed_mps * t_odom, np.full(t_odom.size, speed_mps)),
        gps=GpsSeries(t_gps, lat, lon, 20.0 + rng.normal(0, 0.5, t_gps.size), 0.3),
        truth=TruthSeries(t_odom, speed_mps * t_odom - 10.0, np.full(t_odom.size, speed_mps)),
        trace=trace, bridges=[BridgeSite("P30", 0.0, 30.0), BridgeSite("B2", 50.0, 62.5)],
        wheelbase_m=3.75, metadata={"seed": seed, "scenario": {"speed_mps": speed_mps}})


@pytest.fixture(scope="module")
def drive() -> Drive:
    return make_drive()


@pytest.fixture(scope="module")
def bag(drive, tmp_path_factory) -> Path:
    return write_drive_bag(drive, tmp_path_factory.mktemp("bags") / "drive", compression="zstd")


@pytest.fixture(scope="module")
def plain_bag(drive, tmp_path_factory) -> Path:
    return write_drive_bag(drive, tmp_path_factory.mktemp("bags") / "plain")


def _mcap(bagdir: Path) -> Path:
    return next(bagdir.glob("*.mcap"))


# ---------------------------------------------------------------------------------------------
# codec


@pytest.mark.parametrize("frame", ["front_axle", "rear_axle", "", "x", "abcdefgh", "imu_link_7"])
def test_imu_codec_is_byte_identical_to_rosbags(frame):
    store = get_typestore()
    rng = np.random.default_rng(3)
    stamps = np.sort(rng.integers(0, 2**31 * 10**9, 50)).astype(np.int64)
    acc = rng.normal(9.81, 2.0, (50, 3))
    rows = cdr.encode_imu(stamps, acc[:, 2], frame, 2.5e-4, acc_x=acc[:, 0], acc_y=acc[:, 1])
    for i in range(len(stamps)):
        ref = store.serialize_cdr(cdr.imu_message(int(stamps[i]), frame, acc[i], 2.5e-4), IMU)
        assert rows[i].tobytes() == bytes(ref)
    size = rows.shape[1]
    stamp, values, ok = cdr.decode_fixed(IMU, rows.reshape(-1), np.arange(50) * size,
                                         np.full(50, size))
    assert ok.all() and values["frame_id"] == frame
    np.testing.assert_array_equal(stamp, stamps)
    np.testing.assert_array_equal(values["acc_z"], acc[:, 2])
    np.testing.assert_array_equal(values["acc_x"], acc[:, 0])


def test_decode_mixed_layouts_in_one_array():
    """Different frame ids (same and other lengths) and a big-endian message in one buffer."""
    store = get_typestore()
    frames = ["front_axle", "front_axlf", "rear_axle", "front_axle"]
    acc = np.array([9.8, 9.7, 9.6, 9.5])
    msgs = [bytes(store.serialize_cdr(cdr.imu_message(i, f, (0, 0, a)), IMU))
            for i, (f, a) in enumerate(zip(frames, acc))]
    msgs.append(bytes(store.serialize_cdr(cdr.imu_message(9, "x", (0, 0, 1.0)), IMU,
                                          little_endian=False)))
    lengths = np.array([len(m) for m in msgs])
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    buf = np.frombuffer(b"".join(msgs), dtype=np.uint8)
    stamp, values, ok = cdr.decode_fixed(IMU, buf, offsets, lengths)
    np.testing.assert_array_equal(ok, [True, True, True, True, False])
    np.testing.assert_array_equal(stamp[:4], [0, 1, 2, 3])
    np.testing.assert_array_equal(values["acc_z"][:4], acc)
    assert list(values["frame_id"][:4]) == frames
    assert cdr.decode_with_rosbags(IMU, msgs[4]) == (9, {"acc_x": 0.0, "acc_y": 0.0,
                                                         "acc_z": 1.0, "frame_id": "x"})


@pytest.mark.parametrize("frame,child", [("odom", "base_link"), ("map", "front_axle"), ("", ""),
                                         ("abc", "abcdefg")])
def test_odometry_codec_is_byte_identical_to_rosbags(frame, child):
    store = get_typestore()
    stamps = np.array([0, 1, T0_NS, 2**31 * 10**9 - 1], dtype=np.int64)
    x = np.array([0.0, -1.5, 1234.5678, np.pi])
    v = np.array([0.0, 3.0, 12.5, -np.e])
    rows = cdr.encode_odometry(stamps, x, v, frame, child)
    for i in range(len(stamps)):
        ref = store.serialize_cdr(cdr.odometry_message(int(stamps[i]), frame, child, x[i], v[i]),
                                  ODOMETRY)
        assert rows[i].tobytes() == bytes(ref)


@pytest.mark.parametrize("frame", ["gps", "", "abcd", "abcde"])
def test_navsatfix_codec_is_byte_identical_to_rosbags(frame):
    store = get_typestore()
    stamps = np.array([5, T0_NS], dtype=np.int64)
    lat, lon, alt = np.array([36.08, -33.9]), np.array([140.11, 151.2]), np.array([20.0, -3.5])
    rows = cdr.encode_navsatfix(stamps, lat, lon, alt, frame, 0.3)
    for i in range(2):
        ref = store.serialize_cdr(cdr.navsatfix_message(int(stamps[i]), frame, lat[i], lon[i],
                                                        alt[i], 0.3), NAVSATFIX)
        assert rows[i].tobytes() == bytes(ref)


def test_stamp_out_of_range_is_refused():
    with pytest.raises(ValueError):
        cdr.encode_imu(np.array([-1]), np.array([0.0]), "f", 0.0)


# ---------------------------------------------------------------------------------------------
# round trip


@pytest.mark.parametrize("which", ["bag", "plain_bag"])
def test_round_trip_exact(which, request, drive):
    path = request.getfixturevalue(which)
    data = read_bag(path)
    assert set(data.topics) == set(CONTRACT_TOPICS)
    t_imu = drive.stamp_ns(drive.imu.t_s)
    for topic, acc, frame in [(FRONT_IMU_TOPIC, drive.imu.acc_front_mps2, "front_axle"),
                              (REAR_IMU_TOPIC, drive.imu.acc_rear_mps2, "rear_axle")]:
        b = data[topic]
        assert b.kind == "imu" and b.values["frame_id"] == frame
        np.testing.assert_array_equal(b.stamp_ns, t_imu)
        np.testing.assert_array_equal(b.log_time_ns, t_imu)  # log time = header stamp
        np.testing.assert_array_equal(b.values["acc_z_mps2"], acc + G)
        assert not np.any(b.values["acc_x_mps2"]) and not np.any(b.values["acc_y_mps2"])
    odom = data[ODOM_TOPIC]
    assert odom.kind == "odom"
    np.testing.assert_array_equal(odom.stamp_ns, drive.stamp_ns(drive.odom.t_s))
    np.testing.assert_array_equal(odom.values["distance_m"], drive.odom.distance_m)
    np.testing.assert_array_equal(odom.values["speed_mps"], drive.odom.speed_mps)
    truth = data[TRUTH_TOPIC]
    assert truth.kind == "truth" and truth.values["frame_id"] == "map"
    np.testing.assert_array_equal(truth.values["chainage_m"], drive.truth.chainage_m)
    gps = data[GPS_TOPIC]
    assert gps.kind == "gps"
    np.testing.assert_array_equal(gps.stamp_ns, drive.stamp_ns(drive.gps.t_s))
    np.testing.assert_array_equal(gps.values["latitude_deg"], drive.gps.latitude_deg)
    np.testing.assert_array_equal(gps.values["longitude_deg"], drive.gps.longitude_deg)
    np.testing.assert_array_equal(gps.values["altitude_m"], drive.gps.altitude_m)
    assert np.all(gps.values["status"] == 0)  # STATUS_FIX
    assert data.stats.messages_lost == 0 and data.stats.fallback_messages == 0


def test_batches_are_time_ordered_and_chunking_invariant(bag):
    whole = read_bag(bag)
    for max_batch in (1, 997, 50_000):
        batches = list(iter_batches(bag, max_batch=max_batch)) if max_batch > 1 else \
            list(iter_batches(bag, topics=[GPS_TOPIC, ODOM_TOPIC], max_batch=1))
        firsts = [int(b.log_time_ns[0]) for b in batches]
        assert firsts == sorted(firsts)
        assert all(1 <= len(b) <= max_batch for b in batches)
        assert len({b.topic for b in batches}) >= 2
        for topic in {b.topic for b in batches}:
            mine = [b for b in batches if b.topic == topic]
            np.testing.assert_array_equal(np.concatenate([b.stamp_ns for b in mine]),
                                          whole[topic].stamp_ns)
            key = "acc_z_mps2" if mine[0].kind == "imu" else next(
                k for k in mine[0].values if k != "frame_id")
            np.testing.assert_array_equal(np.concatenate([b.values[key] for b in mine]),
                                          whole[topic].values[key])
        if max_batch == 997:
            # time slices hold at most one batch per topic, so batches 5 apart are in different
            # slices: every message of batch i precedes every message of batch i + 5
            ends = np.maximum.accumulate([int(b.log_time_ns[-1]) for b in batches])
            lags = [ends[i] - firsts[i + len(CONTRACT_TOPICS)] for i in range(len(batches) - 5)]
            assert max(lags) <= 0


def test_rosbags_anyreader_reads_our_bag(bag, drive):
    from rosbags.highlevel import AnyReader

    store = get_typestore()
    with AnyReader([bag], default_typestore=store) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == CONTRACT_TOPICS
        counts = {t: c.msgcount for t, c in conns.items()}
        assert counts[FRONT_IMU_TOPIC] == counts[REAR_IMU_TOPIC] == drive.imu.t_s.size
        assert counts[ODOM_TOPIC] == drive.odom.t_s.size
        assert counts[GPS_TOPIC] == drive.gps.t_s.size
        first: dict[str, object] = {}
        times: dict[str, list[int]] = {}
        last = -1
        for conn, t, raw in reader.messages():
            assert t >= last  # interleaved in time order
            last = t
            times.setdefault(conn.topic, []).append(t)
            if conn.topic not in first:
                first[conn.topic] = store.deserialize_cdr(raw, conn.msgtype)
                stamp = first[conn.topic].header.stamp
                assert stamp.sec * 10**9 + stamp.nanosec == t
    rates = {k: 1e9 / np.median(np.diff(v)) for k, v in times.items()}
    assert rates[FRONT_IMU_TOPIC] == pytest.approx(1000.0)
    assert rates[ODOM_TOPIC] == pytest.approx(100.0)
    assert rates[GPS_TOPIC] == pytest.approx(10.0)
    imu = first[REAR_IMU_TOPIC]
    assert imu.header.frame_id == "rear_axle"
    assert imu.orientation_covariance[0] == -1 and imu.angular_velocity_covariance[0] == -1
    np.testing.assert_array_equal(imu.linear_acceleration_covariance.reshape(3, 3),
                                  np.eye(3) * 0.012**2)
    assert imu.orientation.w == 1.0
    assert imu.linear_acceleration.z == pytest.approx(G + drive.imu.acc_rear_mps2[0], abs=0)
    fix = first[GPS_TOPIC]
    assert (fix.status.status, fix.status.service) == (fix.status.STATUS_FIX, fix.status.SERVICE_GPS)
    assert fix.position_covariance_type == fix.COVARIANCE_TYPE_DIAGONAL_KNOWN
    np.testing.assert_allclose(np.diag(fix.position_covariance.reshape(3, 3)), [0.09] * 3)
    odom = first[ODOM_TOPIC]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert odom.pose.pose.orientation.w == 1.0
    truth = first[TRUTH_TOPIC]
    assert (truth.header.frame_id, truth.child_frame_id) == ("map", "front_axle")


@pytest.mark.parametrize("compression", [None, "zstd"])
def test_bulk_writer_equals_rosbags_per_message_writer(tmp_path, compression):
    """Our chunk-at-once MCAP storage writes exactly the bytes of rosbags' own write loop."""
    from vbi_ros.bag.writer import encode_drive

    drive = make_drive(duration_s=7.0, seed=2)  # > 4 MiB: several chunks
    topics = {t: (CONTRACT_TOPICS[t], s, rows) for t, (s, rows) in encode_drive(drive).items()}
    from mcap.reader import make_reader
    from vbi_ros.bag.reader import _decompress, _scan_file

    out = {}
    for name, kwargs in [("rosbags", dict(bulk=False)), ("bulk", dict(crc=False)), ("crc", {})]:
        path = tmp_path / name / "bag"
        write_encoded_bag(path, topics, compression=compression, custom_data={"k": "v"}, **kwargs)
        out[name] = (bytearray((path / "bag.mcap").read_bytes()),
                     (path / "metadata.yaml").read_text())
    assert out["bulk"] == out["rosbags"]
    # with CRCs (and checksummed zstd frames): the same chunk records, with right CRC-32s
    crc_file = tmp_path / "crc" / "bag" / "bag.mcap"
    ref_file = tmp_path / "rosbags" / "bag" / "bag.mcap"
    info, ref_info = _scan_file(crc_file), _scan_file(ref_file)
    chunks, ref_chunks = info.chunks, ref_info.chunks
    assert len(chunks) == len(ref_chunks) >= 3
    with open(crc_file, "rb") as f, open(ref_file, "rb") as g:
        for ch, ref in zip(chunks, ref_chunks):
            assert (ch.start_ns, ch.end_ns, ch.uncompressed_size) == \
                (ref.start_ns, ref.end_ns, ref.uncompressed_size)
            data = _decompress(info, ch, f)
            assert data == _decompress(ref_info, ref, g)
            assert ch.crc == zlib.crc32(data) and ref.crc == 0
    if compression is None:  # byte for byte, but for each chunk's uncompressed_crc field
        raw = out["crc"][0]
        for ch in chunks:
            at = ch.record_offset + 9 + 24
            raw[at:at + 4] = bytes(4)
        assert out["crc"] == out["rosbags"]
    with open(crc_file, "rb") as f:  # the mcap library checks the CRCs as it reads
        n = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == sum(len(s) for _, s, _ in topics.values())


def test_metadata_compression_and_custom_data(bag, plain_bag, drive):
    from mcap.reader import make_reader

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    with open(_mcap(bag), "rb") as f:
        summary = make_reader(f).get_summary()
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
    with open(_mcap(plain_bag), "rb") as f:
        summary = make_reader(f).get_summary()
    assert {ci.compression for ci in summary.chunk_indexes} == {""}
    for path in (bag, _mcap(bag)):  # the directory and the bare .mcap carry the bridge truth
        info = bag_info(path)
        assert info.vbi_ros["bridges"][1] == {"bridge_id": "B2", "entry_chainage_m": 50.0,
                                              "exit_chainage_m": 62.5}
        assert info.vbi_ros["wheelbase_m"] == 3.75 and info.vbi_ros["metadata"]["seed"] == 0
        assert info.rate_hz(FRONT_IMU_TOPIC) == pytest.approx(1000.0, rel=1e-3)
        assert info.topics[GPS_TOPIC].count == drive.gps.t_s.size
    assert bag_info(bag).compression == ["zstd"]


def test_split_bag_of_two_files_reads_as_one(tmp_path, drive):
    """A rosbag2 directory listing two .mcap files (a split recording) merges by time."""
    from vbi_ros.bag.writer import encode_drive

    enc = encode_drive(drive)
    t_split = int(drive.stamp_ns(np.array([1.5]))[0])
    split = tmp_path / "split"
    split.mkdir()
    metas = []
    for part, keep in (("a", lambda t: t < t_split), ("b", lambda t: t >= t_split)):
        topics = {}
        for topic, (stamps, rows) in enc.items():
            sel = np.flatnonzero(keep(stamps))
            topics[topic] = (CONTRACT_TOPICS[topic], stamps[sel], rows(0, len(stamps))[sel])
        write_encoded_bag(tmp_path / part, topics)
        shutil.copy(tmp_path / part / f"{part}.mcap", split / f"{part}.mcap")
        metas.append(yaml.safe_load((tmp_path / part / "metadata.yaml").read_text()))
    meta = metas[0]
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["b.mcap", "a.mcap"]
    (split / "metadata.yaml").write_text(yaml.safe_dump(meta))
    whole = read_bag(split)
    np.testing.assert_array_equal(whole[REAR_IMU_TOPIC].stamp_ns, drive.stamp_ns(drive.imu.t_s))
    np.testing.assert_array_equal(whole[ODOM_TOPIC].values["distance_m"], drive.odom.distance_m)
    firsts = [int(b.log_time_ns[0]) for b in iter_batches(split, max_batch=500)]
    assert firsts == sorted(firsts)
    assert bag_info(split).topics[FRONT_IMU_TOPIC].count == drive.imu.t_s.size


def test_empty_series_are_written_as_empty_topics(tmp_path):
    d = make_drive(duration_s=0.3)
    d.gps = GpsSeries(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), 0.3)  # no fix at all
    bag = write_drive_bag(d, tmp_path / "nogps")
    data = read_bag(bag)
    assert len(data[GPS_TOPIC]) == 0 and data[GPS_TOPIC].kind == "gps"
    assert len(data[FRONT_IMU_TOPIC]) == d.imu.t_s.size
    assert bag_info(bag).topics[GPS_TOPIC].count == 0


def test_reads_bags_of_the_mcap_library_writer(tmp_path, drive):
    """An independent writer: CRCs on, lz4 or no chunking (messages outside chunks)."""
    from mcap.writer import CompressionType, Writer

    store = get_typestore()
    encoded_t = drive.stamp_ns(drive.imu.t_s)[:300]
    rows = cdr.encode_imu(encoded_t, drive.imu.acc_front_mps2[:300] + G, "front_axle", 1e-4)
    for name, kwargs in [("lz4", dict(compression=CompressionType.LZ4, chunk_size=4096)),
                         ("loose", dict(use_chunking=False))]:
        path = tmp_path / f"{name}.mcap"
        with open(path, "wb") as f:
            w = Writer(f, **kwargs)
            w.start("ros2", "test")
            sid = w.register_schema(IMU, "ros2msg", store.generate_msgdef(IMU)[0].encode())
            cid = w.register_channel(FRONT_IMU_TOPIC, "cdr", sid)
            for i, t in enumerate(encoded_t.tolist()):
                data = rows[i].tobytes()
                if i % 7 == 3:  # some big-endian messages: the rosbags fallback path
                    msg = cdr.imu_message(t, "front_axle", (0, 0, rows[i, -80:-72].view("<f8")[0]))
                    data = bytes(store.serialize_cdr(msg, IMU, little_endian=False))
                w.add_message(cid, t, data, t)
                if i == 100:  # a garbage message: counted and dropped, the others kept
                    w.add_message(cid, t, b"\x00\x01\x00\x00garbage", t)
            w.finish()
        stats = ReadStats()
        batches = list(iter_batches(path, stats=stats, max_batch=128))
        b = read_bag(path)[FRONT_IMU_TOPIC]
        np.testing.assert_array_equal(b.stamp_ns, encoded_t)
        np.testing.assert_array_equal(b.values["acc_z_mps2"], drive.imu.acc_front_mps2[:300] + G)
        assert b.values["frame_id"] == "front_axle"
        assert stats.fallback_messages == len(range(3, 300, 7))
        assert stats.rejected == {FRONT_IMU_TOPIC: 1}
        assert sum(len(x) for x in batches) == 300


# ---------------------------------------------------------------------------------------------
# shared sample drives (independent simulator)


@pytest.mark.parametrize("name", DRIVES)
def test_shared_drives_read(reference_data, name):
    from rosbags.highlevel import AnyReader

    bagdir = reference_data / "drives" / name
    if not bagdir.is_dir():
        pytest.skip(f"{bagdir} absent")
    meta = yaml.safe_load((bagdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    expected = {t["topic_metadata"]["name"]: t["message_count"]
                for t in meta["topics_with_message_count"]}
    truth = json.loads((reference_data / "drives" / f"{name}.truth.json").read_text())
    for path in (bagdir, _mcap(bagdir)):
        data = read_bag(path)
        assert {t: len(b) for t, b in data.topics.items()} == expected
        front = data[FRONT_IMU_TOPIC]
        assert front.stamp_ns[0] == truth["first_stamp_ns"]
        assert np.mean(front.values["acc_z_mps2"]) == pytest.approx(G, abs=0.05)  # gravity in
        assert np.all(np.diff(data[ODOM_TOPIC].values["distance_m"]) >= 0)
    store = get_typestore()
    with AnyReader([bagdir], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic in (REAR_IMU_TOPIC, GPS_TOPIC)]
        n = {REAR_IMU_TOPIC: 0, GPS_TOPIC: 0}
        for conn, _, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            i = n[conn.topic]
            n[conn.topic] += 1
            if conn.topic == GPS_TOPIC:
                assert data[GPS_TOPIC].values["longitude_deg"][i] == msg.longitude
            elif i < 2000:
                assert data[REAR_IMU_TOPIC].values["acc_z_mps2"][i] == msg.linear_acceleration.z


# ---------------------------------------------------------------------------------------------
# bad input


def test_missing_and_not_a_bag(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "nope")
    with pytest.raises(BagError, match="not a rosbag2 bag"):
        read_bag(tmp_path)
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello, I am not a bag\n")
    with pytest.raises(BagError, match="junk.mcap.*not an MCAP"):
        list(iter_batches(junk))
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "metadata.yaml").write_text("::: not yaml [")
    with pytest.raises(BagError, match="metadata"):
        bag_info(tmp_path / "d")


def test_truncated_bag(bag, tmp_path):
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    mcap = _mcap(cut)
    size = mcap.stat().st_size
    os.truncate(mcap, size // 2)
    with pytest.raises(BagError, match="truncated"):
        read_bag(cut)
    with pytest.raises(BagError, match="truncated"):
        iter_batches(mcap)  # raised at the call, before any batch
    stats = ReadStats()
    n = sum(len(b) for b in iter_batches(cut, allow_truncated=True, stats=stats))
    full = sum(t.count for t in bag_info(bag).topics.values())
    assert stats.truncated and 0 < n < full
    assert stats.messages_lost == full - n
    # the bare truncated .mcap has no counts to compare with: loss unknown, not zero
    stats = ReadStats()
    assert sum(len(b) for b in iter_batches(mcap, allow_truncated=True, stats=stats)) == n
    assert stats.messages_lost is None
    # what was read is exact
    part = read_bag(cut, allow_truncated=True)[FRONT_IMU_TOPIC]
    whole = read_bag(bag)[FRONT_IMU_TOPIC]
    np.testing.assert_array_equal(part.values["acc_z_mps2"],
                                  whole.values["acc_z_mps2"][:len(part)])


def test_truncated_between_chunk_and_its_indexes(plain_bag, tmp_path):
    """Cut after the first MessageIndex of a chunk: that chunk is still read completely."""
    from vbi_ros.bag.reader import _scan_file

    src = _mcap(plain_bag)
    chunks = _scan_file(src).chunks
    ch = chunks[2]
    end = ch.data_offset + ch.data_length
    raw = src.read_bytes()
    assert raw[end] == 0x07  # a MessageIndex record follows the chunk
    first_index_len = 9 + int.from_bytes(raw[end + 1:end + 9], "little")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:end + first_index_len])
    whole = read_bag(plain_bag)
    part = read_bag(cut, allow_truncated=True)
    assert part.stats.truncated and part.stats.messages_lost is None
    n_front = len(part[FRONT_IMU_TOPIC])
    assert n_front > 0 and len(part[REAR_IMU_TOPIC]) == n_front  # both IMUs, whole chunk
    for topic, batch in part.topics.items():
        np.testing.assert_array_equal(batch.stamp_ns, whole[topic].stamp_ns[:len(batch)])
    last = max(int(b.log_time_ns[-1]) for b in part.topics.values() if len(b))
    assert last == ch.end_ns
    assert bag_info(cut, allow_truncated=True).topics[FRONT_IMU_TOPIC].count == n_front


def test_corrupt_bytes(bag, plain_bag, tmp_path):
    from vbi_ros.bag.reader import _scan_file

    # bad magic
    p = tmp_path / "magic.mcap"
    raw = bytearray(_mcap(plain_bag).read_bytes())
    raw[1:5] = b"XXXX"
    p.write_bytes(raw)
    with pytest.raises(BagError, match="not an MCAP"):
        read_bag(p)
    # a flipped byte in a message record of an uncompressed chunk (caught by the index check)
    raw = bytearray(_mcap(plain_bag).read_bytes())
    sample = cdr.encode_imu(np.array([T0_NS]), np.array([0.0]), "front_axle", 0.01**2)[0]
    at = raw.find(sample[:16].tobytes()) - 31  # record start of the first front IMU message
    assert at > 0 and raw[at] == 0x05
    raw[at + 9] ^= 0xFF  # channel id of that record
    p = tmp_path / "flip.mcap"
    p.write_bytes(raw)
    with pytest.raises(BagError, match="corrupt"):
        read_bag(p)
    # one flipped bit inside a zstd chunk's payload (the frame checksum catches it)
    raw = bytearray(_mcap(bag).read_bytes())
    ch = _scan_file(_mcap(bag)).chunks[1]
    raw[ch.data_offset + ch.data_length // 2] ^= 0x10
    p = tmp_path / "zstd_flip.mcap"
    p.write_bytes(raw)
    with pytest.raises(BagError, match="corrupt"):
        read_bag(p)
    # a zstd chunk whose payload is garbage
    raw = bytearray(_mcap(bag).read_bytes())
    at = raw.find(b"\x28\xb5\x2f\xfd")  # zstd frame magic of the first chunk
    raw[at:at + 64] = bytes(64)
    p = tmp_path / "zstd.mcap"
    p.write_bytes(raw)
    with pytest.raises(BagError, match="corrupt"):
        read_bag(p)


def test_random_byte_flips_in_the_data_section_never_pass_silently(tmp_path):
    """Every single-byte flip in the chunks or message indexes of our bag is a BagError."""
    from vbi_ros.bag.reader import _scan_file

    src = write_drive_bag(make_drive(duration_s=0.6), tmp_path / "small") / "small.mcap"
    chunks = _scan_file(src).chunks
    lo, hi = chunks[0].record_offset, chunks[-1].data_offset + chunks[-1].data_length
    raw = src.read_bytes()
    rng = np.random.default_rng(7)
    p = tmp_path / "flipped.mcap"
    for at in rng.integers(lo, hi + 200, 150).tolist():  # + message index records after it
        bad = bytearray(raw)
        bad[at] ^= 1 << int(rng.integers(0, 8))
        p.write_bytes(bad)
        with pytest.raises(BagError):
            read_bag(p)


def _topic_rows(drive: Drive, topics):
    t = drive.stamp_ns(drive.gps.t_s)
    store = get_typestore()
    out = {}
    for topic in topics:
        if topic == GPS_TOPIC:
            msg = store.types[STRING](data="not a fix")
            row = np.frombuffer(bytes(store.serialize_cdr(msg, STRING)), np.uint8)
            out[topic] = (STRING, t, np.tile(row, (len(t), 1)))
        else:
            out[topic] = (ODOMETRY, t, cdr.encode_odometry(t, t * 0.0, t * 0.0, "odom", "base_link"))
    return out


def test_wrong_type_and_missing_topics(drive, tmp_path):
    wrong = tmp_path / "wrong"
    write_encoded_bag(wrong, _topic_rows(drive, [GPS_TOPIC, ODOM_TOPIC]))
    with pytest.raises(BagError, match=r"/gps/fix has type std_msgs/msg/String"):
        iter_batches(wrong)
    assert sum(len(b) for b in iter_batches(wrong, topics=[ODOM_TOPIC])) == drive.gps.t_s.size
    partial = tmp_path / "partial"
    write_encoded_bag(partial, _topic_rows(drive, [ODOM_TOPIC]))
    with pytest.raises(BagError, match=r"missing topics.*/vehicle/front_axle/imu"):
        iter_batches(partial, topics=DETECTOR_TOPICS)
    chatter = _string_only(tmp_path, drive)
    with pytest.raises(BagError, match="cannot decode"):
        iter_batches(chatter, topics=["/chatter"])


def _string_only(tmp_path: Path, drive: Drive) -> Path:
    store = get_typestore()
    row = np.frombuffer(bytes(store.serialize_cdr(store.types[STRING](data="hi"), STRING)), np.uint8)
    t = drive.stamp_ns(drive.gps.t_s)
    path = tmp_path / "chatter"
    write_encoded_bag(path, {"/chatter": (STRING, t, np.tile(row, (len(t), 1)))})
    assert list(iter_batches(path)) == []  # undecodable, unrequested topics are skipped
    return path


def test_writer_is_atomic_and_checks_the_drive(drive, tmp_path):
    bad = make_drive(duration_s=0.5)
    bad.imu.acc_rear_mps2 = bad.imu.acc_rear_mps2[:-1]
    with pytest.raises(BagError, match="acc_rear_mps2"):
        write_drive_bag(bad, tmp_path / "bad")
    assert list(tmp_path.iterdir()) == []  # nothing left behind, not even a temp dir
    good = write_drive_bag(make_drive(duration_s=0.5), tmp_path / "good")
    with pytest.raises(BagError, match="exists"):
        write_drive_bag(drive, good)
    with pytest.raises(BagError, match="compression"):
        write_drive_bag(drive, tmp_path / "c", compression="bz2")
    write_drive_bag(drive, good, overwrite=True)
    assert bag_info(good).topics[FRONT_IMU_TOPIC].count == drive.imu.t_s.size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good"]


def test_stored_message_definitions_are_what_the_rosbags_store_generates(bag, tmp_path, monkeypatch):
    """vbi_ros/data/msgdefs.json (the writer's connection records, without loading the store)
    equals the Jazzy store's generated definitions and hashes, and a bag records exactly them."""
    from rosbags.rosbag2 import Reader

    from vbi_ros.bag import msgdefs
    from vbi_ros.bag.typestore import MSGTYPES

    for msgtype in MSGTYPES:
        assert msgdefs.connection_definition(msgtype) == msgdefs.generated(msgtype), msgtype
    with Reader(bag) as reader:
        for conn in reader.connections:
            assert (conn.msgdef.data, conn.digest) == msgdefs.generated(conn.msgtype)
    # a damaged table: the store answers, with the same result
    broken = tmp_path / "msgdefs.json"
    broken.write_text("{not json", encoding="utf-8")
    monkeypatch.setattr(msgdefs, "DATA", broken)
    msgdefs._stored.cache_clear()
    try:
        assert msgdefs._stored() == {}
        assert msgdefs.connection_definition(IMU) == msgdefs.generated(IMU)
    finally:
        msgdefs._stored.cache_clear()
