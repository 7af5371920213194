"""Derived signals of a reference (wheel inputs, identified rear axle, wheel-input lag, own kink
fits), computed once per reference and kept in an explicit :class:`ReferenceCache`."""
from __future__ import annotations

import dataclasses
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

from vbi_ros.alignment.axle import identify_rear_axle
from vbi_ros.alignment.kinks import kink_fit
from vbi_ros.alignment.odometer import resynchronised, shift_rear, wheel_input_lag_m
from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.wheel_inputs import WindowSignals, window_signals
from vbi_ros.params import VehicleParams

__all__ = ["CACHE_REFERENCES", "DerivedReference", "ReferenceCache", "derive_reference", "shared_cache",
           "synchronised_reference"]

CACHE_REFERENCES = 64     # derived signals of this many references are kept (LRU)


@dataclass(frozen=True)
class DerivedReference:
    """What the hybrid needs of a reference, derived once: its wheel-input signals and ``fits``
    (``vehicle``: the identified vehicle, ``cancellation``: its road residual, ``lag_m`` /
    ``lag_peak``: the pass's own wheel-input lag, ``entry``/``exit``: its own kink fits)."""

    signals: WindowSignals
    fits: dict


def derive_reference(reference, wheelbase_m: float, vehicle: VehicleParams,
                     p: AlignParams) -> DerivedReference:
    """Signals and own kink fits of a reference.

    The rear axle is identified (:func:`identify_rear_axle`) and the wheelbase lag of the pass
    measured on its wheel inputs (:func:`wheel_input_lag_m`); a lag above ``lag_min_m`` is
    removed from the rear channel and the axle identified again on the corrected pass."""
    bridge = (reference.entry_m, reference.exit_m)
    rwin = synchronised_reference(reference, wheelbase_m)
    veh, cancel = identify_rear_axle(rwin, wheelbase_m, vehicle, p, bridge)
    lag, peak = (wheel_input_lag_m(rwin, wheelbase_m, veh, p, (bridge[0] - 5.0, bridge[1] + 5.0))
                 if p.lag_refine else (float("nan"), 0.0))
    lag_ok = bool(math.isfinite(lag) and peak >= p.lag_min_peak)
    if lag_ok and abs(lag) > p.lag_min_m:
        rwin = shift_rear(rwin, lag)
        veh, cancel = identify_rear_axle(rwin, wheelbase_m, vehicle, p, bridge)
    sig = window_signals(rwin, wheelbase_m, veh, p)
    fits = {"vehicle": veh, "cancellation": cancel, "lag_m": lag if lag_ok else float("nan"),
            "lag_peak": peak}
    for side, x in (("entry", reference.entry_m), ("exit", reference.exit_m)):
        fits[side] = kink_fit(sig, side, x, 0.1, p)
    return DerivedReference(sig, fits)


def synchronised_reference(reference, wheelbase_m: float):
    """The reference's window with its rear re-shifted from the wheelbase it was recorded with
    (``meta["wheelbase_m"]``) to ``wheelbase_m`` when they differ (a detector that adopted a
    measured wheelbase, :mod:`vbi_ros.detector.vehicle_check`): :func:`resynchronised`."""
    meta = getattr(reference, "meta", None) or {}
    w_ref = meta.get("wheelbase_m")
    if not isinstance(w_ref, (int, float)) or not math.isfinite(w_ref):
        return reference.window
    return resynchronised(reference.window, float(w_ref), wheelbase_m)


class ReferenceCache:
    """Derived references kept for reuse (least recently used dropped beyond ``capacity``).

    One per detector (or per caller): a reference is identified by the object itself (held by
    the cache, so its id cannot be reused) and the vehicle and parameters it was derived with.
    Thread-safe."""

    def __init__(self, capacity: int = CACHE_REFERENCES) -> None:
        self.capacity = int(capacity)
        self._entries: OrderedDict[tuple, tuple[object, DerivedReference]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, reference) -> bool:
        with self._lock:
            return any(ref is reference for ref, _ in self._entries.values())

    def get(self, reference, wheelbase_m: float, vehicle: VehicleParams, p: AlignParams) -> DerivedReference:
        """The derived reference, computed on first use."""
        key = (id(reference), wheelbase_m, dataclasses.astuple(vehicle), dataclasses.astuple(p))
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None and hit[0] is reference:
                self._entries.move_to_end(key)
                return hit[1]
        derived = derive_reference(reference, wheelbase_m, vehicle, p)
        if self.capacity > 0:
            with self._lock:
                self._entries[key] = (reference, derived)
                while len(self._entries) > self.capacity:
                    self._entries.popitem(last=False)
        return derived


_SHARED = ReferenceCache()


def shared_cache() -> ReferenceCache:
    """The process's shared :class:`ReferenceCache` (what a detector uses unless given its own):
    many detectors of one process (a fleet worker's bags, a benchmark's runs) derive each
    reference once."""
    return _SHARED
