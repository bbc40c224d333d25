"""The model put on the surveyed targets (recon/georef.py): triangulation and the similarity to the survey."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from swarmscan.errors import ConfigError
from swarmscan.geometry import Pose
from swarmscan.recon.config import GeorefConfig
from swarmscan.recon.georef import fit_to_survey, triangulate


def _plate(centre, facing_y=True, size=0.8):
    h = size / 2
    if facing_y:
        return np.array(centre) + np.array([[-h, 0, h], [h, 0, h], [h, 0, -h], [-h, 0, -h]])
    return np.array(centre) + np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])


SURVEY = {0: _plate([7.2, 0, 1.6]), 1: _plate([9.6, 0, 1.6]), 6: _plate([7.2, 18, 30], False),
          7: _plate([10.2, 18, 30], False), 12: _plate([7.2, 40, 1.6])}


def _in_model(s, R, t):
    """The survey's corners as a model that is world = s R model + t would hold them."""
    return {(i, c): R.T @ (p - t) / s for i, pts in SURVEY.items() for c, p in enumerate(pts)}


def test_a_corner_seen_from_two_cameras_is_triangulated():
    X = np.array([1.0, 2.0, 8.0])
    views = []
    for cx in (0.0, 1.5, -1.0):
        T_world_cam = Pose(np.eye(3), [cx, 0.0, 0.0])
        P = T_world_cam.inverse().matrix[:3]
        pc = P[:, :3] @ X + P[:, 3]
        views.append((pc[:2] / pc[2], P))
    assert np.allclose(triangulate(views), X, atol=1e-9)


def test_the_similarity_to_the_survey_is_recovered_and_a_wrong_corner_left_out():
    s, R, t = 1.012, Rotation.from_euler("z", 0.7, degrees=True).as_matrix(), np.array([0.3, -0.2, 0.1])
    pts = _in_model(s, R, t)
    rng = np.random.default_rng(0)
    pts = {k: v + 0.01 * rng.standard_normal(3) for k, v in pts.items()}
    pts[(7, 2)] = pts[(7, 2)] + [0.0, 0.0, 1.0]  # a corner triangulated wrongly
    sim, reason, info = fit_to_survey(pts, SURVEY, GeorefConfig())
    assert sim is not None and reason == ""
    s_, R_, t_ = sim
    assert s_ == pytest.approx(s, abs=1e-3) and np.allclose(R_, R, atol=1e-3) and np.allclose(t_, t, atol=0.02)
    assert info["corners"] == 19 and info["residual_median_m"] < 0.02 and info["markers"] == 5


def test_too_few_markers_or_markers_on_one_line_are_not_used():
    pts = _in_model(1.0, np.eye(3), np.zeros(3))
    two = {k: v for k, v in pts.items() if k[0] in (0, 1)}
    sim, reason, _ = fit_to_survey(two, SURVEY, GeorefConfig())
    assert sim is None and "2 markers" in reason
    line = {(i, c): v for (i, c), v in pts.items() if i in (0, 1)}
    survey = dict(SURVEY)
    survey[2] = _plate([12.0, 0, 1.6])  # three plates side by side at one height: rotation about their line free
    line.update({(2, c): p for c, p in enumerate(survey[2])})
    sim, reason, _ = fit_to_survey(line, survey, GeorefConfig())
    assert sim is None and "one line" in reason
    moved = {k: v + ([0.5, 0, 0] if k[0] == 1 else 0) for k, v in pts.items()}  # one plate not where surveyed
    sim, _, info = fit_to_survey(moved, SURVEY, GeorefConfig(max_residual_m=0.05))
    assert sim is not None and info["corners"] == 16 and info["residual_median_m"] < 1e-6  # its corners left out
    rng = np.random.default_rng(1)
    loose = {k: v + 0.1 * rng.standard_normal(3) for k, v in pts.items()}  # a model that does not fit the survey
    sim, reason, _ = fit_to_survey(loose, SURVEY, GeorefConfig(max_residual_m=0.05))
    assert sim is None and "from the survey" in reason


def test_bad_settings_are_config_errors():
    with pytest.raises(ConfigError, match="min_views"):
        GeorefConfig(min_views=1)
    with pytest.raises(ConfigError, match="max_residual_m"):
        GeorefConfig(max_residual_m=0)
