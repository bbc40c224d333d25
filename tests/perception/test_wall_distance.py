import numpy as np

from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.perception.wall_distance import estimate_wall_distance

K = CameraIntrinsics.from_fov(640, 480, np.radians(90))


def _wall(rng, n, y, x_range=(-3, 3), z_range=(0, 4)):
    return np.c_[rng.uniform(*x_range, n), np.full(n, y), rng.uniform(*z_range, n)]


def test_distance_on_uneven_wall_rejects_background_and_sees_protrusions():
    rng = np.random.default_rng(0)
    cam = Pose.from_yaw_pitch(np.array([0.0, -4.0, 2.0]), np.pi / 2, 0.0)  # faces the wall y = 0
    wall = _wall(rng, 300, 0.0) + np.c_[np.zeros(300), 0.02 * rng.standard_normal(300), np.zeros(300)]
    pilasters = _wall(rng, 40, -0.25, (-0.3, 0.3))  # a 0.25 m protrusion
    background = _wall(rng, 60, 25.0, (-20, 20), (0, 15))  # seen through/past the wall
    strays = np.array([[0.1, -1.0, 2.0], [-0.2, -0.5, 2.1]])  # two wrong triangulations close by
    wd = estimate_wall_distance(np.vstack([wall, pilasters, background, strays]), cam, K)
    assert wd.ok
    assert abs(wd.distance_m - 4.0) < 0.1
    assert abs(wd.perpendicular_m - 4.0) < 0.15
    assert abs(abs(wd.normal_world[1]) - 1.0) < 0.05 and wd.normal_world[1] < 0  # towards the camera

    # a balcony 1 m out filling the view: the distance ahead shrinks (the drone must back off)
    balcony = _wall(rng, 400, -1.0, (-2, 2), (1, 3))
    wd2 = estimate_wall_distance(np.vstack([wall, balcony]), cam, K)
    assert abs(wd2.distance_m - 3.0) < 0.1


def test_no_estimate_without_points():
    cam = Pose.from_yaw_pitch(np.array([0.0, -4.0, 2.0]), np.pi / 2, 0.0)
    assert not estimate_wall_distance(np.zeros((0, 3)), cam, K).ok
    behind = np.array([[0.0, -8.0, 2.0]] * 20)
    assert not estimate_wall_distance(behind, cam, K).ok
