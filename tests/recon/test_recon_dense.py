"""Dense stage pieces on synthetic views of a textured wall: SGBM depth, the disparity range, the
multi-view consistency check, partner selection by covisibility. Fast: images are warped, not rendered."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.recon.config import DenseConfig
from swarmscan.recon.dense import (
    PairDisparity,
    View,
    consistent_points,
    pair_points,
    select_stereo_pairs,
    stereo_pair_disparity,
)

K = CameraIntrinsics.from_fov(320, 240, np.radians(90))
DEPTH = 4.0  # the wall is the plane y = 0, cameras at y = -4 look along +y
TEX_M_PER_PX = 0.01
TEX_ORIGIN = (-6.0, 4.0)  # (x, z) of texture pixel (0, 0)


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    import cv2

    rng = np.random.default_rng(0)
    noise = rng.uniform(0, 255, (800, 1500)).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), 1.5)
    tex = (tex - tex.mean()) * 4 + 128
    return np.repeat(np.clip(tex, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


def wall_view(x: float, texture: np.ndarray, depth_range=(3.8, 4.0, 4.2),
              K: CameraIntrinsics = K) -> tuple[View, np.ndarray]:
    """A camera at (x, -4, 1.5) facing the wall, and its image (the texture warped by the plane homography)."""
    import cv2

    T = Pose.from_yaw_pitch([x, -DEPTH, 1.5], np.pi / 2, 0.0)
    # texture pixel (tu, tv, 1) -> world (x0 + s tu, 0, z0 - s tv)
    M = np.array([[TEX_M_PER_PX, 0, TEX_ORIGIN[0]], [0, 0, 0], [0, -TEX_M_PER_PX, TEX_ORIGIN[1]]])
    R_cw = T.R.T
    H = K.K @ (R_cw @ M + (-R_cw @ T.t)[:, None] * np.array([[0, 0, 1.0]]))
    img = cv2.warpPerspective(texture, H, (K.width, K.height), flags=cv2.INTER_LINEAR)
    return View(f"x{x}", Path("unused"), K, T, depth_range), img


def wall_error(pts: np.ndarray) -> np.ndarray:
    """Distance of points to the wall plane."""
    return np.abs(pts[:, 1])


def test_sgbm_pair_measures_the_wall(texture):
    (vi, a), (vj, b) = wall_view(0.0, texture), wall_view(1.2, texture)
    pd, colors = stereo_pair_disparity(vi, vj, DenseConfig(), a, b)
    pts, cols, normals = pair_points(pd, colors, with_normals=True)
    assert len(pts) > 5000
    assert np.median(wall_error(pts)) < 0.01
    good = np.isfinite(normals[:, 0])
    assert good.mean() > 0.8 and np.median(normals[good, 1]) < -0.98  # facing the cameras (-y)


def test_wide_range_keeps_the_near_surface(texture):
    # Far outliers in the sparse depths (95th percentile 50 m) and a baseline as long as the depth: the needed
    # search is deeper than max_disparities; it must be cut at the far end, not at the wall.
    far = (3.0, 4.0, 50.0)
    big = CameraIntrinsics.from_fov(640, 480, np.radians(90))  # the wall at 320 px of disparity, the search 20-276
    (vi, a), (vj, b) = wall_view(0.0, texture, far, big), wall_view(4.0, texture, far, big)
    pd, colors = stereo_pair_disparity(vi, vj, DenseConfig(), a, b)
    pts, _ = pair_points(pd, colors)
    assert len(pts) > 2000
    assert np.median(wall_error(pts)) < 0.01


def test_consistency_keeps_agreeing_pairs_and_drops_a_wrong_one(texture):
    views = [wall_view(x, texture) for x in (0.0, 0.8, 1.6)]
    cfg = DenseConfig()
    maps, pts = [], []
    for i, j in ((0, 1), (1, 2), (0, 2)):
        pd, colors = stereo_pair_disparity(views[i][0], views[j][0], cfg, views[i][1], views[j][1])
        maps.append(pd)
        pts.append(pair_points(pd, colors)[0])
    # a fourth "pair" that matched everything 6 px off: a consistent but wrong surface ~0.5 m in front of the wall
    bad = PairDisparity(maps[0].R_rect_world, maps[0].centre, maps[0].f, maps[0].cx, maps[0].cy,
                        maps[0].baseline_m, maps[0].stride,
                        np.where(maps[0].disp16 > 0, maps[0].disp16 + 6 * 16, -1).astype(np.int16))
    maps.append(bad)
    pts.append(pair_points(bad, np.zeros(bad.disp16.shape + (3,), np.uint8))[0])
    out = consistent_points(maps, pts, cfg)
    for k in range(3):
        keep, refined = out[k]
        assert keep.mean() > 0.5
        assert np.median(wall_error(refined[keep])) <= np.median(wall_error(pts[k][keep])) + 1e-4
        assert np.percentile(wall_error(refined[keep]), 90) < 0.03
    assert out[3][0].mean() < 0.02  # nobody confirms the wrong surface


def test_partners_cover_both_sides_of_the_reference():
    # reference at x = 0; two near-duplicate partners on its left, one a little farther on its right
    xs = [0.0, -0.6, -0.7, 0.8]
    ids = np.arange(-40, 41)  # sparse points every 10 cm on the wall, x = id / 10
    views = []
    for x in xs:
        seen = ids[np.abs(ids / 10.0 - x) <= DEPTH]  # 90 deg field of view
        views.append(View(f"x{x}", Path("unused"), K, Pose.from_yaw_pitch([x, -DEPTH, 1.5], np.pi / 2, 0.0),
                          (3.8, 4.0, 4.2), seen.astype(np.int64)))
    cfg = DenseConfig(pairs_per_image=2)
    pairs = set(select_stereo_pairs(views, cfg))
    assert (0, 1) in pairs and (0, 3) in pairs  # left and right, not the two on the left
    # without covisibility: the two geometrically best (both on the left)
    blind = [View(v.name, v.path, v.K, v.T_world_cam, v.depth_range_m) for v in views]
    assert (0, 2) in set(select_stereo_pairs(blind, cfg))


def test_a_pair_too_narrow_for_its_search_is_skipped_not_fatal(texture):
    # A baseline far longer than the depth: the wall sits beyond the image's width in disparity. OpenCV's SGBM
    # would ask for a negative (astronomical) allocation; the pair must be refused with a clear, skippable error.
    from swarmscan.recon.dense import UnusablePairError

    (vi, a), (vj, b) = wall_view(0.0, texture, (0.5, 4.0, 4.2)), wall_view(3.5, texture, (0.5, 4.0, 4.2))
    with pytest.raises(UnusablePairError, match="too small for a disparity search"):
        stereo_pair_disparity(vi, vj, DenseConfig(), a, b)


def test_checking_pairs_are_those_that_measured_the_surface_not_one_in_front(texture):
    # The view's real partners overlap it partly; pairs looking at a surface in front of the wall (from the
    # building's other side the front's points project onto the back wall) cover the whole view. With few
    # checks allowed, those must not take the places of the real partners.
    views = [wall_view(x, texture) for x in (0.0, 0.8, 1.6)]
    cfg = DenseConfig(max_check_pairs=2)
    maps, pts = [], []
    for i, j in ((0, 1), (1, 2), (0, 2)):
        pd, colors = stereo_pair_disparity(views[i][0], views[j][0], cfg, views[i][1], views[j][1])
        maps.append(pd)
        pts.append(pair_points(pd, colors)[0])
    m = maps[0]
    near16 = int(round(16 * m.f * m.baseline_m / 3.0))  # a surface 1 m in front of the wall, everywhere
    for _ in range(4):
        maps.append(PairDisparity(m.R_rect_world, m.centre, m.f, m.cx, m.cy, m.baseline_m, m.stride,
                                  np.full(m.disp16.shape, near16, np.int16)))
        pts.append(np.zeros((0, 3)))
    out = consistent_points(maps, pts, cfg)
    for k in range(3):
        assert out[k][0].mean() > 0.5


def _pair(views, i, j, cfg):
    pd, colors = stereo_pair_disparity(views[i][0], views[j][0], cfg, views[i][1], views[j][1])
    return pd, pair_points(pd, colors)[0]


def test_a_strip_only_one_pair_sees_is_kept_unless_another_pair_could_measure_it(texture):
    # Captures 1.6 m apart at 4 m with a 90 deg field: a strip of the wall is seen by two images only, one
    # pair, and nothing can confirm it. It is kept on the pair's own check, not dropped for want of a second.
    views = [wall_view(x, texture) for x in (0.0, 1.6, 3.2)]
    cfg = DenseConfig()
    (m01, p01), (m12, p12) = _pair(views, 0, 1, cfg), _pair(views, 1, 2, cfg)
    strip = p01[:, 0] < 3.2 - DEPTH - 0.2  # left of the third image's field, where only (0, 1) sees
    keep = consistent_points([m01, m12], [p01, p12], cfg)[0][0]
    assert strip.sum() > 500 and keep[strip].mean() > 0.9
    strict = consistent_points([m01, m12], [p01, p12], DenseConfig(keep_unverifiable=False))[0][0]
    assert strict[strip].mean() < 0.05
    # A pair of the same geometry that could measure the strip but found nothing there vetoes it.
    blind = PairDisparity(m01.R_rect_world, m01.centre, m01.f, m01.cx, m01.cy, m01.baseline_m, m01.stride,
                          np.full_like(m01.disp16, -1), m01.seen_ref, m01.seen_partner)
    vetoed = consistent_points([m01, m12, blind], [p01, p12, np.zeros((0, 3))], cfg)[0][0]
    assert vetoed[strip].mean() < 0.05


def test_a_pair_looking_the_other_way_does_not_veto(texture):
    # The wall seen from behind (a pair on the far side of it, looking -y): its frustum holds the strip, but it
    # looks at another surface; the strip stays.
    views = [wall_view(x, texture) for x in (0.0, 1.6)]
    cfg = DenseConfig()
    m01, p01 = _pair(views, 0, 1, cfg)
    R_back = m01.R_rect_world * np.array([[-1], [1], [-1]])  # x and z flipped: looking -y
    back = PairDisparity(R_back, np.array([1.6, 8.0, 1.5]), m01.f, m01.cx, m01.cy, m01.baseline_m, m01.stride,
                         np.full_like(m01.disp16, -1))
    assert back.measurable(p01).mean() > 0.5
    keep = consistent_points([m01, back], [p01, np.zeros((0, 3))], cfg)[0][0]
    assert keep.mean() > 0.9


def test_disparity_gradient_of_a_facing_wall_and_of_a_side_face(texture):
    views = [wall_view(x, texture) for x in (0.0, 1.6)]
    m01, p01 = _pair(views, 0, 1, DenseConfig())
    wall_n = np.tile([0.0, -1.0, 0.0], (len(p01), 1))
    assert np.nanmax(m01.disparity_gradient(p01, wall_n)) < 0.02  # facing the pair: constant disparity
    # a face perpendicular to the baseline (a pilaster's side) 2 m to the side of the reference camera
    side = np.array([[2.0, -1.0, 1.5]])
    g = m01.disparity_gradient(side, np.array([[1.0, 0.0, 0.0]]))
    assert g[0] == pytest.approx(m01.baseline_m / 2.0, rel=0.02)
    # the farther the face's plane from the camera, the gentler; a balcony's floor 1 m below likewise steep
    far = m01.disparity_gradient(np.array([[4.0, -1.0, 1.5]]), np.array([[1.0, 0.0, 0.0]]))
    assert far[0] == pytest.approx(m01.baseline_m / 4.0, rel=0.02)
    floor = m01.disparity_gradient(np.array([[0.5, -1.0, 0.5]]), np.array([[0.0, 0.0, 1.0]]))
    assert floor[0] == pytest.approx(m01.baseline_m / 1.0, rel=0.02)


def test_a_pair_the_surface_is_too_slanted_for_does_not_veto(texture):
    # The strip only pair (0, 1) measured, and a blind pair along the same baseline: on the wall (facing both)
    # the blind pair vetoes; were the strip a face perpendicular to that baseline, as a pilaster's side is to
    # the pairs flying along the facade, the blind pair could not have matched it and does not veto.
    views = [wall_view(x, texture) for x in (0.0, 1.6, 3.2)]
    cfg = DenseConfig()
    (m01, p01), (m12, p12) = _pair(views, 0, 1, cfg), _pair(views, 1, 2, cfg)
    strip = p01[:, 0] < 3.2 - DEPTH - 0.2
    blind = PairDisparity(m01.R_rect_world, m01.centre + [0.3, 0, 0], m01.f, m01.cx, m01.cy, m01.baseline_m,
                          m01.stride, np.full_like(m01.disp16, -1), m01.seen_ref, m01.seen_partner)
    pairs, pts = [m01, m12, blind], [p01, p12, np.zeros((0, 3))]
    as_wall = [np.tile([0.0, -1.0, 0.0], (len(p), 1)) for p in pts]
    as_side = [np.tile([1.0, 0.0, 0.0], (len(p), 1)) for p in pts]
    assert consistent_points(pairs, pts, cfg, as_wall)[0][0][strip].mean() < 0.05
    assert consistent_points(pairs, pts, cfg, as_side)[0][0][strip].mean() > 0.9
    off = DenseConfig(max_disparity_gradient=None)
    assert consistent_points(pairs, pts, off, as_side)[0][0][strip].mean() < 0.05
