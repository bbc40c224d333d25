"""Stage 5, CPU densification: StereoSGBM on pairs rectified from the SfM poses, fused across views.

``patch_match_stereo`` needs CUDA (DESIGN.md section 7), so dense geometry comes from classic stereo:
for every registered image the best partners (baseline 6-45 % of the scene depth, similar viewing
direction) are rectified with rotations computed from the SfM poses directly (both cameras turned so
that their x axis runs along the baseline; this also handles vertical baselines, e.g. nadir roof
images), undistorted and rectified in one ``remap``, matched by SGBM, and back-projected. Fusion keeps a
voxel only when at least ``min_views`` different stereo pairs put a point into it (consistency across
views), and outputs one averaged, coloured, normal-oriented point per voxel.
"""

from __future__ import annotations

import logging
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
                          T_cam_world.inverse(), tuple(float(v) for v in np.percentile(z, [5, 50, 95]))))
    return views


def select_stereo_pairs(views: list[View], cfg: DenseConfig) -> list[tuple[int, int]]:
    """Unordered stereo pairs (i, j), up to ``pairs_per_image`` per reference view, best geometry first."""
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
        for j in cand[np.argsort(score)][: cfg.pairs_per_image]:
            pairs.add((min(i, int(j)), max(i, int(j))))
    return sorted(pairs)


def _load_rgb(path: Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputDataError(f"dense: cannot read image {path}")
    return bgr[:, :, ::-1].copy()


def stereo_pair_points(vi: View, vj: View, cfg: DenseConfig, rgb_i: np.ndarray, rgb_j: np.ndarray,
                       stride: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) float32 and colours (M, 3) uint8 from one rectified SGBM pair (i left)."""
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
    d_min = int(np.floor(f * B / z_hi))
    n_disp = int(np.ceil((f * B / max(z_lo, 1e-3) - d_min) / 16.0)) * 16
    n_disp = int(np.clip(n_disp, 16, 256))
    bs = 5
    sgbm = cv2.StereoSGBM_create(minDisparity=d_min, numDisparities=n_disp, blockSize=bs, P1=8 * 3 * bs * bs,
                                 P2=32 * 3 * bs * bs, disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100,
                                 speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM)
    gl = cv2.cvtColor(rect[0][0], cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(rect[1][0], cv2.COLOR_RGB2GRAY)
    disp = sgbm.compute(gl, gr).astype(np.float32) / 16.0
    # Texture mask: SGBM "matches" flat regions (sky, plain paint) at arbitrary depths.
    g = gl.astype(np.float32)
    mean = cv2.boxFilter(g, -1, (7, 7))
    var = cv2.boxFilter(g * g, -1, (7, 7)) - mean * mean
    textured = var > cfg.min_texture_std ** 2
    vv, uu = np.mgrid[0:H:stride, 0:W:stride]
    d = disp[vv, uu]
    ok = (d > d_min + 0.5) & (d < d_min + n_disp - 1) & rect[0][1][vv, uu] & textured[vv, uu]
    u_r = uu - d
    ok &= (u_r >= 0) & (u_r <= W - 1)
    ok[ok] &= rect[1][1][vv[ok], np.clip(np.round(u_r[ok]).astype(int), 0, W - 1)]
    Z = f * B / d[ok]
    X = (uu[ok] - cx) * Z / f
    Y = (vv[ok] - cy) * Z / f
    p_rect = np.stack([X, Y, Z], 1)
    p_world = p_rect @ R_rect_world + c_i
    colors = rect[0][0][vv[ok], uu[ok]]
    return p_world.astype(np.float32), colors.astype(np.uint8)


def _voxel_keys(pts: np.ndarray, voxel_m: float) -> np.ndarray:
    ijk = np.floor(pts / voxel_m).astype(np.int64) + (1 << 20)
    return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]


def _aggregate(keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique keys, per-key sums of ``values`` (N, C) and counts."""
    uniq, inv = np.unique(keys, return_inverse=True)
    sums = np.stack([np.bincount(inv, weights=values[:, a], minlength=len(uniq)) for a in range(values.shape[1])], 1)
    return uniq, sums, np.bincount(inv, minlength=len(uniq)).astype(float)


class VoxelFuser:
    """Streaming fusion: each stereo cloud is reduced to one row per voxel (sums, count) as it arrives, so
    memory follows the number of voxels, not the number of raw stereo points."""

    def __init__(self, voxel_m: float):
        self.voxel_m = float(voxel_m)
        self._keys: list[np.ndarray] = []
        self._sums: list[np.ndarray] = []
        self._counts: list[np.ndarray] = []
        self.raw_points = 0

    def add(self, pts: np.ndarray, cols: np.ndarray, centre: np.ndarray) -> None:
        """One stereo cloud: points (M, 3), colours (M, 3), the reference camera centre (3,)."""
        if len(pts) == 0:
            return
        p = np.asarray(pts, np.float64)
        vdir = np.asarray(centre, float) - p
        vdir /= np.maximum(np.linalg.norm(vdir, axis=1, keepdims=True), 1e-9)
        k, sm, cnt = _aggregate(_voxel_keys(p, self.voxel_m), np.hstack([p, np.asarray(cols, np.float64), vdir]))
        self._keys.append(k)
        self._sums.append(sm)
        self._counts.append(cnt)
        self.raw_points += len(p)

    def result(self, min_views: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (K, 3), colours (K, 3) uint8 and mean unit view directions (K, 3) (point -> camera) of the
        voxels that at least ``min_views`` different clouds hit."""
        if not self._keys:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros((0, 3))
        uniq, inv = np.unique(np.concatenate(self._keys), return_inverse=True)
        support = np.bincount(inv, minlength=len(uniq))  # one row per cloud and voxel: rows = distinct clouds
        s_all = np.concatenate(self._sums)
        c_all = np.bincount(inv, weights=np.concatenate(self._counts), minlength=len(uniq))
        tot = np.stack([np.bincount(inv, weights=s_all[:, a], minlength=len(uniq)) for a in range(9)], 1)
        keep = support >= min_views
        tot, c_all = tot[keep], c_all[keep]
        out_p = tot[:, 0:3] / c_all[:, None]
        out_c = np.clip(np.round(tot[:, 3:6] / c_all[:, None]), 0, 255).astype(np.uint8)
        out_v = tot[:, 6:9]
        out_v /= np.maximum(np.linalg.norm(out_v, axis=1, keepdims=True), 1e-9)
        return out_p, out_c, out_v


def fuse_points(chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], voxel_m: float,
                min_views: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fuse clouds given as (points (M,3), colours (M,3), view centre (3,)); see :class:`VoxelFuser`."""
    fuser = VoxelFuser(voxel_m)
    for pts, cols, centre in chunks:
        fuser.add(pts, cols, centre)
    return fuser.result(min_views)


def estimate_normals(points: np.ndarray, view_dirs: np.ndarray, k: int = 16, block: int = 200000) -> np.ndarray:
    """PCA normals (N, 3) of a cloud, oriented towards the cameras that saw each point (blockwise in memory)."""
    from scipy.spatial import cKDTree

    n = len(points)
    if n < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1))
    k = min(k, n)
    tree = cKDTree(points)
    normals = np.empty((n, 3))
    for a in range(0, n, block):
        _, idx = tree.query(points[a:a + block], k=k)
        nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
        _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
        normals[a:a + block] = vecs[:, :, 0]
    flip = np.einsum("ni,ni->n", normals, view_dirs) < 0
    normals[flip] *= -1
    return normals


def densify(view_groups: list[list[View]], cfg: DenseConfig, out_ply: Path, progress=None) -> dict:
    """Dense, fused, coloured cloud with normals into ``out_ply``; returns a summary.

    ``view_groups``: the views of each SfM model; stereo pairs are formed within a model only.
    """
    import cv2

    from swarmscan.recon.ply import write_points_ply

    view_groups = [g for g in view_groups if len(g) >= 2]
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
    fuser = VoxelFuser(voxel)
    for n_done, (g, i, j) in enumerate(jobs):
        p, c = stereo_pair_points(g[i], g[j], cfg, rgb(g, i), rgb(g, j))
        fuser.add(p, c, g[i].T_world_cam.t)
        if progress is not None:
            progress(n_done + 1, len(jobs))
    pts, cols, vdir = fuser.result(cfg.min_views)
    if len(pts) < 100:
        raise ReconstructionError(f"dense: only {len(pts)} consistent points after fusion (stereo found no "
                                  f"agreeing depth; texture too weak or poses wrong)")
    normals = estimate_normals(pts, vdir)
    write_points_ply(out_ply, pts, cols, normals)
    raw = int(fuser.raw_points)
    log.info("dense: %d stereo pairs in %d model(s), %d raw points -> %d fused points (voxel %.3f m)", len(jobs),
             len(view_groups), raw, len(pts), voxel)
    return {"stereo_pairs": len(jobs), "raw_points": raw, "fused_points": int(len(pts)), "voxel_m": voxel}
