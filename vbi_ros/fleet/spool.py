"""A crash-safe on-disk spool of outgoing messages: append-only records + acknowledged offsets.

    DIR/spool.jsonl   one message per line (compact JSON), appended and fsynced before it is sent
    DIR/acked.log     byte offsets (decimal, one per line) of the records the broker acknowledged
    DIR/quarantine.jsonl  records the publisher cannot send at all (e.g. a topic too long for
                      MQTT), each {"offset", "reason", "record"}: kept aside, counted, not resent

A record is pending until its offset is in ``acked.log``; on restart every pending record is
sent again (at-least-once: a record acknowledged by the broker but not yet logged as acked is
re-sent, and subscribers drop the duplicate by its ``event_id``). A torn last line (a crash in
the middle of an append) is cut off and counted. When every record is acknowledged the spool is
compacted: ``acked.log`` is truncated first, then ``spool.jsonl`` — a crash in between only
re-sends (never loses) records.
"""
from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path

from vbi_ros.errors import UserError
from vbi_ros.fleet.ledger import fsync_dir

log = logging.getLogger(__name__)


class Spool:
    """Thread-safe append-only message spool with acknowledged offsets."""

    def __init__(self, directory: str | os.PathLike, *, compact_bytes: int = 1 << 20) -> None:
        self.dir = Path(directory)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create spool directory {self.dir}: {exc.strerror or exc}") from exc
        self.path = self.dir / "spool.jsonl"
        self.ack_path = self.dir / "acked.log"
        self.quarantine_path = self.dir / "quarantine.jsonl"
        self.compact_bytes = compact_bytes
        self._lock = threading.Lock()
        self.n_torn = 0
        self.n_bad_acks = 0
        self._pending: dict[int, str] = {}
        self._load()
        self._fh = open(self.path, "ab")
        self._ack_fh = open(self.ack_path, "ab")

    # -- loading -------------------------------------------------------------------------------
    def _load(self) -> None:
        data = self.path.read_bytes() if self.path.exists() else b""
        end = data.rfind(b"\n") + 1
        if end < len(data):  # torn append: drop the partial line
            self.n_torn += 1
            log.warning("spool %s: dropped a torn last record (%d bytes)", self.path, len(data) - end)
            with open(self.path, "r+b") as fh:
                fh.truncate(end)
                fh.flush()
                os.fsync(fh.fileno())
            data = data[:end]
        records: dict[int, str] = {}
        pos = 0
        for line in data.split(b"\n")[:-1] if data else []:
            records[pos] = line.decode("utf-8")
            pos += len(line) + 1
        acked: set[int] = set()
        if self.ack_path.exists():
            for tok in self.ack_path.read_bytes().split(b"\n"):
                tok = tok.strip()
                if not tok:
                    continue
                try:
                    acked.add(int(tok))
                except ValueError:
                    self.n_bad_acks += 1  # a torn ack line: that record is simply re-sent
        self._pending = {off: rec for off, rec in records.items() if off not in acked}
        self._size = len(data)

    # -- API -----------------------------------------------------------------------------------
    def append(self, message: str) -> int:
        """Store one message (a JSON object, any formatting) durably; returns its offset."""
        obj = json.loads(message) if isinstance(message, str) else message
        line = json.dumps(obj, separators=(",", ":"), sort_keys=True, allow_nan=False)
        raw = line.encode("utf-8") + b"\n"
        with self._lock:
            off = self._size
            self._fh.write(raw)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._size += len(raw)
            self._pending[off] = line
        return off

    def ack(self, offsets: list[int] | int) -> None:
        """Mark records as delivered to the broker (durably)."""
        offs = [offsets] if isinstance(offsets, int) else list(offsets)
        if not offs:
            return
        with self._lock:
            offs = [o for o in offs if o in self._pending]
            if not offs:
                return
            self._ack_fh.write("".join(f"{o}\n" for o in offs).encode("ascii"))
            self._ack_fh.flush()
            os.fsync(self._ack_fh.fileno())
            for o in offs:
                self._pending.pop(o, None)
            if not self._pending and self._size >= self.compact_bytes:  # quarantine.jsonl is kept
                self._compact_locked()

    def quarantine(self, offset: int, reason: str) -> None:
        """Set a record that can never be sent aside (appended to quarantine.jsonl, fsynced),
        then mark it done in the spool so that it blocks nothing, now or after a restart."""
        with self._lock:
            record = self._pending.get(offset)
            if record is None:
                return
            entry = json.dumps({"offset": offset, "reason": reason, "record": record},
                               separators=(",", ":"))
            with open(self.quarantine_path, "ab") as fh:
                fh.write(entry.encode("utf-8") + b"\n")
                fh.flush()
                os.fsync(fh.fileno())
        self.ack([offset])

    def quarantined(self) -> list[dict]:
        """The records set aside (oldest first)."""
        if not self.quarantine_path.exists():
            return []
        out = []
        for line in self.quarantine_path.read_bytes().split(b"\n"):
            if line.strip():
                try:
                    out.append(json.loads(line))
                except ValueError:
                    continue  # a torn last line: its record is still pending, quarantined again
        return out

    def pending(self) -> list[tuple[int, str]]:
        """Unacknowledged records, oldest first."""
        with self._lock:
            return sorted(self._pending.items())

    def __len__(self) -> int:
        with self._lock:
            return len(self._pending)

    def compact(self) -> bool:
        """Truncate both files if every record is acknowledged; returns True if it did."""
        with self._lock:
            if self._pending:
                return False
            self._compact_locked()
            return True

    def _compact_locked(self) -> None:
        for fh, path in ((self._ack_fh, self.ack_path), (self._fh, self.path)):  # acks first
            fh.truncate(0)
            fh.flush()
            os.fsync(fh.fileno())
        fsync_dir(self.dir)
        self._size = 0

    def close(self) -> None:
        with self._lock:
            for fh in (self._fh, self._ack_fh):
                if not fh.closed:
                    fh.close()

    def stats(self) -> dict:
        with self._lock:
            return {"pending": len(self._pending), "spool_bytes": self._size, "torn_records": self.n_torn,
                    "bad_ack_lines": self.n_bad_acks}
