import numpy as np

from swarmscan.geometry import Box3


def test_gap_between_boxes_is_zero_when_they_touch_and_euclidean_otherwise():
    a = Box3([0, 0, 0], [1, 1, 1])
    assert a.gap(Box3([1, 0, 0], [2, 1, 1])) == 0.0  # touching
    assert a.gap(Box3([0.5, 0.5, 0.5], [3, 3, 3])) == 0.0  # overlapping
    assert a.gap(Box3([3, 0, 0], [4, 1, 1])) == 2.0
    assert np.isclose(a.gap(Box3([4, 5, 0], [5, 6, 1])), 5.0)  # 3 along x, 4 along y
    assert Box3([4, 5, 0], [5, 6, 1]).gap(a) == a.gap(Box3([4, 5, 0], [5, 6, 1]))
