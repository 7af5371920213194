"""Unit tests of the live plumbing that need no DDS: input monitoring, playback
re-stamping, raw batch decoding, domain leases, sim_node overrides, demo references."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import REF_DRIVE, ros_session  # noqa: F401

from vbi_ros.errors import UserError
from vbi_ros.ros.streams import StreamMonitor

MS = 1_000_000


def test_monitor_counts_drops_nan_and_out_of_order_exactly():
    mon = StreamMonitor("front imu")
    t = np.arange(0, 100) * MS
    mon.account(t, np.ones(100))
    # 7 samples missing (a hole of 8 periods), two NaN, one duplicate, one going back by 1 sample
    t2 = np.array([107, 108, 109, 109, 108, 110]) * MS
    v2 = np.array([1.0, np.nan, 1.0, 1.0, np.inf, 1.0])
    mon.account(t2, v2)
    assert mon.received == 106
    assert mon.dropped == 7
    assert mon.nan == 2
    assert mon.out_of_order == 2
    mon.close_window(0.5)
    assert mon.rate_hz == pytest.approx(212.0)


def test_monitor_restarts_its_count_when_a_publisher_restarts():
    mon = StreamMonitor("front imu")
    mon.account(np.arange(1000, 2000) * MS, np.zeros(1000))
    mon.account(np.arange(1995, 1999) * MS, np.zeros(4))          # reordered/duplicates: counted
    assert mon.out_of_order == 4 and mon.restarts == 0
    mon.account(np.arange(0, 500) * MS, np.zeros(500))            # 2 s back: a new stream, not 500 late samples
    assert mon.restarts == 1 and mon.out_of_order == 4 and mon.dropped == 0
    assert mon.received == 1504


@pytest.mark.skipif(not REF_DRIVE.is_dir(), reason="shared reference drive missing")
def test_playlist_restamps_only_the_header_and_decodes_like_the_bag_reader():
    from sim_node.playlist import header_stamp_ns, load_bag, restamp
    from vbi_ros.bag.reader import iter_batches
    from vbi_ros.ros.msg_codec import decode_batch

    pl = load_bag(REF_DRIVE)
    assert np.all(np.diff(pl.order_stamp_ns) >= 0) and len(pl) == 22105
    front = next(t for t in pl.tracks if t.topic == "/vehicle/front_axle/imu")
    buf = front.payloads[5]
    new = restamp(buf, 1_234_567_890_123_456_789)
    assert header_stamp_ns(new) == 1_234_567_890_123_456_789
    assert len(new) == len(buf) and new[:4] == buf[:4] and new[12:] == buf[12:]
    dec = decode_batch("imu", front.payloads)
    ref = [b for b in iter_batches(REF_DRIVE) if b.topic == "/vehicle/front_axle/imu"]
    np.testing.assert_array_equal(dec.stamp_ns, np.concatenate([b.stamp_ns for b in ref]))
    np.testing.assert_array_equal(dec.values["acc_z_mps2"], np.concatenate([b.values["acc_z_mps2"] for b in ref]))
    # a corrupt message in a batch is dropped and counted, the others still decode
    bad = decode_batch("imu", front.payloads[:3] + [b"\x00\x01\x00\x00garbage"] + front.payloads[3:6])
    assert bad.n_rejected == 1 and len(bad) == 6
    odom = next(t for t in pl.tracks if t.topic == "/vehicle/odom")
    d = decode_batch("odom", odom.payloads[:11])
    np.testing.assert_allclose(np.diff(d.values["distance_m"]), 0.1, atol=1e-9)   # 10 m/s at 100 Hz


def test_domain_leases_are_exclusive_and_env_is_isolated():
    from vbi_ros.ros.env import isolated_env, lease_domain_id

    a = lease_domain_id(preferred=40)
    b = lease_domain_id(preferred=40)
    try:
        assert a.domain_id != b.domain_id
        assert 1 <= a.domain_id <= 101 and 1 <= b.domain_id <= 101
    finally:
        a.release()
    c = lease_domain_id(preferred=a.domain_id - 1)   # freed again
    assert c.domain_id == a.domain_id
    c.release()
    b.release()
    env = isolated_env(17, base={"ROS_LOCALHOST_ONLY": "1", "PATH": "/bin"})
    assert env["ROS_DOMAIN_ID"] == "17" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4" and "ROS_LOCALHOST_ONLY" not in env


def test_sim_overrides_map_onto_scenario_keys_and_apply():
    from sim_node.source import Overrides, load_source
    from vbi_ros.scenario import load_scenario

    o = Overrides(noise_sigma_mps2=0.02, gps_offset_m=8.0, seed=4)
    nested = o.nested()
    assert nested == {"sensors": {"imu": {"noise_pct": None, "sigma_mps2": 0.02}, "gps": {"offset_m": 8.0}},
                      "seed": 4}
    s = load_scenario(None, overrides=nested)
    assert s.sensors.imu.sigma_mps2 == 0.02 and s.sensors.imu.noise_pct is None
    assert s.sensors.gps.offset_m == 8.0 and s.seed == 4
    assert Overrides().nested() == {}
    with pytest.raises(UserError, match="not both"):
        Overrides(noise_pct=1.0, noise_sigma_mps2=0.01).nested()
    with pytest.raises(UserError, match="either"):
        load_source("a.yaml", "b", Overrides())
    with pytest.raises(UserError, match="need a scenario"):
        load_source("", str(REF_DRIVE), Overrides(gps_offset_m=1.0))
    with pytest.raises(UserError, match="needs a 'scenario'"):
        load_source("", "", Overrides())


def test_demo_references_are_built_once_into_a_cache(tmp_path, monkeypatch):
    pytest.importorskip("vbi_ros.detector.reference")
    from vbi_ros.detector.reference import load_library
    from vbi_ros.ros import sample

    monkeypatch.setattr(sample, "REPO_BAGS", tmp_path / "no_bags")      # as on a pip install
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    first = sample.demo_references()
    refs = load_library(first)
    assert sorted(r.bridge_id for r in refs) == ["B1", "B2"]
    assert all(r.ends_source == "surveyed" for r in refs)
    assert math.isclose(refs[0].span_m, 30.0, abs_tol=0.02) and math.isclose(refs[1].span_m, 20.0, abs_tol=0.02)
    mtime = Path(first[0], "B1.npz").stat().st_mtime_ns
    assert sample.demo_references() == first and Path(first[0], "B1.npz").stat().st_mtime_ns == mtime
    assert sample.demo_references(["x/y"]) == [Path("x/y")]


def test_the_warm_up_compiles_the_slow_decode_path_before_the_first_sample():
    """rosbags generates a type's (de)serialisers on its first message; detector_node's warm-up
    pays that at start-up for every input type (not the live stream's first odd message)."""
    pytest.importorskip("rclpy")
    from vbi_ros.bag.typestore import IMU, NAVSATFIX, ODOMETRY, get_typestore
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.ros.detector_node import warm_up

    store = get_typestore()
    for msgtype in (IMU, ODOMETRY, NAVSATFIX):
        store.cache.pop(msgtype, None)
    warm_up(DetectorConfig())
    assert {IMU, ODOMETRY, NAVSATFIX} <= set(store.cache)


@pytest.mark.ros
@pytest.mark.parametrize("overrides,poller_s", [
    ({}, 0.05),                                   # best effort, depth 1 000: the 50 ms ceiling
    ({"imu_queue_depth": 20}, 0.01),              # 20 samples at 1 kHz: twice per depth
    ({"imu_queue_depth": 60}, 0.03),
    ({"process_period_s": 0.02}, 0.02),           # never slower than the worker
    ({"lossless": True}, 0.01),                   # the reliable queues are paced at 10 ms
])
def test_the_poller_wakes_as_rarely_as_its_queues_allow(ros_session, overrides, poller_s):  # noqa: F811
    from rclpy.parameter import Parameter

    from vbi_ros.ros.detector_node import DetectorNode

    node = ros_session.add(DetectorNode(context=ros_session.context, detector_factory=lambda: None,
                                        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
    assert node._idle_poll_period == pytest.approx(poller_s)
    assert node._poll_period == pytest.approx(min(0.01, overrides.get("process_period_s", 0.2)))
