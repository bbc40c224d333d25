"""Pose-guided pair selection: which images to match, chosen from the poses estimated in flight.

Exhaustive matching is quadratic (DESIGN.md section 7: ~0.18 s a pair on one core, a day at 1000 images);
the flight already tells where each camera was and where it looked. Two views are matched when their
cameras are spatial neighbours AND look the same way AND their footprints on the surface overlap. The
overlap test projects a grid of points of one view's footprint (at the scene depth) into the other view.
This runs across drones, so neighbouring sub-areas get linked wherever their views overlap, and the
drone's own stream is always linked to its next frames so that no image is left without partners.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from swarmscan.geometry import CameraIntrinsics, Pose

log = logging.getLogger(__name__)


def footprint_points_world(T_world_cam: Pose, K: CameraIntrinsics, depth_m: float, n: int = 5) -> np.ndarray:
    """World points (n*n, 3) of an n x n pixel grid of the view, at ``depth_m`` along the optical axis."""
    us = np.linspace(0.05, 0.95, n) * (K.width - 1)
    vs = np.linspace(0.05, 0.95, n) * (K.height - 1)
    uu, vv = np.meshgrid(us, vs)
    p_cam = K.unproject(np.stack([uu.ravel(), vv.ravel()], 1), depth_m)
    return T_world_cam.apply(p_cam)


def fraction_in_view(points_world: np.ndarray, T_world_cam: Pose, K: CameraIntrinsics) -> float:
    """Fraction of points (N, 3) in front of the camera and inside its image."""
    p_cam = T_world_cam.inverse().apply(points_world)
    uv, z = K.project(p_cam)
    ok = (z > 1e-6) & (uv[:, 0] >= 0) & (uv[:, 0] <= K.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= K.height - 1)
    return float(np.mean(ok))


def pose_guided_pairs(poses: list[Pose], intrinsics: list[CameraIntrinsics], depth_m: np.ndarray | float,
                      streams: list[tuple[str, int]] | None = None, max_neighbors: int = 12,
                      min_overlap: float = 0.15, max_view_angle_deg: float = 60.0,
                      stream_links: int = 2) -> list[tuple[int, int]]:
    """Image index pairs (i < j) worth matching.

    Args:
        poses: estimated T_world_cam per image.
        intrinsics: camera per image.
        depth_m: distance to the observed surface per image (N,) or one value, metres.
        streams: (drone_id, seq) per image; consecutive frames of a stream are always linked
            (``stream_links`` following frames) when their views overlap at all.
        max_neighbors: partners kept per image, best overlap first.
        min_overlap: minimum symmetric footprint overlap (mean of both directions).
        max_view_angle_deg: maximum angle between optical axes.
    """
    n = len(poses)
    if n < 2:
        return []
    depth = np.broadcast_to(np.asarray(depth_m, float), (n,)).copy()
    centers = np.array([p.t for p in poses])
    axes = np.array([p.R[:, 2] for p in poses])
    look = centers + axes * depth[:, None]
    # Footprint radius on the surface: half diagonal of the view at its depth.
    radius = np.array([0.5 * np.hypot(*K.footprint_m(d)) for K, d in zip(intrinsics, depth, strict=True)])
    tree = cKDTree(look)
    cos_max = np.cos(np.radians(max_view_angle_deg))
    grids = [footprint_points_world(p, K, d) for p, K, d in zip(poses, intrinsics, depth, strict=True)]
    overlap_cache: dict[tuple[int, int], float] = {}

    def overlap(i: int, j: int) -> float:
        key = (min(i, j), max(i, j))
        if key not in overlap_cache:
            a = fraction_in_view(grids[i], poses[j], intrinsics[j])
            b = fraction_in_view(grids[j], poses[i], intrinsics[i])
            overlap_cache[key] = 0.5 * (a + b)
        return overlap_cache[key]

    pairs: set[tuple[int, int]] = set()
    for i in range(n):
        cand = tree.query_ball_point(look[i], r=2.0 * radius[i])
        scored = []
        for j in cand:
            if j == i or float(axes[i] @ axes[j]) < cos_max:
                continue
            o = overlap(i, j)
            if o >= min_overlap:
                scored.append((o, j))
        scored.sort(reverse=True)
        for _, j in scored[:max_neighbors]:
            pairs.add((min(i, j), max(i, j)))
    if streams is not None:
        order = sorted(range(n), key=lambda k: streams[k])
        for a, i in enumerate(order):
            for b in range(1, stream_links + 1):
                if a + b >= len(order):
                    break
                j = order[a + b]
                if streams[j][0] != streams[i][0]:
                    break
                if overlap(i, j) > 0.0:
                    pairs.add((min(i, j), max(i, j)))
    out = sorted(pairs)
    lonely = n - len({k for p in out for k in p})
    log.info("pose-guided pairs: %d for %d images (exhaustive would be %d); %d images without partners",
             len(out), n, n * (n - 1) // 2, lonely)
    return out


def estimate_depths_from_points(poses: list[Pose], intrinsics: list[CameraIntrinsics], points_world: np.ndarray,
                                default_m: float, cells: tuple[int, int] = (16, 12), kth: int = 3) -> np.ndarray:
    """Distance (N,) from each view to the nearest surface in its view, from world points (e.g. the online
    map); ``default_m`` where too few points are in view.

    The map holds every drone's points: seen from the front facade, the back facade and the scenery behind
    the building project into the view too, and outnumber the wall (the median depth of all points in view
    was 45 m for a wall 5 m away). A coarse z-buffer keeps the near surface: the image is cut into
    ``cells``, each cell gives the ``kth`` nearest of its points (a few stray points in front of the wall do
    not count), and the view's depth is the median over the cells.
    """
    out = np.full(len(poses), float(default_m))
    if points_world is None or len(points_world) == 0:
        return out
    pts = np.asarray(points_world, float)
    if len(pts) > 200000:
        pts = pts[np.random.default_rng(0).choice(len(pts), 200000, replace=False)]
    nx, ny = cells
    for k, (T, K) in enumerate(zip(poses, intrinsics, strict=True)):
        uv, z = K.project(T.inverse().apply(pts))
        ok = (z > 0.3) & (uv[:, 0] >= 0) & (uv[:, 0] < K.width) & (uv[:, 1] >= 0) & (uv[:, 1] < K.height)
        if ok.sum() < 10:
            continue
        uv, z = uv[ok], z[ok]
        cell = (np.minimum((uv[:, 1] * ny / K.height).astype(int), ny - 1) * nx
                + np.minimum((uv[:, 0] * nx / K.width).astype(int), nx - 1))
        order = np.lexsort((z, cell))  # by cell, nearest first
        cell, z = cell[order], z[order]
        first = np.r_[0, np.flatnonzero(np.diff(cell)) + 1]
        counts = np.diff(np.r_[first, len(cell)])
        near = z[first[counts >= kth] + kth - 1]
        if len(near):
            out[k] = float(np.median(near))
    return out


def depth_to_box(poses: list[Pose], box) -> np.ndarray:
    """Distance (N,) along each optical axis to where it enters ``box`` (slab method); NaN if it misses."""
    c = np.array([p.t for p in poses])
    d = np.array([p.R[:, 2] for p in poses])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (box.min - c) / d
        t2 = (box.max - c) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_far >= np.maximum(t_near, 0.0)) & (t_near > 0)
    return np.where(hit, t_near, np.nan)
