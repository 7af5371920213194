"""Batch runner: one Dask task per bag, results stored per bag as they arrive, merged at the end.

The per-bag function is pluggable: ``task(bag_path: str, options: dict) -> dict`` returning
``{"events": [event dicts], "n_imu_msgs": int, ...}`` (plain JSON-able values; the default is
:func:`vbi_ros.fleet.process.process_bag`). Tasks run on a ``dask.distributed`` LocalCluster by
default (threads, or a few processes with ``processes=True``) or on an existing cluster
(``scheduler`` address). Each bag is keyed by its content hash (computed on the workers, cached
in OUT/hash_cache.json by file size and mtime); bags already done in the ledger are skipped and
every result is written atomically as soon as its task finishes; a task that raises (or a
worker that dies) becomes a failure record with its reason, and the other bags go on.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, TextIO

from vbi_ros.errors import UserError
from vbi_ros.fleet.bags import BagRef, content_hash, imu_message_count, vehicle_id_for
from vbi_ros.fleet.ledger import Ledger, atomic_write_bytes

log = logging.getLogger(__name__)

BagTask = Callable[[str, dict], dict]

# bags up to this size are hashed on the client (a few ms of SHA-256) instead of in a Dask task,
# and processed several per task (:func:`_batch_size`): per-task overhead dominates short bags
SHORT_BAG_BYTES = 16 << 20
MAX_BATCH = 16


@dataclass
class FleetSummary:
    n_bags: int = 0
    n_processed: int = 0
    n_skipped: int = 0
    n_failed: int = 0
    n_events: int = 0
    n_imu_msgs: int = 0
    elapsed_s: float = 0.0
    failures: list[dict] = field(default_factory=list)

    @property
    def bags_per_s(self) -> float:
        return self.n_processed / self.elapsed_s if self.elapsed_s > 0 else 0.0

    @property
    def imu_msgs_per_s(self) -> float:
        return self.n_imu_msgs / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def to_dict(self) -> dict:
        return {"n_bags": self.n_bags, "n_processed": self.n_processed, "n_skipped": self.n_skipped,
                "n_failed": self.n_failed, "n_events": self.n_events, "n_imu_msgs": self.n_imu_msgs,
                "elapsed_s": self.elapsed_s, "bags_per_s": self.bags_per_s,
                "imu_msgs_per_s": self.imu_msgs_per_s}


class Progress:
    """A one-line progress bar on a terminal (stderr), redrawn in place; on a stream that is not a
    terminal (a log file, a pipe) only the final line is written, never ``\\r`` redraws."""

    def __init__(self, total: int, stream: TextIO | None = sys.stderr, width: int = 30) -> None:
        self.total, self.stream, self.width = total, stream, width
        isatty = getattr(stream, "isatty", None)
        self.live = bool(isatty()) if callable(isatty) else False
        self.done = self.failed = 0
        self.t0 = time.perf_counter()

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        self.draw()

    def draw(self, final: bool = False) -> None:
        if self.stream is None or not (self.live or final):
            return
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * self.width))
        rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
        self.stream.write(f"{chr(13) if self.live else ''}fleet [{bar:<{self.width}}] {self.done}/{self.total} bags, "
                          f"{self.failed} failed, {rate:.2f} bags/s")
        if final:
            self.stream.write("\n")
        self.stream.flush()


def _run_task(task: BagTask, bag_path: str, options: dict) -> dict:
    """Worker side: run the task, turn any exception into a failure result with its reason."""
    t0 = time.perf_counter()
    try:
        result = dict(task(bag_path, options))
        result.setdefault("ok", True)
    except Exception as exc:  # noqa: BLE001 - one bad bag must not stop the fleet
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
        result = {"ok": False, "reason": f"{type(exc).__name__}: {exc}{where}"}
    result["elapsed_s"] = time.perf_counter() - t0
    return result


def stable_event_id(bag_hash: str, event: dict) -> str:
    key = f"{bag_hash}:{event.get('bridge_id')}:{event.get('event')}:{event.get('stamp_ns')}"
    return hashlib.sha256(key.encode("utf-8")).hexdigest()[:20]


def _events_for_ledger(bag: BagRef, bag_hash: str, vehicle_id: str, events: list[dict]) -> list[dict]:
    out = []
    for e in events:
        rec = dict(e)
        if rec.get("vehicle_id") and rec["vehicle_id"] != vehicle_id:
            rec["event_vehicle_id"] = rec["vehicle_id"]
        rec.update(vehicle_id=vehicle_id, trip=bag.trip, bag_hash=bag_hash, bag_path=bag.path)
        if not rec.get("event_id"):
            rec["event_id"] = stable_event_id(bag_hash, rec)
        out.append(rec)
    return out


def _make_client(scheduler: str | None, workers: int, processes: bool, timeout_s: float = 10.0,
                 dashboard: str | None = None):
    from dask.distributed import Client     # the 'fleet' extra: the CLI names it when missing
    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout_s}s"), None
        except (OSError, TimeoutError) as exc:
            raise UserError(f"cannot connect to the Dask scheduler at --scheduler {scheduler}: {exc}") from exc
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    cluster = local_cluster(workers, processes, dashboard)
    return Client(cluster), cluster


def local_cluster(workers: int, processes: bool, dashboard: str | None = None):
    """A LocalCluster on loopback only, with no dashboard unless ``dashboard`` (an address such as
    ``127.0.0.1:8787``) asks for one. ``dashboard_address=None`` alone is not enough: distributed's
    scheduler and workers always open an HTTP server (default port 8787) on their host address,
    which for in-process (inproc://) workers is a non-loopback interface. So the cluster talks tcp
    on 127.0.0.1 and, without a dashboard, its HTTP servers have no routes (they serve nothing).
    Asked for, the dashboard needs bokeh (else distributed serves a page saying it is missing)."""
    import dask
    from dask.distributed import LocalCluster

    routes: dict[str, list] = {} if dashboard else {"distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}
    with dask.config.set(routes):
        # tcp on loopback also for in-process workers: an inproc:// address names the host's IP,
        # where their HTTP servers would then listen
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes, host="127.0.0.1",
                            protocol="tcp://",
                            dashboard_address=dashboard, scheduler_kwargs={"dashboard": bool(dashboard)},
                            silence_logs=logging.ERROR)


def _run_batch(task: BagTask, jobs: list[tuple[str, dict]]) -> list[dict]:
    """Worker side: several short bags in one Dask task (each with its own failure record)."""
    return [_run_task(task, path, opts) for path, opts in jobs]


def _bag_size(bag: BagRef) -> int | None:
    try:
        return sum(os.stat(f).st_size for f in bag.mcap_files)
    except OSError:
        return None


def _batch_size(n_small: int, n_workers: int) -> int:
    """Short bags per task: a Dask round trip costs ~15 ms of CPU, as much as a short bag's
    whole detection, so short bags go in batches, small enough that every worker still gets
    about four batches to balance the load."""
    return max(1, min(MAX_BATCH, -(-n_small // (4 * max(n_workers, 1)))))


def _hash_task(files: tuple[str, ...]) -> str:
    """Worker side: SHA-256 of a bag's MCAP bytes (the bag is read where it is processed)."""
    return content_hash(BagRef(files[0], tuple(files), ""))


class HashCache:
    """OUT/hash_cache.json: bag file list + sizes + mtimes -> content hash, so reruns do not
    re-read every bag. A bag whose files changed (size or mtime) is hashed again."""

    def __init__(self, out_dir: str) -> None:
        self.path = Path(out_dir) / "hash_cache.json"
        try:
            self.entries: dict = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self.entries = {}
        self.dirty = False

    @staticmethod
    def _stat(bag: BagRef) -> list | None:
        try:
            return [[f, os.stat(f).st_size, os.stat(f).st_mtime_ns] for f in bag.mcap_files]
        except OSError:
            return None

    def get(self, bag: BagRef) -> str | None:
        e = self.entries.get(os.path.abspath(bag.path))
        st = self._stat(bag)
        return e["sha256"] if e and st is not None and e.get("files") == st else None

    def put(self, bag: BagRef, digest: str) -> None:
        st = self._stat(bag)
        if st is not None:
            self.entries[os.path.abspath(bag.path)] = {"files": st, "sha256": digest}
            self.dirty = True

    def save(self) -> None:
        if self.dirty:
            atomic_write_bytes(self.path, json.dumps(self.entries, sort_keys=True).encode("utf-8"))
            self.dirty = False


def run_fleet(bags: list[BagRef], out_dir: str, options: dict, *, task: BagTask | None = None,
              scheduler: str | None = None, workers: int = 1, processes: bool = False,
              vehicle_id_from: str = "dirname", progress_stream: TextIO | None = sys.stderr,
              merge: bool = True, client=None, scheduler_timeout_s: float = 10.0,
              dashboard: str | None = None) -> FleetSummary:
    """Run ``task`` over ``bags`` on Dask, store each result in ``out_dir``'s ledger, then (if
    ``merge``) rebuild the merged outputs. Returns counts and throughput of this run.

    Bags are hashed on the workers (in parallel, where they are read anyway) unless the hash
    cache knows them; as each hash arrives the client skips the bag if the ledger has it done
    (or another bag of this run has the same content) and otherwise submits its task."""
    if task is None:
        from vbi_ros.fleet.process import process_bag
        task = process_bag
    ledger = Ledger(out_dir)
    cache = HashCache(out_dir)
    summary = FleetSummary(n_bags=len(bags))
    t0 = time.perf_counter()

    entries: list[tuple[BagRef, str, str | None]] = []
    for bag in bags:
        try:
            vid = vehicle_id_for(bag, vehicle_id_from) or ""
        except (UserError, OSError) as exc:
            _record_failure(ledger, summary, bag, None, f"vehicle id: {exc}", "vehicle_id")
            continue
        h = cache.get(bag)
        size = _bag_size(bag)
        if h is None and size is not None and size <= SHORT_BAG_BYTES:
            try:
                h = content_hash(bag)
            except OSError as exc:
                _record_failure(ledger, summary, bag, None, f"{type(exc).__name__}: {exc}", "hash", vid)
                continue
            cache.put(bag, h)
        entries.append((bag, vid, h))
    # nothing to hash and everything done: no cluster at all (a rerun over a complete output)
    needs_work = any(h is None or not ledger.is_done(h) for _, _, h in entries)
    prog = Progress(len(entries), progress_stream)
    own_client = client is None
    cluster = None
    if needs_work:
        if own_client:
            client, cluster = _make_client(scheduler, workers, processes, scheduler_timeout_s, dashboard)
        try:
            _submit_and_collect(client, task, entries, options, ledger, cache, summary, prog, vehicle_id_from)
        finally:
            cache.save()
            if own_client:
                client.close()
                if cluster is not None:
                    cluster.close()
        prog.draw(final=True)
    else:
        summary.n_skipped = len(entries)
    summary.elapsed_s = time.perf_counter() - t0
    if merge:
        from vbi_ros.fleet.merge import merge_outputs
        merge_outputs(out_dir, options.get("aggregate", {}))
    return summary


def _record_failure(ledger: Ledger, summary: FleetSummary, bag: BagRef, h: str | None, reason: str,
                    stage: str, vehicle_id: str = "") -> None:
    if h is None:
        h = hashlib.sha256(bag.path.encode("utf-8")).hexdigest()
    ledger.write_failure(h, bag.path, reason, stage=stage, vehicle_id=vehicle_id)
    summary.n_failed += 1
    summary.failures.append({"bag_path": bag.path, "bag_hash": h, "reason": reason})
    log.warning("fleet: bag %s failed: %s", bag.path, reason)


def _submit_and_collect(client, task, entries, options, ledger, cache, summary, prog, vehicle_id_from) -> None:
    from dask.distributed import as_completed

    ac = as_completed()
    pending: dict = {}
    seen: set[str] = set()
    trips = _Trips(ledger)
    batch: list[tuple[BagRef, str, str]] = []
    try:
        n_workers = sum(client.nthreads().values())
    except Exception:  # noqa: BLE001 - an unusual scheduler: no batching
        n_workers = 0
    n_short = sum(1 for b, _, h in entries if h is not None and (_bag_size(b) or SHORT_BAG_BYTES + 1) <= SHORT_BAG_BYTES)
    per_task = _batch_size(n_short, n_workers) if n_workers else 1

    def opts_for(vid: str) -> dict:
        return dict(options, vehicle_id=vid) if vid else options

    def flush() -> None:
        if batch:
            jobs = [(b.path, opts_for(v)) for b, v, _ in batch]
            fut = client.submit(_run_batch, task, jobs, key=f"vbi-batch-{batch[0][2][:16]}-{time.time_ns()}",
                                pure=False)
            pending[fut] = ("batch", list(batch), None, None)
            ac.add(fut)
            batch.clear()

    def consider(bag: BagRef, vid: str, h: str, short: bool = False) -> None:
        if ledger.is_done(h) or h in seen:
            trips.stored(bag, h)  # this path now holds that recording: retire its older one
            summary.n_skipped += 1
            prog.update(True)
            return
        seen.add(h)
        if short and per_task > 1:
            batch.append((bag, vid, h))
            if len(batch) >= per_task:
                flush()
            return
        fut = client.submit(_run_task, task, bag.path, opts_for(vid), key=f"vbi-bag-{h[:16]}-{time.time_ns()}",
                            pure=False)
        pending[fut] = ("process", bag, vid, h)
        ac.add(fut)

    for bag, vid, h in entries:
        if h is None:
            fut = client.submit(_hash_task, bag.mcap_files, key=f"vbi-hash-{time.time_ns()}-{len(pending)}",
                                pure=False)
            pending[fut] = ("hash", bag, vid, None)
            ac.add(fut)
    for bag, vid, h in entries:
        if h is not None:
            consider(bag, vid, h, short=(_bag_size(bag) or SHORT_BAG_BYTES + 1) <= SHORT_BAG_BYTES)
    flush()

    for fut in ac:
        stage, bag, vid, h = pending.pop(fut)
        if stage == "hash":
            try:
                h = fut.result()
            except Exception as exc:  # noqa: BLE001 - unreadable bag file
                _record_failure(ledger, summary, bag, None, f"{type(exc).__name__}: {exc}", "hash", vid)
                prog.update(False)
                continue
            cache.put(bag, h)
            consider(bag, vid, h)
            continue
        if stage == "batch":
            try:
                results = fut.result()
            except Exception as exc:  # noqa: BLE001 - a killed worker, a lost task: every bag of it
                results = [{"ok": False, "reason": f"{type(exc).__name__}: {exc}"}] * len(bag)
            for (b, v, hh), result in zip(bag, results):
                _store(result, b, v, hh, ledger, summary, trips, prog, vehicle_id_from)
            continue
        try:
            result = fut.result()
        except Exception as exc:  # noqa: BLE001 - a killed worker, a lost task
            result = {"ok": False, "reason": f"{type(exc).__name__}: {exc}"}
        _store(result, bag, vid, h, ledger, summary, trips, prog, vehicle_id_from)


def _store(result: dict, bag: BagRef, vid: str, h: str, ledger: Ledger, summary: FleetSummary, trips,
           prog: Progress, vehicle_id_from: str) -> None:
    """One bag's task result into the ledger (events or a failure record)."""
    if result.get("ok") and not vid:
        vid = _vehicle_from_events(result.get("events", []))
        if not vid:
            result = {"ok": False, "reason": f"no vehicle_id for the bag (--vehicle-id-from "
                                             f"{vehicle_id_from}: none in its metadata nor its events)"}
    if result.get("ok"):
        events = _events_for_ledger(bag, h, vid, list(result.get("events", [])))
        n_imu = result.get("n_imu_msgs")
        if n_imu is None:
            n_imu = imu_message_count(bag) or 0
        header = {"bag_path": bag.path, "bag_abspath": os.path.abspath(bag.path), "trip": bag.trip,
                  "vehicle_id": vid,
                  "n_imu_msgs": int(n_imu), "elapsed_s": result.get("elapsed_s"),
                  "info": result.get("info", {}), "passes": result.get("passes", [])}
        ledger.write_result(h, header, events)
        trips.stored(bag, h)
        summary.n_processed += 1
        summary.n_events += len(events)
        summary.n_imu_msgs += int(n_imu)
    else:
        _record_failure(ledger, summary, bag, h, str(result.get("reason", "unknown failure")), "process", vid)
        trips.stored(bag, h)
    prog.update(bool(result.get("ok")))


class _Trips:
    """A trip is the bag at one path: storing a recording's result (or failure) for a path
    retires the results of other recordings once stored for that path (ledger docstring),
    unless another path still holds that recording (copies are one recording)."""

    def __init__(self, ledger: Ledger) -> None:
        self.ledger = ledger
        self.by_path = ledger.hashes_by_path()
        self.owners: dict[str, set[str]] = {}
        for path, hashes in self.by_path.items():
            for h in hashes:
                self.owners.setdefault(h, set()).add(path)

    def stored(self, bag: BagRef, bag_hash: str) -> None:
        path = os.path.abspath(bag.path)
        for old in self.by_path.get(path, set()) - {bag_hash}:
            others = self.owners.get(old, set()) - {path}
            self.owners[old] = others
            if others:
                continue
            log.info("fleet: %s was re-recorded: result %s replaces %s", bag.path, bag_hash[:12], old[:12])
            self.ledger.retire(old)
        self.by_path[path] = {bag_hash}
        self.owners.setdefault(bag_hash, set()).add(path)


def _vehicle_from_events(events: list[dict]) -> str:
    ids = {e.get("vehicle_id") for e in events if e.get("vehicle_id")}
    return ids.pop() if len(ids) == 1 else ""


def load_json_lines(path: str) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]
