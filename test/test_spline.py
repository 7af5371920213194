"""vbi_ros.dsp.spline (SciPy's not-a-knot CubicSpline without importing scipy.interpolate) and the
indicator's running maximum (scipy.ndimage.maximum_filter1d without scipy.ndimage): bit-equal to
SciPy, exact on what they must reproduce, clear errors on bad input."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.ndimage import maximum_filter1d

from vbi_ros.dsp.indicators import _running_max
from vbi_ros.dsp.spline import cubic_spline


def test_the_spline_is_scipys_bit_for_bit_inside_outside_and_at_the_knots():
    rng = np.random.default_rng(1)
    for n in (4, 5, 11, 2000):
        x = np.cumsum(rng.uniform(0.01, 1.0, n))
        y = rng.standard_normal(n)
        xe = np.concatenate([rng.uniform(x[0] - 2.0, x[-1] + 2.0, 3000), x, [np.nan]])
        got = cubic_spline(x, y)(xe)
        assert np.array_equal(got, CubicSpline(x, y)(xe), equal_nan=True), n
        assert np.isnan(got[-1]) and np.allclose(got[3000:-1], y, rtol=0, atol=1e-12)   # through the data


def test_the_spline_reproduces_a_cubic():
    """A not-a-knot spline is exact on any cubic polynomial (uneven knots, extrapolated too)."""
    x = np.sort(np.random.default_rng(2).uniform(0.0, 10.0, 40))
    cubic = np.polynomial.Polynomial([0.3, -1.2, 0.7, 0.05])
    xe = np.linspace(-1.0, 11.0, 500)
    assert np.allclose(cubic_spline(x, cubic(x))(xe), cubic(xe), rtol=0, atol=1e-10)


def test_bad_spline_input_is_a_clear_error():
    with pytest.raises(ValueError, match="strictly increasing"):
        cubic_spline([0.0, 1.0, 1.0, 2.0], [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match="finite"):
        cubic_spline([0.0, 1.0, 2.0, 3.0], [1.0, np.nan, 3.0, 4.0])


def test_the_running_maximum_is_scipys_maximum_filter():
    rng = np.random.default_rng(0)
    for n, w in ((1, 1), (5, 3), (100, 1), (1000, 17), (50, 60)):
        for a in (rng.standard_normal(n), -rng.random(n) - 0.1):   # negative: the zeros outside count
            assert np.array_equal(_running_max(a, w), maximum_filter1d(a, 2 * w + 1, mode="constant")), (n, w)
