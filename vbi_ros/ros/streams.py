"""Per-topic input monitoring and pass-break detection for the live detector (no ROS import).

Counts what the detection core should not have to guess about a live link: message rates, samples
missing from gaps in the stamp sequence (best-effort drops), NaN/inf values, out-of-order or
duplicate stamps. It also spots the breaks that end a pass for good — the stamps jumping back (a
publisher restarted in fast mode), the odometer jumping back (a restarted odometer), a long
silence in the stamps — so the node can drop the broken pass and start clean.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BreakRules:
    backjump_s: float = 0.5        # stamps going back more than this end the pass
    gap_s: float = 2.0             # a hole in the stamps longer than this ends the pass
    odom_drop_m: float = 1.0       # odometer distance going back more than this ends the pass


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

    def find_break(self, stamp_ns: np.ndarray, distance_m: np.ndarray | None, rules: BreakRules
                   ) -> tuple[int, str] | None:
        """First index where this batch breaks with what came before (and why), or None."""
        if stamp_ns.size == 0:
            return None
        prev = np.empty(stamp_ns.size, dtype=np.int64)
        prev[1:] = stamp_ns[:-1]
        prev[0] = stamp_ns[0] if self.last_stamp_ns is None else self.last_stamp_ns
        dt = (stamp_ns - prev) / 1e9
        back = np.flatnonzero(dt < -rules.backjump_s)
        gap = np.flatnonzero(dt > rules.gap_s)
        cands: list[tuple[int, str]] = []
        if back.size:
            cands.append((int(back[0]), f"{self.kind} stamps jumped back by {-dt[back[0]]:.3f} s"))
        if gap.size:
            cands.append((int(gap[0]), f"{self.kind} stamps jumped ahead by {dt[gap[0]]:.3f} s"))
        if distance_m is not None and distance_m.size:
            dprev = np.empty(distance_m.size)
            dprev[1:] = distance_m[:-1]
            dprev[0] = distance_m[0] if self.last_distance_m is None else self.last_distance_m
            drop = np.flatnonzero(distance_m - dprev < -rules.odom_drop_m)
            if drop.size:
                j = int(drop[0])
                cands.append((j, f"odometer went back from {dprev[j]:.2f} m to {distance_m[j]:.2f} m"))
        return min(cands) if cands else None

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
                "nan": self.nan, "out_of_order": self.out_of_order}
