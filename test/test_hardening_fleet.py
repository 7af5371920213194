"""Issue 11, fleet and MQTT cases: a re-recorded trip (8), an unsendable MQTT record (2), MQTT
TLS options and failures (7), mqtt-bridge checking its input first (9). The MQTT tests run a
real amqtt broker on loopback (as test_mqtt.py)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from test_fleet import fake_events, fake_task, make_bags

from vbi_ros.fleet.bags import discover_bags
from vbi_ros.fleet.runner import run_fleet

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------------------------
# case 8: a trip re-recorded at the same path


def test_8_a_rerecorded_trip_replaces_its_old_rows(tmp_path):
    root = tmp_path / "bags"
    make_bags(root, 3)
    out = tmp_path / "out"
    run_fleet(discover_bags([str(root)]), str(out), {}, task=fake_task, progress_stream=None)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_bags_done"] == 3 and summary["n_events"] == 6
    # trip001 re-recorded: new content (3 events) at the same path
    path = next(root.glob("*/trip001.mcap"))
    evs = fake_events(1, 1000.0, 1030.0) + fake_events(1, 1000.0, 1030.0)[:1]
    evs[2] = dict(evs[2], stamp_ns=evs[2]["stamp_ns"] + 10**10)
    path.write_text(json.dumps({"i": 1, "events": evs, "n_imu": 999}))
    s = run_fleet(discover_bags([str(root)]), str(out), {}, task=fake_task, progress_stream=None)
    assert s.n_processed == 1 and s.n_skipped == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_bags_done"] == 3, summary           # before: 4 (old and new recording)
    rows = pq.read_table(out / "events.parquet").to_pylist()
    assert len(rows) == 2 + 2 + 3, len(rows)              # before: 9 (the old trip's 2 kept)
    assert sum(r["trip"] == "trip001" for r in rows) == 3
    # a copy of an unchanged bag elsewhere is the same recording: done once, nothing retired
    shutil.copy(next(root.glob("*/trip000.mcap")), root / "copy_of_trip000.mcap")
    s = run_fleet(discover_bags([str(root)]), str(out), {}, task=fake_task, progress_stream=None)
    assert s.n_processed == 0
    assert json.loads((out / "summary.json").read_text())["n_bags_done"] == 3


# ---------------------------------------------------------------------------------------------
# MQTT against a real broker

amqtt = pytest.importorskip("amqtt")
from test_mqtt import Broker, Subscriber, broker, events, free_port  # noqa: F401 (broker: the fixture)

from vbi_ros.errors import UserError
from vbi_ros.fleet.mqtt import MqttConfig, SpoolingPublisher
from vbi_ros.fleet.spool import Spool


def test_2_an_unsendable_record_is_quarantined_and_the_rest_delivered(tmp_path, broker):
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(20)
    spool = Spool(tmp_path / "spool")
    bad = dict(events(0, 1)[0], vehicle_id="v" * 70_000, event_id="ev-huge")
    good = events(1, 10)
    for e in [bad] + good:
        spool.append(json.dumps(e))
    pub = SpoolingPublisher(spool, MqttConfig(port=broker.port, client_id="pub-q"))
    pub.start()
    try:
        assert pub.wait_idle(60), f"{len(spool)} pending"   # before: the sender thread died
        assert sub.wait_ids({e["event_id"] for e in good}, 30)
        assert pub.counters["quarantined"] == 1 and pub._thread.is_alive()
    finally:
        pub.stop()
    kept = spool.quarantined()
    assert len(kept) == 1 and json.loads(kept[0]["record"])["event_id"] == "ev-huge"
    assert "too long" in kept[0]["reason"]
    spool.close()
    # a restart on the same spool: nothing pending, nothing dies, the record stays aside
    spool2 = Spool(tmp_path / "spool")
    assert len(spool2) == 0 and len(spool2.quarantined()) == 1
    pub2 = SpoolingPublisher(spool2, MqttConfig(port=broker.port, client_id="pub-q2")).start()
    try:
        pub2.submit(events(20, 1)[0])
        assert pub2.wait_idle(30) and pub2._thread.is_alive()
    finally:
        pub2.stop()
        sub.stop()


def _certificate(tmp_path: Path) -> tuple[Path, Path]:
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key),
                    "-out", str(cert), "-days", "2", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    return cert, key


@pytest.fixture()
def tls_broker(tmp_path):
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    cert, key = _certificate(tmp_path)
    b = Broker(tmp_path, free_port())
    b.tls_port = free_port()
    b.cert = cert
    b.cfg.write_text(
        f"listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:{b.port}\n"
        f"  secure:\n    type: tcp\n    bind: 127.0.0.1:{b.tls_port}\n    ssl: true\n"
        f"    certfile: {cert}\n    keyfile: {key}\n"
        "plugins:\n  amqtt.plugins.authentication.AnonymousAuthPlugin:\n    allow_anonymous: true\n")
    b.start()
    yield b
    b.kill()


def test_7_tls_options_and_a_failure_that_names_its_cause(tmp_path, tls_broker):
    from vbi_ros.fleet.mqtt import check_tls
    b = tls_broker
    with pytest.raises(UserError, match="certificate verify failed.*--tls-ca-file"):
        check_tls(MqttConfig(port=b.tls_port, tls=True))          # self-signed, system CAs
    with pytest.raises(UserError, match="TLS handshake.*failed"):
        check_tls(MqttConfig(port=b.port, tls=True))              # a plain port
    with pytest.raises(UserError, match="no such file"):
        MqttConfig(port=b.tls_port, tls_ca_file=str(tmp_path / "missing.pem")).validate()
    assert check_tls(MqttConfig(port=b.tls_port, tls_ca_file=str(b.cert))) is None
    assert check_tls(MqttConfig(port=b.tls_port, tls_insecure=True)) is None
    # the command: a TLS failure is one line, exit 2, naming the cause
    evfile = tmp_path / "events.jsonl"
    evfile.write_text("".join(json.dumps(e) + "\n" for e in events(0, 3)))
    p = subprocess.run([sys.executable, "-m", "vbi_ros.cli", "mqtt-bridge", str(evfile), "--port",
                        str(b.tls_port), "--tls", "--spool", str(tmp_path / "sp1")],
                       capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 2 and "certificate verify failed" in p.stderr and "Traceback" not in p.stderr, p.stderr
    # with the broker's CA the events are delivered over TLS
    sub = Subscriber(b.port)
    assert sub.subscribed.wait(20)
    try:
        p = subprocess.run([sys.executable, "-m", "vbi_ros.cli", "mqtt-bridge", str(evfile), "--port",
                            str(b.tls_port), "--tls-ca-file", str(b.cert), "--spool", str(tmp_path / "sp2"),
                            "--drain-timeout-s", "60"], capture_output=True, text=True, timeout=180, check=False)
        assert p.returncode == 0, p.stderr
        assert sub.wait_ids({e["event_id"] for e in events(0, 3)}, 30)
    finally:
        sub.stop()


def test_9_mqtt_bridge_checks_its_input_before_creating_the_spool(tmp_path):
    p = subprocess.run([sys.executable, "-m", "vbi_ros.cli", "mqtt-bridge", str(tmp_path / "missing.jsonl"),
                        "--port", str(free_port())], capture_output=True, text=True, timeout=120, cwd=tmp_path, check=False)
    assert p.returncode == 2 and "missing.jsonl" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "mqtt-spool").exists()
