"""Camera model: lens distortion by remapping, sensor noise statistics, exposure drift, vignetting."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim import camera_model as cm
from swarmscan.sim.world import WorldConfig, build_world


def test_distortion_remap_puts_points_where_opencv_projects_them():
    """A distorted render must show a 3D point exactly where cv2.projectPoints (with distortion) puts it."""
    from swarmscan.sim.render.raycast import RayCastRenderer

    world = build_world(WorldConfig(neighbours=False, pilasters=False, balconies=False, ground_size_m=30.0))
    base = CameraIntrinsics.from_fov(320, 240, np.radians(90))
    K = CameraIntrinsics(320, 240, base.fx, base.fy, base.cx, base.cy, (-0.25, 0.07, 0.001, -0.001, 0.0))
    T = Pose.from_yaw_pitch(np.array([-1.0, -4.0, 2.5]), np.radians(60), np.radians(-5))
    r = RayCastRenderer(world)
    res = cm.render_camera(r, T, K)
    assert res.rgb.shape == (240, 320, 3) and res.depth_m.shape == (240, 320)
    remap = cm.distortion_remap(K)
    assert remap.render_intrinsics.width > 320  # barrel distortion sees beyond the pinhole's edge
    # Points on the front wall: their true depth must be what the distorted depth image shows at the projection.
    rng = np.random.default_rng(0)
    X = np.stack([rng.uniform(1, 11, 200), np.zeros(200), rng.uniform(0.5, 5.5, 200)], axis=1)
    Xc = T.inverse().apply(X)
    uv, _ = cv2.projectPoints(Xc, np.zeros(3), np.zeros(3), K.K, K.dist_coeffs)
    uv = uv.reshape(-1, 2)
    inside = (uv[:, 0] > 2) & (uv[:, 0] < 317) & (uv[:, 1] > 2) & (uv[:, 1] < 237)
    assert inside.sum() > 50
    ui, vi = np.round(uv[inside]).astype(int).T
    z_img = res.depth_m[vi, ui]
    z_true = Xc[inside, 2]
    # Rounding to the pixel grid moves at most half a pixel: depth changes by less than |grad z| * 0.71 px.
    with np.errstate(invalid="ignore"):  # inf - inf next to the sky
        gy, gx = np.gradient(res.depth_m)
    bound = 0.75 * np.hypot(gx, gy)[vi, ui] + 1e-3
    good = np.abs(z_img - z_true) <= bound
    assert good.mean() > 0.95  # the rest sit on pilaster/balcony/parapet edges of the depth image


def test_too_strong_distortion_is_a_config_error():
    base = CameraIntrinsics.from_fov(64, 48, np.radians(90))
    K = CameraIntrinsics(64, 48, base.fx, base.fy, base.cx, base.cy, (-0.9, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ConfigError):
        cm.DistortionRemap(K)


def test_noise_statistics_follow_read_and_shot_noise():
    rng = np.random.default_rng(0)
    for level in (20, 200):
        img = np.full((200, 200, 3), level, np.uint8)
        out = cm.add_noise(img, rng, read_noise_dn=2.0, shot_noise_gain=0.1).astype(float)
        expected = np.sqrt(2.0**2 + 0.1 * level)
        assert out.mean() == pytest.approx(level, abs=0.1)
        assert out.std() == pytest.approx(expected, rel=0.08)


def test_exposure_drift_is_slow_bounded_and_seeded():
    cfg = cm.CameraEffectsConfig(exposure_sigma=0.1, exposure_tau_s=5.0)
    a = cm.ExposureDrift(cfg, np.random.default_rng(7))
    b = cm.ExposureDrift(cfg, np.random.default_rng(7))
    ts = np.arange(0, 2000, 0.2)
    ga = np.array([a.gain_at(t) for t in ts])
    gb = np.array([b.gain_at(t) for t in ts])
    assert np.array_equal(ga, gb)
    lg = np.log(ga)
    assert np.std(lg) == pytest.approx(0.1, rel=0.25)
    # Slow: consecutive frames 0.2 s apart differ far less than the long-run spread.
    assert np.std(np.diff(lg)) < 0.3 * np.std(lg)
    c = cm.ExposureDrift(cfg, np.random.default_rng(8))
    assert not np.allclose([c.gain_at(t) for t in ts[:50]], ga[:50])


def test_vignetting_and_exposure_apply():
    img = np.full((48, 64, 3), 200, np.uint8)
    v = cm.vignette(img, 0.2)
    assert v[24, 32, 0] >= 199 and v[0, 0, 0] < 170
    assert cm.apply_exposure(img, 1.5)[0, 0, 0] == 255 and cm.apply_exposure(img, 0.5)[0, 0, 0] == 100
    fx = cm.CameraEffects(cm.CameraEffectsConfig(), np.random.default_rng(0))
    out = fx.apply(img, 0.0)
    assert out.shape == img.shape and out.dtype == np.uint8 and not np.array_equal(out, img)
    with pytest.raises(ConfigError):
        cm.CameraEffectsConfig.from_dict({"grain": 1})


def test_camera_effects_noise_level_and_fast_normal():
    x = cm.fast_normal(np.random.default_rng(0), (400_000,))
    assert abs(x.mean()) < 0.01 and x.std() == pytest.approx(1.0, abs=0.01)
    assert np.mean(np.abs(x) < 1.0) == pytest.approx(0.6827, abs=0.02)  # Irwin-Hall n=4: 0.668
    assert np.mean(np.abs(x) < 2.0) == pytest.approx(0.9545, abs=0.01)
    cfg = cm.CameraEffectsConfig(read_noise_dn=2.0, shot_noise_gain=0.1, exposure_sigma=0.0, vignetting=0.0)
    fx = cm.CameraEffects(cfg, np.random.default_rng(1))
    img = np.full((200, 200, 3), 120, np.uint8)
    out = fx.apply(img, 0.0).astype(float)
    assert out.mean() == pytest.approx(120, abs=0.1)
    assert out.std() == pytest.approx(np.sqrt(4.0 + 12.0), rel=0.08)
    again = cm.CameraEffects(cfg, np.random.default_rng(1)).apply(img, 0.0)
    assert np.array_equal(again, out.astype(np.uint8))
