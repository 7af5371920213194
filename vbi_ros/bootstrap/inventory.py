"""A bridge inventory as RFC 7946 GeoJSON (OpenStreetMap ``bridge=yes`` ways, a national register).

One Feature per bridge: a ``LineString`` along the road (first position = the end met first
when driving in the coordinates' order; its ends are known to +-5-15 m), or a ``Point`` (the
bridge's middle) with ``span_m``. Properties: ``bridge_id`` (required, unique), optional
``span_m`` (> 0) and ``name``. Positions are ``[longitude, latitude]`` (RFC 7946 Sec. 3.1.1).
Features of other geometry types are skipped (counted in :attr:`Inventory.skipped`).

Bad input raises :class:`InventoryError` (a :class:`vbi_ros.errors.UserError`) with one line
naming the problem: not JSON / not GeoJSON, no LineString or Point feature, a missing or
duplicate ``bridge_id``, a coordinate outside [-180, 180] x [-90, 90], a Point without span.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vbi_ros.errors import UserError
from vbi_ros.geo import latlon_to_local_m

_MAX_BYTES = 256 * 1024 * 1024


class InventoryError(UserError):
    """An unusable bridge inventory file."""


@dataclass(frozen=True)
class InventoryBridge:
    """One inventory entry. ``coords_lonlat``: the LineString's positions, or the single Point."""

    bridge_id: str
    coords_lonlat: tuple[tuple[float, float], ...]
    span_m: float | None = None
    name: str = ""

    @property
    def is_point(self) -> bool:
        return len(self.coords_lonlat) == 1

    @property
    def anchor_latlon(self) -> tuple[float, float]:
        lon, lat = self.coords_lonlat[0]
        return lat, lon

    def length_m(self) -> float | None:
        """Inventory span: ``span_m`` if given, else the LineString's length (None for a Point)."""
        if self.span_m is not None:
            return self.span_m
        if self.is_point:
            return None
        lat0, lon0 = self.anchor_latlon
        c = np.asarray(self.coords_lonlat, float)
        e, n = latlon_to_local_m(c[:, 1], c[:, 0], lat0, lon0)
        return float(np.sum(np.hypot(np.diff(e), np.diff(n))))

    def axis_local_m(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(start, end) east/north metres of the LineString's first and last position relative
        to :attr:`anchor_latlon` (None for a Point)."""
        if self.is_point:
            return None
        lat0, lon0 = self.anchor_latlon
        (lo1, la1), (lo2, la2) = self.coords_lonlat[0], self.coords_lonlat[-1]
        e1, n1 = latlon_to_local_m(la1, lo1, lat0, lon0)
        e2, n2 = latlon_to_local_m(la2, lo2, lat0, lon0)
        return np.array([float(e1), float(n1)]), np.array([float(e2), float(n2)])

    def to_dict(self) -> dict:
        return {"bridge_id": self.bridge_id, "name": self.name, "span_m": self.span_m,
                "geometry": "Point" if self.is_point else "LineString",
                "coordinates": [list(c) for c in self.coords_lonlat]}


@dataclass(frozen=True)
class Inventory:
    bridges: tuple[InventoryBridge, ...]
    source: str = ""
    skipped: int = 0                        # features of other geometry types
    notes: tuple[str, ...] = field(default_factory=tuple)

    def by_id(self) -> dict[str, InventoryBridge]:
        return {b.bridge_id: b for b in self.bridges}


def _position(p, where: str) -> tuple[float, float]:
    if not isinstance(p, (list, tuple)) or len(p) < 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in p[:2]):
        raise InventoryError(f"{where}: a position must be [longitude, latitude], got {p!r}")
    lon, lat = float(p[0]), float(p[1])
    if not (math.isfinite(lon) and math.isfinite(lat) and -180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise InventoryError(f"{where}: coordinate [{p[0]}, {p[1]}] is outside [-180, 180] x [-90, 90] "
                             f"(GeoJSON positions are [longitude, latitude])")
    return lon, lat


def _feature(f, i: int, where: str) -> InventoryBridge | None:
    if not isinstance(f, dict) or f.get("type") != "Feature":
        raise InventoryError(f"{where}: features[{i}] is not a GeoJSON Feature")
    geom = f.get("geometry")
    props = f.get("properties") or {}
    if not isinstance(props, dict):
        raise InventoryError(f"{where}: features[{i}].properties must be an object")
    if not isinstance(geom, dict) or geom.get("type") not in ("LineString", "Point"):
        return None
    bid = props.get("bridge_id")
    if isinstance(bid, (int, float)) and not isinstance(bid, bool):
        bid = str(bid)
    if not isinstance(bid, str) or not bid.strip():
        raise InventoryError(f"{where}: features[{i}] has no 'bridge_id' property")
    bid = bid.strip()
    span = props.get("span_m")
    if span is not None:
        if isinstance(span, bool) or not isinstance(span, (int, float)) or not (math.isfinite(span) and span > 0):
            raise InventoryError(f"{where}: bridge {bid}: span_m must be a positive number, got {span!r}")
        span = float(span)
    name = props.get("name") or ""
    coords = geom.get("coordinates")
    if geom["type"] == "Point":
        pts = (_position(coords, f"{where}: bridge {bid}"),)
        if span is None:
            raise InventoryError(f"{where}: bridge {bid} is a Point without span_m (give span_m or a LineString)")
    else:
        if not isinstance(coords, list) or len(coords) < 2:
            raise InventoryError(f"{where}: bridge {bid}: a LineString needs >= 2 positions")
        pts = tuple(_position(p, f"{where}: bridge {bid}") for p in coords)
        b = InventoryBridge(bid, pts, span, str(name))
        if (b.length_m() or 0.0) < 1.0 and span is None:
            raise InventoryError(f"{where}: bridge {bid}: LineString shorter than 1 m and no span_m")
    return InventoryBridge(bid, pts, span, str(name))


def parse_inventory(doc, where: str = "inventory") -> Inventory:
    """Inventory from a parsed GeoJSON document (FeatureCollection or a single Feature)."""
    if not isinstance(doc, dict) or doc.get("type") not in ("FeatureCollection", "Feature"):
        raise InventoryError(f"{where}: not GeoJSON (expected a FeatureCollection or Feature object)")
    feats = doc.get("features") if doc["type"] == "FeatureCollection" else [doc]
    if not isinstance(feats, list):
        raise InventoryError(f"{where}: 'features' must be a list")
    bridges: list[InventoryBridge] = []
    seen: set[str] = set()
    skipped = 0
    for i, f in enumerate(feats):
        b = _feature(f, i, where)
        if b is None:
            skipped += 1
            continue
        if b.bridge_id in seen:
            raise InventoryError(f"{where}: duplicate bridge_id {b.bridge_id!r}")
        seen.add(b.bridge_id)
        bridges.append(b)
    if not bridges:
        raise InventoryError(f"{where}: no LineString or Point feature (nothing to bootstrap)")
    return Inventory(tuple(bridges), where, skipped)


def load_inventory(path) -> Inventory:
    """Read and validate an inventory file (see module docstring)."""
    p = Path(path)
    try:
        if p.stat().st_size > _MAX_BYTES:
            raise InventoryError(f"{p}: {p.stat().st_size} bytes is too large for an inventory")
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InventoryError(f"{p}: no such inventory file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InventoryError(f"{p}: cannot read the inventory ({exc})") from None
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise InventoryError(f"{p}: not GeoJSON (invalid JSON: {exc})") from None
    return parse_inventory(doc, str(p))
