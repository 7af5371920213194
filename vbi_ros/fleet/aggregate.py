"""Per-bridge aggregation across passes: consensus ends (median, MAD), pass count, indicator trend.

A *pass* is an entry event followed by an exit event of the same bridge in the same bag.
Per-pass positions of each end, all robustly combined (median, MAD, and 1.4826 MAD as a
normal-equivalent sigma):

* ``along_m`` -- where that pass's own GPS put the end, along the road: the event's (lat, lon)
  (the reference's coordinates of the end, vbi_ros/bridge_event/1) minus the GPS offset the
  alignment found, projected on the bridge axis (consensus entry towards consensus exit), in
  metres from the median entry. Independent of the reference pass's GPS error, so its median
  over many passes (and vehicles) re-surveys the end; its spread is the fleet's GNSS error.
* ``truth_chainage_m`` -- with simulated bags, the true front-axle chainage at the event's
  stamp: the per-pass end estimate the detector's timing implies (evaluation only).
* ``span_odom_m`` -- exit minus entry odometer reading of each complete pass.

The bridge indicator: each pass's on-bridge spectrum of D (the exit event's ``indicator``,
:func:`vbi_ros.dsp.indicators.bridge_indicators`) is combined across passes
(:func:`vbi_ros.dsp.indicators.combine_spectra`) into the fleet's first-frequency estimate; its
trend is the least-squares slope of the per-pass peaks against time, and the combined estimate
per time bin (``trend_bin_s``, default one day).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from vbi_ros.dsp.indicators import IndicatorConfig, combine_spectra
from vbi_ros.geo import latlon_to_local_m

MAD_TO_SIGMA = 1.4826
SECONDS_PER_DAY = 86400.0


@dataclass(frozen=True)
class AggregateConfig:
    trend_bin_s: float = SECONDS_PER_DAY
    min_passes_for_trend: int = 3
    indicator: IndicatorConfig = field(default_factory=IndicatorConfig)

    @classmethod
    def from_dict(cls, d: dict | None) -> "AggregateConfig":
        d = dict(d or {})
        ind = d.pop("indicator", None)
        unknown = set(d) - {"trend_bin_s", "min_passes_for_trend"}
        if unknown:
            raise ValueError(f"unknown aggregation option(s): {sorted(unknown)}")
        cfg = cls(**d)
        if isinstance(ind, dict):
            cfg = cls(trend_bin_s=cfg.trend_bin_s, min_passes_for_trend=cfg.min_passes_for_trend,
                      indicator=IndicatorConfig(**_indicator_options(ind)))
        return cfg


@dataclass
class Pass:
    bridge_id: str
    vehicle_id: str
    trip: str
    bag_hash: str
    entry: dict | None = None
    exit: dict | None = None

    @property
    def stamp_ns(self) -> int:
        e = self.entry or self.exit
        return int(e["stamp_ns"]) if e and e.get("stamp_ns") is not None else 0

    @property
    def indicator(self) -> dict | None:
        for e in (self.exit, self.entry):
            if e and isinstance(e.get("indicator"), dict):
                return e["indicator"]
        return None


def _indicator_options(d: dict) -> dict[str, Any]:
    """An ``indicator:`` mapping as IndicatorConfig keywords (``exclude_hz``: pairs as tuples)."""
    return {k: tuple(map(tuple, v)) if k == "exclude_hz" else v for k, v in d.items()}


def pair_passes(events: Iterable[dict]) -> list[Pass]:
    """Group events into passes: per (bag, bridge), in time order, an entry opens a pass and the
    next exit closes it; a lone entry or exit is a pass with one end."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for e in events:
        groups.setdefault((str(e.get("bag_hash")), str(e.get("bridge_id"))), []).append(e)
    passes: list[Pass] = []
    for (bag_hash, bridge_id), evs in sorted(groups.items()):
        evs.sort(key=lambda e: (int(e.get("stamp_ns") or 0), e.get("event") != "entry"))
        cur: Pass | None = None
        for e in evs:
            mk = lambda: Pass(bridge_id, str(e.get("vehicle_id", "")), str(e.get("trip", "")), bag_hash)  # noqa: E731
            if e.get("event") == "entry":
                if cur is not None:
                    passes.append(cur)
                cur = mk()
                cur.entry = e
            elif e.get("event") == "exit":
                if cur is None or cur.exit is not None:
                    if cur is not None:
                        passes.append(cur)
                    cur = mk()
                cur.exit = e
                passes.append(cur)
                cur = None
        if cur is not None:
            passes.append(cur)
    return passes


def robust(values: Iterable[float]) -> dict:
    """Median, MAD, sigma-equivalent (1.4826 MAD), n, min, max of the finite values."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if len(v) == 0:
        return {"n": 0, "median": None, "mad": None, "sigma": None, "min": None, "max": None}
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    return {"n": int(len(v)), "median": med, "mad": mad, "sigma": MAD_TO_SIGMA * mad,
            "min": float(v.min()), "max": float(v.max())}


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def aggregate_bridge(bridge_id: str, passes: list[Pass], config: AggregateConfig) -> dict:
    entries = [p.entry for p in passes if p.entry and _finite(p.entry.get("latitude")) and _finite(p.entry.get("longitude"))]
    exits = [p.exit for p in passes if p.exit and _finite(p.exit.get("latitude")) and _finite(p.exit.get("longitude"))]
    out: dict = {"bridge_id": bridge_id, "n_passes": len(passes),
                 "n_complete_passes": sum(1 for p in passes if p.entry and p.exit),
                 "vehicles": sorted({p.vehicle_id for p in passes}),
                 "first_stamp_ns": min(p.stamp_ns for p in passes), "last_stamp_ns": max(p.stamp_ns for p in passes)}

    # along-road frame: origin = median lat/lon of the entries, axis towards the median exit
    ref_ev = entries or exits
    if ref_ev:
        lat0 = float(np.median([e["latitude"] for e in ref_ev]))
        lon0 = float(np.median([e["longitude"] for e in ref_ev]))
        if entries and exits:
            ex, ny = latlon_to_local_m(float(np.median([e["latitude"] for e in exits])),
                                       float(np.median([e["longitude"] for e in exits])), lat0, lon0)
            norm = math.hypot(float(ex), float(ny))
            u = (float(ex) / norm, float(ny) / norm) if norm > 1e-6 else (1.0, 0.0)
        else:
            u = (1.0, 0.0)
        out["frame"] = {"origin_latitude": lat0, "origin_longitude": lon0,
                        "axis_east": u[0], "axis_north": u[1]}

        def along(e: dict) -> float:
            east, north = latlon_to_local_m(e["latitude"], e["longitude"], lat0, lon0)
            s = float(east) * u[0] + float(north) * u[1]
            off = e.get("gps_offset_m")
            return s - float(off) if _finite(off) else s

        for name, evs in (("entry", entries), ("exit", exits)):
            s = [along(e) for e in evs]
            for e, si in zip(evs, s):
                e["_along_m"] = si
            stats = robust(s)
            end: dict[str, object] = {"along_m": stats}
            if stats["median"] is not None:
                east = stats["median"] * u[0]
                north = stats["median"] * u[1]
                lat = lat0 + math.degrees(north / 6378137.0)
                lon = lon0 + math.degrees(east / (6378137.0 * math.cos(math.radians(lat0))))
                end.update(latitude=lat, longitude=lon)
            end["reference_latitude"] = float(np.median([e["latitude"] for e in evs])) if evs else None
            end["reference_longitude"] = float(np.median([e["longitude"] for e in evs])) if evs else None
            end["truth_chainage_m"] = robust(e.get("truth_chainage_m") for e in evs)
            end["odom_m"] = robust(e.get("odom_m") for e in evs)
            end["score"] = robust(e.get("score") for e in evs)
            end["gps_offset_m"] = robust(e.get("gps_offset_m") for e in evs)
            out[name] = end
        if out["entry"]["along_m"]["median"] is not None and out["exit"]["along_m"]["median"] is not None:
            out["span_m"] = out["exit"]["along_m"]["median"] - out["entry"]["along_m"]["median"]
        out["span_odom_m"] = robust(p.exit["odom_m"] - p.entry["odom_m"] for p in passes
                                    if p.entry and p.exit and _finite(p.entry.get("odom_m"))
                                    and _finite(p.exit.get("odom_m")))

    # indicator: combined spectrum, per-pass peaks and their trend
    inds = [(p.stamp_ns, p.indicator) for p in passes if p.indicator and p.indicator.get("ok")]
    comb = combine_spectra([i for _, i in inds], config.indicator)
    per_pass = [{"stamp_ns": s, "peak_frequency_hz": i.get("peak_frequency_hz"),
                 "band_energy": i.get("band_energy"), "rms_mps2": i.get("rms_mps2"),
                 "mean_speed_mps": i.get("mean_speed_mps")} for s, i in sorted(inds, key=lambda t: t[0])]
    indicator: dict = {"frequency_hz": comb.frequency_hz if comb.ok else None, "n_passes": comb.n_passes,
                       "spectrum": ({"f0_hz": float(comb.f_hz[0]), "df_hz": float(comb.f_hz[1] - comb.f_hz[0]),
                                     "density": [float(f"{x:.4g}") for x in comb.density]}
                                    if comb.ok and len(comb.f_hz) > 1 else None),
                       "per_pass_frequency_hz": robust(p["peak_frequency_hz"] for p in per_pass),
                       "band_energy": robust(p["band_energy"] for p in per_pass)}
    if len(per_pass) >= config.min_passes_for_trend:
        t_days = np.array([p["stamp_ns"] for p in per_pass], dtype=float) * 1e-9 / SECONDS_PER_DAY
        f = np.array([p["peak_frequency_hz"] for p in per_pass], dtype=float)
        if np.ptp(t_days) > 0:
            indicator.update(trend_with_error(t_days, f))
    bins: dict[int, list] = {}
    for stamp_ns, i in inds:
        bins.setdefault(int(stamp_ns * 1e-9 // config.trend_bin_s), []).append(i)
    indicator["bins"] = []
    for b, items in sorted(bins.items()):
        c = combine_spectra(items, config.indicator)
        indicator["bins"].append({"start_unix_s": b * config.trend_bin_s, "n_passes": len(items),
                                  "frequency_hz": c.frequency_hz if c.ok else None})
    out["indicator"] = indicator
    out["passes"] = [_pass_row(p) for p in sorted(passes, key=lambda p: p.stamp_ns)]
    return out


def trend_with_error(t_days: np.ndarray, f_hz: np.ndarray) -> dict:
    """Least-squares slope of ``f_hz`` against ``t_days`` and its standard error
    ``sqrt(sum(residual^2) / (n - 2) / sum((t - mean t)^2))`` (n >= 3; infinite for n = 2)."""
    t = np.asarray(t_days, float) - float(np.mean(t_days))
    f = np.asarray(f_hz, float)
    sxx = float(np.sum(t * t))
    slope = float(np.sum(t * (f - f.mean())) / sxx)
    resid = f - f.mean() - slope * t
    se = math.sqrt(float(np.sum(resid * resid)) / (f.size - 2) / sxx) if f.size > 2 else math.inf
    return {"trend_hz_per_day": slope, "trend_se_hz_per_day": se}


def _pass_row(p: Pass) -> dict:
    row = {"vehicle_id": p.vehicle_id, "trip": p.trip, "bag_hash": p.bag_hash, "stamp_ns": p.stamp_ns}
    for name, e in (("entry", p.entry), ("exit", p.exit)):
        if e is None:
            continue
        row[f"{name}_along_m"] = e.get("_along_m")
        row[f"{name}_truth_chainage_m"] = e.get("truth_chainage_m")
        row[f"{name}_score"] = e.get("score")
        row[f"{name}_event_id"] = e.get("event_id")
    ind = p.indicator
    if ind and ind.get("ok"):
        row["peak_frequency_hz"] = ind.get("peak_frequency_hz")
        row["band_energy"] = ind.get("band_energy")
        row["mean_speed_mps"] = ind.get("mean_speed_mps")
    return row


def aggregate(events: Iterable[dict], config: AggregateConfig = AggregateConfig()) -> list[dict]:
    """Per-bridge summaries (sorted by bridge id) from all events of a fleet output."""
    evs = [dict(e) for e in events]
    by_bridge: dict[str, list[Pass]] = {}
    for p in pair_passes(evs):
        by_bridge.setdefault(p.bridge_id, []).append(p)
    return [aggregate_bridge(b, ps, config) for b, ps in sorted(by_bridge.items())]


CSV_FIELDS = ("bridge_id", "n_passes", "n_complete_passes", "entry_latitude", "entry_longitude",
              "entry_along_median_m", "entry_along_mad_m", "exit_latitude", "exit_longitude",
              "exit_along_median_m", "exit_along_mad_m", "span_m", "entry_truth_chainage_median_m",
              "exit_truth_chainage_median_m", "frequency_hz", "per_pass_frequency_mad_hz",
              "trend_hz_per_day", "trend_se_hz_per_day", "vehicles")


def csv_row(b: dict) -> dict:
    en, ex, ind = b.get("entry", {}), b.get("exit", {}), b.get("indicator", {})
    return {
        "bridge_id": b["bridge_id"], "n_passes": b["n_passes"], "n_complete_passes": b["n_complete_passes"],
        "entry_latitude": en.get("latitude"), "entry_longitude": en.get("longitude"),
        "entry_along_median_m": en.get("along_m", {}).get("median"), "entry_along_mad_m": en.get("along_m", {}).get("mad"),
        "exit_latitude": ex.get("latitude"), "exit_longitude": ex.get("longitude"),
        "exit_along_median_m": ex.get("along_m", {}).get("median"), "exit_along_mad_m": ex.get("along_m", {}).get("mad"),
        "span_m": b.get("span_m"),
        "entry_truth_chainage_median_m": en.get("truth_chainage_m", {}).get("median"),
        "exit_truth_chainage_median_m": ex.get("truth_chainage_m", {}).get("median"),
        "frequency_hz": ind.get("frequency_hz"),
        "per_pass_frequency_mad_hz": ind.get("per_pass_frequency_hz", {}).get("mad"),
        "trend_hz_per_day": ind.get("trend_hz_per_day"), "trend_se_hz_per_day": ind.get("trend_se_hz_per_day"),
        "vehicles": " ".join(b.get("vehicles", [])),
    }
