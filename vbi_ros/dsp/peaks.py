"""Sub-sample peak location (one helper for every correlation / spectrum peak)."""
from __future__ import annotations

import numpy as np


def parabolic_offset(values: np.ndarray, i: int) -> float:
    """Offset in samples, within [-0.5, 0.5], of the vertex of the parabola through
    ``values[i - 1 : i + 2]`` from ``i`` (a local maximum); 0 at the ends or when the three
    points do not bend downwards."""
    if not 0 < i < len(values) - 1:
        return 0.0
    a, b, c = float(values[i - 1]), float(values[i]), float(values[i + 1])
    den = a - 2.0 * b + c
    if not den < 0:
        return 0.0
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
