import numpy as np

from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.perception.landmarks import LandmarkStore, retriangulate

K = CameraIntrinsics(width=640, height=480, fx=320.0, fy=320.0, cx=320.0, cy=240.0)


def _facing_wall(x_m: float) -> Pose:
    """A level camera at (x, -6.6, 10) facing the wall y = 0 (the paper facade's distance)."""
    return Pose.from_yaw_pitch(np.array([x_m, -6.6, 10.0]), np.pi / 2, 0.0)


def test_a_landmark_tracked_on_is_placed_again_from_the_longer_baseline():
    """Created from keyframes 0.6 m apart with its depth 4 % off (the pair's relative pose off by a centimetre),
    the point seen again 3 m along the row is placed from its creation ray and the new view: to a millimetre;
    one seen from a view with hardly more parallax is left alone."""
    truth = np.array([[1.5, 0.0, 10.4], [2.0, 0.0, 9.1], [0.9, 0.0, 11.0]])
    T0 = _facing_wall(0.0)
    store = LandmarkStore()
    off = T0.t + 1.04 * (truth - T0.t)  # along the creating rays: 4 % too deep
    parallax0 = np.radians([5.0, 5.0, 5.0])
    ids = store.add(off, np.zeros((3, 3), np.uint8), np.zeros((3, 15, 15), np.uint8), T0, 0.0, parallax0)
    T1 = _facing_wall(3.0)
    px, _ = K.project(T1.inverse().apply(truth))
    moved = retriangulate(store, ids, T1, px, K, min_gain=1.5, max_error_px=1.5)
    assert moved == 3
    assert np.abs(store.xyz[ids] - truth).max() < 1e-3
    assert np.all(store.parallax_rad[ids] > 3 * parallax0)

    store2 = LandmarkStore()
    ids2 = store2.add(off, np.zeros((3, 3), np.uint8), np.zeros((3, 15, 15), np.uint8), T0, 0.0, parallax0)
    T_near = _facing_wall(0.6)  # 0.6 m along: ~5 deg from the creation ray, not 1.5 times the 5 deg it had
    px2, _ = K.project(T_near.inverse().apply(truth))
    assert retriangulate(store2, ids2, T_near, px2, K, min_gain=1.5, max_error_px=1.5) == 0
    assert np.array_equal(store2.xyz[ids2], off)


def test_a_pixel_that_does_not_fit_the_creation_ray_moves_nothing():
    """A wrong track (the pixel now of another brick) meets the creation ray far from it in either image."""
    truth = np.array([[1.5, 0.0, 10.4]])
    T0 = _facing_wall(0.0)
    store = LandmarkStore()
    ids = store.add(truth.copy(), np.zeros((1, 3), np.uint8), np.zeros((1, 15, 15), np.uint8), T0, 0.0,
                    np.radians([5.0]))
    T1 = _facing_wall(3.0)
    px, _ = K.project(T1.inverse().apply(truth))
    assert retriangulate(store, ids, T1, px + np.array([[0.0, 12.0]]), K, 1.5, 1.5) == 0
    assert np.array_equal(store.xyz[ids], truth)


def test_a_moved_landmark_is_placed_again_in_the_moved_frame():
    """An anchor or heading fix moves the map: the creation rays move with it, so re-triangulating afterwards
    lands where the moved point is, not back in the old frame."""
    from swarmscan.geometry import Rz

    truth = np.array([[1.5, 0.0, 10.4]])
    T0 = _facing_wall(0.0)
    store = LandmarkStore()
    ids = store.add(truth.copy(), np.zeros((1, 3), np.uint8), np.zeros((1, 15, 15), np.uint8), T0, 0.0,
                    np.radians([5.0]))
    delta = Pose(Rz(np.radians(2.0)), np.array([0.3, -0.2, 0.1]))
    store.move(ids, delta)
    moved = delta.apply(truth)
    T1 = delta @ _facing_wall(3.0)  # the camera seen in the moved frame
    px, _ = K.project(T1.inverse().apply(moved))
    assert retriangulate(store, ids, T1, px, K, 1.5, 1.5) == 1
    assert np.abs(store.xyz[ids] - moved).max() < 1e-6
