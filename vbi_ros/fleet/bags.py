"""Finding bags, naming them, and keying them by content.

A *bag* is a rosbag2 directory (``metadata.yaml`` + ``*.mcap`` or ``*.db3``) or a bare ``.mcap``
file. Its key is the SHA-256 of its storage bytes (streamed; for a directory, of its storage
files in sorted name order), so a bag copied or renamed keeps its key and is never processed
twice. A *trip* is the bag at one path (see :mod:`vbi_ros.fleet.ledger`).
"""
from __future__ import annotations

import glob
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from vbi_ros.contract import IMU_TOPICS
from vbi_ros.errors import BagError, UserError

_CHUNK = 1 << 20


@dataclass(frozen=True)
class BagRef:
    """One bag found on disk: ``path`` (directory or .mcap), its ``.mcap`` files, a trip name."""

    path: str
    mcap_files: tuple[str, ...]
    trip: str

    @property
    def is_directory(self) -> bool:
        return os.path.isdir(self.path)


def _bag_from_path(p: Path) -> BagRef | None:
    if p.is_file() and p.suffix == ".mcap":
        parent = p.parent
        if (parent / "metadata.yaml").is_file() and len(list(parent.glob("*.mcap"))) == 1:
            return _bag_from_path(parent)  # the file of a one-file rosbag2 directory: the directory
        return BagRef(str(p), (str(p),), p.stem)
    if p.is_dir() and (p / "metadata.yaml").is_file():
        files = sorted(str(m) for m in p.glob("*.mcap")) or sorted(str(m) for m in p.glob("*.db3"))
        if files:
            return BagRef(str(p), tuple(files), p.name)
    return None


def _walk(top: Path) -> list[BagRef]:
    """Bags below ``top`` (following symbolic links, each real directory once)."""
    out: list[BagRef] = []
    seen: set[str] = set()
    for dirpath, dirnames, filenames in os.walk(top, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames.sort()
        d = Path(dirpath)
        if "metadata.yaml" in filenames:
            b = _bag_from_path(d)
            if b is not None:
                out.append(b)
                dirnames[:] = []  # a bag directory holds no further bags
                continue
        for name in sorted(filenames):
            if name.endswith(".mcap"):
                out.append(BagRef(str(d / name), (str(d / name),), Path(name).stem))
    return out


def discover_bags(patterns: list[str]) -> list[BagRef]:
    """Expand ``BAG_DIR_OR_GLOB...`` into bags, sorted by path, duplicates removed.

    Each argument may be a bag (rosbag2 directory or .mcap), a glob, or a directory searched
    recursively for bags. An argument matching nothing raises :class:`UserError` naming it.
    """
    found: dict[str, BagRef] = {}
    for pattern in patterns:
        matches = sorted(glob.glob(pattern, recursive=True)) if glob.has_magic(pattern) else [pattern]
        hits = 0
        for m in matches:
            p = Path(m)
            bag = _bag_from_path(p)
            if bag is not None:
                found.setdefault(os.path.abspath(bag.path), bag)
                hits += 1
                continue
            if p.is_dir():
                for b in _walk(p):
                    found.setdefault(os.path.abspath(b.path), b)
                    hits += 1
        if hits == 0:
            raise UserError(f"no bag (rosbag2 directory or .mcap) found at {pattern!r}")
    return [found[k] for k in sorted(found)]


def content_hash(bag: BagRef) -> str:
    """SHA-256 (hex) of the bag's MCAP bytes, streamed in 1 MiB chunks."""
    h = hashlib.sha256()
    for f in bag.mcap_files:
        try:
            with open(f, "rb") as fh:
                while True:
                    block = fh.read(_CHUNK)
                    if not block:
                        break
                    h.update(block)
        except OSError as exc:
            raise BagError(f"cannot read bag file {f}: {exc.strerror or exc}") from exc
    return h.hexdigest()


def imu_message_count(bag: BagRef) -> int | None:
    """IMU messages in the bag from the MCAP summary (no decoding); None if no summary."""
    from mcap.reader import make_reader

    total = 0
    try:
        for f in bag.mcap_files:
            with open(f, "rb") as fh:
                summary = make_reader(fh).get_summary()
                if summary is None or summary.statistics is None:
                    return None
                ids = {cid for cid, ch in summary.channels.items() if ch.topic in IMU_TOPICS}
                total += sum(n for cid, n in summary.statistics.channel_message_counts.items() if cid in ids)
    except Exception:  # noqa: BLE001 - a bag without a readable summary: unknown count
        return None
    return total


def _custom_data(bag: BagRef) -> dict:
    """rosbag2 ``custom_data`` (metadata.yaml, else the MCAP 'rosbag2' metadata record)."""
    meta_file = Path(bag.path) / "metadata.yaml" if bag.is_directory else None
    text = None
    if meta_file is not None and meta_file.is_file():
        text = meta_file.read_text(encoding="utf-8")
    else:
        from mcap.reader import make_reader
        try:
            with open(bag.mcap_files[0], "rb") as fh:
                for rec in make_reader(fh).iter_metadata():
                    if rec.name == "rosbag2" and "serialized_metadata" in rec.metadata:
                        text = rec.metadata["serialized_metadata"]
                    elif "vehicle_id" in rec.metadata:
                        return dict(rec.metadata)
        except Exception:  # noqa: BLE001
            return {}
    if not text:
        return {}
    try:
        doc = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return {}
    info = doc.get("rosbag2_bagfile_information", doc)
    custom = info.get("custom_data") if isinstance(info, dict) else None
    return dict(custom) if isinstance(custom, dict) else {}


def vehicle_id_for(bag: BagRef, mode: str) -> str | None:
    """The vehicle id of a bag: ``dirname`` = the directory holding the bag (a per-vehicle
    folder, e.g. ``fleet/bus-07/2026-12-13.mcap``); ``metadata`` = ``custom_data.vehicle_id`` of
    the rosbag2 metadata, else ``vehicle_id`` in the vbi_ros custom data's ``metadata`` (bags
    written by ``vbi-ros simulate``/``record``); None when absent (the caller decides)."""
    if mode == "dirname":
        return Path(os.path.abspath(bag.path)).parent.name or None  # as named, symlinks kept
    if mode == "metadata":
        custom = _custom_data(bag)
        vid = custom.get("vehicle_id")
        if vid in (None, "") and isinstance(custom.get("vbi_ros"), str):
            try:
                doc = json.loads(custom["vbi_ros"])
                meta = doc.get("metadata") if isinstance(doc, dict) else None
                vid = meta.get("vehicle_id") if isinstance(meta, dict) else None
            except ValueError:
                vid = None
        return str(vid) if vid not in (None, "") else None
    raise UserError(f"--vehicle-id-from must be 'dirname' or 'metadata', got {mode!r}")
