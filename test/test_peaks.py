import numpy as np

from vbi_ros.dsp.peaks import parabolic_offset


def test_vertex_of_a_sampled_parabola_is_recovered():
    x = np.arange(7.0)
    for vertex in (3.0, 3.3, 2.6):
        y = -(x - vertex) ** 2 + 5.0
        i = int(np.argmax(y))
        assert abs(i + parabolic_offset(y, i) - vertex) < 1e-12


def test_ends_and_flat_or_upward_points_give_no_offset():
    assert parabolic_offset(np.array([3.0, 2.0, 1.0]), 0) == 0.0
    assert parabolic_offset(np.array([1.0, 1.0, 1.0]), 1) == 0.0
    assert parabolic_offset(np.array([2.0, 1.0, 2.0]), 1) == 0.0
