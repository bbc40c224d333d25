"""Surveyed targets: their corners' order and facing, the survey's validation and its round trip."""

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.geometry.targets import TargetPlacement, TargetSurvey


def test_corners_run_clockwise_from_the_top_left_seen_from_the_front():
    t = TargetPlacement(3, (10.0, -0.02, 1.5), "-y", 0.8)
    c = t.corners_m()
    assert np.allclose(c[0], [9.6, -0.02, 1.9]) and np.allclose(c[2], [10.4, -0.02, 1.1])
    assert np.allclose(t.normal, [0, -1, 0])
    roof = TargetPlacement(4, (5.0, 5.0, 30.0), "+z", 1.0)
    assert np.allclose(roof.normal, [0, 0, 1])
    # seen from above (+z) with +y up in the image: top-left is at -x, +y
    assert np.allclose(roof.corners_m()[0], [4.5, 5.5, 30.0])
    for facing in ("+y", "-x", "+x"):
        t = TargetPlacement(0, (0, 0, 0), facing)
        c = t.corners_m()
        # the corners turn clockwise seen from the front: (right x down) points into the wall
        assert np.dot(np.cross(c[1] - c[0], c[3] - c[0]), t.normal) < 0


@pytest.mark.parametrize("bad", [
    {"id": 1, "center_m": [0, 0, 0], "facing": "up"},
    {"id": 1, "center_m": [0, 0], "facing": "-y"},
    {"id": 1, "center_m": [0, 0, 0], "facing": "-y", "size_m": -1},
    {"id": -2, "center_m": [0, 0, 0], "facing": "-y"},
    {"center_m": [0, 0, 0], "facing": "-y"},
    {"id": 1, "center_m": [0, 0, 0], "facing": "-y", "colour": "red"},
    "target 1",
])
def test_bad_placements_are_config_errors(bad):
    with pytest.raises(ConfigError):
        TargetPlacement.from_dict(bad)


def test_survey_round_trip_and_bad_surveys():
    t = TargetPlacement(7, (1.0, 2.0, 3.0), "+x", 0.5)
    s = TargetSurvey({7: t.corners_m()})
    back = TargetSurvey.from_dict(s.to_dict())
    assert np.allclose(back.corners_m[7], t.corners_m(), atol=1e-4) and back.dictionary == s.dictionary
    with pytest.raises(ConfigError, match="twice"):
        TargetSurvey.from_dict({"targets": [{"id": 1, "corners_m": t.corners_m().tolist()}] * 2})
    with pytest.raises(ConfigError, match="four"):
        TargetSurvey.from_dict({"targets": [{"id": 1, "corners_m": [[0, 0, 0]] * 3}]})
    with pytest.raises(ConfigError, match="3 cm"):
        TargetSurvey.from_dict({"targets": [{"id": 1, "corners_m": [[0, 0, 0]] * 4}]})
    with pytest.raises(ConfigError, match="list"):
        TargetSurvey.from_dict({"markers": []})
