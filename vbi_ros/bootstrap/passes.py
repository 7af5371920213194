"""One pass over one inventory bridge: is it the bridge's road, where is the bridge in it, its ends.

For a gridded pass (:func:`vbi_ros.detector.offline.gridded_pass`) and an inventory entry:

1. **Geometry** (:func:`pass_geometry`). The pass's GPS fixes are projected on the entry's axis
   (LineString: first to last position; Point: the pass's own track direction through it, +-
   span/2): along-track (from the inventory's first end) and cross-track metres. The pass is
   near when fixes fall within ``search_m`` of the inventory ends; its cross-track distance
   (median over those fixes) must stay within ``max_cross_track_m`` (a bridge on a parallel
   road 20 m away is another road), and it must be driven in the coordinates' order. The
   inventory's ends in this pass's odometer: median over fixes of (odometer - along-track),
   as the detector predicts an entry (off by the inventory's and the GPS's error).
2. **Locate** (:mod:`vbi_ros.dsp.discovery`): the discovery statistic's candidates (du energy of
   the inverted half-car, > 14 dB for >= 6 m) within ``search_m`` of the predicted ends; the one
   nearest the prediction (and, with an inventory span, nearest that length). No candidate: no
   dynamic response on this road here (an overpass, a culvert, another road).
3. **Ends** (:func:`vbi_ros.alignment.estimate_ends`): the kinks of du at both supports on the
   candidate +- ``ends_margin_m``; each within ``ends_tolerance_m`` of the candidate's ends
   (status "located"). On rough roads and at speed the single-pass estimate often declines:
   the pass stays a "candidate" with the discovered stretch as provisional ends, and its kinks
   are found by aligning it with a located pass (:mod:`vbi_ros.bootstrap.consensus`).
4. **Window**: the pass cut as a reference (:func:`vbi_ros.detector.reference.make_reference`,
   ``ends_source`` "estimated:transient") so that passes can be aligned with each other.

Everything is in that pass's own odometer metres; :mod:`vbi_ros.bootstrap.consensus` relates
the passes.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from vbi_ros.bootstrap.inventory import InventoryBridge
from vbi_ros.dsp.discovery import Candidate, DiscoveryConfig, discover
from vbi_ros.alignment import AlignConfig
from vbi_ros.geo import latlon_to_local_m

ACCEPTED = "located"         # a bridge response and both ends resolved on its own
CANDIDATE = "candidate"       # a bridge response (discovery), ends not resolved on its own


@dataclass(frozen=True)
class BootstrapConfig:
    """Parameters of the bootstrap (SI units; ``vbi-ros reference bootstrap`` options)."""

    search_m: float = 40.0            # inventory ends (+-15 m) + GPS error (+-25 m): look this far
    max_cross_track_m: float = 8.0    # GPS track farther from the bridge's axis: another road
    ends_margin_m: float = 30.0       # end estimate on the candidate +- this (road context)
    ends_tolerance_m: float = 5.0     # estimated ends vs the discovered stretch
    window_search_m: float = 30.0     # per-pass / written reference window: ends +- search +
    window_context_m: float = 20.0    #   context (as ``reference build``)
    min_passes: int = 3               # located and consistent passes needed for a reference
    min_located_fraction: float = 0.5  # of the passes near the bridge (else "not confirmed")
    reject_sigma: float = 3.0         # consensus: |value - median| > this x robust sigma ...
    reject_floor_m: float = 0.10      # ... and > this: the pass is rejected as an outlier
    min_sigma_m: float = 0.01         # robust sigma floor (a handful of nearly equal passes)
    link_search_m: float = 10.0       # mutual alignment of passes: +- this around their estimates
    vote_width_m: float = 0.10        # first round: raw kinks of >= 2 passes within this agree
    link_min_fraction: float = 0.5    # fingerprint links needed (fraction of passes) for linked ends
    coverage_factor: float = 2.5      # stated uncertainty = this x standard error (see consensus)
    systematic_m: float = 0.015       # per-bridge kink bias between vehicles/speeds (inflation rule)
    max_span_sigma_m: float = 0.5     # passes disagreeing more on the span: "not confirmed"
    max_uncertainty_m: float = 0.15   # ends less certain than this: no reference ("too few passes")
    stretch_tolerance_m: float = 2.0  # consensus entry vs the passes' discovered stretch start
    min_deck_response_m: float = 10.0  # responses without ends shorter than this: joints, not a deck
    stack_scan_m: float = 3.0         # stack: an unresolved end is scanned +- this around its estimate ...
    stack_scan_ratio: float = 2.0     # ... and taken when no other kink there is within this of its sharpness

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"bootstrap.{f.name} must be a finite number >= 0, got {v!r}")
        if self.min_passes < 1:
            raise ValueError(f"bootstrap.min_passes must be >= 1, got {self.min_passes!r}")


@dataclass
class PassGeometry:
    along_at_entry_odom_m: float      # inventory first end in this pass's odometer metres
    length_m: float                   # inventory length (span_m, or the LineString's length)
    cross_track_m: float
    direction: int                    # +1: driven in the coordinates' order
    n_fixes: int


@dataclass
class PassMeasurement:
    """One pass's evidence for one inventory bridge (plain values: JSON in the fleet ledger)."""

    bridge_id: str
    pass_key: str                     # bag path (or content hash) identifying the pass
    vehicle_id: str = ""
    status: str = "rejected"          # "located", "candidate" or "rejected"
    reason: str = ""
    speed_mps: float = float("nan")
    cross_track_m: float = float("nan")
    predicted_entry_m: float = float("nan")   # inventory's first end, this pass's odometer
    candidate: dict = field(default_factory=dict)
    entry_m: float = float("nan")     # estimated ends (candidate: the discovered stretch), own metres
    exit_m: float = float("nan")
    raw_entry_m: float = float("nan")  # the single-pass estimate's kinks even when it declined
    raw_exit_m: float = float("nan")   #   (a vote in the consensus's first round only)
    entry_lat: float = float("nan")   # this pass's GPS at its estimated ends
    entry_lon: float = float("nan")
    exit_lat: float = float("nan")
    exit_lon: float = float("nan")
    window_file: str = ""             # per-pass reference file (fleet runs)

    @property
    def located(self) -> bool:
        """Ends resolved from this pass alone (:func:`vbi_ros.alignment.estimate_ends`)."""
        return self.status == ACCEPTED

    @property
    def responded(self) -> bool:
        """A bridge response where the inventory says (a window is kept)."""
        return self.status in (ACCEPTED, CANDIDATE)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> PassMeasurement:
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: (float("nan") if v is None and k not in ("candidate",) else v) for k, v in d.items() if k in names}
        return cls(**kw)


def _fixes(gp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    o, la, lo = (np.asarray(a, float) for a in (gp.gps_odom_m, gp.gps_lat, gp.gps_lon))
    ok = np.isfinite(o) & np.isfinite(la) & np.isfinite(lo)
    return o[ok], la[ok], lo[ok]


def pass_geometry(gp, bridge: InventoryBridge, config: BootstrapConfig,
                  report_within_m: float = 100.0) -> PassGeometry | None:
    """The pass relative to the bridge's inventory axis; None when the pass never comes within
    ``search_m`` along and ``report_within_m`` across of it."""
    odom, lat, lon = _fixes(gp)
    if odom.size < 2:
        return None
    lat0, lon0 = bridge.anchor_latlon
    e, n = latlon_to_local_m(lat, lon, lat0, lon0)
    axis = bridge.axis_local_m()
    if axis is None:                          # a Point: the track's direction through it
        near = np.hypot(e, n) <= 150.0
        if np.count_nonzero(near) < 3 or np.ptp(odom[near]) < 10.0:
            return None
        ce = np.polyfit(odom[near], e[near], 1)[0]
        cn = np.polyfit(odom[near], n[near], 1)[0]
        u = np.array([ce, cn]) / max(float(np.hypot(ce, cn)), 1e-12)
        length = float(bridge.span_m)
        start = -0.5 * length * u
    else:
        start, end = axis
        d = end - start
        geo_len = float(np.hypot(*d))
        if geo_len <= 0:
            return None
        u = d / geo_len
        length = geo_len
    pe, pn = e - start[0], n - start[1]
    along = pe * u[0] + pn * u[1]
    cross = -pe * u[1] + pn * u[0]
    near = (along >= -config.search_m) & (along <= length + config.search_m) & (np.abs(cross) <= report_within_m)
    if np.count_nonzero(near) < 2:
        return None
    slope = np.polyfit(odom[near], along[near], 1)[0] if np.ptp(odom[near]) > 1.0 else 0.0
    direction = 1 if slope >= 0 else -1
    at_entry = float(np.median(odom[near] - direction * along[near]))
    return PassGeometry(at_entry, length, float(np.median(np.abs(cross[near]))), direction,
                        int(np.count_nonzero(near)))


def choose_candidate(cands: list[Candidate], lo_m: float, hi_m: float, pred_mid_m: float,
                     span_m: float | None) -> Candidate | None:
    """The discovery candidate overlapping [lo_m, hi_m] nearest the predicted middle (and span)."""
    best, cost = None, math.inf
    for c in cands:
        if c.end_m < lo_m or c.start_m > hi_m:
            continue
        k = abs(0.5 * (c.start_m + c.end_m) - pred_mid_m)
        if span_m is not None:
            k += abs(c.length_m - span_m)
        if k < cost:
            best, cost = c, k
    return best


def measure_pass(gp, bridges, config: BootstrapConfig, *, pass_key: str, vehicle_id: str = "",
                 detector_config=None, discovery: DiscoveryConfig | None = None):
    """Evidence of one gridded pass for each inventory bridge it comes near.

    Returns ``[(PassMeasurement, ReferenceSignature | None)]`` (the per-pass window when located)."""
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.alignment import estimate_ends

    dcfg = detector_config or DetectorConfig()
    acfg = AlignConfig(search_m=config.window_search_m, context_m=config.window_context_m,
                       wheelbase_m=dcfg.wheelbase_m, vehicle=dcfg.vehicle)
    disc_cfg = discovery or DiscoveryConfig(wheelbase_m=dcfg.wheelbase_m, vehicle=dcfg.vehicle)
    grid = gp.grid
    cands: list[Candidate] | None = None
    out = []
    for b in bridges:
        geo = pass_geometry(gp, b, config)
        if geo is None:
            continue
        m = PassMeasurement(b.bridge_id, pass_key, vehicle_id, cross_track_m=round(geo.cross_track_m, 2),
                            predicted_entry_m=geo.along_at_entry_odom_m)
        out.append((m, None))
        if geo.cross_track_m > config.max_cross_track_m:
            m.reason = (f"GPS track {geo.cross_track_m:.1f} m from the bridge's axis (> {config.max_cross_track_m:g} m): "
                        f"another road")
            continue
        if geo.direction < 0:
            m.reason = "driven against the inventory's direction (references are per direction)"
            continue
        pe, px = geo.along_at_entry_odom_m, geo.along_at_entry_odom_m + geo.length_m
        lo, hi = pe - config.search_m, px + config.search_m
        if lo < grid.x0_m or hi > grid.x_end_m:
            m.reason = f"the pass does not cover the bridge +- {config.search_m:g} m"
            continue
        if cands is None:
            cands = discover(grid, disc_cfg)
        c = choose_candidate(cands, lo, hi, 0.5 * (pe + px), b.length_m())
        if c is None:
            m.reason = (f"no bridge response within +-{config.search_m:g} m of the inventory position "
                        f"(discovery: no stretch above {disc_cfg.threshold_db:g} dB)")
            continue
        m.candidate = c.to_dict()
        w = grid.slice_m(max(grid.x0_m, c.start_m - config.ends_margin_m),
                         min(grid.x_end_m, c.end_m + config.ends_margin_m))
        est = estimate_ends(w, acfg)
        m.raw_entry_m, m.raw_exit_m = float(est.entry_m), float(est.exit_m)
        entry, exit_ = c.start_m, c.end_m
        if not est.ok:
            m.reason = f"ends not resolved on its own: {est.reason}"
        elif (abs(est.entry_m - c.start_m) > config.ends_tolerance_m
              or not est.entry_m + 1.0 < est.exit_m <= c.end_m + config.ends_tolerance_m):
            # the stretch starts at the entry; it may run on past the exit (the vehicle rings
            # after it on a smooth road) but never stops well before it
            m.reason = (f"estimated ends {est.entry_m:.2f}-{est.exit_m:.2f} m disagree with the discovered "
                        f"stretch {c.start_m:.1f}-{c.end_m:.1f} m")
        else:
            entry, exit_ = float(est.entry_m), float(est.exit_m)
        try:
            ref = _pass_window(gp, b.bridge_id, entry, exit_, config, dcfg)
        except Exception as exc:  # noqa: BLE001 - a gap near the bridge, too few GPS fixes: one pass lost
            m.reason = f"window: {exc}"
            continue
        on = (grid.x_m >= entry) & (grid.x_m <= exit_)
        sp = grid.speed_mps[on]
        m.speed_mps = float(np.nanmean(sp)) if sp.size else float("nan")
        m.status = CANDIDATE if m.reason else ACCEPTED
        m.entry_m, m.exit_m = entry, exit_
        m.entry_lat, m.entry_lon, m.exit_lat, m.exit_lon = ref.entry_lat, ref.entry_lon, ref.exit_lat, ref.exit_lon
        out[-1] = (m, ref)
    return out


def _pass_window(gp, bridge_id: str, entry_m: float, exit_m: float, config: BootstrapConfig, dcfg):
    from vbi_ros.detector.reference import make_reference

    meta = {"fs_hz": gp.fs_hz, "wheelbase_m": dcfg.wheelbase_m, "vehicle": dataclasses.asdict(dcfg.vehicle),
            "step_m": dcfg.step_m, "software": "vbi_ros"}
    return make_reference(gp.grid, gp.gps_odom_m, gp.gps_lat, gp.gps_lon, bridge_id=bridge_id,
                          entry_m=entry_m, exit_m=exit_m, ends_source="estimated:transient",
                          search_m=config.window_search_m, context_m=config.window_context_m, meta=meta)
