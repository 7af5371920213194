"""Fix a bridge's ends by a robust consensus over passes and vehicles; choose its signature.

Frames. Every pass measures its ends in its OWN odometer metres (they start wherever the bag
started) and its GPS is off by metres, so neither can be averaged directly. What is common:

* the **span** of each pass (exit - entry: independent of where its odometer started);
* the **road** under both passes: the road fingerprint of the alignment
  (:func:`vbi_ros.alignment.align_window`, wheel-input profile at 0.1-1 cycles/m) of pass j
  against the seed pass gives the offset of j's odometer against the seed's to millimetres,
  independent of the bridge, where the road has texture (``link = "fingerprint"``).

The written reference is the **seed** pass (the slowest pass whose span agrees with the
consensus span; the paper's reference pass was its slowest and least noisy) with the ends
expressed in the seed's metres:

* **linked** (rough road, at least ``link_min_fraction`` of the passes linked): each linked pass's
  entry/exit mapped into the seed frame, E_j = e_j - shift_j; entry = median(E_j), exit =
  median(X_j). Standard error of a median 1.2533 sigma / sqrt(n), sigma = 1.4826 MAD.
* **span only** (smooth road, no fingerprint): span S = median(span_j); the seed's own middle;
  entry/exit = middle -+ S / 2. The per-pass end scatter is measured frame-free from the spans
  (var(span) = 2 var(end)), and the seed's middle is ONE pass: its standard error is
  sigma_end / sqrt(2), not divided by sqrt(n).

Robustness: values farther than max(``reject_sigma`` x sigma, ``reject_floor_m``) from the median
are rejected with their reason (one bad pass cannot move a median); the median is recomputed.

Stated uncertainty (``entry_uncertainty_m``/``exit_uncertainty_m``): ``coverage_factor`` (2.5)
x sqrt(standard error above ^ 2 + ``systematic_m`` ^ 2) (sigma floored at ``min_sigma_m``).
Inflation rule, documented because the plain standard error covered only 50 % of the class-B
ends in ``bench/bench_bootstrap.py``: the kinks of different vehicles and speeds share a bias
of 1-3 cm that more passes do not average out, so a systematic term of 1.5 cm is added in
quadrature, and k = 2.5 rather than the Gaussian 1.645 allows for the few-pass t-distribution
(README's bootstrap table: coverage after the rule).

Absolute position: each pass's GPS at the consensus ends (in that pass's frame) -> local
east/north; median over passes; uncertainty the same way. GPS errors common to all passes (the
same receiver model, a datum shift, multipath at that site) do NOT average out and are not in
the stated figure (``geo_note``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from vbi_ros.bootstrap.passes import BootstrapConfig, PassMeasurement
from vbi_ros.alignment import AlignConfig
from vbi_ros.geo import EARTH_RADIUS_M, latlon_to_local_m

GEO_NOTE = ("GPS errors common to all passes (receiver model, datum, multipath at the site) do not "
            "average out and are not included in geo_uncertainty_m")


def robust_center(values, config: BootstrapConfig) -> tuple[float, float, np.ndarray]:
    """(median, robust sigma, kept mask): values beyond max(reject_sigma x sigma, reject_floor_m)
    of the median are dropped and the median recomputed (twice)."""
    v = np.asarray(values, float)
    keep = np.isfinite(v)
    if not keep.any():
        return math.nan, math.nan, keep
    for _ in range(2):
        med = float(np.median(v[keep]))
        sig = max(1.4826 * float(np.median(np.abs(v[keep] - med))), config.min_sigma_m)
        keep = np.isfinite(v) & (np.abs(v - med) <= max(config.reject_sigma * sig, config.reject_floor_m))
        if not keep.any():
            return med, sig, keep
    med = float(np.median(v[keep]))
    sig = max(1.4826 * float(np.median(np.abs(v[keep] - med))), config.min_sigma_m)
    return med, sig, keep


def densest_cluster(values, width_m: float) -> tuple[float, int]:
    """(median of the largest group of values within +-``width_m`` of one of them, its size):
    a mode, for votes most of which may be wrong (declined single-pass estimates)."""
    v = np.sort(np.asarray([x for x in values if math.isfinite(x)], float))
    if v.size == 0:
        return math.nan, 0
    lo = np.searchsorted(v, v - width_m, side="left")
    hi = np.searchsorted(v, v + width_m, side="right")
    i = int(np.argmax(hi - lo))
    return float(np.median(v[lo[i]:hi[i]])), int(hi[i] - lo[i])


def to_seed_frame(rec: PassInFrame, own_m: float) -> float:
    """A position in a linked pass's metres -> the seed's metres."""
    if rec.link == "seed":
        return own_m
    return rec.x0_m + (own_m - rec.x0_m) / rec.scale - rec.shift_m


def median_standard_error(sigma: float, n: int) -> float:
    return 1.2533 * sigma / math.sqrt(max(n, 1))


@dataclass
class PassInFrame:
    """One located pass related to the seed frame (kept in bootstrap.json for refinement)."""

    pass_key: str
    vehicle_id: str
    speed_mps: float
    span_m: float
    link: str = "none"                # "seed", "fingerprint", "none"
    link_peak: float = math.nan
    entry_ref_m: float = math.nan     # its entry / exit in the seed's metres (linked only)
    exit_ref_m: float = math.nan
    own_mid_m: float = math.nan       # its own middle, its own metres
    shift_m: float = math.nan         # its metres minus the seed's at the same road point
    scale: float = 1.0                # its metres w -> seed metres (w - x0)/scale + x0
    x0_m: float = 0.0
    entry_lat: float = math.nan
    entry_lon: float = math.nan
    exit_lat: float = math.nan
    exit_lon: float = math.nan
    own_entry_m: float = math.nan
    own_exit_m: float = math.nan
    ends_from: str = ""               # "estimate" (its own), "kinks" (aligned with the seed), "" (none)
    used: bool = True
    reason: str = ""

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> PassInFrame:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: (math.nan if v is None else v) for k, v in d.items() if k in names})

    def own_from_seed(self, x_seed_m: float) -> float:
        """A seed-frame position in this pass's metres (linked passes)."""
        return self.x0_m + (x_seed_m + self.shift_m - self.x0_m) * self.scale


def link_pass(seed_ref, m: PassMeasurement, window_ref, config: BootstrapConfig, detector_config,
              prior_shift_m: float | None = None) -> PassInFrame:
    """Align pass ``m`` (its window) with the seed reference: the road fingerprint is the frame
    link; the alignment's kinks (found around it, paired by the seed's span) are its ends, else
    its own estimate (``ends_from``). Without a fingerprint only its own-frame span counts.
    ``prior_shift_m``: where to look (this pass's metres minus the seed's), default the
    difference of the two passes' middles."""
    from vbi_ros.alignment import align_window

    rec = PassInFrame(m.pass_key, m.vehicle_id, m.speed_mps, math.nan,
                      own_mid_m=0.5 * (m.entry_m + m.exit_m), own_entry_m=m.entry_m, own_exit_m=m.exit_m,
                      entry_lat=m.entry_lat, entry_lon=m.entry_lon, exit_lat=m.exit_lat, exit_lon=m.exit_lon)
    seed_mid = 0.5 * (seed_ref.entry_m + seed_ref.exit_m)
    prior = rec.own_mid_m - seed_mid
    if prior_shift_m is not None and math.isfinite(prior_shift_m):
        prior = prior_shift_m
    acfg = AlignConfig(search_m=config.link_search_m, context_m=config.window_context_m,
                       prior_shift_m=prior,
                       wheelbase_m=detector_config.wheelbase_m, vehicle=detector_config.vehicle)
    try:
        al = align_window(seed_ref, window_ref.window, acfg)
    except ValueError as exc:
        al = None
        rec.reason = f"alignment with the seed: {exc}"
    d = al.details if al is not None else {}
    kinks = bool(al is not None and al.ok and "transient" in al.method)
    if kinks:
        rec.own_entry_m, rec.own_exit_m, rec.ends_from = float(al.entry_m), float(al.exit_m), "kinks"
    elif m.located:
        rec.ends_from = "estimate"
    if m.located:
        rec.span_m = m.exit_m - m.entry_m          # frame-free, not paired by the seed's span
    elif kinks:
        rec.span_m = rec.own_exit_m - rec.own_entry_m
    if d.get("fp_ok") and math.isfinite(d.get("fp_shift_m", math.nan)):
        k = float(d.get("scale_correction", 1.0))
        k = k if math.isfinite(k) and abs(k - 1.0) > 2e-4 else 1.0
        x0 = float(window_ref.window.x0_m)
        rec.link, rec.link_peak, rec.shift_m, rec.scale, rec.x0_m = "fingerprint", float(d["fp_peak"]), \
            float(d["fp_shift_m"]), k, x0
        if rec.ends_from:
            rec.entry_ref_m = x0 + (rec.own_entry_m - x0) / k - rec.shift_m
            rec.exit_ref_m = x0 + (rec.own_exit_m - x0) / k - rec.shift_m
    if rec.ends_from:
        rec.own_mid_m = 0.5 * (rec.own_entry_m + rec.own_exit_m)
    elif rec.link == "none":
        rec.used = False
        rec.reason = rec.reason or ("no road fingerprint to link it and no ends of its own ("
                                    + (al.reason if al is not None else "") + ")")
    return rec


def seed_record(m: PassMeasurement) -> PassInFrame:
    return PassInFrame(m.pass_key, m.vehicle_id, m.speed_mps, m.exit_m - m.entry_m, link="seed", link_peak=1.0,
                       ends_from="estimate",
                       entry_ref_m=m.entry_m, exit_ref_m=m.exit_m, own_mid_m=0.5 * (m.entry_m + m.exit_m),
                       shift_m=0.0, own_entry_m=m.entry_m, own_exit_m=m.exit_m, entry_lat=m.entry_lat,
                       entry_lon=m.entry_lon, exit_lat=m.exit_lat, exit_lon=m.exit_lon)


def choose_seed(measurements: list[PassMeasurement], span_m: float, sigma_m: float) -> int:
    """Index of the slowest pass whose span is within one sigma (>= 2 cm) of the consensus."""
    tol = max(sigma_m, 0.02)
    ok = [i for i, m in enumerate(measurements) if abs((m.exit_m - m.entry_m) - span_m) <= tol]
    pool = ok or list(range(len(measurements)))
    return min(pool, key=lambda i: (measurements[i].speed_mps, abs((measurements[i].exit_m - measurements[i].entry_m) - span_m)))


@dataclass
class Ends:
    entry_m: float
    exit_m: float
    entry_u_m: float
    exit_u_m: float
    mode: str                         # "linked" or "span-only"
    n_used: int
    span_m: float
    span_sigma_m: float
    notes: list = field(default_factory=list)


def _position_at(rec: PassInFrame, which: str, own_m: float) -> tuple[float, float]:
    """Lat/lon at ``own_m`` (the pass's metres) on the straight line through its GPS ends."""
    if not (math.isfinite(rec.entry_lat) and math.isfinite(rec.exit_lat)):
        return math.nan, math.nan
    span = rec.own_exit_m - rec.own_entry_m
    t = (own_m - rec.own_entry_m) / span if span > 0 else 0.0
    return (rec.entry_lat + t * (rec.exit_lat - rec.entry_lat), rec.entry_lon + t * (rec.exit_lon - rec.entry_lon))


def consensus_ends(records: list[PassInFrame], seed: PassInFrame, config: BootstrapConfig) -> Ends:
    """Ends in the seed's metres from the records (see module docstring); marks outliers unused."""
    k = config.coverage_factor
    spans = np.array([r.span_m if r.used else math.nan for r in records])
    S, sig_s, keep_s = robust_center(spans, config)
    for r, kp in zip(records, keep_s):
        if not kp and math.isfinite(r.span_m) and r.used:
            r.used, r.reason = False, f"span {r.span_m:.3f} m disagrees with the consensus {S:.3f} m (sigma {sig_s:.3f})"
    linked = [r for r in records if r.used and r.link in ("seed", "fingerprint") and math.isfinite(r.entry_ref_m)]
    n_used = sum(r.used and r.ends_from != "" for r in records)
    if len(linked) >= max(2, config.link_min_fraction * n_used):
        e, sig_e, ke = robust_center([r.entry_ref_m for r in linked], config)
        x, sig_x, kx = robust_center([r.exit_ref_m for r in linked], config)
        for r, a, b in zip(linked, ke, kx):
            if not (a and b):
                r.used = False
                r.reason = (f"linked ends {r.entry_ref_m:.3f}/{r.exit_ref_m:.3f} m far from the consensus "
                            f"{e:.3f}/{x:.3f} m")
        n = int(np.count_nonzero(ke & kx))
        if n >= 2:
            e = float(np.median([r.entry_ref_m for r in linked if r.used]))
            x = float(np.median([r.exit_ref_m for r in linked if r.used]))
        ue = k * math.hypot(median_standard_error(sig_e, n), config.systematic_m)
        ux = k * math.hypot(median_standard_error(sig_x, n), config.systematic_m)
        return Ends(e, x, ue, ux, "linked", n, S, sig_s)
    n = int(np.count_nonzero(keep_s))
    sig_end = max(sig_s / math.sqrt(2.0), config.min_sigma_m)
    mid = seed.own_mid_m if seed.link == "seed" else seed.entry_ref_m + 0.5 * seed.span_m
    u = k * math.sqrt((sig_end / math.sqrt(2.0)) ** 2 + (0.5 * median_standard_error(sig_s, n)) ** 2
                      + config.systematic_m ** 2)
    return Ends(mid - 0.5 * S, mid + 0.5 * S, u, u, "span-only", n, S, sig_s,
                ["no road texture to link the passes: the seed pass's middle and the consensus span"])


def consensus_geo(records: list[PassInFrame], ends: Ends, config: BootstrapConfig) -> dict:
    """Lat/lon of both ends combined over the used passes, with their uncertainty."""
    out: dict = {"geo_note": GEO_NOTE}
    for which, xs in (("entry", ends.entry_m), ("exit", ends.exit_m)):
        pts = []
        for r in records:
            if not r.used:
                continue
            if r.link in ("seed", "fingerprint"):
                own = r.own_from_seed(xs) if r.link == "fingerprint" else xs
            else:          # span only: its own middle -+ S/2
                own = r.own_mid_m + (-0.5 if which == "entry" else 0.5) * ends.span_m
            pts.append(_position_at(r, which, own))
        pts = [p for p in pts if all(map(math.isfinite, p))]
        if not pts:
            out.update({f"{which}_lat": math.nan, f"{which}_lon": math.nan, f"{which}_geo_uncertainty_m": math.nan})
            continue
        lat0, lon0 = pts[0]
        en = np.array([latlon_to_local_m(la, lo, lat0, lon0) for la, lo in pts], float)
        ce, se, _ = robust_center(en[:, 0], dataclasses.replace(config, reject_floor_m=5.0))
        cn, sn, _ = robust_center(en[:, 1], dataclasses.replace(config, reject_floor_m=5.0))
        u = config.coverage_factor * median_standard_error(math.hypot(se, sn), len(pts))
        out[f"{which}_lat"] = lat0 + math.degrees(cn / EARTH_RADIUS_M)
        out[f"{which}_lon"] = lon0 + math.degrees(ce / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        out[f"{which}_geo_uncertainty_m"] = u
        out[f"{which}_geo_spread_m"] = math.hypot(se, sn)
    return out
