import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose, look_at
from swarmscan.geometry.se3 import R_world_cam_from_yaw_pitch, camera_yaw_rad


def test_facing_front_facade_looks_along_plus_y_with_image_down_world_down():
    R = R_world_cam_from_yaw_pitch(np.pi / 2, 0.0)
    np.testing.assert_allclose(R[:, 2], [0, 1, 0], atol=1e-12)  # optical axis +y
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)  # image down is world down
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)  # image right is +x
    assert np.isclose(np.linalg.det(R), 1.0)


def test_nadir_image_top_points_along_heading():
    R = R_world_cam_from_yaw_pitch(0.3, -np.pi / 2)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(-R[:, 1], [np.cos(0.3), np.sin(0.3), 0], atol=1e-12)


@pytest.mark.parametrize("pitch", [0.0, -0.6, -np.pi / 2])
def test_camera_yaw_is_the_heading_at_any_pitch_straight_down_too(pitch):
    for yaw in (0.3, -2.9, 3.1):
        assert camera_yaw_rad(R_world_cam_from_yaw_pitch(yaw, pitch)) == pytest.approx(yaw, abs=1e-12)


@pytest.mark.parametrize("yaw,pitch,roll", [(0.1, 0.2, 0.0), (-2.5, -0.7, 0.05), (1.0, -1.2, -0.1)])
def test_yaw_pitch_roll_round_trip(yaw, pitch, roll):
    T = Pose.from_yaw_pitch(np.zeros(3), yaw, pitch, roll)
    np.testing.assert_allclose(T.yaw_pitch_roll(), (yaw, pitch, roll), atol=1e-9)


def test_pose_inverse_compose_and_quaternion():
    T = Pose.from_yaw_pitch(np.array([1.0, 2.0, 3.0]), 0.4, -0.3)
    np.testing.assert_allclose((T @ T.inverse()).matrix, np.eye(4), atol=1e-12)
    T2 = Pose.from_quat_xyzw(T.t, T.quat_xyzw)
    np.testing.assert_allclose(T2.matrix, T.matrix, atol=1e-12)


def test_look_at_centres_target():
    cam = CameraIntrinsics.from_fov(640, 480, np.radians(90))
    T = look_at(np.array([3.0, -5.0, 2.0]), np.array([1.0, 4.0, 6.0]))
    uv, z = cam.project(T.inverse().apply(np.array([[1.0, 4.0, 6.0]])))
    np.testing.assert_allclose(uv[0], [cam.cx, cam.cy], atol=1e-9)
    assert z[0] > 0


def test_pinhole_footprint_matches_design_note():
    cam = CameraIntrinsics.from_fov(640, 480, np.radians(90), np.radians(60))
    a, b = cam.footprint_m(10.0)
    assert a == pytest.approx(20.0)
    assert b == pytest.approx(11.547, abs=1e-3)
    uv = np.array([[10.0, 20.0], [600.0, 470.0]])
    uv2, _ = cam.project(cam.unproject(uv, 7.0))
    np.testing.assert_allclose(uv2, uv)


def test_bad_fov_is_config_error():
    with pytest.raises(ConfigError, match="inside"):
        CameraIntrinsics.from_fov(640, 480, np.radians(180))
