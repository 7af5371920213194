"""MQTT publisher of bridge events (paho-mqtt 2.x, QoS 1) backed by a disk spool.

Each event JSON goes to ``vbi/<vehicle_id>/bridge_events``. ``submit()`` first appends the event
to the :class:`~vbi_ros.fleet.spool.Spool` (fsync) and returns; a sender thread publishes
pending records whenever the broker is reachable and marks a record acknowledged only on its
PUBACK. paho retransmits in-flight messages after a reconnect; records still pending when the
process stops are sent by the next publisher opened on the same spool. Delivery is therefore
at-least-once across broker and publisher restarts; every event carries its stable
``event_id`` so subscribers drop duplicates.

paho calls ``on_publish`` while holding its own message lock, so the callbacks only post to a
queue and all client calls happen on the sender thread (no lock-order inversion).
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import queue
import re
import socket
import ssl
import threading
import time
from dataclasses import dataclass

from vbi_ros.errors import UserError
from vbi_ros.fleet.spool import Spool

log = logging.getLogger(__name__)

TOPIC_TEMPLATE = "vbi/{vehicle_id}/bridge_events"
_TOPIC_UNSAFE = re.compile(r"[/+#\s\x00]")


def topic_for(vehicle_id: str | None, default_vehicle_id: str = "unknown") -> str:
    """``vbi/<vehicle_id>/bridge_events`` with MQTT-reserved characters replaced by '_'."""
    vid = (vehicle_id or default_vehicle_id or "unknown").strip() or "unknown"
    return TOPIC_TEMPLATE.format(vehicle_id=_TOPIC_UNSAFE.sub("_", vid))


def ensure_event_id(event: dict) -> dict:
    """Return the event with an ``event_id`` (kept if present, else a stable hash of its
    bridge/end/stamp/vehicle so the same event always gets the same id)."""
    if event.get("event_id"):
        return event
    key = "|".join(str(event.get(k)) for k in ("vehicle_id", "bridge_id", "event", "stamp_ns"))
    return dict(event, event_id=hashlib.sha256(key.encode("utf-8")).hexdigest()[:20])


@dataclass(frozen=True)
class MqttConfig:
    host: str = "127.0.0.1"
    port: int = 1883
    client_id: str = ""
    qos: int = 1
    keepalive_s: int = 30
    default_vehicle_id: str = "unknown"
    username: str | None = None
    password: str | None = None
    tls: bool = False
    tls_ca_file: str | None = None    # CA certificate(s) to verify the broker (default: the system's)
    tls_certfile: str | None = None   # client certificate (mutual TLS)
    tls_keyfile: str | None = None    # its private key
    tls_insecure: bool = False        # do not verify the broker's certificate nor host name
    max_in_client: int = 500          # records handed to paho at once
    reconnect_min_s: float = 0.2
    reconnect_max_s: float = 10.0

    def validate(self) -> None:
        if self.qos not in (0, 1, 2):
            raise UserError(f"mqtt qos must be 0, 1 or 2, got {self.qos!r}")
        if not (0 < int(self.port) < 65536):
            raise UserError(f"mqtt port must be in 1..65535, got {self.port!r}")
        if not self.host:
            raise UserError("mqtt host must not be empty")
        for name in ("tls_ca_file", "tls_certfile", "tls_keyfile"):
            value = getattr(self, name)
            if value is not None and not os.path.isfile(value):
                raise UserError(f"mqtt {name.replace('_', '-')} {value}: no such file")
        if self.tls_keyfile and not self.tls_certfile:
            raise UserError("mqtt tls-keyfile needs tls-certfile")

    @property
    def uses_tls(self) -> bool:
        return bool(self.tls or self.tls_ca_file or self.tls_certfile or self.tls_insecure)

    def ssl_context(self) -> ssl.SSLContext:
        """The TLS context of the connection (UserError naming a bad certificate or key file)."""
        try:
            ctx = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=self.tls_ca_file)
            if self.tls_certfile:
                ctx.load_cert_chain(self.tls_certfile, self.tls_keyfile)
        except (ssl.SSLError, OSError) as exc:
            raise UserError(f"mqtt TLS: cannot load the certificate files ({exc})") from None
        if self.tls_insecure:
            ctx.check_hostname = False
            ctx.verify_mode = ssl.CERT_NONE
        return ctx


def check_tls(config: MqttConfig, timeout_s: float = 5.0) -> str | None:
    """Try one TLS handshake with the broker. A refused or unreachable broker is not an error
    here (the spool waits for it): returns that reason. A handshake failure (unknown CA,
    expired certificate, wrong host name, not a TLS port...) is a UserError naming the cause."""
    ctx = config.ssl_context()
    try:
        raw = socket.create_connection((config.host, int(config.port)), timeout=timeout_s)
    except OSError as exc:
        return f"broker {config.host}:{config.port} not reachable yet ({exc.strerror or exc})"
    try:
        with ctx.wrap_socket(raw, server_hostname=config.host):
            return None
    except ssl.SSLError as exc:
        verify = getattr(exc, "verify_message", None)
        cause = f"certificate verify failed: {verify}" if verify else (exc.reason or str(exc))
        hint = " (give --tls-ca-file CA.pem, or --tls-insecure)" if verify else ""
        raise UserError(f"TLS handshake with {config.host}:{config.port} failed: {cause}{hint}") from None
    except OSError as exc:
        raise UserError(f"TLS handshake with {config.host}:{config.port} failed: "
                        f"{exc.strerror or exc} (is this a TLS port?)") from None
    finally:
        raw.close()


class SpoolingPublisher:
    """Disk-backed at-least-once publisher. Use as a context manager or call start()/stop()."""

    def __init__(self, spool: Spool, config: MqttConfig = MqttConfig()) -> None:
        try:
            import paho.mqtt.client as mqtt
        except ImportError as exc:  # pragma: no cover - the 'fleet' extra
            raise UserError("MQTT needs paho-mqtt >= 2 (pip install 'vbi_ros[fleet]')") from exc
        config.validate()
        self._mqtt = mqtt
        self.spool = spool
        self.config = config
        cid = config.client_id or f"vbi-ros-{socket.gethostname()}-{id(self) & 0xffff:x}"
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=cid, clean_session=True)
        if config.username:
            self.client.username_pw_set(config.username, config.password)
        if config.uses_tls:
            self.client.tls_set_context(config.ssl_context())
            if config.tls_insecure:
                self.client.tls_insecure_set(True)
        self.client.max_queued_messages_set(0)
        # paho's stub says int; its back-off takes seconds as any number (0.2 s is meant)
        self.client.reconnect_delay_set(config.reconnect_min_s, config.reconnect_max_s)  # type: ignore[arg-type]
        self.client.on_connect = lambda c, u, f, rc, p: self._q.put(("connect", rc))
        self.client.on_disconnect = lambda c, u, f, rc, p: self._q.put(("disconnect", rc))
        self.client.on_publish = lambda c, u, mid, rc, p: self._q.put(("ack", mid, rc))
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._inflight: dict[int, int] = {}     # paho mid -> spool offset
        self._handed: set[int] = set()          # spool offsets given to paho
        self._connected = threading.Event()
        self._idle = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.counters = {"submitted": 0, "published": 0, "acked": 0, "connects": 0, "disconnects": 0,
                         "rejected": 0, "quarantined": 0, "sender_errors": 0}

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> SpoolingPublisher:
        self.client.connect_async(self.config.host, int(self.config.port), keepalive=self.config.keepalive_s)
        self.client.loop_start()
        self._thread = threading.Thread(target=self._run, name="vbi-mqtt-sender", daemon=True)
        self._thread.start()
        self._q.put(("kick",))
        return self

    def stop(self, drain_timeout_s: float = 0.0) -> bool:
        """Stop (after waiting up to ``drain_timeout_s`` for the spool to empty). Returns True
        if nothing is left pending; pending records stay in the spool for the next run."""
        drained = self.wait_idle(drain_timeout_s) if drain_timeout_s > 0 else len(self.spool) == 0
        self._stop.set()
        self._q.put(("stop",))
        if self._thread is not None:
            self._thread.join(5.0)
        try:
            self.client.disconnect()
        finally:
            self.client.loop_stop()
        if len(self.spool) == 0:
            self.spool.compact()
        return drained

    def __enter__(self) -> SpoolingPublisher:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- API ------------------------------------------------------------------------------------
    def submit(self, event: dict | str) -> int:
        """Spool one event (durably) and schedule it; returns its spool offset."""
        ev = json.loads(event) if isinstance(event, str) else dict(event)
        if not isinstance(ev, dict):
            raise UserError("an MQTT event must be a JSON object")
        ev = ensure_event_id(ev)
        off = self.spool.append(json.dumps(ev, allow_nan=False))
        self.counters["submitted"] += 1
        self._idle.clear()
        self._q.put(("kick",))
        return off

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        return self._connected.wait(timeout_s)

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until every spooled record is acknowledged by the broker."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if len(self.spool) == 0:
                return True
            self._idle.wait(min(0.05, max(deadline - time.monotonic(), 0.0)))
        return len(self.spool) == 0

    # -- sender thread --------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._step()
            except Exception as exc:  # noqa: BLE001 - the sender must outlive any one failure
                self.counters["sender_errors"] += 1
                log.warning("mqtt: sender error (%s: %s); continuing", type(exc).__name__, exc)
                self._stop.wait(0.2)

    def _step(self) -> None:
        """One round of the sender: take queued callbacks, log acks, hand records to paho."""
        try:
            item = self._q.get(timeout=0.5)
        except queue.Empty:
            item = ("kick",)
        acks: list[int] = []
        items = [item]
        while True:  # drain whatever else is queued, acks in one fsync
            try:
                items.append(self._q.get_nowait())
            except queue.Empty:
                break
        for it in items:
            kind = it[0]
            if kind == "ack":
                off = self._inflight.pop(it[1], None)
                rc = it[2]
                if off is None:
                    continue
                if getattr(rc, "is_failure", False):  # broker refused (MQTT 5 reason code)
                    self.counters["rejected"] += 1
                    self._handed.discard(off)
                    log.warning("mqtt: broker refused record at offset %d: %s", off, rc)
                    continue
                acks.append(off)
            elif kind == "connect":
                if getattr(it[1], "is_failure", False):
                    log.warning("mqtt: connection refused: %s", it[1])
                    continue
                self.counters["connects"] += 1
                self._connected.set()
                log.info("mqtt: connected to %s:%s", self.config.host, self.config.port)
            elif kind == "disconnect":
                self.counters["disconnects"] += 1
                self._connected.clear()
                log.info("mqtt: disconnected (%s); %d record(s) pending", it[1], len(self.spool))
            elif kind == "stop":
                break
        if acks:
            self.spool.ack(acks)
            for off in acks:
                self._handed.discard(off)
            self.counters["acked"] += len(acks)
        self._hand_over()
        if len(self.spool) == 0:
            self._idle.set()

    def _quarantine(self, off: int, reason: str) -> None:
        self.spool.quarantine(off, reason)
        self.counters["quarantined"] += 1
        log.warning("mqtt: record at spool offset %d cannot be sent (%s): kept aside in %s",
                    off, reason, self.spool.quarantine_path)

    def _hand_over(self) -> None:
        """Give pending records not yet handed to paho (paho keeps and retransmits them across
        reconnects; only a new process needs the spool to resend)."""
        room = self.config.max_in_client - len(self._inflight)
        if room <= 0 or not self._connected.is_set():
            return
        for off, line in self.spool.pending():
            if room <= 0:
                break
            if off in self._handed:
                continue
            try:
                vid = json.loads(line).get("vehicle_id")
            except ValueError:
                vid = None
            try:
                info = self.client.publish(topic_for(vid, self.config.default_vehicle_id),
                                           line.encode("utf-8"), qos=self.config.qos)
            except (ValueError, TypeError, UnicodeError) as exc:  # e.g. topic too long: never sendable
                self._quarantine(off, f"{type(exc).__name__}: {exc}")
                continue
            if info.rc not in (self._mqtt.MQTT_ERR_SUCCESS, self._mqtt.MQTT_ERR_NO_CONN):
                log.warning("mqtt: publish failed rc=%s; will retry", info.rc)
                break
            self._inflight[info.mid] = off
            self._handed.add(off)
            self.counters["published"] += 1
            room -= 1
            if self.config.qos == 0:  # fire and forget: no PUBACK will come
                self._q.put(("ack", info.mid, None))
