"""Building edges from one keyframe's triangulated tracks: the vertical border (a corner) and the roof line.

Paper section 3: "if a drone reaches a vertical border of the building, then the corner has been achieved ...
if it reaches a horizontal border, it has flown up enough to reach the Z border". Here a border is where the
facade ends *inside the image*: the tracks are split by their depth into wall (about the wall distance D),
background (much farther: neighbours, distant ground; inverse depth near zero, so well classified even though
their depth itself is poorly known) and ground near the building (ignored). The facade ends at a column (row)
if the wall's tracks stop there while background tracks — or an empty band, e.g. sky — lie beyond. The
border's world coordinate is the median of the wall points next to it, so the center can compare it with the
rough bounds and shorten the trajectory.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EdgeConfig:
    """Thresholds of the border detector."""

    wall_depth_range: tuple[float, float] = (0.5, 1.25)
    """Tracks with depth in this range times the wall's depth are wall (balconies stand out, closer)."""
    background_ratio: float = 1.5
    """Tracks deeper than this times the wall's depth (or at infinity) are background: nothing there occludes
    them, so the facade does not continue in front of them (far ground past a corner counts too)."""
    ground_z_max_m: float = 0.3
    """Tracks lower than this (world z) and nearer than the background are ground in front of the building,
    ignored, metres."""
    min_wall_points: int = 20
    """Fewer wall tracks than this: no decision."""
    max_gap_px: float = 40.0
    """The wall's extent ends at the first gap wider than this between its tracks (from the image's middle
    towards the asked side), pixels."""
    margin_px: float = 25.0
    """The wall must end at least this far inside the image to count as a border, pixels."""
    min_background: int = 6
    """Background tracks beyond the border needed for a confident detection."""
    empty_density_ratio: float = 0.15
    """Without background tracks, the band beyond the wall counts as empty (sky) if it has fewer FAST corners
    per pixel than this fraction of the wall's band (needs the image), with lower confidence."""
    min_empty_fraction: float = 0.12
    """The empty band must be at least this fraction of the image wide (high) to be judged."""
    continue_density_ratio: float = 0.6
    """... and at least half of the sub-bands beyond must be less than this fraction as textured as the wall
    (beyond a facade that is merely not tracked yet, every sub-band is as textured as the wall)."""
    texture_end_ratio: float = 0.3
    """Beyond the last wall track, the facade's rim ends where the image's gradient energy falls below this
    fraction of the wall's (used when nothing is tracked beyond, e.g. sky above the roof)."""
    edge_band_px: float = 20.0
    """Wall tracks within this distance of the border give its world coordinate, pixels."""

    def __post_init__(self) -> None:
        lo, hi = self.wall_depth_range
        if not 0 < lo < 1 < hi:
            raise ConfigError(f"wall_depth_range {self.wall_depth_range} must bracket 1")
        if self.background_ratio <= hi:
            raise ConfigError("background_ratio must exceed the wall depth range")


@dataclass(frozen=True)
class Border:
    """A detected (or not) border of the facade."""

    found: bool
    """True if the facade visibly ends in the image on the asked side."""
    kind: str
    """'vertical' (a corner) or 'roof'."""
    point_world: np.ndarray
    """(3,) world point on the border (median of the wall points next to it); NaN if not found."""
    coordinate_m: float
    """For 'vertical': the world x of the corner; for 'roof': the world z of the roof line; NaN if not found."""
    image_coordinate_px: float
    """Column (vertical) or row (roof) of the border in the image, pixels."""
    confidence: float
    """0..1: how clearly the facade ends (background seen beyond it > empty band > nothing)."""
    n_wall: int
    """Wall tracks used."""
    n_beyond: int
    """Background tracks beyond the border."""


def _not_found(kind: str, n_wall: int = 0) -> Border:
    nan = float("nan")
    return Border(False, kind, np.full(3, nan), nan, nan, 0.0, n_wall, 0)


def classify_tracks(px: np.ndarray, inv_depth: np.ndarray, T_world_cam: Pose, intrinsics: CameraIntrinsics,
                    wall_distance_m: float, config: EdgeConfig | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                                        np.ndarray]:
    """Split tracks (N, 2) with inverse depths (N,) into wall and background; also their world points (N, 3).

    Returns (wall mask, background mask, world points; inf for points at infinity).
    """
    c = config or EdgeConfig()
    px = np.asarray(px, float).reshape(-1, 2)
    inv = np.asarray(inv_depth, float).reshape(-1)
    rays = np.stack([(px[:, 0] - intrinsics.cx) / intrinsics.fx, (px[:, 1] - intrinsics.cy) / intrinsics.fy,
                     np.ones(len(px))], axis=1)
    with np.errstate(divide="ignore"):
        depth = np.where(inv > 1e-6, 1.0 / np.maximum(inv, 1e-6), np.inf)
    finite = np.isfinite(depth)
    pts = np.full((len(px), 3), np.inf)
    pts[finite] = T_world_cam.apply(rays[finite] * depth[finite, None])
    # the wall's own depth: the median of the tracks around the given distance (which may be a balcony's)
    around = (finite & (depth > 0.6 * wall_distance_m) & (depth < 1.6 * wall_distance_m)
              & (pts[:, 2] >= c.ground_z_max_m))
    d_ref = float(np.median(depth[around])) if np.count_nonzero(around) >= 10 else wall_distance_m
    d_ref = max(d_ref, wall_distance_m)
    background = (~finite) | (depth >= c.background_ratio * d_ref)
    ground = finite & (pts[:, 2] < c.ground_z_max_m) & ~background
    lo, hi = c.wall_depth_range
    wall = finite & (depth >= lo * d_ref) & (depth <= hi * d_ref) & ~ground
    return wall, background, pts


def _corner_density(gray: np.ndarray, x0: int, x1: int, y0: int, y1: int) -> float:
    """FAST corners per 1000 pixels in a window of a grey image (0 for an empty window)."""
    import cv2

    x0, x1 = max(0, x0), min(gray.shape[1], x1)
    y0, y1 = max(0, y0), min(gray.shape[0], y1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return float("nan")
    kps = cv2.FastFeatureDetector_create(threshold=12, nonmaxSuppression=True).detect(gray[y0:y1, x0:x1])
    return 1000.0 * len(kps) / float((x1 - x0) * (y1 - y0))


def _texture_end(gray: np.ndarray, axis: int, towards_high: bool, edge_img: float, band: tuple[int, int],
                 c: EdgeConfig) -> float:
    """Image coordinate where the texture stops beyond ``edge_img`` (the untracked rim of the facade)."""
    import cv2

    g = gray.astype(np.float32)
    energy = np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)) + np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3))
    lo, hi = max(0, band[0]), min(gray.shape[1 - axis], band[1])
    if hi - lo < 8:
        return edge_img
    profile = energy[:, lo:hi].mean(axis=1) if axis == 1 else energy[lo:hi, :].mean(axis=0)
    profile = np.convolve(profile, np.ones(5) / 5.0, mode="same")
    e = int(round(edge_img))
    m = int(c.margin_px)
    ref_part = profile[max(0, e - 4 * m):e] if towards_high else profile[e:e + 4 * m]
    if ref_part.size == 0:
        return edge_img
    ref = float(np.median(ref_part))
    steps = range(e, len(profile)) if towards_high else range(e, -1, -1)
    for i in steps:
        if profile[i] < c.texture_end_ratio * ref:
            rest = profile[i:] if towards_high else profile[:i + 1]
            if np.mean(rest > c.texture_end_ratio * ref) > 0.1:  # texture resumes: not the facade's end
                return float("nan")
            return float(i)
    return float("nan")


def _detect(px: np.ndarray, inv_depth: np.ndarray, T_world_cam: Pose, intrinsics: CameraIntrinsics,
            wall_distance_m: float, axis: int, towards_high: bool, kind: str, config: EdgeConfig,
            gray: np.ndarray | None) -> Border:
    c = config
    if len(px) == 0 or not np.isfinite(wall_distance_m) or wall_distance_m <= 0:
        return _not_found(kind)
    px = np.asarray(px, float).reshape(-1, 2)
    wall, bg, pts = classify_tracks(px, inv_depth, T_world_cam, intrinsics, wall_distance_m, c)
    n_wall = int(np.count_nonzero(wall))
    if n_wall < c.min_wall_points:
        return _not_found(kind, n_wall)
    size = intrinsics.width if axis == 0 else intrinsics.height
    sgn = 1.0 if towards_high else -1.0
    coord = px[:, axis] * sgn  # from here on "beyond" is always towards larger values
    other = px[:, 1 - axis]
    wc = np.sort(coord[wall])
    # the wall's contiguous extent from its median towards the asked side: stop at the first gap
    med = float(np.median(wc))
    run = wc[wc >= med]
    gaps = np.flatnonzero(np.diff(run) > c.max_gap_px)
    edge = float(run[gaps[0]] if gaps.size else run[-1])
    limit = (size - 1) if towards_high else 0.0
    inside = limit * sgn - edge
    if inside < c.margin_px:
        return _not_found(kind, n_wall)
    o_lo, o_hi = np.percentile(other[wall], [5, 95])
    in_band = (other >= o_lo) & (other <= o_hi)
    beyond = coord > edge + 2.0
    next_wall = coord[wall & beyond]
    stop = float(next_wall.min()) if next_wall.size else np.inf  # background only up to the next wall
    bg_beyond = bg & beyond & in_band & (coord < stop)
    n_beyond = int(np.count_nonzero(bg_beyond))
    border_px = edge
    if n_beyond >= c.min_background:
        first_bg = float(np.min(coord[bg_beyond]))
        # the border lies between the last wall track and the first background one, near the wall's
        border_px = edge + min(0.5 * (first_bg - edge), 0.25 * c.max_gap_px)
        confidence = float(max(0.5, min(1.0, n_beyond / (3.0 * c.min_background))))
    elif gray is not None and not np.isfinite(stop) and inside >= c.min_empty_fraction * size:
        # nothing tracked beyond: is it empty (sky) or just not triangulated yet? Compare corner densities.
        e_img = edge * sgn
        m = int(c.margin_px)
        empty_rows = (int(o_lo), int(o_hi))
        if axis == 1:
            xs, ys_w = (int(o_lo), int(o_hi)), (int(e_img), int(e_img) + 4 * m)
            ys_b = (0, int(e_img) - m) if not towards_high else (int(e_img) + m, size)
            d_wall = _corner_density(gray, xs[0], xs[1], ys_w[0], ys_w[1])
            d_beyond = _corner_density(gray, xs[0], xs[1], ys_b[0], ys_b[1])
        else:
            # per horizontal sub-band: sky beyond a corner is empty, the ground below it is not, but beyond a
            # facade that merely is not tracked yet every sub-band is as textured as the wall
            xs_w = (int(e_img) - 4 * m, int(e_img)) if towards_high else (int(e_img), int(e_img) + 4 * m)
            xs_b = (int(e_img) + m, size) if towards_high else (0, int(e_img) - m)
            edges_y = np.linspace(o_lo, o_hi, 5).astype(int)
            ratios: list[tuple[float, tuple[int, int]]] = []
            for y0, y1 in zip(edges_y[:-1], edges_y[1:], strict=True):
                dw = _corner_density(gray, xs_w[0], xs_w[1], y0, y1)
                db = _corner_density(gray, xs_b[0], xs_b[1], y0, y1)
                if np.isfinite(dw) and np.isfinite(db) and dw > 0:
                    ratios.append((db / dw, (int(y0), int(y1))))
            r = np.array([q for q, _ in ratios])
            # sky lies above the ground: the empty sub-band beyond a corner is the top one
            plausible = (r.size >= 2 and np.count_nonzero(r < c.continue_density_ratio) >= r.size / 2
                         and int(np.argmin(r)) == 0)
            d_wall, d_beyond = 1.0, (float(r.min()) if plausible else np.inf)
            if plausible:
                empty_rows = ratios[0][1]
        if not (np.isfinite(d_wall) and np.isfinite(d_beyond)) or d_beyond > c.empty_density_ratio * d_wall:
            return _not_found(kind, n_wall)
        confidence = 0.5
        band = (int(o_lo), int(o_hi)) if axis == 1 else empty_rows
        end_img = _texture_end(gray, axis, towards_high, edge * sgn, band, c)
        if not np.isfinite(end_img):
            return _not_found(kind, n_wall)
        border_px = end_img * sgn
    else:
        return _not_found(kind, n_wall)
    near = wall & (np.abs(coord - edge) <= c.edge_band_px)
    if np.count_nonzero(near) < 3:
        near = wall & (np.abs(coord - edge) <= 3 * c.edge_band_px)
    # the border's world point: the ray through the border pixel, at the depth of the wall next to it
    T_cw = T_world_cam.inverse()
    depth = float(np.median(T_cw.apply(pts[near])[:, 2]))
    uv = np.array([intrinsics.cx, intrinsics.cy], float)
    uv[axis] = border_px * sgn
    uv[1 - axis] = float(np.median(other[near]))
    p = T_world_cam.apply(intrinsics.unproject(uv[None, :], depth)[0])
    value = float(p[2] if kind == "roof" else p[0])
    return Border(True, kind, p, value, border_px * sgn, confidence, n_wall, n_beyond)


def detect_vertical_border(px: np.ndarray, inv_depth: np.ndarray, T_world_cam: Pose, intrinsics: CameraIntrinsics,
                           wall_distance_m: float, side: Literal["right", "left"] = "right",
                           config: EdgeConfig | None = None, gray: np.ndarray | None = None) -> Border:
    """Does the facade end on the image's ``side`` (the direction of flight)? If so, where is the corner?

    ``px`` (N, 2) and ``inv_depth`` (N,) are one keyframe's tracks (``PoseEstimate.track_px`` /
    ``track_inv_depth``), seen from ``T_world_cam``; ``wall_distance_m`` is the current wall distance.
    ``gray`` (H, W), the keyframe's image, lets a textureless band (sky) beyond the wall count as its end.
    """
    if side not in ("right", "left"):
        raise ConfigError(f"side must be 'right' or 'left', got {side!r}")
    return _detect(px, inv_depth, T_world_cam, intrinsics, wall_distance_m, 0, side == "right", "vertical",
                   config or EdgeConfig(), gray)


def detect_roof_line(px: np.ndarray, inv_depth: np.ndarray, T_world_cam: Pose, intrinsics: CameraIntrinsics,
                     wall_distance_m: float, config: EdgeConfig | None = None,
                     gray: np.ndarray | None = None) -> Border:
    """Does the facade end towards the top of the image? If so, the world z of the roof line.

    Above a roof there is mostly sky, with no tracks at all: pass the keyframe's ``gray`` image so that a
    textureless band above the wall counts as the facade's end.
    """
    return _detect(px, inv_depth, T_world_cam, intrinsics, wall_distance_m, 1, False, "roof", config or EdgeConfig(),
                   gray)
