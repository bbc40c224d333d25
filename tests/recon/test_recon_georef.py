"""The model put on the surveyed targets (recon/georef.py): triangulation, the similarity to the survey, and the
stage on rendered images of markers (a model off the world put back on them)."""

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


@pytest.fixture(scope="module")
def rendered_facade(tmp_path_factory):
    """Eight rendered views of the `small` front facade with three markers on it, and the survey handed over."""
    import cv2

    from swarmscan.geometry import CameraIntrinsics
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.scenario import load_scenario
    from swarmscan.sim.world import build_world

    world = build_world(load_scenario("small-targets").world_config())
    renderer = make_renderer(world)
    K = CameraIntrinsics.from_fov(640, 480, np.radians(75.0))
    root = tmp_path_factory.mktemp("georef_images")
    truth = {}
    for k, (x, z) in enumerate([(x, z) for z in (1.8, 2.8) for x in (0.6, 1.8, 3.0, 4.2)]):
        T_world_cam = Pose.from_yaw_pitch([x, -4.5, z], np.pi / 2, 0.0)
        name = f"d0/{k:06d}.jpg"
        (root / "d0").mkdir(exist_ok=True)
        cv2.imwrite(str(root / name), cv2.cvtColor(renderer.render(T_world_cam, K).rgb, cv2.COLOR_RGB2BGR))
        truth[name] = T_world_cam
    return {"root": root, "truth": truth, "K": K, "survey": world.target_survey()}


def _model_off_the_world(facade, out_dir, s, R, t):
    """A COLMAP model of the rendered views whose frame is off the world's: world = s R model + t."""
    import pycolmap

    K = facade["K"]
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(camera_id=1, model="PINHOLE", width=K.width, height=K.height,
                                                    params=[K.fx, K.fy, K.cx, K.cy]))
    for i, (name, T) in enumerate(sorted(facade["truth"].items())):
        R_cam_model = T.R.T @ R
        c_model = R.T @ (T.t - t) / s
        rec.add_image_with_trivial_frame(pycolmap.Image(name=name, keypoints=np.zeros((0, 2)), camera_id=1,
                                                        image_id=i + 1),
                                         pycolmap.Rigid3d(pycolmap.Rotation3d(R_cam_model), -R_cam_model @ c_model))
    out_dir.mkdir(parents=True)
    rec.write(str(out_dir))
    return out_dir


def test_a_model_off_the_world_is_put_back_on_the_markers_found_in_its_rendered_images(rendered_facade, tmp_path):
    """What the stage does on a flight's images: detect, triangulate with the model's cameras, fit, write back."""
    import pycolmap

    from swarmscan.recon.georef import georeference_model

    s, R, t = 0.97, Rotation.from_euler("zx", [2.0, 0.5], degrees=True).as_matrix(), np.array([0.4, -0.3, 0.2])
    model = _model_off_the_world(rendered_facade, tmp_path / "model", s, R, t)
    result = georeference_model(model, rendered_facade["root"], rendered_facade["survey"], GeorefConfig())
    assert result.applied and result.reason == ""
    assert result.markers == 3 and result.corners >= 10
    assert result.scale == pytest.approx(s, rel=0.005)
    assert result.residual_median_m < 0.03  # the survey's own noise is 1 cm a coordinate
    back = pycolmap.Reconstruction(str(model))
    off = [np.linalg.norm(im.projection_center() - rendered_facade["truth"][im.name].t) for im in back.images.values()]
    assert len(off) == 8 and max(off) < 0.05, off  # 0.4-0.6 m and 3 % before


def test_a_model_that_sees_fewer_markers_than_asked_for_is_left_as_it_was(rendered_facade, tmp_path):
    from swarmscan.recon.georef import georeference_model

    model = _model_off_the_world(rendered_facade, tmp_path / "model", 1.02, np.eye(3), np.array([0.3, 0.0, 0.0]))
    before = {p.name: p.read_bytes() for p in model.iterdir()}
    result = georeference_model(model, rendered_facade["root"], rendered_facade["survey"], GeorefConfig(min_markers=4))
    assert not result.applied and result.reason == "3 markers triangulated (needs 4)"
    assert {p.name: p.read_bytes() for p in model.iterdir()} == before
