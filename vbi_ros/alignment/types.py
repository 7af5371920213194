"""The alignment's records: its parameters per call, its result, and what it may use of a
reference. Coordinates: front-axle odometer metres (see :mod:`vbi_ros.dsp.window`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from vbi_ros.alignment.odometer import OdometerMapping
from vbi_ros.alignment.params import AlignParams, EndsParams
from vbi_ros.dsp.window import DistanceWindow

__all__ = ["AlignConfig", "Alignment", "EndEstimate", "ReferenceLike"]


@dataclass(frozen=True)
class AlignConfig:
    """Parameters of one alignment (the detector builds one per pass from its DetectorConfig).

    ``prior_shift_m``: the GPS-predicted shift (live odometer position of the reference's entry
    minus ``reference.entry_m``). ``search_m``: consider shifts with |shift - prior_shift_m| <=
    search_m (GNSS error). ``min_score``: alignments scoring below are rejected (``ok=False``).
    ``method``: a registered method (:func:`vbi_ros.alignment.method_names`: "auto", "transient",
    "fingerprint", "paper", ...). ``wheelbase_m`` and ``vehicle`` (a
    :class:`vbi_ros.params.VehicleParams`) for the transfer-function based methods. ``params``,
    ``ends``: the tuning of the hybrid and of :func:`estimate_ends`. ``odometer``: the lag and
    scale correction already applied to the window (None: the window is in live metres as
    recorded).
    """

    search_m: float = 30.0
    context_m: float = 20.0
    prior_shift_m: float = 0.0
    min_score: float = 0.5
    method: str = "auto"
    wheelbase_m: float = 3.75
    vehicle: object | None = None
    params: AlignParams = field(default_factory=AlignParams)
    ends: EndsParams = field(default_factory=EndsParams)
    odometer: OdometerMapping | None = None


class ReferenceLike(Protocol):
    """What the alignment may use of a reference signature."""

    bridge_id: str
    window: DistanceWindow       # the reference pass on the same grid as a live window
    entry_m: float               # odometer metres (reference window coordinate) of the entry
    exit_m: float                # ... of the exit
    ends_source: str             # "surveyed" | "estimated:<method>"
    speed_mps: float             # mean speed of the reference pass over the bridge
    meta: dict                   # "odometer_scale_error_est": that pass's odometer scale error

    @property
    def span_m(self) -> float: ...


@dataclass(frozen=True)
class Alignment:
    """Result of ``align_window``.

    ``entry_m``/``exit_m``: the bridge ends in the live window's odometer coordinate (front
    axle). ``shift_m``: live position minus reference position of the same road point
    (``entry_m = reference.entry_m + shift_m`` when the odometer scales agree).
    ``score`` in [0, 1] (higher = surer); ``method`` names what decided ("fingerprint",
    "transient", "paper", ...); ``reason`` says why ``ok`` is False (or extra info).
    """

    ok: bool
    entry_m: float = float("nan")
    exit_m: float = float("nan")
    shift_m: float = float("nan")
    score: float = 0.0
    method: str = ""
    reason: str = ""
    details: dict = field(default_factory=dict)


@dataclass(frozen=True)
class EndEstimate:
    """Result of ``estimate_ends``: bridge ends found from the signal alone (no reference)."""

    ok: bool
    entry_m: float = float("nan")
    exit_m: float = float("nan")
    method: str = ""
    score: float = 0.0
    reason: str = ""
