"""MQTT publisher with disk spool against a real broker (amqtt from PyPI) on loopback.

A small TCP proxy sits between the publisher and the broker so the test decides when the
publisher can reach the broker again (after a broker restart the subscriber must have
re-subscribed first, otherwise the broker would drop the messages for lack of a subscriber,
which says nothing about the publisher).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

mqtt = pytest.importorskip("paho.mqtt.client")
AMQTT = shutil.which("amqtt") or str(Path(sys.executable).with_name("amqtt"))
if not os.path.exists(AMQTT):
    pytest.skip("amqtt broker not installed (pip install amqtt)", allow_module_level=True)

from vbi_ros.fleet.mqtt import MqttConfig, SpoolingPublisher, ensure_event_id, topic_for  # noqa: E402
from vbi_ros.fleet.spool import Spool  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout_s: float = 90.0) -> None:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listening on {port}")


class Broker:
    """An amqtt broker process on a loopback port; stop() is a hard kill (a crash)."""

    def __init__(self, tmp: Path, port: int) -> None:
        self.port = port
        self.cfg = tmp / "broker.yaml"
        self.cfg.write_text(
            "listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:%d\n"
            "plugins:\n  amqtt.plugins.authentication.AnonymousAuthPlugin:\n    allow_anonymous: true\n" % port)
        self.log = tmp / "broker.log"
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen([AMQTT, "-c", str(self.cfg)], stdout=open(self.log, "ab"),
                                     stderr=subprocess.STDOUT, start_new_session=True)
        wait_port(self.port)

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


class Proxy:
    """TCP forwarder; while closed it refuses (accepts and drops) connections and cuts live ones."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream = upstream_port
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.port = self.sock.getsockname()[1]
        self.open = threading.Event()
        self.open.set()
        self.conns: list[socket.socket] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            if not self.open.is_set():
                c.close()
                continue
            try:
                u = socket.create_connection(("127.0.0.1", self.upstream), timeout=2)
            except OSError:
                c.close()
                continue
            with self.lock:
                self.conns += [c, u]
            for a, b in ((c, u), (u, c)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(a: socket.socket, b: socket.socket) -> None:
        try:
            while True:
                data = a.recv(65536)
                if not data:
                    break
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def close(self) -> None:
        self.open.clear()
        with self.lock:
            for s in self.conns:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                s.close()
            self.conns.clear()

    def reopen(self) -> None:
        self.open.set()


class Subscriber:
    """Collects every event received on vbi/+/bridge_events; re-subscribes after reconnects."""

    def __init__(self, port: int) -> None:
        self.received: list[dict] = []
        self.topics: set[str] = set()
        self.subscribed = threading.Event()
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"test-sub-{port}")
        self.c.reconnect_delay_set(0.05, 0.2)
        self.c.on_connect = lambda c, u, f, rc, p: c.subscribe("vbi/+/bridge_events", qos=1)
        self.c.on_subscribe = lambda c, u, mid, rcs, p: self.subscribed.set()
        self.c.on_disconnect = lambda c, u, f, rc, p: self.subscribed.clear()
        self.c.on_message = self._on_message
        self.c.connect_async("127.0.0.1", port, keepalive=5)
        self.c.loop_start()

    def _on_message(self, c, u, msg) -> None:
        self.topics.add(msg.topic)
        self.received.append(json.loads(msg.payload))

    def ids(self) -> set[str]:
        return {e["event_id"] for e in list(self.received)}

    def wait_ids(self, expected: set[str], timeout_s: float = 90.0) -> bool:
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            if expected <= self.ids():
                return True
            time.sleep(0.05)
        return expected <= self.ids()

    def stop(self) -> None:
        self.c.disconnect()
        self.c.loop_stop()


def events(start: int, n: int, vehicle: str = "bus-07") -> list[dict]:
    return [{"bridge_id": "P30", "event": "entry" if i % 2 == 0 else "exit", "stamp_ns": 10**18 + i * 10**9,
             "odom_m": 100.0 + i, "latitude": 36.08, "longitude": 140.11 + 1e-5 * i, "score": 0.9,
             "vehicle_id": vehicle, "event_id": f"ev-{i:05d}"} for i in range(start, start + n)]


@pytest.fixture()
def broker(tmp_path):
    b = Broker(tmp_path, free_port())
    b.start()
    yield b
    b.kill()


def test_topic_and_event_id_rules():
    assert topic_for("bus-07") == "vbi/bus-07/bridge_events"
    assert topic_for("a/b+#c") == "vbi/a_b__c/bridge_events"
    assert topic_for("", "fallback") == "vbi/fallback/bridge_events"
    e = {"vehicle_id": "v", "bridge_id": "B", "event": "exit", "stamp_ns": 5}
    assert ensure_event_id(e)["event_id"] == ensure_event_id(dict(e))["event_id"]  # stable
    assert ensure_event_id(dict(e, stamp_ns=6))["event_id"] != ensure_event_id(e)["event_id"]
    assert ensure_event_id(dict(e, event_id="keep"))["event_id"] == "keep"


def test_spool_survives_torn_writes_and_compacts(tmp_path):
    s = Spool(tmp_path / "sp", compact_bytes=10**9)
    offs = [s.append(json.dumps(e)) for e in events(0, 5)]
    s.ack(offs[:2])
    s.close()
    with open(tmp_path / "sp" / "spool.jsonl", "ab") as fh:
        fh.write(b'{"event_id": "torn')  # crash in the middle of an append
    with open(tmp_path / "sp" / "acked.log", "ab") as fh:
        fh.write(b"12x")  # and in the middle of an ack line
    s2 = Spool(tmp_path / "sp")
    assert [json.loads(line)["event_id"] for _, line in s2.pending()] == ["ev-00002", "ev-00003", "ev-00004"]
    assert s2.stats()["torn_records"] == 1 and s2.stats()["bad_ack_lines"] == 1
    assert not s2.compact()  # records pending: nothing removed
    s2.ack([o for o, _ in s2.pending()])
    assert len(s2) == 0 and s2.compact()
    assert (tmp_path / "sp" / "spool.jsonl").stat().st_size == 0
    off = s2.append(json.dumps(events(9, 1)[0]))
    assert off == 0 and len(s2) == 1
    s2.close()


def test_no_loss_across_broker_restart(tmp_path, broker):
    proxy = Proxy(broker.port)
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(60)
    pub = SpoolingPublisher(Spool(tmp_path / "spool"), MqttConfig(port=proxy.port, client_id="pub-a",
                                                                  reconnect_min_s=0.05, reconnect_max_s=0.2))
    pub.start()
    try:
        assert pub.wait_connected(60)
        first = events(0, 20)
        for e in first:
            pub.submit(e)
        assert sub.wait_ids({e["event_id"] for e in first})
        assert pub.wait_idle(60)
        assert sub.topics == {"vbi/bus-07/bridge_events"}
        # the broker crashes; events keep coming and go to the spool
        proxy.close()
        broker.kill()
        second = events(20, 25)
        for e in second[:10]:
            pub.submit(e)
        deadline = time.time() + 60   # the publisher notices the lost broker (no fixed sleep: load)
        while pub.connected and time.time() < deadline:
            time.sleep(0.05)
        assert not pub.connected and len(pub.spool) == 10
        broker.start()
        assert sub.subscribed.wait(60)  # subscriber back first, then the publisher's route
        for e in second[10:]:
            pub.submit(e)
        proxy.reopen()
        assert pub.wait_idle(60), f"{len(pub.spool)} still pending"
        expected = {e["event_id"] for e in first + second}
        assert sub.wait_ids(expected), sorted(expected - sub.ids())
        assert pub.counters["connects"] >= 2
    finally:
        pub.stop()
        sub.stop()
        proxy.close()


def test_no_loss_across_publisher_kill_and_restart(tmp_path, broker):
    """`vbi-ros mqtt-bridge` killed (SIGKILL) while the broker is unreachable, then restarted."""
    proxy = Proxy(broker.port)
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(60)
    evs = events(100, 40, vehicle="bus-11")
    src = tmp_path / "events.jsonl"
    src.write_text("".join(json.dumps(e) + "\n" for e in evs[:30]) + "not json\n")
    spool = tmp_path / "spool"
    cmd = [sys.executable, "-m", "vbi_ros.cli", "mqtt-bridge", str(src), "--port", str(proxy.port),
           "--spool", str(spool), "--drain-timeout-s", "30"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    try:
        # run 1: everything sent and acknowledged
        r = subprocess.run(cmd[:-1] + ["5"], env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "1 bad line(s) skipped" in r.stderr
        assert sub.wait_ids({e["event_id"] for e in evs[:30]})
        # run 2: new events appended while the broker is unreachable; the bridge is killed
        proxy.close()
        with open(src, "a") as fh:
            fh.write("".join(json.dumps(e) + "\n" for e in evs[30:]))
        p = subprocess.Popen(cmd + ["--follow"], env=env, stderr=subprocess.PIPE, start_new_session=True)
        deadline = time.time() + 30
        while time.time() < deadline:
            if (spool / "spool.jsonl").exists() and \
                    len((spool / "spool.jsonl").read_text().splitlines()) >= 10:
                break
            time.sleep(0.05)
        time.sleep(0.3)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)
        pending = Spool(spool)
        assert len(pending) == 10  # spooled, never acknowledged
        pending.close()
        # run 3: broker reachable again; the restarted bridge sends what the killed one spooled,
        # and does not re-read (re-send) lines of the file it had already spooled
        proxy.reopen()
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "0 event(s) read" in r.stderr
        assert sub.wait_ids({e["event_id"] for e in evs})
        ids = [e["event_id"] for e in sub.received]
        # at-least-once: every id present; duplicates, if any, are recognisable by event_id
        assert set(ids) == {e["event_id"] for e in evs}
        assert len(Spool(spool)) == 0
    finally:
        sub.stop()
        proxy.close()


def test_connection_cut_mid_stream_loses_nothing(tmp_path, broker):
    """The link drops while QoS 1 messages are in flight: unacknowledged ones stay pending and
    are retransmitted after the reconnect; the spool only forgets acknowledged records."""
    proxy = Proxy(broker.port)
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(60)
    pub = SpoolingPublisher(Spool(tmp_path / "spool"), MqttConfig(port=proxy.port, client_id="pub-c",
                                                                  reconnect_min_s=0.05, reconnect_max_s=0.2))
    pub.start()
    try:
        assert pub.wait_connected(60)
        evs = events(500, 300, vehicle="bus-3")
        for e in evs[:150]:
            pub.submit(e)
        proxy.close()  # cut while the first batch is still being sent / acknowledged
        for e in evs[150:]:
            pub.submit(e)
        time.sleep(0.3)
        pending_during_cut = len(pub.spool)
        assert pending_during_cut >= 150  # at least everything submitted after the cut
        proxy.reopen()
        assert pub.wait_idle(60), f"{len(pub.spool)} still pending"
        assert sub.wait_ids({e["event_id"] for e in evs})
        n_dup = len(sub.received) - len(sub.ids())
        assert n_dup >= 0 and pub.counters["disconnects"] >= 1
    finally:
        pub.stop()
        sub.stop()
        proxy.close()
