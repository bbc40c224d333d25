"""The camera's pose from surveyed targets: rendered ArUco pairs on the ``small`` building's front facade."""

from dataclasses import replace

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.geometry import Pose
from swarmscan.geometry.targets import TargetSurvey
from swarmscan.perception.targets import TargetConfig, TargetLocator, load_survey

_TARGETS = [{"id": 0, "center_m": [1.2, -0.02, 1.4], "facing": "-y", "size_m": 0.6},
            {"id": 1, "center_m": [3.6, -0.02, 1.4], "facing": "-y", "size_m": 0.6},
            {"id": 5, "center_m": [8.4, -0.02, 1.4], "facing": "-y", "size_m": 0.6}]


@pytest.fixture(scope="module")
def target_world():
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.scenario import load_scenario
    from swarmscan.sim.world import build_world

    scn = load_scenario("small")
    world = build_world(replace(scn.world_config(), targets=_TARGETS))
    renderer = make_renderer(world)
    yield scn, world, renderer
    renderer.close()


def _gray(renderer, T, intrinsics, seed=0):
    import cv2

    res = renderer.render(T, intrinsics)
    rgb = np.clip(res.rgb + np.random.default_rng(seed).normal(0, 3, res.rgb.shape), 0, 255).astype(np.uint8)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


@pytest.mark.parametrize("position, yaw_deg, pitch_deg", [
    ((2.4, -4.0, 1.5), 90.0, 0.0), ((1.5, -4.3, 2.5), 95.0, -8.0), ((3.2, -3.7, 1.0), 84.0, 5.0)])
def test_a_pair_in_view_gives_the_camera_to_centimetres(target_world, position, yaw_deg, pitch_deg):
    scn, world, renderer = target_world
    T = Pose.from_yaw_pitch(np.array(position), np.radians(yaw_deg), np.radians(pitch_deg))
    loc = TargetLocator(world.target_survey(), scn.camera)
    guess = Pose(T.R, T.t + np.array([0.4, -0.3, 0.2]))  # the drone's own estimate, off as a placement is
    fix = loc.locate(_gray(renderer, T, scn.camera), guess)
    assert fix is not None and set(fix.ids) == {0, 1}
    assert np.linalg.norm(fix.T_world_cam.t - T.t) < 0.06
    dR = fix.T_world_cam.R.T @ T.R
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 1.0


def test_one_marker_alone_is_not_trusted_and_nothing_is_searched_out_of_view(target_world):
    scn, world, renderer = target_world
    T = Pose.from_yaw_pitch(np.array([8.4, -4.0, 1.5]), np.radians(90.0), 0.0)  # only target 5 in view
    gray = _gray(renderer, T, scn.camera)
    assert TargetLocator(world.target_survey(), scn.camera).locate(gray, T) is None
    one = TargetLocator(world.target_survey(), scn.camera, TargetConfig(min_markers=1))
    fix = one.locate(gray, T)
    assert fix is not None and fix.ids == (5,)
    away = Pose.from_yaw_pitch(np.array([8.4, -4.0, 1.5]), np.radians(-90.0), 0.0)  # the estimate looks away
    assert one.in_view(away) == [] and one.locate(gray, away) is None


def test_bad_surveys_are_one_line_errors(tmp_path, target_world):
    scn, world, _ = target_world
    with pytest.raises(ConfigError, match="dictionary"):
        TargetLocator(TargetSurvey(world.target_survey().corners_m, "DICT_NOPE"), scn.camera)
    with pytest.raises(ConfigError, match="not found"):
        load_survey(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{targets: ")
    with pytest.raises(ConfigError, match="not JSON"):
        load_survey(tmp_path / "bad.json")
    with pytest.raises(ConfigError):
        TargetConfig(min_markers=0)
