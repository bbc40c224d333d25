"""Distance from the camera to the wall ahead, from recently triangulated points.

The center keeps the distance D to the facade with it (paper section 3.1: "on each step the drone tries to keep
the desired distance to the building using a distance approximation from the online map"). Only points that
project into the central part of the image count — that is the wall the drone faces — and the estimate is robust:
the sorted depths are split into surfaces at gaps, the nearest surface holding a fair share of the points is
the wall ahead (background seen past a corner or through a gap lies behind it), and the distance is its
median depth. A balcony or
protrusion in front of the camera therefore *does* shorten the distance (the drone should back off), while a few
wrong triangulations do not move it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class WallDistanceConfig:
    """How the wall ahead is selected among the triangulated points."""

    central_fraction: float = 0.5
    """Width and height of the central image window, as a fraction of the image (0.5 = middle half)."""
    gap_m: float = 0.3
    """Sorted depths split into surfaces at gaps wider than this (metres) ..."""
    gap_relative: float = 0.08
    """... or than this fraction of the depth, whichever is larger (a pilaster 0.25 m out stays wall)."""
    min_surface_fraction: float = 0.2
    """The wall ahead is the nearest surface holding at least this fraction of the points (a balcony filling
    a fifth of the view counts; a few wrong triangulations do not)."""
    min_points: int = 8
    """Fewer points than this in the window: no estimate."""
    max_depth_m: float = 60.0
    """Points farther than this are ignored outright (badly conditioned triangulations)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.central_fraction <= 1.0:
            raise ConfigError(f"central_fraction must be in (0, 1], got {self.central_fraction}")
        if not 0.0 < self.min_surface_fraction <= 1.0:
            raise ConfigError(f"min_surface_fraction must be in (0, 1], got {self.min_surface_fraction}")
        if self.min_points < 3:
            raise ConfigError(f"min_points must be >= 3, got {self.min_points}")


@dataclass(frozen=True)
class WallDistance:
    """The wall ahead as seen from one camera pose."""

    ok: bool
    """True if enough points supported an estimate; otherwise the other fields are NaN / zero."""
    distance_m: float
    """Median depth along the optical axis of the wall points in the central window, metres."""
    nearest_m: float
    """The 5th-percentile depth of that surface (its closest part), metres; useful as a safety value."""
    perpendicular_m: float
    """Distance from the camera to the plane fitted to the wall points, metres (NaN if not fitted)."""
    normal_world: np.ndarray
    """(3,) unit normal of that plane, pointing from the wall towards the camera (NaN if not fitted)."""
    n_points: int
    """Number of wall points used."""
    spread_m: float
    """Interquartile range of their depth, metres: large on an uneven wall."""


def _no_estimate(n: int) -> WallDistance:
    nan = float("nan")
    return WallDistance(False, nan, nan, nan, np.full(3, nan), n, nan)


def nearest_surface(depth_m: np.ndarray, config: WallDistanceConfig | None = None) -> np.ndarray:
    """Mask (N,) of the depths (N,) that belong to the nearest surface holding enough of them."""
    c = config or WallDistanceConfig()
    z = np.asarray(depth_m, float)
    order = np.argsort(z)
    zs = z[order]
    gaps = np.diff(zs) > np.maximum(c.gap_m, c.gap_relative * zs[1:])
    label = np.concatenate([[0], np.cumsum(gaps)])
    counts = np.bincount(label)
    big = np.flatnonzero(counts >= c.min_surface_fraction * len(z))
    chosen = int(big[0]) if big.size else int(np.argmax(counts))
    mask = np.zeros(len(z), bool)
    mask[order[label == chosen]] = True
    return mask


def estimate_wall_distance(points_world: np.ndarray, T_world_cam: Pose, intrinsics: CameraIntrinsics,
                           config: WallDistanceConfig | None = None) -> WallDistance:
    """Distance to the wall ahead from 3D points (N, 3) in world coordinates, seen from ``T_world_cam``."""
    c = config or WallDistanceConfig()
    p = np.asarray(points_world, float).reshape(-1, 3)
    if p.shape[0] == 0:
        return _no_estimate(0)
    p_cam = T_world_cam.inverse().apply(p)
    z = p_cam[:, 2]
    front = (z > 0.1) & (z < c.max_depth_m)
    if not np.any(front):
        return _no_estimate(0)
    uv, _ = intrinsics.project(p_cam[front])
    half_w = 0.5 * c.central_fraction * intrinsics.width
    half_h = 0.5 * c.central_fraction * intrinsics.height
    in_win = (np.abs(uv[:, 0] - intrinsics.cx) <= half_w) & (np.abs(uv[:, 1] - intrinsics.cy) <= half_h)
    zw = z[front][in_win]
    pw = p[front][in_win]
    if zw.size < c.min_points:
        return _no_estimate(int(zw.size))
    surface = nearest_surface(zw, c)
    zs, ps = zw[surface], pw[surface]
    if zs.size < c.min_points:
        return _no_estimate(int(zs.size))
    q5, q25, q50, q75 = np.percentile(zs, [5, 25, 50, 75])
    z_near = float(q5)
    perp, normal = float("nan"), np.full(3, np.nan)
    if zs.size >= 10:
        centroid = np.median(ps, axis=0)
        _, sv, vt = np.linalg.svd(ps - centroid, full_matrices=False)
        if sv[1] > 3.0 * sv[2]:  # the points span a surface, not a line
            n = vt[2]
            cam = T_world_cam.t
            if n @ (cam - centroid) < 0:
                n = -n
            normal = n
            perp = float(n @ (cam - centroid))
    return WallDistance(True, float(q50), z_near, perp, normal, int(zs.size), float(q75 - q25))
