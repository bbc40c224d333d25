"""Absolute heading: the IMU's yaw bias and drift rate, observed from the building's walls.

A low-cost drone has no usable magnetometer near a building: its IMU yaw starts at the heading it was
told (a hand-placement error of a few degrees) and drifts at a constant-ish rate. Visual odometry cannot
see either — it builds its map in whatever heading the drone believes — and over a 40 m facade a 4 degree
error is already a 3 m position error.

The building gives the missing reference: the rough bounds the mission was planned from are a box
aligned with the mission frame, so every wall is parallel to the x or the y axis. When the camera faces a
wall, the landmarks on it lie on a vertical plane; the direction of that plane in the drone's map, compared
with the nearest axis, is the map's heading error. :class:`YawBiasFilter` turns those fixes into the IMU's
bias and drift rate (two states), so the heading also holds where no wall is in view.

Over the roof the camera looks straight down and no wall is in view, but the roof's outline is: the
coping along each edge is a long straight line in the image, and with the image plane parallel to the
roof a horizontal line keeps its direction under the projection. Its direction in the image, turned by the
camera's estimated rotation, is a world direction that must lie along an axis: :func:`nadir_line_heading_error`
gives the heading error from it (measured on the paper scenario's captures against the truth: within
~0.03 deg of the true error of the estimate). The outer drones see a side edge at every row's end, all
drones the front and back edges on the first and last rows.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import looks_down_within, wrap_angle

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class HeadingConfig:
    """Noise model of the IMU yaw and how wall fixes are taken."""

    use_wall_fixes: bool = True
    """Observe the heading from walls (assumes walls parallel to the mission frame's x or y axis, as the rough
    bounds box is); off: the yaw bias is learnt from PnP alone, relative to the drone's own map."""
    initial_yaw_std_deg: float = 3.0
    """Uncertainty of the heading the drone was placed with, degrees."""
    initial_rate_std_dps: float = 0.03
    """Prior uncertainty of the IMU's yaw drift rate, degrees per second."""
    yaw_random_walk_deg_rt_s: float = 0.03
    """Random walk of the yaw bias, degrees per square root of a second."""
    rate_random_walk_dps_rt_s: float = 2e-4
    """Random walk of the drift rate, degrees per second per square root of a second."""
    wall_fix_std_deg: float = 1.0
    """Standard deviation of one wall fix, degrees. Consecutive fixes share most of their landmarks, so their
    errors are correlated: this is larger than one fix's scatter, and fixes are spaced in time."""
    min_fix_interval_s: float = 1.0
    """At most one wall fix per this many seconds, seconds."""
    gate_sigma: float = 3.0
    """An observation farther than this many standard deviations of its innovation is rejected (a wrong wall:
    a corner, the roof edge seen at an angle)."""
    reset_after_rejects: int = 4
    """After this many observations in a row gated out, the filter admits it was wrong: the bias uncertainty is
    reset to the placement's and the next observation is taken."""
    pnp_yaw_std_deg: float = 4.0
    """Standard deviation given to the map-relative yaw of one PnP pose as an observation of the bias; large:
    the map's heading is what the drone believed, it only steadies the short term, degrees."""
    pnp_yaw_before_first_fix: bool = False
    """Let the PnP yaw observe the bias before the first wall or line fix too (with both kinds of fix off it
    always does). Off: until then the map's heading is the placement's, and the observations only made the bias
    look known (the localizer's ``_learn_yaw_bias``)."""
    max_fix_deg: float = 12.0
    """A wall direction farther than this from the nearest axis is not taken as a wall of the box, degrees."""
    max_view_pitch_deg: float = 20.0
    """Fixes only while the camera looks within this of horizontal (facing a facade), degrees."""
    min_points: int = 25
    """Landmarks on the wall plane needed for a fix."""
    min_extent_m: float = 2.5
    """The wall landmarks must span at least this much along the wall, metres (angle conditioning)."""
    inlier_m: float = 0.06
    """Distance to the wall line within which a landmark counts as on it (RANSAC), metres."""
    min_inlier_fraction: float = 0.5
    """A wall line supported by fewer of the landmarks than this is not a fix (clutter, corners)."""
    use_line_fixes: bool = True
    """Observe the heading from long straight lines (the roof's edges) while the camera looks straight down."""
    line_max_tilt_deg: float = 8.0
    """Line fixes only while the optical axis is within this of straight down, degrees (the image plane must be
    parallel to the roof for a line to keep its direction)."""
    line_min_length_frac: float = 0.25
    """Segments shorter than this fraction of the image width are ignored (gravel, noise)."""
    line_min_total_frac: float = 0.4
    """The agreeing segments must add up to this fraction of the image width."""
    line_max_spread_deg: float = 0.4
    """Segments within this of their length-weighted median direction agree; the rest are other lines, degrees."""
    line_fix_std_deg: float = 0.25
    """Standard deviation of one line fix, degrees (the camera's rotation noise dominates the line's)."""

    def __post_init__(self) -> None:
        for name in ("initial_yaw_std_deg", "initial_rate_std_dps", "wall_fix_std_deg", "pnp_yaw_std_deg",
                     "inlier_m", "min_extent_m", "line_fix_std_deg", "line_max_spread_deg", "line_min_length_frac"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"heading.{name} must be > 0, got {getattr(self, name)}")
        if self.yaw_random_walk_deg_rt_s < 0 or self.rate_random_walk_dps_rt_s < 0:
            raise ConfigError("heading random walks must be >= 0")
        if self.min_points < 5:
            raise ConfigError(f"heading.min_points must be >= 5, got {self.min_points}")


class YawBiasFilter:
    """Two-state Kalman filter on the IMU's yaw bias ``b`` (reported minus true) and its rate, radians."""

    def __init__(self, bias0_rad: float, config: HeadingConfig):
        self.cfg = config
        self.x = np.array([wrap_angle(bias0_rad), 0.0])
        self.P = np.diag([math.radians(config.initial_yaw_std_deg) ** 2,
                          math.radians(config.initial_rate_std_dps) ** 2])
        self.n_wall_fixes = 0
        self.n_line_fixes = 0
        self._rejects_in_row: dict[str, int] = {}  # per kind of observation

    @property
    def bias_rad(self) -> float:
        return float(self.x[0])

    @property
    def rate_radps(self) -> float:
        return float(self.x[1])

    def predict(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        F = np.array([[1.0, dt_s], [0.0, 1.0]])
        qb = math.radians(self.cfg.yaw_random_walk_deg_rt_s) ** 2 * dt_s
        qr = math.radians(self.cfg.rate_random_walk_dps_rt_s) ** 2 * dt_s
        self.x = F @ self.x
        self.x[0] = wrap_angle(self.x[0])
        self.P = F @ self.P @ F.T + np.diag([qb, qr])

    def update(self, bias_meas_rad: float, std_rad: float, source: str = "") -> float | None:
        """Fuse one observation of the bias; returns the change of the bias estimate (None: gated out), rad.

        ``source`` names the kind of observation (``wall``, ``pnp``): rejections in a row are counted per kind,
        so the frequent, loose PnP observations do not hide that every wall fix disagrees.
        """
        y = wrap_angle(bias_meas_rad - self.x[0])
        S = self.P[0, 0] + std_rad ** 2
        if y * y > self.cfg.gate_sigma ** 2 * S:
            self._rejects_in_row[source] = self._rejects_in_row.get(source, 0) + 1
            if self._rejects_in_row[source] < self.cfg.reset_after_rejects:
                return None
            self.P[0, 0] = max(self.P[0, 0], math.radians(self.cfg.initial_yaw_std_deg) ** 2)
            self.P[0, 1] = self.P[1, 0] = 0.0
            S = self.P[0, 0] + std_rad ** 2
        self._rejects_in_row[source] = 0
        K = self.P[:, 0] / S
        self.x = self.x + K * y
        self.x[0] = wrap_angle(self.x[0])
        self.P = self.P - np.outer(K, self.P[0, :])
        return float(K[0] * y)


@dataclass(frozen=True)
class WallFix:
    """The map's heading error seen on one wall."""

    error_rad: float
    """Direction of the wall in the map minus the direction of the nearest axis, radians."""
    n_inliers: int
    """Landmarks on the wall line."""
    extent_m: float
    """Their spread along the wall, metres."""


def wall_heading_error(points_world: np.ndarray, config: HeadingConfig,
                       rng: np.random.Generator | None = None) -> WallFix | None:
    """RANSAC line through the landmarks' horizontal positions; the line's angle to the nearest axis.

    Walls are vertical, so a wall is a line in the xy plane; protruding pilasters and balconies, recessed
    windows and the ground in front are outliers of the dominant face. None when the landmarks do not show one
    clear, long enough wall (a corner, the roof, clutter).
    """
    c = config
    P = np.asarray(points_world, float).reshape(-1, 3)[:, :2]
    n = len(P)
    if n < c.min_points:
        return None
    rng = rng or np.random.default_rng(0)
    best: np.ndarray | None = None
    best_count = 0
    for _ in range(60):
        i, j = rng.choice(n, size=2, replace=False)
        d = P[j] - P[i]
        L = float(np.hypot(*d))
        if L < 0.5:
            continue
        nrm = np.array([-d[1], d[0]]) / L
        inl = np.abs((P - P[i]) @ nrm) < c.inlier_m
        k = int(np.count_nonzero(inl))
        if k > best_count:
            best_count, best = k, inl
    if best is None or best_count < max(c.min_points, c.min_inlier_fraction * n):
        return None
    Q = P[best]
    Q0 = Q - Q.mean(axis=0)
    _, _, Vt = np.linalg.svd(Q0, full_matrices=False)
    direction = Vt[0]
    # refit once on the refined line's inliers
    nrm = np.array([-direction[1], direction[0]])
    inl = np.abs((P - Q.mean(axis=0)) @ nrm) < c.inlier_m
    if np.count_nonzero(inl) >= c.min_points:
        Q = P[inl]
        Q0 = Q - Q.mean(axis=0)
        _, _, Vt = np.linalg.svd(Q0, full_matrices=False)
        direction = Vt[0]
    along = Q0 @ direction
    extent = float(np.percentile(along, 95) - np.percentile(along, 5))
    if extent < c.min_extent_m:
        return None
    ang = math.atan2(direction[1], direction[0])
    err = (ang + math.pi / 4) % (math.pi / 2) - math.pi / 4  # to the nearest multiple of 90 degrees
    if abs(err) > math.radians(c.max_fix_deg):
        return None
    return WallFix(float(err), len(Q), extent)


@dataclass(frozen=True)
class LineFix:
    """The camera's heading error seen on straight lines of the roof's outline."""

    error_rad: float
    """Direction of the lines in the world (by the estimated rotation) minus the nearest axis, radians."""
    n_segments: int
    """Agreeing line segments."""
    length_px: float
    """Their total length, pixels."""


def nadir_line_heading_error(gray: np.ndarray, R_world_cam: np.ndarray, config: HeadingConfig) -> LineFix | None:
    """Heading error of ``R_world_cam`` from the long straight lines of a (nearly) straight-down image.

    ``gray``: the undistorted grey image. With the optical axis vertical, a horizontal world line projects to an
    image line of the same direction, so ``R_world_cam`` maps the segment's direction to the world, where the
    building's edges lie along x or y. Segments are found by OpenCV's line segment detector; the long ones
    that agree on a direction (length-weighted median) give the fix. None when the camera is not looking down,
    or no long, agreeing lines near an axis are in view.
    """
    import cv2

    c = config
    R = np.asarray(R_world_cam, float)
    if not looks_down_within(R, c.line_max_tilt_deg):
        return None
    try:  # a detector per call: one object shared by the drones' localizer threads corrupts its state
        segs = cv2.createLineSegmentDetector().detect(np.ascontiguousarray(gray))[0]
    except cv2.error as exc:  # LSD asserts on some degenerate regions; no fix from this image then
        logger.debug("line segment detector failed: %s", exc)
        return None
    if segs is None:
        return None
    s = segs.reshape(-1, 4).astype(float)
    d = s[:, 2:] - s[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    width = float(gray.shape[1])
    keep = length >= c.line_min_length_frac * width
    if not keep.any():
        return None
    d, length = d[keep] / length[keep, None], length[keep]
    w = d @ R[:2, :2].T  # world xy of each direction (the camera's z column adds nothing: the image has no z)
    ang = np.arctan2(w[:, 1], w[:, 0])
    err = (ang + math.pi / 4) % (math.pi / 2) - math.pi / 4
    order = np.argsort(err)
    cum = np.cumsum(length[order])
    med = float(err[order][np.searchsorted(cum, 0.5 * cum[-1])])
    agree = np.abs(err - med) <= math.radians(c.line_max_spread_deg)
    total = float(length[agree].sum())
    if total < c.line_min_total_frac * width:
        return None
    e = float(np.sum(err[agree] * length[agree]) / total)
    if abs(e) > math.radians(c.max_fix_deg):
        return None
    return LineFix(e, int(np.count_nonzero(agree)), total)
