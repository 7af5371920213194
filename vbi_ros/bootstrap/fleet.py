"""``vbi-ros fleet ... --inventory BRIDGES.geojson``: bootstrap the references, then detect, in one run.

1. **Measure** (Dask, one task per bag, :func:`bootstrap_task`): each bag gridded once and every
   inventory bridge it passes measured (:func:`vbi_ros.bootstrap.run.measure_bag`); the
   per-pass windows go to ``OUT/bootstrap/<inventory hash>/windows/``, the measurements into
   that directory's own ledger (``bags/<bag hash>.jsonl`` headers' ``passes``). Resumable like
   the detection: a rerun skips bags already measured against the same inventory (its content
   hash names the directory, so an edited inventory measures again).
2. **Consensus** (on the client; a few alignments per bridge): every bridge's passes from the
   ledger -> ``OUT/references/<bridge_id>.npz`` + ``OUT/references/bootstrap.json``
   (:func:`vbi_ros.bootstrap.run.bootstrap_library`; an earlier result there is refined).
3. **Detect** (Dask, the normal fleet run) with those references (and any ``--references``).
"""
from __future__ import annotations

import functools
import hashlib
import logging
import os
import sys
from pathlib import Path

from vbi_ros.errors import UserError

log = logging.getLogger("vbi_ros.bootstrap")


@functools.lru_cache(maxsize=4)
def _inventory(path: str, mtime_ns: int):
    from vbi_ros.bootstrap.inventory import load_inventory
    return load_inventory(path)


def bootstrap_task(bag_path: str, options: dict) -> dict:
    """Dask worker: the bootstrap measurements of one bag (no events)."""
    from vbi_ros.bootstrap.passes import BootstrapConfig
    from vbi_ros.bootstrap.run import measure_bag
    from vbi_ros.contract import TopicMap
    from vbi_ros.fleet.process import detector_config

    inv_path = options["inventory"]
    inv = _inventory(inv_path, os.stat(inv_path).st_mtime_ns)
    cfg = BootstrapConfig(**(options.get("bootstrap") or {}))
    dcfg = detector_config({k: v for k, v in options.items() if k != "vehicle_id"})
    out = measure_bag(bag_path, inv, cfg, dcfg, vehicle_id=str(options.get("vehicle_id") or ""),
                      window_dir=options["window_dir"], topic_map=TopicMap(options.get("topics") or {}))
    return {"events": [], "passes": [m.to_dict() for m, _ in out],
            "info": {"bridges_near": len(out), "responded": sum(m.responded for m, _ in out)}}


def inventory_dir(out_dir: str, inventory_path: str) -> Path:
    try:
        digest = hashlib.sha256(Path(inventory_path).read_bytes()).hexdigest()[:16]
    except OSError as exc:
        raise UserError(f"{inventory_path}: cannot read the inventory ({exc})") from None
    return Path(out_dir) / "bootstrap" / digest


def collect_evidence(boot_dir: Path) -> list:
    """(PassMeasurement, window reference or None) of every measured bag in ``boot_dir``."""
    from vbi_ros.bootstrap.passes import PassMeasurement
    from vbi_ros.detector.reference import load_reference
    from vbi_ros.errors import ReferenceFileError
    from vbi_ros.fleet.ledger import Ledger

    led = Ledger(boot_dir)
    out = []
    for h in led.done_hashes():
        header, _ = led.read_result(h)
        for d in header.get("passes", []):
            m = PassMeasurement.from_dict(d)
            w = None
            if m.responded and m.window_file:
                try:
                    w = load_reference(m.window_file)
                except ReferenceFileError as exc:
                    m.status, m.reason = "rejected", f"per-pass window lost: {exc}"
            out.append((m, w))
    return out


def run_fleet_with_inventory(bags, out_dir: str, options: dict, inventory_path: str, *,
                             bootstrap: dict | None = None, progress_stream=sys.stderr, **fleet_kw) -> dict:
    """The three steps of the module docstring; returns {"bootstrap": summary, "measure": ...,
    "detect": FleetSummary or None, "references": [paths]}."""
    from vbi_ros.bootstrap.inventory import load_inventory
    from vbi_ros.bootstrap.passes import BootstrapConfig
    from vbi_ros.bootstrap.run import bootstrap_library
    from vbi_ros.fleet.process import detector_config
    from vbi_ros.fleet.runner import run_fleet

    inv = load_inventory(inventory_path)
    try:
        cfg = BootstrapConfig(**(bootstrap or {}))
        cfg.validate()
    except (TypeError, ValueError) as exc:
        raise UserError(f"bootstrap settings: {exc}") from None
    boot_dir = inventory_dir(out_dir, inventory_path)
    boot_opts = {"inventory": str(Path(inventory_path).resolve()), "bootstrap": bootstrap or {},
                 "detector": options.get("detector") or {}, "vehicle": options.get("vehicle"),
                 "topics": options.get("topics") or {}, "window_dir": str((boot_dir / "windows").resolve())}
    measured = run_fleet(bags, str(boot_dir), boot_opts, task=bootstrap_task, merge=False,
                         progress_stream=progress_stream, **fleet_kw)
    evidence = collect_evidence(boot_dir)
    refdir = Path(out_dir) / "references"
    dcfg = detector_config({k: v for k, v in options.items() if k != "vehicle_id"})
    doc = bootstrap_library(inv, evidence, refdir, cfg, dcfg, n_bags=len(bags))
    refs = [str(refdir)] if any(refdir.glob("*.npz")) else []
    refs += [str(p) for p in options.get("references") or []]
    detected = None
    if refs:
        detected = run_fleet(bags, out_dir, dict(options, references=refs), progress_stream=progress_stream,
                             **fleet_kw)
    else:
        log.warning("bootstrap: no bridge confirmed and no --references: nothing to detect")
    return {"bootstrap": doc["summary"], "measure": measured, "detect": detected, "references": refs,
            "report": str(refdir / "bootstrap.json")}
