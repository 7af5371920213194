"""Bootstrap a reference library: bags + inventory -> REFDIR/<bridge_id>.npz + REFDIR/bootstrap.json.

``measure_bag`` (one bag: grid it once, measure every inventory bridge it passes) and
``bootstrap_library`` (all bridges: consensus, references, report) are the two halves; the CLI
runs them in one process, ``vbi-ros fleet --inventory`` runs the first as Dask tasks.

REFDIR/bootstrap.json (schema ``vbi_ros/bootstrap/1``): ``bridges`` (one entry per inventory
bridge: ``status`` confirmed / not confirmed / too few passes, ``reason``, ends with
``uncertainty_m`` (reference metres) and lat/lon with ``geo_uncertainty_m``, ``passes`` used
(their link to the seed frame) and ``rejected`` with reasons, ``refinement`` when an earlier
run's result was refined), ``summary`` counts, ``geo_note``. An earlier bootstrap.json and its
references in REFDIR are refined, never discarded: passes already counted (same pass key) are
not counted twice.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
import os
from pathlib import Path

from vbi_ros.bootstrap.bridge import CONFIRMED, bootstrap_bridge
from vbi_ros.bootstrap.consensus import GEO_NOTE
from vbi_ros.bootstrap.inventory import Inventory
from vbi_ros.bootstrap.passes import BootstrapConfig, PassMeasurement, measure_pass
from vbi_ros.errors import UserError

SCHEMA = "vbi_ros/bootstrap/1"
REPORT_NAME = "bootstrap.json"
log = logging.getLogger("vbi_ros.bootstrap")


def pass_key_for(bag_path: str) -> str:
    return os.path.abspath(str(bag_path))


def measure_bag(bag_path: str, inventory: Inventory, config: BootstrapConfig, detector_config=None,
                vehicle_id: str = "", window_dir: str | None = None,
                topic_map=None) -> list[tuple[PassMeasurement, object]]:
    """Grid one bag and measure every inventory bridge it comes near. With ``window_dir`` the
    located passes' windows are saved there (``<bridge_id>/<key>.npz``) and named in
    ``window_file``: the fleet's workers hand them to the consensus by file."""
    from vbi_ros.detector.offline import gridded_pass

    gp = gridded_pass(bag_path, detector_config, topic_map=topic_map)
    key = pass_key_for(bag_path)
    out = measure_pass(gp, inventory.bridges, config, pass_key=key, vehicle_id=vehicle_id,
                       detector_config=detector_config)
    if window_dir is not None:
        from vbi_ros.detector.reference import save_reference
        for m, ref in out:
            if ref is None:
                continue
            p = Path(window_dir) / m.bridge_id / (hashlib.sha256(key.encode()).hexdigest()[:24] + ".npz")
            _atomic_save(ref, p, save_reference)
            m.window_file = str(p)
    return out


def _atomic_save(ref, path: Path, save) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        save(ref, tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _previous(refdir: Path) -> tuple[dict, dict]:
    """Earlier bootstrap.json entries by bridge id and their references (confirmed only)."""
    from vbi_ros.detector.reference import load_reference

    p = refdir / REPORT_NAME
    if not p.is_file():
        return {}, {}
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        entries = {b["bridge_id"]: b for b in doc.get("bridges", []) if isinstance(b, dict) and "bridge_id" in b}
    except (OSError, ValueError, TypeError) as exc:
        raise UserError(f"{p}: unreadable earlier bootstrap report ({exc}); move it away to start afresh") from None
    if doc.get("schema") != SCHEMA:
        raise UserError(f"{p}: not a {SCHEMA} report (schema {doc.get('schema')!r})")
    refs = {}
    for bid, e in entries.items():
        f = e.get("reference_file")
        if e.get("status") == CONFIRMED and f and (refdir / Path(f).name).is_file():
            refs[bid] = load_reference(refdir / Path(f).name)
    return entries, refs


def bootstrap_library(inventory: Inventory, evidence: list[tuple[PassMeasurement, object]], refdir,
                      config: BootstrapConfig, detector_config=None, n_bags: int | None = None) -> dict:
    """Consensus for every inventory bridge; write the confirmed references and bootstrap.json
    into ``refdir`` (atomically); return the report document."""
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.reference import save_reference
    from vbi_ros.fleet.ledger import atomic_write_bytes

    dcfg = detector_config or DetectorConfig()
    refdir = Path(refdir)
    try:
        refdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create reference directory {refdir}: {exc.strerror or exc}") from None
    if not os.access(refdir, os.W_OK):
        raise UserError(f"reference directory {refdir} is not writable")
    prev_entries, prev_refs = _previous(refdir)
    by_bridge: dict[str, list] = {b.bridge_id: [] for b in inventory.bridges}
    for m, w in evidence:
        if m.bridge_id in by_bridge:
            by_bridge[m.bridge_id].append((m, w))
    entries = []
    for b in inventory.bridges:
        prev = (prev_entries[b.bridge_id], prev_refs[b.bridge_id]) if b.bridge_id in prev_refs else None
        entry, ref = bootstrap_bridge(b, by_bridge[b.bridge_id], config, dcfg, prev)
        if ref is not None:
            name = f"{b.bridge_id}.npz"
            _atomic_save(ref, refdir / name, save_reference)
            entry["reference_file"] = name
        elif b.bridge_id in prev_refs:          # an earlier reference stays until refuted
            entry["reference_file"] = prev_entries[b.bridge_id].get("reference_file")
            entry["note"] = "kept the earlier reference"
        entries.append(entry)
        log.info("bootstrap: %s: %s %s", b.bridge_id, entry["status"], entry.get("reason", ""))
    doc = {"schema": SCHEMA, "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
           "inventory": inventory.source, "config": _config_dict(config), "geo_note": GEO_NOTE,
           "summary": _summary(entries, n_bags), "bridges": entries}
    atomic_write_bytes(refdir / REPORT_NAME, json.dumps(doc, indent=1, default=_json_default).encode("utf-8"))
    return doc


def _config_dict(config: BootstrapConfig) -> dict:
    import dataclasses
    return dataclasses.asdict(config)


def _json_default(o):
    import math

    import numpy as np
    if isinstance(o, (np.floating, np.integer)):
        o = o.item()
    if isinstance(o, float):
        return None if not math.isfinite(o) else o
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"cannot store {type(o).__name__} in the bootstrap report")


def _summary(entries: list[dict], n_bags: int | None) -> dict:
    st: dict[str, int] = {}
    for e in entries:
        st[e["status"]] = st.get(e["status"], 0) + 1
    return {"bridges": len(entries), "confirmed": st.get(CONFIRMED, 0), "by_status": st, "bags": n_bags,
            "moved": [e["bridge_id"] for e in entries if (e.get("refinement") or {}).get("moved_beyond_uncertainty")]}


def summary_lines(doc: dict) -> list[str]:
    """Human-readable one line per bridge (stderr of the CLI)."""
    out = []
    for e in doc["bridges"]:
        if e["status"] == CONFIRMED:
            en, ex = e["entry"], e["exit"]
            mv = e.get("refinement") or {}
            out.append(f"{e['bridge_id']}: confirmed from {e['n_used']} passes ({e['mode']}), entry {en['odom_m']:.3f} "
                       f"+- {en['uncertainty_m']:.3f} m, exit {ex['odom_m']:.3f} +- {ex['uncertainty_m']:.3f} m, "
                       f"span {e['span_m']:.3f} m; {len(e['rejected'])} passes rejected"
                       + ("; MOVED beyond its uncertainty" if mv.get("moved_beyond_uncertainty") else ""))
        else:
            out.append(f"{e['bridge_id']}: {e['status']}: {e['reason']}")
    return out
