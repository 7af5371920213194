"""The package's entry points: :func:`align_window` (a method from the registry on a prepared
window), :func:`prepare_reference` (warm a cache) and :func:`prepare_window` /
:func:`to_live` (a raw window from the detector's ring -> the window a method sees, and its
result back to live metres)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vbi_ros.alignment.cache import ReferenceCache
from vbi_ros.alignment.gaps import fill_or_trim_gaps
from vbi_ros.alignment.odometer import OdometerMapping, correct_lag_and_scale, rescaled_to_reference
from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.registry import get_method, method_names
from vbi_ros.alignment.types import AlignConfig, Alignment
from vbi_ros.dsp.window import DistanceWindow
from vbi_ros.params import VehicleParams

__all__ = ["PreparedWindow", "WindowSettings", "align_window", "prepare_reference", "prepare_window",
           "to_live"]


def align_window(reference, window: DistanceWindow, config: AlignConfig = AlignConfig(),
                 cache: ReferenceCache | None = None) -> Alignment:
    """Find the bridge ends of ``reference`` in ``window`` with the method ``config.method``
    (contract: :mod:`vbi_ros.dsp.window`); ``cache`` keeps the reference's derived signals."""
    method = getattr(config, "method", "auto") or "auto"
    fn = get_method(method)
    if fn is None:
        return Alignment(False, method=method, reason=f"unknown alignment method {method!r} "
                                                      f"(known: {', '.join(method_names())})")
    if method != config.method:
        config = dataclasses.replace(config, method=method)
    return fn(reference, window, config, cache)


def prepare_reference(reference, config: AlignConfig, cache: ReferenceCache) -> None:
    """Compute and cache a reference's derived signals (wheel inputs, identified rear axle,
    wheel-input lag, own kink fits) now instead of at its first alignment: a live detector
    calls this at start-up so that no bridge's first event waits for it."""
    vehicle = config.vehicle if isinstance(config.vehicle, VehicleParams) else VehicleParams()
    cache.get(reference, float(config.wheelbase_m), vehicle, config.params)


@dataclass(frozen=True)
class WindowSettings:
    """What turning a raw window into an aligned one needs of the detector's configuration."""

    context_m: float = 20.0
    min_score: float = 0.5
    method: str = "auto"
    wheelbase_m: float = 3.75
    vehicle: object | None = None
    max_window_gap_m: float = 0.2
    min_speed_mps: float = 0.5
    correct_wheelbase_lag: bool = True
    params: AlignParams = dataclasses.field(default_factory=AlignParams)


@dataclass(frozen=True)
class PreparedWindow:
    """A raw window made ready for a method. ``live``: gaps filled, rear re-shifted, in live
    odometer metres (stamps, speeds and indicators come from it); ``window`` and ``config``: what
    the method is called with (reference metres, see ``mapping``); ``reason``: why the pass
    cannot be aligned (then ``window``/``config`` are None)."""

    live: DistanceWindow
    mapping: OdometerMapping
    window: DistanceWindow | None
    config: AlignConfig | None
    reason: str = ""


def prepare_window(reference, raw: DistanceWindow, predicted_entry_m: float, search_m: float,
                   settings: WindowSettings) -> PreparedWindow | str:
    """Gaps (filled up to ``max_window_gap_m``, longer ones refused within the signature window
    or trimmed), the lag and scale correction (:func:`correct_lag_and_scale` on the road before
    ``predicted_entry_m - search_m - 2``), the speed check, and the window resampled to the
    reference's metres with the prior shift in them. A str when the gaps refuse the pass."""
    pred = predicted_entry_m
    win = fill_or_trim_gaps(raw, (pred - search_m, pred + reference.span_m + search_m),
                            settings.max_window_gap_m)
    if isinstance(win, str):
        return win
    win, mapping = correct_lag_and_scale(win, reference, pred - search_m - 2.0, settings.wheelbase_m,
                                         settings.correct_wheelbase_lag)
    sp = win.speed_mps[np.isfinite(win.speed_mps)]
    if sp.size == 0 or float(np.median(sp)) < settings.min_speed_mps:
        return PreparedWindow(win, mapping, None, None, "vehicle too slow over the bridge window")
    awin = rescaled_to_reference(win, mapping.scale) if mapping.resampled else win
    prior = mapping.to_reference_m(pred)
    config = AlignConfig(search_m=search_m, context_m=settings.context_m, prior_shift_m=prior - reference.entry_m,
                         min_score=settings.min_score, method=settings.method, wheelbase_m=settings.wheelbase_m,
                         vehicle=settings.vehicle, params=settings.params, odometer=mapping)
    return PreparedWindow(win, mapping, awin, config)


def to_live(al: Alignment, prepared: PreparedWindow, reference) -> Alignment:
    """An alignment of the prepared window with its ends in live odometer metres."""
    if not (prepared.mapping.resampled and al.ok):
        return al
    e, x = float(prepared.mapping.to_live_m(al.entry_m)), float(prepared.mapping.to_live_m(al.exit_m))
    return dataclasses.replace(al, entry_m=e, exit_m=x, shift_m=e - reference.entry_m)
