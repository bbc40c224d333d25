"""Stage 5, CPU densification: StereoSGBM on pairs rectified from the SfM poses, checked across pairs, fused.

``patch_match_stereo`` needs CUDA (DESIGN.md section 7), so dense geometry comes from classic stereo:
for every registered image partners (baseline 6-90 % of the scene depth, similar viewing direction) are
chosen to cover the sparse points it observes, rectified with rotations computed from the SfM poses
directly (both cameras turned so that their x axis runs along the baseline; this also handles vertical
baselines, e.g. nadir roof images), undistorted and rectified in one ``remap``, matched by SGBM (loose
uniqueness and texture thresholds), and back-projected. Multi-view geometric consistency then decides what
is kept: each pair's points are projected into the other pairs' rectified disparity grids and kept when at
least ``min_views`` pairs measure the same depth (within their disparity uncertainty), moved to the
precision-weighted mean of those depths. The kept points are thinned to one averaged, coloured point per
voxel, with the normal of the local surface from the disparity grids.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError, ReconstructionError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.recon.config import DenseConfig

log = logging.getLogger(__name__)


@dataclass
class View:
    """A registered image as the dense stage needs it."""

    name: str
    """Image name (relative to the image root)."""
    path: Path
    """Image file."""
    K: CameraIntrinsics
    """Intrinsics, with distortion, of the SfM camera."""
    T_world_cam: Pose
    """SfM pose."""
    depth_range_m: tuple[float, float, float]
    """(5th percentile, median, 95th percentile) depth of the sparse points this view observes."""
    point_ids: np.ndarray | None = None
    """Sorted ids of the sparse points this view observes (covisibility for pair selection); None: unknown."""


def _intrinsics_from_colmap(cam) -> CameraIntrinsics:
    model = str(cam.model_name) if hasattr(cam, "model_name") else str(cam.model).split(".")[-1]
    p = list(cam.params)
    if model == "PINHOLE":
        fx, fy, cx, cy, dist = p[0], p[1], p[2], p[3], (0.0,) * 5
    elif model == "SIMPLE_PINHOLE":
        fx = fy = p[0]
        cx, cy, dist = p[1], p[2], (0.0,) * 5
    elif model == "SIMPLE_RADIAL":
        fx = fy = p[0]
        cx, cy, dist = p[1], p[2], (p[3], 0.0, 0.0, 0.0, 0.0)
    elif model == "RADIAL":
        fx = fy = p[0]
        cx, cy, dist = p[1], p[2], (p[3], p[4], 0.0, 0.0, 0.0)
    elif model == "OPENCV":
        fx, fy, cx, cy = p[:4]
        dist = (p[4], p[5], p[6], p[7], 0.0)
    else:
        raise ReconstructionError(f"dense: camera model {model} is not supported (PINHOLE, SIMPLE_RADIAL, "
                                  f"RADIAL, OPENCV)")
    return CameraIntrinsics(int(cam.width), int(cam.height), fx, fy, cx, cy, tuple(float(d) for d in dist))


def views_from_model(model_dir: Path, image_root: Path) -> list[View]:
    """Registered views of a COLMAP model with their depth ranges from the sparse points."""
    from swarmscan.recon.sfm import import_pycolmap

    pycolmap = import_pycolmap()
    rec = pycolmap.Reconstruction(str(model_dir))
    pts = {pid: p.xyz for pid, p in rec.points3D.items()}
    views = []
    for im in rec.images.values():
        if not im.has_pose:
            continue
        m = im.cam_from_world().matrix()
        T_cam_world = Pose(m[:, :3], m[:, 3])
        ids = [p2.point3D_id for p2 in im.points2D if p2.has_point3D()]
        if len(ids) < 10:
            continue
        xyz = np.array([pts[i] for i in ids])
        z = T_cam_world.apply(xyz)[:, 2]
        z = z[z > 0]
        if len(z) < 10:
            continue
        views.append(View(im.name, Path(image_root) / im.name, _intrinsics_from_colmap(rec.cameras[im.camera_id]),
                          T_cam_world.inverse(), tuple(float(v) for v in np.percentile(z, [5, 50, 95])),
                          np.unique(np.asarray(ids, np.int64))))
    return views


def select_stereo_pairs(views: list[View], cfg: DenseConfig) -> list[tuple[int, int]]:
    """Unordered stereo pairs (i, j), up to ``pairs_per_image`` per reference view.

    Candidates have a usable baseline (``min/max_baseline_ratio`` of the view's depth, not along the optical
    axis) and similar viewing directions. With covisibility (the sparse points each view observes) partners
    are chosen greedily to cover the reference's sparse points, each at most twice (two pairs are what the
    consistency check needs; a point's first pair counts double), a candidate's gain weighted by its
    geometry: on a facade flown with a large capture spacing every partner overlaps only part of the image,
    and the geometrically best two (often both on one side) left the rest of the view without stereo.
    Without covisibility: best geometry first.
    """
    centers = np.array([v.T_world_cam.t for v in views])
    axes = np.array([v.T_world_cam.R[:, 2] for v in views])
    cos_max = np.cos(np.radians(cfg.max_pair_angle_deg))
    pairs: set[tuple[int, int]] = set()
    for i, v in enumerate(views):
        depth = v.depth_range_m[1]
        b = centers - centers[i]
        dist = np.linalg.norm(b, axis=1)
        ratio = dist / depth
        along_axis = np.abs(b @ axes[i]) / np.maximum(dist, 1e-9)
        ok = (ratio >= cfg.min_baseline_ratio) & (ratio <= cfg.max_baseline_ratio) & (axes @ axes[i] >= cos_max)
        ok &= along_axis < 0.5
        ok[i] = False
        cand = np.flatnonzero(ok)
        score = np.abs(ratio[cand] - 0.15) + 0.5 * (1 - axes[cand] @ axes[i]) + 0.3 * along_axis[cand]
        cand = cand[np.argsort(score)]
        score = np.sort(score)
        if v.point_ids is None or len(v.point_ids) == 0 or any(views[j].point_ids is None for j in cand):
            chosen = list(cand[: cfg.pairs_per_image])
        else:
            shared = [np.isin(v.point_ids, views[j].point_ids, assume_unique=True) for j in cand]
            weight = 1.0 / (1.0 + score)
            covered = np.zeros(len(v.point_ids), np.int32)
            chosen = []
            for _ in range(min(cfg.pairs_per_image, len(cand))):
                value = np.select([covered == 0, covered == 1], [1.0, 0.5], 0.0)  # a first pair counts double
                gain = np.array([weight[k] * value[shared[k]].sum() if cand[k] not in chosen else -1.0
                                 for k in range(len(cand))])
                k = int(np.argmax(gain))
                if gain[k] <= 0.02 * len(v.point_ids):
                    break
                chosen.append(cand[k])
                covered += shared[k]
        for j in chosen:
            pairs.add((min(i, int(j)), max(i, int(j))))
    return sorted(pairs)


def _load_rgb(path: Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputDataError(f"dense: cannot read image {path}")
    return bgr[:, :, ::-1].copy()


@dataclass
class PairDisparity:
    """One rectified stereo pair's disparity on its reference (left) view's rectified grid, subsampled.

    Kept for the whole stage so that every other pair's points can be checked against it (multi-view
    consistency): stored as SGBM's fixed-point int16 (1/16 px), about 0.4 MB a pair at 800 px.
    """

    R_rect_world: np.ndarray
    """(3, 3) rows: the rectified axes in the world."""
    centre: np.ndarray
    """(3,) reference camera centre, world."""
    f: float
    """Rectified focal length, pixels."""
    cx: float
    """Rectified principal point x, pixels."""
    cy: float
    """Rectified principal point y, pixels."""
    baseline_m: float
    """Stereo baseline, SfM units (metres with pose priors)."""
    stride: int
    """Grid cell (r, c) is rectified pixel (r * stride, c * stride)."""
    disp16: np.ndarray
    """(h, w) int16 disparity x 16; -1 where no trusted match."""
    seen_ref: np.ndarray | None = None
    """(h, w) bool: grid cells inside the reference image (the rectified grid is larger); None: all."""
    seen_partner: np.ndarray | None = None
    """(h, w) bool: the same for the partner's rectified image, on the same grid."""

    def disparity(self) -> np.ndarray:
        """(h, w) float32 disparity in pixels, NaN where none."""
        d = self.disp16.astype(np.float32) / 16.0
        d[self.disp16 < 0] = np.nan
        return d

    def depth_sigma(self, z: np.ndarray) -> np.ndarray:
        """Depth change (same units as z) of one pixel of disparity at rectified depth ``z``."""
        return z * z / (self.f * self.baseline_m)

    def _grid(self, pts: np.ndarray, partner: bool = False) -> tuple[np.ndarray, ...]:
        """Rectified depth (N,) of world points (N, 3), their grid column and row and, with ``partner``, their
        column in the partner's rectified image (float32, unrounded; meaningless where the depth is not
        positive). Without ``partner`` the last is None: :meth:`lookup` is the consistency check's inner loop."""
        p = (np.asarray(pts, np.float32) - self.centre.astype(np.float32)) @ self.R_rect_world.T.astype(np.float32)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (self.f / self.stride) / z
            c = p[:, 0] * s + self.cx / self.stride
            r = p[:, 1] * s + self.cy / self.stride
            c_partner = (p[:, 0] - np.float32(self.baseline_m)) * s + self.cx / self.stride if partner else None
        return z, c, r, c_partner

    def lookup(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectified depth of world points (N, 3) and the depth this pair measured along the same grid pixel
        (NaN where the point is behind, outside the grid or has no match). float32: this is the inner loop of
        the consistency check."""
        z, c, r, _ = self._grid(pts)
        c, r = np.rint(c), np.rint(r)
        h, w = self.disp16.shape
        inside = (z > 1e-6) & (c >= 0) & (c < w) & (r >= 0) & (r < h)
        idx = np.where(inside, r * w + c, 0).astype(np.int64)
        d16 = self.disp16.ravel()[idx]
        ok = inside & (d16 > 0)
        with np.errstate(divide="ignore"):
            z_map = np.where(ok, np.float32(16.0 * self.f * self.baseline_m) / d16, np.nan).astype(np.float32)
        return z, z_map

    def disparity_gradient(self, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """How steeply (N,) the disparity of this pair changes across its rectified image, pixels per pixel, on
        the local planes through world points (N, 3) with unit normals (N, 3); NaN where a normal is unknown.

        For a plane at distance c from the reference camera centre with normal n (rectified axes), the
        disparity is d = B (n_x x + n_y y + n_z f) / c, so its gradient is B (n_x, n_y) / c: zero on a wall
        facing the pair, about one pixel per pixel on a pilaster's side seen by a pair flying along the facade.
        Block matching cannot follow more than a fraction of a pixel per pixel across its block."""
        n = np.asarray(normals, float)
        rel = np.asarray(pts, float) - self.centre
        c = np.abs(np.einsum("ij,ij->i", n, rel))
        nx, ny = n @ self.R_rect_world[0], n @ self.R_rect_world[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.baseline_m * np.hypot(nx, ny) / c

    def measurable(self, pts: np.ndarray, normals: np.ndarray | None = None,
                   max_gradient: float | None = None) -> np.ndarray:
        """Mask (N,) of world points inside both of this pair's rectified views and in front of them: those the
        pair could have measured, whether or not it found a match there. With ``normals`` (N, 3) and
        ``max_gradient``, not where the surface is so slanted to the pair that its disparity changes faster than
        that (:meth:`disparity_gradient`; an unknown normal does not exclude a point)."""
        z, c, r, c_partner = self._grid(pts, partner=True)
        h, w = self.disp16.shape
        ok = (z > 1e-6) & (c >= 0) & (c < w) & (c_partner >= 0) & (c_partner < w) & (r >= 0) & (r < h)
        rr = np.where(ok, r, 0).astype(np.int64)
        if self.seen_ref is not None:
            ok &= self.seen_ref[rr, np.where(ok, c, 0).astype(np.int64)]
        if self.seen_partner is not None:
            ok &= self.seen_partner[rr, np.where(ok, c_partner, 0).astype(np.int64)]
        if normals is not None and max_gradient is not None and ok.any():
            g = self.disparity_gradient(pts[ok], normals[ok])
            ok[np.flatnonzero(ok)[g > max_gradient]] = False  # NaN compares False: kept
        return ok


class UnusablePairError(ReconstructionError):
    """A stereo pair whose rectified geometry leaves nothing to match (skipped, not fatal)."""


def stereo_pair_disparity(vi: View, vj: View, cfg: DenseConfig, rgb_i: np.ndarray, rgb_j: np.ndarray,
                          stride: int = 2) -> tuple[PairDisparity, np.ndarray]:
    """SGBM disparity of one pair rectified from the SfM poses (i left), and the rectified left colours on the
    same grid ((h, w, 3) uint8)."""
    import cv2

    c_i, c_j = vi.T_world_cam.t, vj.T_world_cam.t
    base = c_j - c_i
    B = float(np.linalg.norm(base))
    x = base / B
    z_avg = vi.T_world_cam.R[:, 2] + vj.T_world_cam.R[:, 2]
    z = z_avg - (z_avg @ x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    R_rect_world = np.stack([x, y, z])  # rows: rectified axes in world
    scale = min(1.0, cfg.max_image_size_px / max(vi.K.width, vi.K.height))
    f = scale * 0.25 * (vi.K.fx + vi.K.fy + vj.K.fx + vj.K.fy)
    w = int(round(vi.K.width * scale))
    h = int(round(vi.K.height * scale))
    R_ri = R_rect_world @ vi.T_world_cam.R
    R_rj = R_rect_world @ vj.T_world_cam.R
    # Principal point so that both rectified images' corners fit (capped at 1.6x the size).
    corners = []
    for K, R in ((vi.K, R_ri), (vj.K, R_rj)):
        uv = np.array([[0, 0], [K.width - 1, 0], [0, K.height - 1], [K.width - 1, K.height - 1]], float)
        rays = (R @ K.unproject(uv, 1.0).T).T
        rays = rays[rays[:, 2] > 1e-6]
        corners.append(rays[:, :2] / rays[:, 2:3] * f)
    corners = np.concatenate(corners)
    lo, hi = corners.min(0), corners.max(0)
    W = int(min(1.6 * w, np.ceil(hi[0] - lo[0]) + 1))
    H = int(min(1.6 * h, np.ceil(hi[1] - lo[1]) + 1))
    cx = -lo[0] if np.ceil(hi[0] - lo[0]) + 1 <= W else W / 2.0 - 0.5 * (hi[0] + lo[0])
    cy = -lo[1] if np.ceil(hi[1] - lo[1]) + 1 <= H else H / 2.0 - 0.5 * (hi[1] + lo[1])
    K_new = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    rect = []
    for v, R, rgb in ((vi, R_ri, rgb_i), (vj, R_rj, rgb_j)):
        m1, m2 = cv2.initUndistortRectifyMap(v.K.K, v.K.dist_coeffs, R, K_new, (W, H), cv2.CV_32FC1)
        if scale < 0.75:
            rgb = cv2.GaussianBlur(rgb, (0, 0), 0.5 / scale)
        img = cv2.remap(rgb, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        valid = cv2.remap(np.full(rgb.shape[:2], 255, np.uint8), m1, m2, cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        rect.append((img, valid > 0))
    z_lo = 0.8 * min(vi.depth_range_m[0], vj.depth_range_m[0])
    z_hi = 1.25 * max(vi.depth_range_m[2], vj.depth_range_m[2])
    d_max = int(np.ceil(f * B / max(z_lo, 1e-3)))
    d_min = int(np.floor(f * B / z_hi))
    n_disp = int(np.clip(int(np.ceil((d_max - d_min) / 16.0)) * 16, 16, cfg.max_disparities))
    # Too deep a range for the search (a wide baseline, far background in the sparse points): keep the near
    # end, where the scanned surface is, and give up the far background rather than the facade.
    d_min = max(d_min, d_max - n_disp)
    bs = cfg.block_size
    # SGBM sizes its buffers from the width left after the disparity search; a pair whose rectified image is
    # narrower than its search (a near-degenerate geometry, far outliers in the sparse depths) makes OpenCV
    # ask for a negative, i.e. astronomically large, allocation: such a pair gives nothing, skip it.
    if W - (abs(d_min) + n_disp) < max(32, W // 8) or H < 4 * bs:
        raise UnusablePairError(f"pair {vi.name} / {vj.name}: rectified {W}x{H} px too small for a disparity "
                                f"search of {n_disp} from {d_min}")
    # 3-way SGBM: on demo2 faster than the 5-direction mode and 2 points more complete at 5 cm (8-direction HH:
    # as complete as 5-direction, twice the time).
    sgbm = cv2.StereoSGBM_create(minDisparity=d_min, numDisparities=n_disp, blockSize=bs, P1=8 * 3 * bs * bs,
                                 P2=32 * 3 * bs * bs, disp12MaxDiff=1, uniquenessRatio=cfg.uniqueness_ratio,
                                 speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    gl = cv2.cvtColor(rect[0][0], cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(rect[1][0], cv2.COLOR_RGB2GRAY)
    disp16 = sgbm.compute(gl, gr)
    # Texture mask: SGBM "matches" flat regions (sky, plain paint) at arbitrary depths.
    g = gl.astype(np.float32)
    mean = cv2.boxFilter(g, -1, (7, 7))
    var = cv2.boxFilter(g * g, -1, (7, 7)) - mean * mean
    textured = var > cfg.min_texture_std ** 2
    vv, uu = np.mgrid[0:H:stride, 0:W:stride]
    d16 = disp16[vv, uu]
    d = d16.astype(np.float32) / 16.0
    ok = (d > d_min + 0.5) & (d < d_min + n_disp - 1) & rect[0][1][vv, uu] & textured[vv, uu]
    u_r = uu - d
    ok &= (u_r >= 0) & (u_r <= W - 1)
    ok[ok] &= rect[1][1][vv[ok], np.clip(np.round(u_r[ok]).astype(int), 0, W - 1)]
    pd = PairDisparity(R_rect_world, np.asarray(c_i, float), float(f), float(cx), float(cy), B, stride,
                       np.where(ok, d16, -1).astype(np.int16), rect[0][1][vv, uu], rect[1][1][vv, uu])
    return pd, rect[0][0][vv, uu]


NORMAL_SPAN_CELLS = 2
"""Normals from the disparity grid use neighbours this many grid cells away on each side (a 4-cell span,
~10 cm at 4 m with stride 2 and 800 px): short spans make them follow the disparity noise."""


def pair_points(pd: PairDisparity, colors: np.ndarray,
                with_normals: bool = False) -> tuple[np.ndarray, ...]:
    """World points (M, 3) float64 and colours (M, 3) uint8 of a pair's trusted disparities; with
    ``with_normals`` also unit normals (M, 3) of the local surface from the disparity grid (central differences
    over :data:`NORMAL_SPAN_CELLS`, NaN where a neighbour is missing), turned towards the camera."""
    d = pd.disparity()
    h, w = d.shape
    rr, cc = np.mgrid[0:h, 0:w]
    Z = pd.f * pd.baseline_m / d
    grid = np.stack([(cc * pd.stride - pd.cx) * Z / pd.f, (rr * pd.stride - pd.cy) * Z / pd.f, Z], -1)
    ok = np.isfinite(d)
    p_world = grid[ok] @ pd.R_rect_world + pd.centre
    if not with_normals:
        return p_world, colors[ok]
    k = NORMAL_SPAN_CELLS
    du = np.full_like(grid, np.nan)
    dv = np.full_like(grid, np.nan)
    du[:, k:-k] = grid[:, 2 * k:] - grid[:, :-2 * k]
    dv[k:-k] = grid[2 * k:] - grid[:-2 * k]
    n = np.cross(du[ok], dv[ok])  # rectified frame: x right, y down, z forward
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = n @ pd.R_rect_world
    flip = np.einsum("ij,ij->i", n, pd.centre - p_world) < 0
    n[flip] *= -1
    return p_world, colors[ok], n


def stereo_pair_points(vi: View, vj: View, cfg: DenseConfig, rgb_i: np.ndarray, rgb_j: np.ndarray,
                       stride: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) float32 and colours (M, 3) uint8 from one rectified SGBM pair (i left)."""
    pd, colors = stereo_pair_disparity(vi, vj, cfg, rgb_i, rgb_j, stride)
    p, c = pair_points(pd, colors)
    return p.astype(np.float32), c


def consistent_points(pairs: list[PairDisparity], points: list[np.ndarray], cfg: DenseConfig,
                      normals: list[np.ndarray] | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Multi-view geometric consistency of the pairs' points, per pair (kept mask, refined points); see
    :func:`iter_consistent_points`."""
    return list(iter_consistent_points(pairs, points, cfg, normals))


def _agreeing_fraction(pb: PairDisparity, pts: np.ndarray, cfg: DenseConfig) -> float:
    """Share of the points (N, 3) whose depth pair ``pb`` measured alike (within ``cfg.consistency_px`` pixels of
    its disparity, and a little more: the probe's own error is not known here)."""
    if len(pts) == 0:
        return 0.0
    z_b, z_map = pb.lookup(pts)
    ok = np.isfinite(z_map)
    if not ok.any():
        return 0.0
    tol = 2.0 * cfg.consistency_px * pb.depth_sigma(z_b[ok])
    return float(np.count_nonzero(np.abs(z_map[ok] - z_b[ok]) <= tol)) / len(pts)


def _measurable_by_others(pairs: list[PairDisparity], a: int, pts: np.ndarray, depth_m: float,
                          cfg: DenseConfig, centres: np.ndarray, axes: np.ndarray,
                          normals: np.ndarray | None = None) -> np.ndarray:
    """Mask (N,) of pair ``a``'s points (N, 3) that some other pair could have measured: inside both of its
    views and not hidden behind the surface it measured there (a roof pair's frustum holds the side walls'
    ground floor, behind the roof). Only pairs looking the same way (axes within twice ``max_pair_angle_deg``)
    from within a few depths are tried: a pair looking across the surface, or at the building's other side,
    would not measure it even where its frustum holds it (what hides the point from it, the near wall at the
    edge of its disparity search, it often did not measure either). With ``normals`` (N, 3) of the points' local
    surface, nor a pair to which that surface is too slanted for block matching
    (``cfg.max_disparity_gradient``): a pilaster's or a balcony's side that one pair measured is not something
    the pairs flying along the facade could have confirmed."""
    seen = np.zeros(len(pts), bool)
    if len(pts) == 0:
        return seen
    cos_max = np.cos(np.radians(min(89.0, 2.0 * cfg.max_pair_angle_deg)))
    near = (np.linalg.norm(centres - centres[a], axis=1) <= 3.0 * depth_m) & (axes @ axes[a] >= cos_max)
    near[a] = False
    for b in np.flatnonzero(near):
        pb = pairs[b]
        todo = np.flatnonzero(~seen)
        if len(todo) == 0:
            break
        q = pts[todo]
        inside = pb.measurable(q, None if normals is None else normals[todo], cfg.max_disparity_gradient)
        z_b, z_map = pb.lookup(q)
        hidden = z_map < z_b - cfg.consistency_px * 2.0 * pb.depth_sigma(z_b)  # NaN compares False
        seen[todo] = inside & ~hidden
    return seen


def iter_consistent_points(pairs: list[PairDisparity], points: list[np.ndarray], cfg: DenseConfig,
                           normals: list[np.ndarray] | None = None):
    """Multi-view geometric consistency of the pairs' points; yields per pair (kept mask, refined points), one
    pair at a time so that the caller can fuse them as they come.

    A point of pair p is confirmed by another pair q when, projected into q's rectified reference view, its
    depth agrees with the depth q measured at that pixel within ``consistency_px`` pixels of disparity of
    either pair (the sum of both pairs' depth uncertainties there). A wrong match of one pair (repetitive
    facade texture, reflections) is rarely confirmed by an independent pair at the same wrong depth, whereas a
    true surface is; the voxel vote this replaces needed two noisy points to fall into the same voxel, which
    dropped most true surface seen by only two or three pairs. Points confirmed by ``min_views`` pairs in all
    (itself included) are kept, with ``keep_unverifiable`` also those that no other pair could have measured
    (see :class:`DenseConfig`); kept points are moved along their own ray to the precision-weighted mean depth
    of all confirming pairs, which averages out the independent disparity noise. ``normals``: per pair, the
    local surface normals of its points (NaN where unknown), for the single-pair rule.
    """
    n = len(pairs)
    centres = np.array([pb.centre for pb in pairs]).reshape(-1, 3)
    axes = np.array([pb.R_rect_world[2] for pb in pairs]).reshape(-1, 3)  # the pairs' viewing directions
    probe = [pts[:: max(1, len(pts) // 200)] for pts in points]
    for a in range(n):
        pa, pts = pairs[a], points[a]
        if len(pts) == 0:
            yield np.zeros(0, bool), pts
            continue
        z_a = (pts - pa.centre) @ pa.R_rect_world[2]
        sig_a = pa.depth_sigma(z_a)
        w_sum = 1.0 / sig_a ** 2
        dz_sum = np.zeros(len(pts))
        support = np.ones(len(pts), np.int32)
        # The pairs that measured most of p's surface (a sample of its points) check it, at most
        # max_check_pairs of them: support needs few, and the nearly unseen ones cost as much as the others.
        # A probe counts for q only where q's depth agrees with it: q must have measured this surface, not
        # one in front of it (from the back facade the front's points project onto the back wall, and such
        # pairs, ranked by mere overlap, crowded the front's own neighbours out of the 40 on the paper scenario).
        hit = np.array([_agreeing_fraction(pairs[b], probe[a], cfg) if b != a else 0.0 for b in range(n)])
        order = np.argsort(-hit)[: cfg.max_check_pairs]
        for b in order[hit[order] >= 0.05]:
            pb = pairs[b]
            z_b, z_map = pb.lookup(pts)
            sig_b = pb.depth_sigma(np.where(np.isfinite(z_map), z_map, 1.0))
            diff = z_map - z_b
            ok = np.abs(diff) <= cfg.consistency_px * (sig_a + sig_b)
            support += ok
            w = 1.0 / sig_b[ok] ** 2
            w_sum[ok] += w
            dz_sum[ok] += w * diff[ok]
        keep = support >= cfg.min_views
        if cfg.keep_unverifiable and not keep.all():
            alone = np.flatnonzero(~keep)
            nrm = None if normals is None else normals[a][alone]
            keep[alone[~_measurable_by_others(pairs, a, pts[alone], float(np.median(z_a)), cfg,
                                                              centres, axes, nrm)]] = True
        # Depth change along q's ray ~ along p's ray: the pairs' axes are within max_pair_angle_deg.
        z_new = z_a + dz_sum / w_sum
        ray = pts - pa.centre
        refined = pa.centre + ray * (z_new / z_a)[:, None]
        yield keep, refined


def _voxel_keys(pts: np.ndarray, voxel_m: float) -> np.ndarray:
    ijk = np.floor(pts / voxel_m).astype(np.int64) + (1 << 20)
    return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]


def _aggregate(keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique keys, per-key sums of ``values`` (N, C) and counts."""
    uniq, inv = np.unique(keys, return_inverse=True)
    sums = np.stack([np.bincount(inv, weights=values[:, a], minlength=len(uniq)) for a in range(values.shape[1])], 1)
    return uniq, sums, np.bincount(inv, minlength=len(uniq)).astype(float)


class VoxelFuser:
    """Streaming fusion: each stereo cloud is reduced to one row per voxel (sums, count) as it arrives, and the
    rows are merged per voxel whenever they have doubled, so memory follows the number of voxels, not the
    number of raw stereo points or of clouds."""

    def __init__(self, voxel_m: float):
        self.voxel_m = float(voxel_m)
        self._keys: list[np.ndarray] = []
        self._sums: list[np.ndarray] = []
        self._counts: list[np.ndarray] = []
        self._support: list[np.ndarray] = []
        self._rows = 0
        self._rows_merged = 0
        self.raw_points = 0

    def add(self, pts: np.ndarray, cols: np.ndarray, centre: np.ndarray, normals: np.ndarray | None = None) -> None:
        """One stereo cloud: points (M, 3), colours (M, 3), the reference camera centre (3,) and optionally unit
        normals (M, 3), NaN where unknown."""
        if len(pts) == 0:
            return
        p = np.asarray(pts, np.float64)
        vdir = np.asarray(centre, float) - p
        vdir /= np.maximum(np.linalg.norm(vdir, axis=1, keepdims=True), 1e-9)
        if normals is None:
            nrm = np.zeros_like(p)
            has = np.zeros((len(p), 1))
        else:
            nrm = np.asarray(normals, np.float64)
            has = np.isfinite(nrm[:, :1]).astype(float)
            nrm = np.where(has > 0, nrm, 0.0)
        k, sm, cnt = _aggregate(_voxel_keys(p, self.voxel_m),
                                np.hstack([p, np.asarray(cols, np.float64), vdir, nrm, has]))
        self._keys.append(k)
        self._sums.append(sm)
        self._counts.append(cnt)
        self._support.append(np.ones(len(k)))  # one row per cloud and voxel: support = distinct clouds
        self._rows += len(k)
        self.raw_points += len(p)
        if self._rows > max(500000, 2 * self._rows_merged):
            self._merge()

    def _merge(self) -> None:
        """All rows into one per voxel (sums, counts and supports added)."""
        if len(self._keys) <= 1:
            return
        uniq, inv = np.unique(np.concatenate(self._keys), return_inverse=True)
        s_all = np.concatenate(self._sums)
        self._sums = [np.stack([np.bincount(inv, weights=s_all[:, a], minlength=len(uniq))
                                for a in range(s_all.shape[1])], 1)]
        self._counts = [np.bincount(inv, weights=np.concatenate(self._counts), minlength=len(uniq))]
        self._support = [np.bincount(inv, weights=np.concatenate(self._support), minlength=len(uniq))]
        self._keys = [uniq]
        self._rows = self._rows_merged = len(uniq)

    def result(self, min_views: int, with_normals: bool = False):
        """Points (K, 3), colours (K, 3) uint8 and mean unit view directions (K, 3) (point -> camera) of the
        voxels that at least ``min_views`` different clouds hit; with ``with_normals`` also the mean of the
        normals given to :meth:`add` (K, 3), NaN where none was."""
        if not self._keys:
            empty = (np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros((0, 3)))
            return empty + (np.zeros((0, 3)),) if with_normals else empty
        self._merge()
        tot, c_all, support = self._sums[0], self._counts[0], self._support[0]
        keep = support >= min_views
        tot, c_all = tot[keep], c_all[keep]
        out_p = tot[:, 0:3] / c_all[:, None]
        out_c = np.clip(np.round(tot[:, 3:6] / c_all[:, None]), 0, 255).astype(np.uint8)
        out_v = tot[:, 6:9]
        out_v /= np.maximum(np.linalg.norm(out_v, axis=1, keepdims=True), 1e-9)
        if not with_normals:
            return out_p, out_c, out_v
        out_n = tot[:, 9:12]
        norm = np.linalg.norm(out_n, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out_n = np.where((tot[:, 12:13] > 0) & (norm > 1e-9), out_n / norm, np.nan)
        return out_p, out_c, out_v, out_n


def fuse_points(chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], voxel_m: float,
                min_views: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fuse clouds given as (points (M,3), colours (M,3), view centre (3,)); see :class:`VoxelFuser`."""
    fuser = VoxelFuser(voxel_m)
    for pts, cols, centre in chunks:
        fuser.add(pts, cols, centre)
    return fuser.result(min_views)


def estimate_normals(points: np.ndarray, view_dirs: np.ndarray, k: int = 16, block: int = 200000,
                     only: np.ndarray | None = None) -> np.ndarray:
    """PCA normals (N, 3) of a cloud, oriented towards the cameras that saw each point (blockwise in memory).

    ``only``: indices of the points that need one (the others are returned as NaN); all by default.
    """
    from scipy.spatial import cKDTree

    n = len(points)
    if n < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1))
    k = min(k, n)
    todo = np.arange(n) if only is None else np.asarray(only, np.int64)
    tree = cKDTree(points)
    normals = np.full((n, 3), np.nan)
    for a in range(0, len(todo), block):
        sel = todo[a:a + block]
        _, idx = tree.query(points[sel], k=k)
        nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
        _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
        normals[sel] = vecs[:, :, 0]
    flip = np.einsum("ni,ni->n", normals, view_dirs) < 0
    normals[flip] *= -1
    return normals


def densify(view_groups: list[list[View]], cfg: DenseConfig, out_ply: Path, progress=None) -> dict:
    """Dense, fused, coloured cloud with normals into ``out_ply``; returns a summary.

    ``view_groups``: the views of each SfM model; stereo pairs are formed within a model only, and each model's
    points are fused on their own and written one model after the other (``model_points`` of the summary: how
    many of each, in the order of ``view_groups``), since the models are placed independently.
    """
    import cv2

    from swarmscan.recon.ply import write_points_ply

    n_models = len(view_groups)
    model_index = [k for k, g in enumerate(view_groups) if len(g) >= 2]
    view_groups = [view_groups[k] for k in model_index]
    if not view_groups:
        raise ReconstructionError("dense: fewer than 2 registered views with sparse points")
    jobs = [(g, i, j) for g in view_groups for i, j in select_stereo_pairs(g, cfg)]
    if not jobs:
        raise ReconstructionError("dense: no stereo pair has a usable baseline (all views too close or too far "
                                  "apart)")
    cv2.setNumThreads(1)
    cache: dict[tuple[int, int], np.ndarray] = {}

    def rgb(group: list[View], k: int) -> np.ndarray:
        key = (id(group), k)
        if key not in cache:
            if len(cache) > 32:
                cache.pop(next(iter(cache)))
            cache[key] = _load_rgb(group[k].path)
        return cache[key]

    views = [v for g in view_groups for v in g]
    if cfg.voxel_m:
        voxel = float(cfg.voxel_m)
    else:
        scale = min(1.0, cfg.max_image_size_px / max(views[0].K.width, views[0].K.height))
        pix = np.median([v.depth_range_m[1] / (v.K.fx * scale) for v in views])
        voxel = float(1.5 * pix)
    t0 = time.perf_counter()
    pair_maps: list[PairDisparity] = []
    pair_pts: list[np.ndarray] = []
    pair_cols: list[np.ndarray] = []
    pair_nrm: list[np.ndarray] = []
    group_of: list[int] = []
    gid = {id(g): k for k, g in enumerate(view_groups)}
    n_skipped = 0
    for n_done, (g, i, j) in enumerate(jobs):
        try:
            pd, colors = stereo_pair_disparity(g[i], g[j], cfg, rgb(g, i), rgb(g, j))
        except UnusablePairError as exc:
            n_skipped += 1
            log.debug("dense: %s", exc)
            if progress is not None:
                progress(n_done + 1, len(jobs))
            continue
        p, c, nrm = pair_points(pd, colors, with_normals=True)
        pair_maps.append(pd)
        pair_pts.append(p.astype(np.float32))
        pair_cols.append(c)
        pair_nrm.append(nrm.astype(np.float32))
        group_of.append(gid[id(g)])
        if progress is not None:
            progress(n_done + 1, len(jobs))
    raw = int(sum(len(p) for p in pair_pts))
    t1 = time.perf_counter()
    group_of_arr = np.array(group_of)
    kept = 0
    parts = []
    model_points = [0] * n_models
    for k in range(len(view_groups)):
        idx = np.flatnonzero(group_of_arr == k)  # models are placed independently: never cross-check them
        checked = iter_consistent_points([pair_maps[a] for a in idx], [pair_pts[a] for a in idx], cfg,
                                         [pair_nrm[a] for a in idx])
        fuser = VoxelFuser(voxel)
        for a, (keep, refined) in zip(idx, checked, strict=True):
            kept += int(keep.sum())
            fuser.add(refined[keep], pair_cols[a][keep], pair_maps[a].centre, pair_nrm[a][keep])
        parts.append(fuser.result(1, with_normals=True))
        model_points[model_index[k]] = len(parts[-1][0])
    pts, cols, vdir, normals = (np.concatenate([part[a] for part in parts]) for a in range(4))
    t2 = time.perf_counter()
    if len(pts) < 100:
        raise ReconstructionError(f"dense: only {len(pts)} consistent points after fusion (stereo found no "
                                  f"agreeing depth; texture too weak or poses wrong)")
    # Normals come from each pair's disparity grid (averaged per voxel); PCA on the cloud only where no pair had
    # the neighbours for one (isolated points, depth edges): PCA over the whole cloud was a third of the stage.
    missing = np.flatnonzero(~np.isfinite(normals[:, 0]))
    if len(missing):
        normals[missing] = estimate_normals(pts, vdir, only=missing)[missing]
    write_points_ply(out_ply, pts, cols, normals)
    if n_skipped:
        log.info("dense: %d of %d stereo pairs skipped (rectified too narrow for their disparity search)", n_skipped,
                 len(jobs))
    log.info("dense: %d stereo pairs in %d model(s), %d raw points, %d confirmed by >= %d pairs -> %d fused points "
             "(voxel %.3f m); stereo %.1f s, consistency %.1f s, normals %.1f s", len(jobs), len(view_groups), raw,
             kept, cfg.min_views, len(pts), voxel, t1 - t0, t2 - t1, time.perf_counter() - t2)
    return {"stereo_pairs": len(jobs), "skipped_pairs": n_skipped, "raw_points": raw, "consistent_points": kept,
            "fused_points": int(len(pts)),
            "model_points": model_points, "voxel_m": voxel}
