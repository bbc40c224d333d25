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


def test_a_fix_measures_the_scale_of_the_map_around_the_plates(target_world):
    """Landmarks at FAST corners of a rendered view (true positions from the depth pass) put in a map 6 % too
    large and 0.4 m off: the fix's plane gives the map's scale back, whatever its offset."""
    import cv2

    scn, world, renderer = target_world
    K = scn.camera
    T = Pose.from_yaw_pitch(np.array([2.4, -4.0, 1.5]), np.radians(90.0), 0.0)
    res = renderer.render(T, K)
    gray = _gray(renderer, T, K)
    loc = TargetLocator(world.target_survey(), K)
    fix = loc.locate(gray, T)
    assert fix is not None
    kp = cv2.FastFeatureDetector_create(30).detect(gray)
    px = np.array([k.pt for k in kp])
    depth = res.depth_m[px[:, 1].astype(int), px[:, 0].astype(int)]
    px, depth = px[np.isfinite(depth)], depth[np.isfinite(depth)]
    true_world = T.apply(K.unproject(px, depth))
    pivot, offset = np.array([0.0, -5.0, 0.0]), np.array([0.3, -0.2, 0.25])
    map_pts = pivot + 1.06 * (true_world - pivot) + offset
    T_map = Pose(T.R, pivot + 1.06 * (T.t - pivot) + offset)
    m = loc.map_scale(fix, T_map, map_pts, px)
    assert m is not None and m.n_points >= 12, m
    assert abs(m.ratio * 1.06 - 1.0) < 0.01
    exact = loc.map_scale(fix, T, true_world, px)
    assert exact is not None and abs(exact.ratio - 1.0) < 0.01
    assert loc.map_scale(fix, T_map, map_pts[:5], px[:5]) is None  # too few landmarks


def test_a_survey_a_few_centimetres_off_the_plane_is_still_solved_two_surfaces_are_not(target_world):
    """A 1 cm survey leaves a pair's corners up to ~3 cm off their common plane (seed 42's d2 pair: 2.1 cm, refused
    for the whole flight by a 2 cm limit); corners on no common plane are not solved together."""
    scn, world, renderer = target_world
    T = Pose.from_yaw_pitch(np.array([2.4, -4.0, 1.5]), np.radians(90.0), 0.0)
    gray = _gray(renderer, T, scn.camera)
    corners = {i: np.array(c, float) for i, c in world.target_survey().corners_m.items()}
    corners[1][2, 1] -= 0.025  # two corners of one plate measured 2.5 cm proud of the wall and 2.5 cm into it
    corners[1][3, 1] += 0.025
    both = np.vstack([corners[0], corners[1]]) - np.vstack([corners[0], corners[1]]).mean(axis=0)
    assert np.abs(both @ np.linalg.svd(both)[2][2]).max() > 0.025  # beyond the old 2 cm limit
    fix = TargetLocator(TargetSurvey(corners), scn.camera).locate(gray, T)
    assert fix is not None and np.linalg.norm(fix.T_world_cam.t - T.t) < 0.06
    corners[1][:2, 1] -= 0.3  # its top edge on another surface: no one plane through the pair
    assert TargetLocator(TargetSurvey(corners), scn.camera).locate(gray, T) is None


def test_the_drones_heading_steadies_a_facade_fix_along_the_wall_unless_it_is_far_off(target_world):
    """Facing a wall from 6 m, a pair's yaw trades against the camera's position along it; the drone's own heading
    (here 0.1 deg off) as a prior takes most of that error out. A heading 5 deg off is left out: the fix is then
    the markers' (and the tilt prior's) alone, to the digit."""
    from scipy.spatial.transform import Rotation

    scn, world, renderer = target_world
    survey = world.target_survey()
    plain = TargetLocator(survey, scn.camera)
    headed = TargetLocator(survey, scn.camera, TargetConfig(heading_prior_deg=0.3))
    rng = np.random.default_rng(4)
    along_plain, along_headed = [], []
    for k in range(8):
        T = Pose.from_yaw_pitch(np.array([rng.uniform(1.8, 3.0), rng.uniform(-6.4, -5.8), 1.5]),
                                np.radians(90.0 + rng.normal(0, 1.0)), np.radians(rng.uniform(-3, 3)))
        gray = _gray(renderer, T, scn.camera, seed=k)
        guess = Pose(Rotation.from_rotvec([0, 0, np.radians(0.1)]).as_matrix() @ T.R, T.t + rng.normal(0, 0.3, 3))
        a, b = plain.locate(gray, guess), headed.locate(gray, guess)
        assert a is not None and b is not None
        along_plain.append(abs(a.T_world_cam.t[0] - T.t[0]))
        along_headed.append(abs(b.T_world_cam.t[0] - T.t[0]))
        far = Pose(Rotation.from_rotvec([0, 0, np.radians(5.0)]).as_matrix() @ T.R, guess.t)
        c, d = plain.locate(gray, far), headed.locate(gray, far)
        assert np.array_equal(c.T_world_cam.t, d.T_world_cam.t)
    assert np.median(along_headed) < 0.5 * np.median(along_plain), (along_plain, along_headed)
    assert max(along_headed) < 0.04
    with pytest.raises(ConfigError):
        TargetConfig(heading_prior_deg=-1.0)
    with pytest.raises(ConfigError):
        TargetConfig(heading_gate_deg=0.0)
