"""The detector's diagnostics record: counters and "last ..." figures of one stream state (or of
the stream-break router), merged in one place into the cumulative ``Detector.diagnostics()``."""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

__all__ = ["StreamRecord", "pipeline_counters", "render_diagnostics"]

_SEQUENCE = itertools.count()   # orders "last ..." values written by different records


def _is_max_key(key: str) -> bool:
    return key.endswith("longest_gap_s")


@dataclass
class StreamRecord:
    """Counters (summed when merged; ``*longest_gap_s`` keep the maximum) and the latest value of
    each "last ..." figure (the newest write wins when merged)."""

    totals: dict[str, float] = field(default_factory=dict)
    last: dict[str, tuple[int, object]] = field(default_factory=dict)

    def count(self, key: str, n: int = 1) -> None:
        self.totals[key] = self.totals.get(key, 0) + n

    def note(self, **values) -> None:
        """Set "last ..." figures (e.g. ``last_score``)."""
        seq = next(_SEQUENCE)
        for k, v in values.items():
            self.last[k] = (seq, v)

    def __getitem__(self, key: str):
        return self.totals.get(key, 0)

    def value(self, key: str, default=None):
        got = self.last.get(key)
        return default if got is None else got[1]

    def add_totals(self, values: dict) -> None:
        """Fold plain counters (e.g. a pipeline's) into this record."""
        for k, v in values.items():
            if _is_max_key(k):
                self.totals[k] = max(self.totals.get(k, 0.0), float(v))
            else:
                self.totals[k] = self.totals.get(k, 0) + v

    def merged(self, *others: StreamRecord) -> StreamRecord:
        """One record of this and ``others``: the one merge of the diagnostics."""
        out = StreamRecord(dict(self.totals), dict(self.last))
        for o in others:
            out.add_totals(o.totals)
            for k, (seq, v) in o.last.items():
                if k not in out.last or out.last[k][0] < seq:
                    out.last[k] = (seq, v)
        return out


def pipeline_counters(pipe) -> dict:
    """Cumulative counters of one stream state's :class:`~vbi_ros.dsp.subtraction.SpatialPipeline`."""
    d: dict = {}
    for name, q in pipe.axles.items():
        c = q.counters
        d[f"{name}_samples_in"] = c.samples_in
        d[f"{name}_nonfinite_dropped"] = c.nonfinite_dropped
        d[f"{name}_out_of_order_dropped"] = c.out_of_order_dropped
        d[f"{name}_duplicate_dropped"] = c.duplicate_dropped
        d[f"{name}_no_odometry_dropped"] = c.no_odometry_dropped
        d[f"{name}_stuck_dropped"] = c.stuck_dropped
        d[f"{name}_saturated_dropped"] = c.saturated_dropped
        d[f"{name}_missing_samples"] = c.missing_samples
        d[f"{name}_gaps"] = q.resampler.counters["gaps"]
        d[f"{name}_longest_gap_s"] = q.resampler.counters["longest_gap_s"]
        d[f"{name}_collapsed"] = q.resampler.counters["collapsed"]
    oc = pipe.odometer.counters
    d.update(odom_samples_in=oc.samples_in, odom_nonfinite_dropped=oc.nonfinite_dropped,
             odom_out_of_order_dropped=oc.out_of_order_dropped,
             odom_duplicate_dropped=oc.duplicate_dropped, odom_backwards_clamped=oc.backwards_clamped,
             odom_integrated_from_speed=oc.integrated_from_speed, odom_gaps=oc.gaps,
             odom_longest_gap_s=oc.longest_gap_s)
    g = pipe.gps_counters
    d.update(gps_samples_in=g.samples_in, gps_invalid=g.nonfinite_dropped,
             gps_out_of_order_dropped=g.out_of_order_dropped, gps_duplicate_dropped=g.duplicate_dropped,
             gps_missing_samples=g.missing_samples, rear_unpaired=pipe.joiner.rear_missing,
             front_unpaired=pipe.joiner.front_missing)
    return d


_COUNTS = ("gps_dropouts", "gps_no_fix", "stream_breaks", "passes_dropped_at_break")
_PASS_COUNTS = ("passes_opened", "passes_detected", "passes_dead_reckoned", "passes_wide_search",
                "passes_abandoned", "streams_restarted", "wheelbase_lag_corrected", "passes_rejected", "events",
                "passes_abstained", "search_disagreements", "alignment_errors", "alignments_ahead_used",
                "alignments_ahead_redone", "alignments_wheelbase_adopted")
_NAN = float("nan")


def render_diagnostics(record: StreamRecord, pipeline_keys, *, streams_lagging: int, buffer_samples: int,
                       buffer_capacity: int, pending_samples: int, references_loaded: int, passes_open: int,
                       wheelbase_m: float, odometer_m: float | None) -> dict:
    """The plain-JSON dict of ``Detector.diagnostics()`` (keys in their documented order)."""
    r = record
    d = {k: r[k] for k in pipeline_keys}
    d.update({k: r[k] for k in _COUNTS})
    d.update(streams_lagging=streams_lagging, streams_adopted_without_jump=r["streams_adopted_without_jump"],
             streams_silent_at_break=r["streams_silent_at_break"],
             last_break_reason=r.value("last_break_reason", ""), indicator_errors=r["indicator_errors"])
    resid = r.value("last_wheelbase_residual_m", _NAN)
    d.update(standing_still_s=r["still_ns"] * 1e-9, buffer_samples=buffer_samples, buffer_capacity=buffer_capacity,
             pending_samples=pending_samples, references_loaded=references_loaded, passes_open=passes_open)
    d.update({k: r[k] for k in _PASS_COUNTS})
    d.update(last_score=r.value("last_score", _NAN), last_method=r.value("last_method", ""),
             last_reason=r.value("last_reason", ""), last_wheelbase_residual_m=resid,
             last_road_cancellation_db=r.value("last_road_cancellation_db", _NAN),
             last_road_cancellation_plain_db=r.value("last_road_cancellation_plain_db", _NAN),
             odometer_scale_error_est=-resid / r.value("last_wheelbase_residual_of_m", wheelbase_m),
             odometer_m=odometer_m)
    return d
