"""Rendering correctness: exact projection and depth, GL against the ray-cast oracle, orientation."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.errors import RenderError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim.render import make_renderer
from swarmscan.sim.render.raycast import RayCastRenderer
from swarmscan.sim.textures import TextureSpec
from swarmscan.sim.world import WorldConfig, WorldPart, build_world

PLAIN = WorldConfig(pilasters=False, balconies=False, neighbours=False, roof_units=0, ground_size_m=40.0)


def _add_marker(world):
    """A 4 x 4 m asymmetric marker just in front of the front facade: red top-left, blue bottom-right."""
    img = np.full((64, 64, 3), 255, np.uint8)
    img[:32, :32] = (255, 0, 0)
    img[32:, 32:] = (0, 0, 255)
    world.texture_specs["marker"] = TextureSpec("marker", 64, 64, (4.0, 4.0), 0)
    world._images["marker"] = img
    y = -0.02
    corners = np.array([[4, y, 5], [8, y, 5], [8, y, 1], [4, y, 1]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    normals = np.tile(np.float32([0, -1, 0]), (4, 1))
    world.parts.append(WorldPart("marker", corners, np.array([[0, 3, 2], [0, 2, 1]], np.int32), uv, normals,
                                 "marker", False))
    return world


@pytest.fixture(scope="module")
def plain_world():
    return _add_marker(build_world(PLAIN))


def _gl_or_skip(world):
    try:
        return make_renderer(world, "gl")
    except RenderError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no OpenGL: {exc}")


@pytest.fixture(scope="module")
def renderers(plain_world):
    gl = _gl_or_skip(plain_world)
    rc = RayCastRenderer(plain_world)
    yield {"gl": gl, "raycast": rc}
    gl.close()


def _analytic_facade_depth(T: Pose, K: CameraIntrinsics):
    """z-depth of every pixel's ray on the front wall plane y = 0 (inside the wall, NaN elsewhere)."""
    uu, vv = np.meshgrid(np.arange(K.width, dtype=float), np.arange(K.height, dtype=float))
    d_cam = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones_like(uu)], axis=-1)
    d = d_cam @ T.R.T
    s = -T.t[1] / d[..., 1]
    hit = T.t + d * s[..., None]
    inside = (hit[..., 0] > 0.1) & (hit[..., 0] < 11.9) & (hit[..., 2] > 0.1) & (hit[..., 2] < 5.9) & (s > 0)
    # Keep away from the marker (it stands 2 cm in front of the wall).
    marker = (hit[..., 0] > 3.8) & (hit[..., 0] < 8.2) & (hit[..., 2] > 0.8) & (hit[..., 2] < 5.2)
    return np.where(inside & ~marker, s, np.nan)


_K_OFFCENTRE = CameraIntrinsics(640, 480, 330.0, 335.0, 300.3, 250.7)
_K_1280 = CameraIntrinsics.from_fov(640, 480, np.radians(90)).scaled(2.0)


@pytest.mark.parametrize("backend,K", [("gl", _K_OFFCENTRE), ("gl", _K_1280), ("raycast", _K_OFFCENTRE)],
                         ids=["gl-640-offcentre", "gl-1280", "raycast-640-offcentre"])
def test_projection_is_exact_to_a_tenth_of_a_pixel(renderers, backend, K):
    """On an oblique wall depth changes fast across the image; a projection error of e pixels would show as
    a depth error of e x |grad z|. Measuring that bound proves known 3D points land within 0.1 px."""
    T = Pose.from_yaw_pitch(np.array([-1.0, -4.0, 2.5]), np.radians(55), np.radians(-8))
    z_true = _analytic_facade_depth(T, K)
    res = renderers[backend].render(T, K)
    gy, gx = np.gradient(z_true)
    grad = np.hypot(gx, gy)
    ok = np.isfinite(z_true) & np.isfinite(grad) & (grad > 2e-3)
    # Pixels next to the wall's outline may see the parapet or the ground: take the interior only.
    interior = ok & np.roll(ok, 2, 0) & np.roll(ok, -2, 0) & np.roll(ok, 2, 1) & np.roll(ok, -2, 1)
    assert interior.sum() > 0.2 * K.width * K.height
    err_px = np.abs(res.depth_m[interior] - z_true[interior]) / grad[interior]
    assert err_px.max() < 0.1, f"{backend}: projection error up to {err_px.max():.3f} px"
    assert np.median(np.abs(res.depth_m[interior] - z_true[interior])) < 1e-4


def test_gl_agrees_with_the_ray_cast_oracle_on_the_full_world():
    world = build_world(WorldConfig(seed=2))
    gl = _gl_or_skip(world)
    rc = RayCastRenderer(world)
    K = CameraIntrinsics.from_fov(640, 480, np.radians(90))
    views = [Pose.from_yaw_pitch(np.array([-3.0, -5.0, 4.0]), np.radians(60), np.radians(-15)),
             Pose.from_yaw_pitch(np.array([6.0, -4.0, 9.0]), np.radians(90), np.radians(-50))]
    try:
        for T in views:
            a, b = gl.render(T, K), rc.render(T, K)
            fa, fb = np.isfinite(a.depth_m), np.isfinite(b.depth_m)
            assert np.mean(fa == fb) > 0.995
            both = fa & fb
            close = np.abs(a.depth_m[both] - b.depth_m[both]) < 1e-3
            assert close.mean() > 0.99  # the rest are pixels on depth discontinuities
            assert np.median(np.abs(a.depth_m[both] - b.depth_m[both])) < 1e-4
            # Same texture, same light, same sky: colours agree up to the filtering difference.
            diff = np.abs(a.rgb.astype(int) - b.rgb.astype(int))
            assert diff.mean() < 10, f"mean colour difference {diff.mean():.1f}"
            assert np.median(diff) <= 6
    finally:
        gl.close()


@pytest.mark.parametrize("backend", ["gl", "raycast"])
def test_image_is_not_mirrored_or_upside_down(renderers, backend):
    K = CameraIntrinsics.from_fov(640, 480, np.radians(90))
    T = Pose.from_yaw_pitch(np.array([6.0, -5.0, 3.0]), np.pi / 2, 0.0)  # facing the front facade
    res = renderers[backend].render(T, K)
    red_uv, _ = K.project(T.inverse().apply(np.array([[5.0, -0.02, 4.0]])))
    blue_uv, _ = K.project(T.inverse().apply(np.array([[7.0, -0.02, 2.0]])))
    ru, rv = np.round(red_uv[0]).astype(int)
    bu, bv = np.round(blue_uv[0]).astype(int)
    # World x grows to the image right, world z up the image: red is upper-left, blue lower-right.
    assert ru < K.width / 2 < bu and rv < K.height / 2 < bv
    r = res.rgb[rv - 3:rv + 4, ru - 3:ru + 4].reshape(-1, 3).mean(axis=0)
    b = res.rgb[bv - 3:bv + 4, bu - 3:bu + 4].reshape(-1, 3).mean(axis=0)
    assert r[0] > 150 and r[1] < 60 and r[2] < 60, r
    assert b[2] > 150 and b[0] < 60 and b[1] < 60, b
    # Sky above (blue-ish, infinitely far), ground below (finite).
    top = res.rgb[:5].reshape(-1, 3).mean(axis=0)
    assert np.isinf(res.depth_m[0]).all() and top[2] > top[0]
    assert np.isfinite(res.depth_m[-1]).all()


def test_one_renderer_serves_many_cameras(renderers):
    gl = renderers["gl"]
    K1 = CameraIntrinsics.from_fov(640, 480, np.radians(90))
    K2 = K1.scaled(2.0)
    T1 = Pose.from_yaw_pitch(np.array([6.0, -5.0, 3.0]), np.pi / 2, 0.0)
    T2 = Pose.from_yaw_pitch(np.array([-4.0, 4.0, 3.0]), 0.0, -0.2)
    a = gl.render(T1, K1)
    b = gl.render(T2, K2)
    c = gl.render(T1, K1)
    assert b.rgb.shape == (960, 1280, 3) and b.depth_m.shape == (960, 1280)
    assert np.array_equal(a.rgb, c.rgb) and np.array_equal(a.depth_m, c.depth_m)
    assert a.rgb.dtype == np.uint8 and a.depth_m.dtype == np.float32


def test_make_renderer_backends(plain_world):
    with pytest.raises(RenderError, match="unknown renderer backend"):
        make_renderer(plain_world, "vulkan")
    assert make_renderer(plain_world, "raycast").name == "raycast"
    r = make_renderer(plain_world, "auto")
    assert r.name in ("gl", "raycast")
    r.close()


def test_missing_egl_falls_back_to_the_ray_caster_with_a_clear_message(plain_world, monkeypatch, caplog):
    import moderngl

    def no_egl(*args, **kwargs):
        raise Exception("libEGL.so.1: cannot open shared object file: No such file or directory")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(RenderError, match="libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri"):
        make_renderer(plain_world, "gl")
    with caplog.at_level("WARNING"):
        r = make_renderer(plain_world, "auto")
    assert r.name == "raycast"
    assert any("ray caster" in rec.getMessage() and "libegl1" in rec.getMessage() for rec in caplog.records)


def test_sun_shadows_agree_between_gl_and_the_oracle():
    """The building's shadow: same pixels shadowed in GL (shadow map) and in the ray caster
    (exact shadow rays), at the brightness ratio the light model predicts."""
    import dataclasses

    cfg = dataclasses.replace(PLAIN, seed=3)
    lit_world = build_world(dataclasses.replace(cfg, shadows=False))
    world = build_world(cfg)
    K = CameraIntrinsics.from_fov(320, 240, np.radians(90))
    T = Pose.from_yaw_pitch(np.array([20.0, 16.0, 9.0]), np.radians(-135), np.radians(-40))  # behind-right
    gl, gl_lit = _gl_or_skip(world), _gl_or_skip(lit_world)
    try:
        a, a_lit = gl.render(T, K), gl_lit.render(T, K)
    finally:
        gl.close()
        gl_lit.close()
    b = RayCastRenderer(world).render(T, K)
    b_lit = RayCastRenderer(lit_world).render(T, K)
    ground = np.isfinite(a.depth_m)  # everything but the sky
    ratio_gl = (a.rgb.astype(float).sum(axis=2) + 1) / (a_lit.rgb.astype(float).sum(axis=2) + 1)
    ratio_rc = (b.rgb.astype(float).sum(axis=2) + 1) / (b_lit.rgb.astype(float).sum(axis=2) + 1)
    shadow_gl, shadow_rc = ratio_gl < 0.8, ratio_rc < 0.8
    assert 0.05 < shadow_rc[ground].mean() < 0.9
    assert np.mean(shadow_gl[ground] == shadow_rc[ground]) > 0.97
    # Shadowed ground keeps the ambient share only: 0.55 / (0.55 + 0.55 sin(50 deg)) = 0.566.
    assert np.median(ratio_rc[shadow_rc & ground]) == pytest.approx(0.566, abs=0.03)


def test_a_nadir_camera_just_inside_a_walls_plane_renders(tmp_path):
    """This pose (a drone over the roof edge, 3 cm inside the right wall's plane) hung llvmpipe's anisotropic
    sampler for good; the default renderer must return. Run in a child process so a hang fails fast."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import numpy as np
        from swarmscan.geometry import Pose
        from swarmscan.sim.render import make_renderer
        from swarmscan.sim.scenario import load_scenario
        from swarmscan.sim.world import build_world
        sc = load_scenario("small")
        r = make_renderer(build_world(sc.world_config()), "auto")
        R = np.array([[1.0, 0.00716, 0.0], [0.00716, -1.0, 0.00143], [0.0, -0.00143, -1.0]])
        R = np.linalg.qr(R)[0] * np.sign(np.diag(np.linalg.qr(R)[1]))
        out = r.render(Pose(R, np.array([11.9694, 1.0697, 10.5905])), sc.camera)
        assert out.rgb.std() > 1.0
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]
