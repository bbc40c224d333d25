"""The images serve vision: features match across views with the right relative pose; grazing views do not
alias into false corners. Frames carry the camera model's noise, exposure drift and vignetting."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmscan.errors import RenderError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim.camera_model import CameraEffects
from swarmscan.sim.world import WorldConfig, build_world

K = CameraIntrinsics.from_fov(640, 480, np.radians(90))


@pytest.fixture(scope="module")
def world():
    return build_world(WorldConfig(seed=0))


@pytest.fixture(scope="module")
def gl(world):
    from swarmscan.sim.render.gl import GLRenderer

    try:
        r = GLRenderer(world)
    except RenderError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no OpenGL: {exc}")
    yield r
    r.close()


def _gray(renderer, T, effects, t_s):
    return cv2.cvtColor(effects.apply(renderer.render(T, K).rgb, t_s), cv2.COLOR_RGB2GRAY)


def _relative_pose_errors(pts1, pts2, T1: Pose, T2: Pose):
    """Essential matrix + recoverPose on matched pixels; (inliers, rotation error deg, translation dir error deg)."""
    a, b = np.float64(pts1).reshape(-1, 2), np.float64(pts2).reshape(-1, 2)
    E, mask = cv2.findEssentialMat(a, b, K.K, method=cv2.RANSAC, prob=0.999, threshold=1.0)
    # OpenCV 5 drops points farther than 50 baselines unless distanceThresh is given by keyword.
    n, R, t, mask2, _ = cv2.recoverPose(E, a, b, K.K, distanceThresh=1000.0, mask=mask.copy())
    T_c2_c1 = T2.inverse() @ T1  # recoverPose: x2 = R x1 + t
    dR = R @ T_c2_c1.R.T
    rot_err = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    t_true = T_c2_c1.t / np.linalg.norm(T_c2_c1.t)
    t_err = np.degrees(np.arccos(np.clip(float(t.ravel() @ t_true), -1, 1)))
    return int(n), rot_err, t_err


def _pair():
    T1 = Pose.from_yaw_pitch(np.array([5.0, -5.0, 3.0]), np.radians(90), np.radians(-5))
    T2 = Pose.from_yaw_pitch(np.array([6.0, -5.0, 3.1]), np.radians(87), np.radians(-5))
    return T1, T2


def test_sift_matches_give_the_true_relative_pose(gl):
    T1, T2 = _pair()  # 1 m apart along the front facade at D = 5 m, 3 deg of yaw
    fx = CameraEffects(None, np.random.default_rng(1))
    g1, g2 = _gray(gl, T1, fx, 0.0), _gray(gl, T2, fx, 1.0)
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(g1, None)
    k2, d2 = sift.detectAndCompute(g2, None)
    good = [m for m, n in cv2.BFMatcher().knnMatch(d1, d2, k=2) if m.distance < 0.75 * n.distance]
    p1 = [k1[m.queryIdx].pt for m in good]
    p2 = [k2[m.trainIdx].pt for m in good]
    n, rot_err, t_err = _relative_pose_errors(p1, p2, T1, T2)
    assert n >= 300, f"only {n} verified SIFT matches"
    assert rot_err < 0.5 and t_err < 3.0, (rot_err, t_err)


def test_fast_klt_tracks_give_the_true_relative_pose(gl):
    """FAST corners tracked by pyramidal KLT (forward-backward checked) over the 1 m, as VO sees it at 5 fps."""
    T1, T2 = _pair()
    fx = CameraEffects(None, np.random.default_rng(2))
    steps = 5
    frames = []
    for i in range(steps + 1):
        s = i / steps
        T = Pose.from_yaw_pitch(T1.t * (1 - s) + T2.t * s, np.radians(90 - 3 * s), np.radians(-5))
        frames.append(_gray(gl, T, fx, 0.2 * i))
    kps = sorted(cv2.FastFeatureDetector_create(threshold=20).detect(frames[0]), key=lambda k: -k.response)[:1000]
    p0 = np.float32([k.pt for k in kps]).reshape(-1, 1, 2)
    p, alive = p0.copy(), np.ones(len(p0), bool)
    for a, b in zip(frames[:-1], frames[1:], strict=True):
        q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, winSize=(21, 21), maxLevel=3)
        qb, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, q, None, winSize=(21, 21), maxLevel=3)
        alive &= (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm(qb - p, axis=2).ravel() < 0.5)
        p = q
    n, rot_err, t_err = _relative_pose_errors(p0[alive], p[alive], T1, T2)
    assert n >= 300, f"only {n} verified FAST+KLT tracks"
    assert rot_err < 0.5 and t_err < 3.0, (rot_err, t_err)


def _grazing_consistency(renderer):
    """Share of FAST corners whose KLT track to a close second view lands within 1 px of where the true depth
    puts them: (all corners, corners on the front wall seen more than 70 deg off its normal)."""
    fx = CameraEffects(None, np.random.default_rng(3))
    T1 = Pose.from_yaw_pitch(np.array([-1.0, -2.0, 3.0]), np.radians(15), np.radians(-3))
    T2 = Pose.from_yaw_pitch(np.array([-0.8, -2.0, 3.05]), np.radians(15.5), np.radians(-3))
    r1 = renderer.render(T1, K)
    g1 = cv2.cvtColor(fx.apply(r1.rgb, 0.0), cv2.COLOR_RGB2GRAY)
    g2 = _gray(renderer, T2, fx, 0.2)
    kps = sorted(cv2.FastFeatureDetector_create(threshold=20).detect(g1), key=lambda k: -k.response)[:1000]
    p1 = np.float32([k.pt for k in kps])
    z = r1.depth_m[np.round(p1[:, 1]).astype(int), np.round(p1[:, 0]).astype(int)]
    seen = np.isfinite(z)
    X = T1.apply(K.unproject(p1, np.where(seen, z, 1.0)))
    expected, _ = K.project(T2.inverse().apply(X))
    p2, st, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1.reshape(-1, 1, 2), None, winSize=(21, 21), maxLevel=3)
    ok = np.linalg.norm(p2.reshape(-1, 2) - expected, axis=1) < 1.0
    tracked = seen & (st.ravel() == 1)
    ray = X - T1.t
    grazing = tracked & (np.abs(X[:, 1]) < 0.3) & (np.abs(ray[:, 1]) / np.linalg.norm(ray, axis=1) < np.cos(
        np.radians(70)))
    return ok[tracked].mean(), ok[grazing].mean(), int(grazing.sum())


def test_grazing_views_do_not_alias_into_false_corners(world, gl):
    from swarmscan.sim.render.gl import GLRenderer

    all_ok, grazing_ok, n_grazing = _grazing_consistency(gl)
    assert n_grazing > 100
    assert grazing_ok > 0.9, grazing_ok
    assert all_ok > 0.75, all_ok  # trilinear (the default) 0.78 here; anisotropic x16 0.83 (see make_renderer)
    # The check has teeth: without mipmaps the same views give many false corners.
    raw = GLRenderer(world, mipmaps=False)
    try:
        raw_all_ok, _, _ = _grazing_consistency(raw)
    finally:
        raw.close()
    assert raw_all_ok < all_ok - 0.05, (raw_all_ok, all_ok)
