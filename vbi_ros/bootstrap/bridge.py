"""One inventory bridge from its passes' evidence to a reference (or a reason why not).

:func:`bootstrap_bridge` takes every pass's :class:`~vbi_ros.bootstrap.passes.PassMeasurement`
for one bridge (and the per-pass windows of the located ones), decides whether the inventory
entry is a bridge on the driven road, fixes its ends by consensus
(:mod:`vbi_ros.bootstrap.consensus`) and returns the reference to write (the seed pass's window,
ends in its metres, ``ends_source`` "bootstrap:<n passes>", per-end uncertainty in ``meta``)
with its report entry. With a ``previous`` result (the bootstrap.json entry and the reference
written then) new passes refine it in the previous reference's frame; ends moving by more than
their previous uncertainty are flagged ``moved``.

Statuses: ``confirmed``; ``not confirmed`` (no response on the driven road: an overpass, a
culvert, a bridge on another road; or passes that disagree); ``too few passes`` (located in
fewer than ``min_passes`` consistent passes: reported with the count, no reference).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from vbi_ros.bootstrap.consensus import (
    PassInFrame,
    choose_seed,
    consensus_ends,
    consensus_geo,
    densest_cluster,
    link_pass,
    robust_center,
    seed_record,
    to_seed_frame,
)
from vbi_ros.bootstrap.inventory import InventoryBridge
from vbi_ros.bootstrap.passes import BootstrapConfig, PassMeasurement
from vbi_ros.bootstrap.stack import stack_consensus

CONFIRMED, NOT_CONFIRMED, TOO_FEW = "confirmed", "not confirmed", "too few passes"
_ROAD_REJECTIONS = ("GPS track", "driven against", "does not cover")


def _r(v: float, nd: int = 4):
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def _on_road(m: PassMeasurement) -> bool:
    """The pass drove over the inventory position on the bridge's road (whatever it found)."""
    return m.responded or not m.reason.startswith(_ROAD_REJECTIONS)


def _base_entry(bridge: InventoryBridge, evidence: list[PassMeasurement]) -> dict:
    rejected = [{"pass_key": m.pass_key, "vehicle_id": m.vehicle_id, "reason": m.reason}
                for m in evidence if not m.responded]
    return {"bridge_id": bridge.bridge_id, "name": bridge.name, "inventory": bridge.to_dict(),
            "n_passes_near": len(evidence), "n_passes_on_road": sum(_on_road(m) for m in evidence),
            "n_responded": sum(m.responded for m in evidence), "n_located_alone": sum(m.located for m in evidence),
            "rejected": rejected,
            "vehicles": sorted({m.vehicle_id for m in evidence if m.vehicle_id})}


def _not_confirmed(entry: dict, status: str, reason: str) -> tuple[dict, None]:
    entry.update(status=status, confirmed=False, reason=reason, reference_file=None)
    return entry, None


def bootstrap_bridge(bridge: InventoryBridge, evidence: list[tuple[PassMeasurement, object]],
                     config: BootstrapConfig, detector_config, previous: tuple[dict, object] | None = None):
    """(report entry, reference or None) for one bridge; see the module docstring."""
    meas = [m for m, _ in evidence]
    entry = _base_entry(bridge, meas)
    prev_entry, prev_ref = previous if previous else ({}, None)
    stored = [PassInFrame.from_dict(d) for d in prev_entry.get("passes", [])] if prev_ref is not None else []
    known = {r.pass_key for r in stored}
    responded = [(m, w) for m, w in evidence if m.responded and w is not None and m.pass_key not in known]
    on_road = sum(_on_road(m) for m in meas if m.pass_key not in known) + len(stored)
    n_resp = len(responded) + len(stored)
    if on_road == 0:
        why = (f"no pass on the bridge's road ({len(meas)} passes nearby: "
               f"{meas[0].reason})" if meas else "no pass near the inventory position")
        return _not_confirmed(entry, NOT_CONFIRMED, why)
    if n_resp < config.min_located_fraction * on_road:
        return _not_confirmed(entry, NOT_CONFIRMED, f"no bridge response on the driven road in {on_road - n_resp} "
                                                    f"of {on_road} passes (a response in {n_resp})")
    if n_resp < config.min_passes:
        return _not_confirmed(entry, TOO_FEW, f"a bridge response in {n_resp} passes of {on_road}; "
                                              f"needs {config.min_passes}")
    stretch: tuple = (math.nan, math.nan, {})
    if prev_ref is not None and prev_entry.get("mode") == "stacked" and not responded:
        # the stack's passes have no ends of their own to recount: nothing new, the result stands
        return dict(prev_entry, note="no new passes: the stacked ends stand"), prev_ref
    if prev_ref is not None:
        seed_ref = prev_ref
        seed = next((r for r in stored if r.link == "seed"), None) or stored[0]
        records = [dataclasses.replace(r, used=True, reason="") for r in stored]
        records += [link_pass(seed_ref, m, w, config, detector_config) for m, w in responded]
        ends = consensus_ends(records, seed, config)
    else:
        first = _first_consensus(responded, config, detector_config)
        if first is None:
            return _no_ends(entry, responded, config)
        seed, seed_ref, records, ends, stretch = first
    used = [r for r in records if r.used]
    entry["passes"] = [r.to_dict() for r in records]
    entry["rejected"] += [{"pass_key": r.pass_key, "vehicle_id": r.vehicle_id, "reason": r.reason}
                          for r in records if not r.used]
    entry.update(mode=ends.mode, span_m=_r(ends.span_m), span_sigma_m=_r(ends.span_sigma_m),
                 n_used=ends.n_used, n_linked_only=sum(r.ends_from == '' for r in used), seed_pass=seed.pass_key, notes=ends.notes,
                 links={k: sum(r.link == k for r in used) for k in ("seed", "fingerprint", "none")})
    verdict = _ends_verdict(ends, stretch, seed_ref, n_resp, config)
    if verdict is not None:
        return _not_confirmed(entry, *verdict)
    geo = consensus_geo(records, ends, config)
    ref = _reference(seed_ref, bridge, ends, geo, ends.n_used)
    entry.update(status=CONFIRMED, confirmed=True, reason="",
                 entry={"odom_m": _r(ends.entry_m), "uncertainty_m": _r(ends.entry_u_m), "lat": _r(geo["entry_lat"], 8),
                        "lon": _r(geo["entry_lon"], 8), "geo_uncertainty_m": _r(geo["entry_geo_uncertainty_m"], 2)},
                 exit={"odom_m": _r(ends.exit_m), "uncertainty_m": _r(ends.exit_u_m), "lat": _r(geo["exit_lat"], 8),
                       "lon": _r(geo["exit_lon"], 8), "geo_uncertainty_m": _r(geo["exit_geo_uncertainty_m"], 2)},
                 geo_note=geo["geo_note"], ends_source=ref.ends_source)
    if prev_ref is not None:
        entry["refinement"] = _movement(prev_entry, ends)
    return entry, ref


def _unsure(ends, config: BootstrapConfig) -> str:
    """Why ends less certain than ``max_uncertainty_m`` give no reference (each end's figure)."""
    loose = [f"{side} +-{u:.2f} m" for side, u in (("entry", ends.entry_u_m), ("exit", ends.exit_u_m))
             if not u <= config.max_uncertainty_m]
    tight = [f"{side} +-{u:.2f} m" for side, u in (("entry", ends.entry_u_m), ("exit", ends.exit_u_m))
             if u <= config.max_uncertainty_m]
    return (f"ends only within {', '.join(loose)}" + (f" ({', '.join(tight)})" if tight else "")
            + f"; needs {config.max_uncertainty_m:g} m: more passes needed")


def _ends_verdict(ends, stretch: tuple, seed_ref, n_resp: int, config: BootstrapConfig) -> tuple[str, str] | None:
    """(status, reason) when the consensus ends give no reference, else None.

    A stack whose jackknife leaves an end uncertain is "too few passes" before anything else:
    its ends (an entry metres off the responses' start included) are the stack's instability,
    not evidence against a deck. On rough roads the exit is the end that stays loose: the deck
    has vibrated through the whole crossing when the axles leave it (README, bootstrap bench)."""
    if ends.n_used < config.min_passes:
        return TOO_FEW, f"{ends.n_used} consistent passes of {n_resp} with a response; needs {config.min_passes}"
    unsure = not max(ends.entry_u_m, ends.exit_u_m) <= config.max_uncertainty_m
    if ends.mode == "stacked" and unsure:
        return TOO_FEW, "stack of aligned passes: " + _unsure(ends, config)
    if ends.mode != "stacked" and ends.span_sigma_m > config.max_span_sigma_m:
        return NOT_CONFIRMED, f"passes disagree on the span (sigma {ends.span_sigma_m:.2f} m)"
    if ends.mode in ("linked", "stacked") and abs(ends.entry_m - stretch[0]) > config.stretch_tolerance_m:
        return NOT_CONFIRMED, f"consensus entry {ends.entry_m - stretch[0]:+.2f} m from where the passes' bridge response starts"
    if unsure:
        return TOO_FEW, _unsure(ends, config)
    if not (seed_ref.window.x0_m <= ends.entry_m < ends.exit_m <= seed_ref.window.x_end_m):
        return NOT_CONFIRMED, "consensus ends outside the seed pass's window"
    return None


def response_length_vs_speed(responded) -> tuple[float, float, int]:
    """(length at 0 m/s, seconds per m/s, n) of the passes' discovered responses: Theil-Sen fit
    of length = L0 + tau * speed. A deck responds over its span at any speed (L0 ~ span, plus
    the vehicle's ringing after the exit, tau * v); the vehicle ringing after a road feature
    (a culvert's joints, a pothole) lasts a time, not a distance: L0 ~ the feature's length."""
    from scipy.stats import theilslopes

    pts = [(m.speed_mps, m.candidate["end_m"] - m.candidate["start_m"]) for m, _ in responded
           if m.candidate and math.isfinite(m.speed_mps)]
    if len(pts) < 3:
        return math.nan, math.nan, len(pts)
    v, length = np.array(pts, float).T
    if np.ptp(v) < 0.3 * float(np.median(v)):      # too narrow a speed range to tell time from distance
        return math.nan, math.nan, len(pts)
    tau, l0, _, _ = theilslopes(length, v)
    return float(l0), float(tau), len(pts)


def _first_consensus(responded, config: BootstrapConfig, detector_config):
    """(seed record, seed window, records, ends, stretch) of a bridge's first bootstrap: the
    passes linked to the seed and their consensus; the stack of the linked passes when fewer
    than ``min_passes`` resolve ends (:mod:`vbi_ros.bootstrap.stack`); None: no ends at all."""
    seed_m, seed_win, prov, stretch, why = _seed_and_provisional(responded, config, detector_config)
    if seed_m is None:
        return None
    seed = seed_record(seed_m)
    others = [(m, w) for m, w in responded if m is not seed_m]
    records, ends = [], None
    for _ in range(2 if prov is not None else 0):  # link to provisional ends, then to the consensus if it moved
        seed_ref = dataclasses.replace(seed_win, entry_m=prov[0], exit_m=prov[1])
        records = [dataclasses.replace(seed)] + [link_pass(seed_ref, m, w, config, detector_config,
                                                            prior_shift_m=stretch[2].get(m.pass_key))
                                                  for m, w in others]
        ends = consensus_ends(records, records[0], config)
        if ends.mode != "linked" or max(abs(ends.entry_m - prov[0]), abs(ends.exit_m - prov[1])) <= 0.03:
            break
        prov = (ends.entry_m, ends.exit_m)
    if ends is None or ends.n_used < config.min_passes:
        stacked = stack_consensus(seed_m, seed_win, others, records, stretch, config, detector_config)
        if stacked is not None:
            records, ends = stacked
        elif ends is None:
            return None
    return seed, seed_win, records, ends, stretch


def _no_ends(entry: dict, responded, config: BootstrapConfig) -> tuple[dict, None]:
    """Responses but no deck ends in any pass: a deck's response lasts its span (more passes may
    resolve its ends); a response that lasts a time rather than a distance, or only a few
    metres, is the vehicle ringing after a road feature (a culvert's joints), no deck."""
    lengths = [m.candidate["end_m"] - m.candidate["start_m"] for m, _ in responded if m.candidate]
    length = float(np.median(lengths)) if lengths else 0.0
    l0, tau, n = response_length_vs_speed(responded)
    entry.update(response_length_m=_r(length, 2), response_length_at_0_mps_m=_r(l0, 2),
                 response_seconds_per_mps=_r(tau, 3))
    if math.isfinite(l0) and l0 < config.min_deck_response_m:
        return _not_confirmed(entry, NOT_CONFIRMED, f"no dynamic response of a deck: the ~{length:.0f} m responses of "
                                                    f"{n} passes grow with speed ({tau:.2f} s per m/s) and extrapolate "
                                                    f"to {l0:.1f} m at standstill (< {config.min_deck_response_m:g} m): "
                                                    f"the vehicle ringing after a road feature such as a culvert's joints")
    if length >= config.min_deck_response_m:
        return _not_confirmed(entry, TOO_FEW, f"a bridge response over ~{length:.0f} m in {len(responded)} passes but "
                                              f"its ends resolved in none (no kink pair, no two passes agreeing): "
                                              f"more passes needed")
    return _not_confirmed(entry, NOT_CONFIRMED, f"short responses (~{length:.0f} m) in {len(responded)} passes and no "
                                                f"deck ends in any: road features such as joints, not a deck")


def _seed_and_provisional(responded, config: BootstrapConfig, detector_config):
    """The seed pass (slowest located one, span near the located passes' median; else the
    slowest with a response) and provisional ends in its metres for the first alignment round:
    where the passes' raw single-pass kinks, mapped into the seed frame by the road fingerprint,
    agree (:func:`densest_cluster`; most single-pass estimates on rough roads are metres off),
    else the seed's own ends with the located passes' median span."""
    located = [(m, w) for m, w in responded if m.located]
    pool = located or responded
    ms = [m for m, _ in pool]
    S, sig, _ = robust_center([m.exit_m - m.entry_m for m in ms], config)
    if len(located) < 3:       # too few to outvote a wrong one: the span the responses last
        lengths = [m.candidate["end_m"] - m.candidate["start_m"] for m, _ in responded if m.candidate]
        S, sig = (float(np.median(lengths)), 1.0) if lengths else (S, sig)
    seed_m, seed_win = pool[choose_seed(ms, S, sig)]
    mid = 0.5 * (seed_m.entry_m + seed_m.exit_m)
    prov = (mid - 0.5 * S, mid + 0.5 * S) if len(located) >= 3 else (seed_m.entry_m, seed_m.exit_m)
    seed_ref = dataclasses.replace(seed_win, entry_m=seed_m.entry_m, exit_m=seed_m.exit_m)
    start0 = seed_m.candidate.get("start_m", math.nan) if seed_m.candidate else math.nan
    links = [(m, link_pass(seed_ref, m, w, config, detector_config,
                           prior_shift_m=(m.candidate.get("start_m", math.nan) - start0) if m.candidate else None))
             for m, w in responded if m is not seed_m]
    links = [(m, r) for m, r in links if r.link == "fingerprint"] + [(seed_m, seed_record(seed_m))]
    # the discovered stretch starts at the entry (+-1 m) and does not stop before the exit: it
    # rules out kinks of the rear axle reaching the deck (a wheelbase on) that fool single passes
    starts = [to_seed_frame(r, float(m.candidate.get("start_m", math.nan))) for m, r in links if m.candidate]
    stops = [to_seed_frame(r, float(m.candidate.get("end_m", math.nan))) for m, r in links if m.candidate]
    c_e = float(np.nanmedian(starts)) if starts else math.nan
    c_x = float(np.nanmedian(stops)) if stops else math.nan
    tol = config.stretch_tolerance_m
    ev = [v for v in (to_seed_frame(r, m.raw_entry_m) for m, r in links) if abs(v - c_e) <= tol]
    xv = [v for v in (to_seed_frame(r, m.raw_exit_m) for m, r in links) if c_e + 1.0 < v <= c_x + tol]
    e, ne = densest_cluster(ev, config.vote_width_m)
    x, nx = densest_cluster(xv, config.vote_width_m)
    stretch = (c_e, c_x, {m.pass_key: r.shift_m for m, r in links if r.link == "fingerprint"})
    if len(links) >= 3 and min(ne, nx) >= 2 and x - e > 1.0:
        return seed_m, seed_win, (e, x), stretch, ""
    if not located:
        return seed_m, seed_win, None, stretch, "no ends"
    return seed_m, seed_win, prov, stretch, ""


def _movement(prev: dict, ends) -> dict:
    out = {"n_passes_before": prev.get("n_used")}
    moved = False
    for side, new in (("entry", ends.entry_m), ("exit", ends.exit_m)):
        old = (prev.get(side) or {}).get("odom_m")
        u = (prev.get(side) or {}).get("uncertainty_m")
        if old is None:
            continue
        d = new - float(old)
        out[f"{side}_moved_m"] = round(d, 4)
        moved |= u is not None and abs(d) > float(u)
    out["moved_beyond_uncertainty"] = moved
    return out


def _reference(seed_ref, bridge: InventoryBridge, ends, geo: dict, n: int):
    meta = dict(seed_ref.meta)
    meta.update(entry_uncertainty_m=round(ends.entry_u_m, 4), exit_uncertainty_m=round(ends.exit_u_m, 4),
                entry_geo_uncertainty_m=_r(geo["entry_geo_uncertainty_m"], 2),
                exit_geo_uncertainty_m=_r(geo["exit_geo_uncertainty_m"], 2), geo_note=geo["geo_note"],
                bootstrap={"mode": ends.mode, "n_passes": n, "span_sigma_m": round(ends.span_sigma_m, 4),
                           "inventory_name": bridge.name})
    lat = {k: geo[k] if math.isfinite(geo.get(k, math.nan)) else getattr(seed_ref, k)
           for k in ("entry_lat", "entry_lon", "exit_lat", "exit_lon")}
    return dataclasses.replace(seed_ref, bridge_id=bridge.bridge_id, entry_m=float(ends.entry_m),
                               exit_m=float(ends.exit_m), ends_source=f"bootstrap:{n}", meta=meta, **lat)
