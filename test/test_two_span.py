"""Issue 14: two-span continuous decks (``BridgeParams.interior_supports_m``) against analytics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vbi_ros.params import BridgeParams
from vbi_ros.physics.beam import (
    assemble_beam,
    beam_frequencies_hz,
    deflection_at,
    static_deflection,
)


def test_two_equal_continuous_spans_have_the_frequencies_of_one_span_and_of_a_clamped_one():
    """Two equal spans L over a middle support: the first mode is each span's simply supported
    mode (antisymmetric, f = pi/(2 L^2) sqrt(EI/m)); the second (symmetric) is a propped
    cantilever's, (3.9266)^2 / (2 pi L^2) sqrt(EI/m)."""
    b = BridgeParams(span_m=40.0, n_elements=40, interior_supports_m=(20.0,))
    f = beam_frequencies_hz(assemble_beam(b))
    c = math.sqrt(b.flexural_rigidity_nm2 / b.mass_per_length_kgpm)
    assert f[0] == pytest.approx(math.pi / (2 * 20.0 ** 2) * c, rel=1e-4)
    assert f[1] == pytest.approx(3.92660 ** 2 / (2 * math.pi * 20.0 ** 2) * c, rel=1e-3)


def test_no_deflection_at_the_interior_support_and_the_classic_static_solution():
    """A point load P at the middle of one span of two equal spans: deflection under the load
    23 P L^3 / (1536 EI) (continuous beam tables), zero over the middle support."""
    L, P = 15.0, 1.0e5
    b = BridgeParams(span_m=2 * L, n_elements=30, interior_supports_m=(L,))
    m = assemble_beam(b)
    q = static_deflection(m, np.array([P]), np.array([L / 2]))
    assert -deflection_at(m, q, L / 2) == pytest.approx(23 * P * L ** 3 / (1536 * b.flexural_rigidity_nm2), rel=1e-3)
    assert abs(deflection_at(m, q, L)) < 1e-12
    assert deflection_at(m, q, 1.5 * L) > 0         # the other span lifts


def test_interior_support_off_a_node_is_refused():
    with pytest.raises(ValueError, match="interior_supports_m"):
        BridgeParams(span_m=30.0, n_elements=15, interior_supports_m=(15.5,)).validate()
