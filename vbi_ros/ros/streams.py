"""Per-topic input monitoring for the live detector's diagnostics (no ROS import).

Counts what a live link does to a stream: message rates, samples missing from holes in the stamp
sequence (best-effort drops), NaN/inf values, out-of-order or duplicate stamps. A jump back of more
than ``rebase_backjump_s`` (a restarted publisher) starts the count afresh instead of calling the
whole new stream out of order; what such breaks do to a pass is the detection core's business.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StreamMonitor:
    """Counters of one input stream."""

    kind: str
    received: int = 0
    nan: int = 0
    out_of_order: int = 0
    dropped: int = 0
    last_stamp_ns: int | None = None
    last_distance_m: float | None = None
    period_ns: float | None = None
    _window_count: int = 0
    rate_hz: float = 0.0
    restarts: int = 0
    rebase_backjump_s: float = 0.5

    def reset(self) -> None:
        self.last_stamp_ns = None
        self.last_distance_m = None

    def account(self, stamp_ns: np.ndarray, values: np.ndarray | None = None,
                distance_m: np.ndarray | None = None) -> None:
        """Update the counters with an accepted batch (in arrival order)."""
        n = int(stamp_ns.size)
        if n == 0:
            return
        self.received += n
        self._window_count += n
        if values is not None:
            self.nan += int(np.count_nonzero(~np.isfinite(values)))
        if self.last_stamp_ns is not None and stamp_ns[0] < self.last_stamp_ns - self.rebase_backjump_s * 1e9:
            self.restarts += 1
            self.last_stamp_ns = None
        seq = stamp_ns if self.last_stamp_ns is None else np.concatenate(([self.last_stamp_ns], stamp_ns))
        # against the newest stamp so far: not newer = out of order / duplicate; newer by k periods =
        # k - 1 samples missing (a late sample that fills a hole was already counted as missing)
        newest = np.maximum.accumulate(seq)[:-1]
        d = seq[1:] - newest
        self.out_of_order += int(np.count_nonzero(d <= 0))
        fwd = d[d > 0]
        if fwd.size:
            if self.period_ns is None and fwd.size >= 5:
                self.period_ns = float(np.median(fwd))
            if self.period_ns:
                missing = np.round(fwd / self.period_ns) - 1.0
                self.dropped += int(missing[missing > 0].sum())
        self.last_stamp_ns = int(max(stamp_ns.max(), self.last_stamp_ns or stamp_ns.max()))
        if distance_m is not None and distance_m.size:
            self.last_distance_m = float(distance_m[-1])

    def close_window(self, window_s: float) -> None:
        """End of a diagnostics period: turn the count into a rate."""
        self.rate_hz = self._window_count / window_s if window_s > 0 else 0.0
        self._window_count = 0

    def as_dict(self) -> dict[str, float]:
        return {"rate_hz": round(self.rate_hz, 2), "received": self.received, "dropped": self.dropped,
                "nan": self.nan, "out_of_order": self.out_of_order,
                "restarts": self.restarts}
