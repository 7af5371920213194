"""Typed parameters of the alignment (reachable from ``DetectorConfig.align``, the ``align:``
section of detector.yaml, and ROS parameters ``align.<name>``)."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["AlignParams", "EndsParams"]


@dataclass(frozen=True)
class AlignParams:
    """Tuning of the hybrid (``AlignConfig.params``; ``DetectorConfig.align``)."""

    fp_highpass_hz: float = 3.0          # wheel-input high-pass for the road fingerprint (above the
                                         # body anti-resonance, where the inversion is least exact)
    fp_lo_cpm: float = 0.1               # fingerprint band (cycles/m)
    fp_hi_cpm: float = 1.0
    fp_min_peak: float = 0.5             # accepted fingerprint: normalised peak ...
    fp_min_clarity: float = 1.4          # ... and peak / best rival beyond 1.5 m
    fp_env_tol_m: float = 1.5            # ... and within this of the bridge-signal coarse shift
    env_veto_peak: float = 0.7           # ... when that envelope correlation is at least this
    env_veto_max_clarity: float = 1.9    # ... and the fingerprint's clarity below this (chance
                                         # fingerprints of a resurfaced road on the bench: <= 1.65;
                                         # the envelope is metres off under braking and acceleration)
    fp_corroborated_peak: float = 0.4    # a fingerprint below fp_min_peak (clarity as above) is
    fp_corroborated_env_m: float = 1.0   # accepted within this of a bridge envelope of peak >=
                                         # env_veto_peak (not a snippet's: its chance peaks run higher)
    fp_strong_peak: float = 0.65         # a strong fingerprint (same road, same path) is never
    fp_strong_clarity: float = 1.7       # overruled by the bridge signal, only refined by it
    fp_snippet_alone_peak: float = 0.65   # a snippet's fingerprint decides alone at this peak and
    fp_snippet_alone_clarity: float = 1.6  # clarity, or down to fp_snippet_min_peak at a clarity
    fp_snippet_clarity_per_peak: float = 2.0  # higher by this per unit of peak below (chance peaks
    fp_snippet_min_peak: float = 0.55    # of snippets of a resurfaced road, 280 on the envelope
                                         # bench, spans 10-45 m: peak <= 0.62, clarity <= 1.58)
    fp_edge_m: float = 8.0               # window edges down-weighted (deconvolution start-up)
    fp_span_margin_m: float = 3.0        # bridge span +- this masked out of the road fingerprint
    fp_min_span_energy: float = 1.25     # fingerprint alone: du on the span / du on the road
    fp_min_road_rms_m: float = 5e-5      # road texture in the band needed (smooth road: ~0)
    eq_max_residual: float = 3e-3        # road residual (du/u1 power off the bridge) that triggers
    eq_max_evals: int = 40               # ... fitting the rear axle's mass and tyre (Nelder-Mead)
    tr_highpass_hz: float = 6.0          # du high-pass for the kink fit (suppresses the body band)
    tr_before_m: float = 1.5             # kink-fit interval beyond the search range, off-bridge side
    tr_after_m: float = 0.5              # ... on-bridge side
    tr_degree: int = 2                   # smooth nuisance polynomial degree
    tr_order: int = 3                    # one-sided (filtered) powers s^1..s^order
    tr_search_fp_m: float = 0.4          # kink search half-width around a fingerprint guess
    tr_search_coarse_m: float = 1.0      # ... around a bridge-signal (du correlation) guess
    tr_min_sharpness: float = 0.005
    tr_refine_m: float = 0.2             # second, local kink search around the chosen pair
    tr_pair_min_sharpness: float = -0.01  # each kink of a pair near a minimum of its own residual
    tr_single_min_sharpness: float = 0.02  # one end only: its kink must be this well resolved
    act_gap_m: float = 0.05              # activity test: du rms over [gap, len] m each side of an end
    act_len_m: float = 4.0
    act_min_ratio: float = 1.5           # bridge side / road side
    road_side_max_ratio: float = 1.6     # road side next to the end / further out
    tr_single_min_env_peak: float = 0.7  # one end only: the coarse shift must be corroborated
                                         # (this envelope peak, or an accepted fingerprint)
    tr_coarse_steps: int = 2             # kink searches either side of the envelope shift, in
    tr_coarse_steps_weak: int = 4        # tr_search_coarse_m steps (weak envelope: further)
    tr_resolved_sharpness: float = 0.01  # rival candidates: a resolved one (this) beats ones at
    tr_dominance_ratio: float = 3.0      # most 1/this as sharp (ends barely residual minima)
    tr_rival_m: float = 0.25             # a rival kink pair is one farther than this
    tr_pair_minima_first: bool = True    # pair kinks that are each a residual minimum first
    tr_min_margin: float = float("-inf")  # (rival - best) joint residual, % of best (off: not discriminating)      # residual rise 5 cm off the optimum
    tr_slope_ratio_min: float = 0.2      # |c1 / c1_ref| admissible from ...
    tr_slope_ratio_max: float = 4.0      # ... to
    span_tol_m: float = 0.08             # |fitted span - reference span| (plus 0.3 % of span)
    fp_transient_tol_m: float = 0.3      # transient must agree with an accepted fingerprint
    fp_strong_kink_tol_m: float = 0.2    # kinks further than this from a STRONG fingerprint's ends
                                         # (about twice its own 1-sigma at fp_strong_peak: 0.02 +
                                         # 0.25 x 0.35 m) are biased: the fingerprint alone decides
    env_lo_hz: float = 20.0              # coarse alignment: log-energy envelope of du in this band
    env_hi_hz: float = 100.0             # (temporal: the bridge and axle responses scale with speed)
    env_smooth_m: float = 1.0
    env_margin_m: float = 8.0            # reference envelope used over the span +- this
    env_min_peak: float = 0.4
    co_lo_hz: float = 6.0                # coarse bridge locator: log-energy envelope of du in this
    co_hi_hz: float = 40.0               # band (the bridge's own band; 20-100 Hz misses most of it)
    lag_refine: bool = True              # re-measure the wheelbase lag on the WHEEL INPUTS (below)
    lag_min_peak: float = 0.9            # u_1/u_2 correlation needed to trust the lag
    lag_min_road_rms_m: float = 5e-5     # road texture in the lag's band needed (ISO A ~5e-4 m,
                                         # a smooth road ~1e-5 m: body motion would fake a lag)
    lag_max_m: float = 0.25              # lag search range
    lag_min_m: float = 0.002             # smaller lags are left alone
    cancel_margin_m: float = 5.0         # road cancellation measured |x - end| > this off the bridge


@dataclass(frozen=True)
class EndsParams:
    """Tuning of :func:`vbi_ros.alignment.estimate_ends` (``AlignConfig.ends``)."""

    threshold_db: float = 10.0     # du energy above the road floor that counts as "bridge"
    close_gap_m: float = 3.0       # active stretches closer than this are merged
    min_length_m: float = 5.0      # shortest bridge considered
    search_m: float = 1.0          # kink search around each end located by the activity profile
    activity_m: float = 3.0        # du energy compared over this length on either side
    span_tol_m: float = 0.1        # with a given span: |exit - entry - span| tolerance
    quiet_factor: float = 3.0      # 'quiet road' = du energy within this factor of the floor
    rough_min_activity: float = 2.5  # final check of each end on a rough road
    min_activity: float = 3.0      # energy ratio (bridge side / road side) that says 'bridge end'
