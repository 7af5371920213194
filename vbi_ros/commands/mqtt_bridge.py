"""``vbi-ros mqtt-bridge [EVENTS.jsonl|-]``: forward bridge-event JSON lines to MQTT (QoS 1).

Each line (the JSON of ``vbi-ros detect`` / the detector topic) is spooled on disk, then sent
to ``vbi/<vehicle_id>/bridge_events``; unsent events survive restarts of the broker and of this
command. Reading a file resumes where the previous run stopped (offset kept in the spool
directory), so rerunning over the same file re-sends nothing already spooled. ``--follow``
keeps reading lines appended to the file (like ``tail -f``) until interrupted.
Needs the ``fleet`` extra (paho-mqtt >= 2).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

from vbi_ros.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", nargs="?", default="-", help="event JSON lines file, or - for stdin (default)")
    p.add_argument("--host", default="127.0.0.1", help="broker host (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=1883, help="broker port (default 1883)")
    p.add_argument("--spool", default="mqtt-spool", help="spool directory for unsent events (default ./mqtt-spool)")
    p.add_argument("--client-id", default="", help="MQTT client id (default vbi-ros-<host>-...)")
    p.add_argument("--qos", type=int, default=1, choices=(0, 1, 2), help="MQTT QoS (default 1)")
    p.add_argument("--vehicle-id", default="unknown", help="vehicle id for events that carry none")
    p.add_argument("--username", default=None, help="broker user name (password from --password-env)")
    p.add_argument("--password-env", default=None, help="name of an environment variable holding the password")
    p.add_argument("--tls", action="store_true", help="connect with TLS (system CA certificates)")
    p.add_argument("--follow", action="store_true", help="keep reading lines appended to INPUT")
    p.add_argument("--drain-timeout-s", type=float, default=30.0,
                   help="at the end of input, wait this long for the broker to acknowledge everything")


def _load_offsets(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def _save_offsets(path: Path, offsets: dict) -> None:
    from vbi_ros.fleet.ledger import atomic_write_bytes
    atomic_write_bytes(path, json.dumps(offsets, sort_keys=True).encode("utf-8"))


def run(args: argparse.Namespace) -> int:
    from vbi_ros.fleet.mqtt import MqttConfig, SpoolingPublisher
    from vbi_ros.fleet.spool import Spool

    logging.basicConfig(level=logging.WARNING, format="mqtt-bridge: %(message)s")
    password = os.environ.get(args.password_env) if args.password_env else None
    if args.password_env and password is None:
        raise UserError(f"--password-env {args.password_env}: environment variable not set")
    config = MqttConfig(host=args.host, port=args.port, client_id=args.client_id, qos=args.qos,
                        default_vehicle_id=args.vehicle_id, username=args.username, password=password,
                        tls=args.tls)
    spool = Spool(args.spool)
    offsets_path = Path(args.spool) / "inputs.json"
    offsets = _load_offsets(offsets_path)
    stop = {"flag": False}

    def _on_signal(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _on_signal)
    n_read = n_bad = 0
    pub = SpoolingPublisher(spool, config).start()
    if spool.stats()["pending"]:
        print(f"mqtt-bridge: {len(spool)} event(s) pending from a previous run in {args.spool}", file=sys.stderr)
    try:
        if args.input == "-":
            stream, key, start = sys.stdin.buffer, None, 0
        else:
            path = Path(args.input)
            try:
                stream = open(path, "rb")
            except OSError as exc:
                raise UserError(f"cannot read {args.input}: {exc.strerror or exc}") from exc
            st = os.fstat(stream.fileno())
            key = str(path.resolve())
            prev = offsets.get(key, {})
            start = int(prev.get("offset", 0)) if prev.get("ino") == st.st_ino and prev.get("offset", 0) <= st.st_size else 0
            stream.seek(start)
        pos = start
        lineno = 0
        buf = b""
        while not stop["flag"]:
            chunk = stream.readline()
            if not chunk:
                if args.follow and key is not None:
                    time.sleep(0.2)
                    continue
                break
            if not chunk.endswith(b"\n") and key is not None and args.follow:
                buf += chunk  # a line still being written: wait for its end
                continue
            line, buf = buf + chunk, b""
            pos += len(line)
            lineno += 1
            text = line.decode("utf-8", errors="replace").strip()
            if not text:
                continue
            try:
                obj = json.loads(text)
                if not isinstance(obj, dict):
                    raise ValueError("not a JSON object")
                pub.submit(obj)
                n_read += 1
            except ValueError as exc:
                n_bad += 1
                print(f"mqtt-bridge: {args.input}: line {lineno}: skipped ({exc})", file=sys.stderr)
            if key is not None:
                offsets[key] = {"ino": os.fstat(stream.fileno()).st_ino, "offset": pos}
                _save_offsets(offsets_path, offsets)
    except KeyboardInterrupt:
        pass
    finally:
        drained = pub.stop(drain_timeout_s=args.drain_timeout_s)
        left = len(spool)
        spool.close()
    print(f"mqtt-bridge: {n_read} event(s) read, {n_bad} bad line(s) skipped, "
          f"{pub.counters['acked']} acknowledged, {left} pending in {args.spool}", file=sys.stderr)
    if not drained:
        print(f"mqtt-bridge: broker {args.host}:{args.port} did not acknowledge {left} event(s); "
              f"they stay in {args.spool} and are sent by the next run", file=sys.stderr)
        return 1
    return 0
