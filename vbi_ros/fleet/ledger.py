"""The fleet run's ledger: one result file per bag, written atomically, keyed by content hash.

Layout under the output directory ``OUT``::

    OUT/bags/<hash>.jsonl    header line {"kind": "bag", ...} then one {"kind": "event", ...} per event
    OUT/bags/<hash>.done     marker {"bag_hash", "n_events", "jsonl_sha256"}, written after the .jsonl
    OUT/bags/<hash>.failed   last failure of that bag {"bag_hash", "bag_path", "reason", ...}

A *trip* is the bag at one path; its content hash names the recording. A bag re-recorded (or
replaced) at the same path is a new recording of the same trip: its result replaces the old
one's (the old hash's files are retired when the new result or failure is stored), so the
merged outputs hold each trip once. The same bytes at several paths are one recording, done once.

Each file is written to a temporary name and renamed into place; the ``.done`` marker (and a
``.failed`` record) is fsynced with its directory, the ``.jsonl`` is not (the marker holds its
SHA-256: a ``.jsonl`` lost in a power cut fails the check). So a run killed at any instant (or
a power cut) leaves either a complete result or none: a rerun
redoes exactly the bags without a valid ``.done`` (nothing lost) and skips the others (nothing
duplicated). The merged outputs (events.parquet, ...) are always rebuilt from these files.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Iterator
from pathlib import Path

from vbi_ros.errors import UserError
from vbi_ros.outputs import atomic_write_bytes, fsync_dir

log = logging.getLogger(__name__)


class Ledger:
    """Per-bag results of a fleet output directory."""

    def __init__(self, out_dir: str | os.PathLike) -> None:
        self.out_dir = Path(out_dir)
        self.bags_dir = self.out_dir / "bags"
        try:
            self.bags_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create output directory {self.bags_dir}: {exc.strerror or exc}") from exc

    def _paths(self, bag_hash: str) -> tuple[Path, Path, Path]:
        if not bag_hash or any(c not in "0123456789abcdef" for c in bag_hash):
            raise ValueError(f"bag hash must be lowercase hex, got {bag_hash!r}")
        b = self.bags_dir / bag_hash
        return b.with_suffix(".jsonl"), b.with_suffix(".done"), b.with_suffix(".failed")

    def is_done(self, bag_hash: str) -> bool:
        """True when the bag's result is complete (marker present and matching the .jsonl)."""
        jsonl, done, _ = self._paths(bag_hash)
        if not (jsonl.is_file() and done.is_file()):
            return False
        try:
            marker = json.loads(done.read_text(encoding="utf-8"))
            digest = hashlib.sha256(jsonl.read_bytes()).hexdigest()
        except (OSError, ValueError):
            return False
        if marker.get("jsonl_sha256") != digest:
            log.warning("ledger: %s does not match its marker; the bag will be redone", jsonl.name)
            return False
        return True

    def write_result(self, bag_hash: str, header: dict, events: list[dict]) -> None:
        """Store a bag's result: the .jsonl (header + events) then the .done marker."""
        jsonl, done, failed = self._paths(bag_hash)
        head = dict(header, kind="bag", bag_hash=bag_hash, n_events=len(events),
                    finished_unix_s=time.time())
        lines = [json.dumps(head, sort_keys=True)]
        lines += [json.dumps(dict(e, kind="event"), sort_keys=True) for e in events]
        data = ("\n".join(lines) + "\n").encode("utf-8")
        # the .jsonl needs no fsync of its own: the durable marker holds its SHA-256, so a .jsonl
        # lost or torn in a power cut fails is_done and the bag is redone (2 fsyncs per bag, not 4)
        atomic_write_bytes(jsonl, data, durable=False)
        marker = {"bag_hash": bag_hash, "n_events": len(events),
                  "jsonl_sha256": hashlib.sha256(data).hexdigest()}
        atomic_write_bytes(done, json.dumps(marker, sort_keys=True).encode("utf-8"))
        if failed.exists():
            failed.unlink()

    def write_failure(self, bag_hash: str, bag_path: str, reason: str, **extra) -> None:
        _, _, failed = self._paths(bag_hash)
        rec = dict(extra, bag_hash=bag_hash, bag_path=bag_path, bag_abspath=os.path.abspath(bag_path),
                   reason=reason, failed_unix_s=time.time())
        atomic_write_bytes(failed, json.dumps(rec, sort_keys=True).encode("utf-8"))

    def hashes_by_path(self) -> dict[str, set[str]]:
        """Absolute bag path -> hashes of the results and failures stored for it (first lines
        of the .jsonl files and the .failed records; read once per run)."""
        out: dict[str, set[str]] = {}
        for p in self.bags_dir.glob("*.jsonl"):
            try:
                with open(p, encoding="utf-8") as fh:
                    head = json.loads(fh.readline() or "{}")
            except (OSError, ValueError):
                continue
            path = head.get("bag_abspath") or head.get("bag_path")
            if path:
                out.setdefault(os.path.abspath(path), set()).add(p.stem)
        for p in self.bags_dir.glob("*.failed"):
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            path = rec.get("bag_abspath") or rec.get("bag_path")
            if path:
                out.setdefault(os.path.abspath(path), set()).add(p.stem)
        return out

    def retire(self, bag_hash: str) -> None:
        """Remove a superseded recording's result (marker first: a crash in between leaves a
        .jsonl without marker, which counts as not done) and its failure record."""
        jsonl, done, failed = self._paths(bag_hash)
        for p in (done, jsonl, failed):
            try:
                p.unlink()
            except FileNotFoundError:
                pass
        fsync_dir(self.bags_dir)

    def done_hashes(self) -> list[str]:
        return sorted(p.stem for p in self.bags_dir.glob("*.done") if self.is_done(p.stem))

    def read_result(self, bag_hash: str) -> tuple[dict, list[dict]]:
        jsonl, _, _ = self._paths(bag_hash)
        header: dict = {}
        events: list[dict] = []
        with open(jsonl, encoding="utf-8") as fh:
            for line in fh:
                if not line.strip():
                    continue
                rec = json.loads(line)
                if rec.get("kind") == "bag":
                    header = rec
                elif rec.get("kind") == "event":
                    events.append(rec)
        return header, events

    def iter_results(self) -> Iterator[tuple[dict, list[dict]]]:
        for h in self.done_hashes():
            yield self.read_result(h)

    def failures(self) -> list[dict]:
        """Last failure of every bag that is not (since) done."""
        out = []
        for p in sorted(self.bags_dir.glob("*.failed")):
            if self.is_done(p.stem):
                continue
            try:
                out.append(json.loads(p.read_text(encoding="utf-8")))
            except (OSError, ValueError):
                out.append({"bag_hash": p.stem, "reason": "unreadable failure record"})
        return out
