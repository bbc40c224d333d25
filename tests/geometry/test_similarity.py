"""Weighted similarity between point sets."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.geometry import Rz, umeyama


def test_exact_similarity_is_recovered_with_and_without_weights():
    rng = np.random.default_rng(0)
    src = rng.normal(0, 5, (30, 3))
    R = Rz(0.7) @ np.array([[1, 0, 0], [0, np.cos(0.3), -np.sin(0.3)], [0, np.sin(0.3), np.cos(0.3)]])
    dst = 1.8 * src @ R.T + [1.0, -2.0, 3.0]
    for w in (None, rng.uniform(0.1, 5.0, 30)):
        s, R_est, t = umeyama(src, dst, weights=w)
        assert s == pytest.approx(1.8, abs=1e-9)
        assert np.allclose(R_est, R, atol=1e-9)
        assert np.allclose(t, [1.0, -2.0, 3.0], atol=1e-9)


def test_low_weights_keep_uncertain_points_from_moving_the_fit():
    rng = np.random.default_rng(1)
    src = rng.normal(0, 5, (40, 3))
    dst = src.copy()
    dst[30:] += [3.0, 0, 0]  # ten points far off, but known to be uncertain
    w = np.r_[np.full(30, 1.0), np.full(10, 1e-4)]
    _, _, t_w = umeyama(src, dst, with_scale=False, weights=w)
    _, _, t_u = umeyama(src, dst, with_scale=False)
    assert np.linalg.norm(t_w) < 0.01
    assert np.linalg.norm(t_u) > 0.5


def test_bad_weights_are_refused():
    src = np.zeros((3, 3)) + np.eye(3)
    with pytest.raises(ValueError):
        umeyama(src, src, weights=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError):
        umeyama(src, src, weights=np.zeros(3))
