"""Snake trajectories inside one sub-area (paper Figure 2, and Figure 4's sub-sub-areas).

Geometry of one drone's scan, for a sub-area slab ``[x_lo, x_hi]`` of the building box:

* **front**: rows at ``y = y_min - D`` (distance D to the front wall), camera yaw +90° + A, pitch 0;
  rows from the lowest flyable height up to the roof line, evenly spaced at most ``H_max = (1 - o_v) b``
  apart; capture points along each row evenly spaced at most ``(1 - o_h) a`` apart, the first and last
  at the slab's edges so neighbouring drones' images join across the gap G.
* **roof**: rows along x at height D above the roof (``z_max + D``), from the front edge to the back edge
  (rows ``(1 - o_v) b_roof`` apart along y), camera yaw +90° and pitch R (default -90°, nadir: the
  footprint is then the same a x b as on the walls and the flat roof is covered evenly).
* **back**: like the front at ``y = y_max + D``, camera yaw -90° + A, top to bottom.
* **left** / **right** (not in the paper): the side facades at the building's x ends, ``x = x_min - D``
  (camera yaw 0° + A) and ``x = x_max + D`` (yaw 180° + A), rows at the front's heights, captures along y
  spaced like the front's along x. The drone of the first sub-area flies the left one, the drone of the last
  sub-area the right one, after its back facade: its way home to the base in front runs past that side of
  the building anyway. Two captures at each end of a side snake look at the building's vertical corner at
  30° and 60° (:func:`corner_captures`) so photogrammetry can chain the side's images to the back's and front's.

Between parts the drone first climbs to ``z_max + D`` and then moves horizontally, so no straight leg
comes closer than D to the building's edges; legs to and from a side facade instead go round the building
on the ring at distance D (:func:`ring_route`), which is shorter and stays in the drone's own air. A follower
gets the snake's corners and every capture point.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3, R_world_cam_from_yaw_pitch

_EPS = 1e-6


BRIDGE_PITCHES_DEG = (-30.0, -60.0)
"""Gimbal pitches of the bridge captures over a roof edge, facade side first (views ~30 degrees apart)."""

SIDES = ("left", "right")
"""Side facade segment names: ``left`` is the wall x = x_min (seen from -x), ``right`` the wall x = x_max."""

SIDE_YAW_DEG = {"left": 0.0, "right": 180.0}
"""Camera yaw (before the offset A) that looks straight at each side facade."""


class RawPoint(NamedTuple):
    """A waypoint before timing: position (3,), camera yaw/pitch in degrees, segment label, capture flag."""

    position: np.ndarray
    yaw_deg: float
    pitch_deg: float
    segment: str
    capture: bool
    bridge: bool = False


@dataclass(frozen=True)
class ScanGeometry:
    """Shared scan settings of every drone (all lengths metres, angles degrees)."""

    distance_m: float
    """D: distance to facades and to the roof."""
    footprint_m: tuple[float, float]
    """(a, b) footprint on a facade at distance D (width along the row, height)."""
    footprint_roof_m: tuple[float, float]
    """Footprint on the roof: along x, along y."""
    roof_view_offset_m: float
    """How far ahead (+y) of the drone the roof footprint's centre lies (0 at nadir)."""
    overlap_vertical: float
    """Target overlap between rows."""
    overlap_horizontal: float
    """Target overlap along rows."""
    yaw_offset_deg: float = 0.0
    """A: camera yaw relative to the facade normal."""
    roof_pitch_deg: float = -90.0
    """R: camera pitch over the roof."""
    takeoff_height_m: float = 2.0
    """Height above the building's base of the lowest facade row."""
    bridge_pitches_deg: tuple[float, ...] = BRIDGE_PITCHES_DEG
    """Gimbal pitches of the bridge captures where the view turns from the front facade to the roof (and,
    reversed, from the roof to the back facade); empty: none, as in the paper."""
    corner_captures: bool = True
    """Two captures of the building's vertical corner (30 and 60 degrees) at each end of a side facade's snake:
    the side's images look 90 degrees away from the front's and back's, too far apart for feature matching."""
    scale_climb_m: float = 0.0
    """Before the first row, climb this far straight up in front of its start and come back down, the camera on
    the facade (no captures); 0: none, as in the paper. Why: a monocular map's metric scale comes from the
    optical flow (a few per cent off on a low-cost drone) until the barometer sees a climb, and the first row is
    flown before the first climb — its end came out up to ~1 m off on a 20 m row. Over a climb of several
    metres the barometer's change is metric to about a per cent."""

    @property
    def H_max_m(self) -> float:
        return (1.0 - self.overlap_vertical) * self.footprint_m[1]

    @property
    def spacing_max_m(self) -> float:
        return (1.0 - self.overlap_horizontal) * self.footprint_m[0]

    @property
    def H_roof_max_m(self) -> float:
        return (1.0 - self.overlap_vertical) * self.footprint_roof_m[1]

    @property
    def spacing_roof_max_m(self) -> float:
        return (1.0 - self.overlap_horizontal) * self.footprint_roof_m[0]


def roof_footprint(hfov_rad: float, vfov_rad: float, distance_m: float, pitch_deg: float,
                   scale: tuple[float, float] = (1.0, 1.0)) -> tuple[tuple[float, float], float]:
    """Usable footprint (along x, along y) on a flat roof D below a pinhole camera pitched ``pitch_deg``.

    At nadir this is the facade footprint; for an oblique view it is the largest rectangle inside the
    trapezoid (width at the near edge). Returns the footprint and the forward offset of its centre.
    ``scale`` multiplies the result (the paper model's ratio to the pinhole one).
    """
    depression = -math.radians(pitch_deg)
    if not (math.radians(30.0) <= depression <= math.pi / 2 + _EPS):
        raise ConfigError(f"roof camera pitch R {pitch_deg:g} deg must be between -90 (nadir) and -30 degrees")
    far = depression - vfov_rad / 2.0
    if far <= math.radians(2.0):
        raise ConfigError(f"with VFOV {math.degrees(vfov_rad):.3g} deg the roof camera at R = {pitch_deg:g} deg sees "
                          "the horizon; pitch it further down")
    R = R_world_cam_from_yaw_pitch(math.pi / 2, -depression)
    tx, ty = math.tan(hfov_rad / 2.0), math.tan(vfov_rad / 2.0)
    corners = []
    for u, v in ((-tx, -ty), (tx, -ty), (tx, ty), (-tx, ty)):
        ray = R @ np.array([u, v, 1.0])
        s = distance_m / -ray[2]
        corners.append(ray[:2] * s)
    c = np.array(corners)  # (x, y) on the roof; image rows top (v<0, far) and bottom (v>0, near)
    y_far, y_near = float(min(c[0, 1], c[1, 1])), float(max(c[2, 1], c[3, 1]))
    width = float(min(abs(c[1, 0] - c[0, 0]), abs(c[2, 0] - c[3, 0])))
    length = float(abs(y_far - y_near))
    centre = 0.5 * float(y_far + y_near)
    return (width * scale[0], length * scale[1]), centre * scale[1]


def _even_positions(lo: float, hi: float, max_step: float) -> np.ndarray:
    """Evenly spaced positions from lo to hi inclusive, at most ``max_step`` apart (a single one if lo == hi)."""
    span = hi - lo
    if span <= _EPS:
        return np.array([lo])
    n = max(1, math.ceil(span / max_step - 1e-9))
    return np.linspace(lo, hi, n + 1)


@dataclass(frozen=True)
class ScanGrid:
    """Capture positions of one sub-area: columns along x, rows in z (facades) and y (roof)."""

    xs: np.ndarray
    """Facade capture x positions (C,), left to right."""
    xs_roof: np.ndarray
    """Roof capture x positions (C_r,), left to right."""
    zs: np.ndarray
    """Facade row heights (R,), bottom to top."""
    ys_roof: np.ndarray
    """Roof row y positions of the footprint centres (R_r,), front to back."""
    y_front_m: float
    """y of the front rows."""
    y_back_m: float
    """y of the back rows."""
    z_roof_m: float
    """Height of the roof rows."""
    z_safe_m: float
    """Height at which a drone may cross over the building (D above the roof)."""
    roof_view_offset_m: float
    """Roof drone y = footprint centre y - this offset."""
    geometry: ScanGeometry
    """Settings the grid was built from."""
    x_left_m: float = 0.0
    """x of the left side facade's rows (D beyond the building's -x wall)."""
    x_right_m: float = 0.0
    """x of the right side facade's rows (D beyond the building's +x wall)."""
    ys_side: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Side facade capture y positions (C_s,), front to back, spaced like the front's along x."""
    sides: tuple[str, ...] = ()
    """Side facades this drone flies (subset of :data:`SIDES`); when any, legs to and from them go round the
    building on the ring at distance D (:func:`ring_route`)."""

    @property
    def H_m(self) -> float:
        return float(np.diff(self.zs).max()) if len(self.zs) > 1 else 0.0

    @property
    def H_roof_m(self) -> float:
        return float(np.diff(self.ys_roof).max()) if len(self.ys_roof) > 1 else 0.0

    @property
    def spacing_m(self) -> float:
        return float(np.diff(self.xs).max()) if len(self.xs) > 1 else 0.0

    @property
    def spacing_roof_m(self) -> float:
        return float(np.diff(self.xs_roof).max()) if len(self.xs_roof) > 1 else 0.0


def make_grid(subarea: Box3, building: Box3, geo: ScanGeometry, sides: tuple[str, ...] = ()) -> ScanGrid:
    """Capture grid of ``subarea`` (a slab of ``building``) for the settings ``geo``; ``sides``: the side
    facades (``left``, ``right``) the drone of this sub-area flies too."""
    unknown = [s for s in sides if s not in SIDES]
    if unknown:
        raise ConfigError(f"side facade {unknown[0]!r} unknown; choose left or right")
    D = geo.distance_m
    z_lo = min(float(building.min[2]) + geo.takeoff_height_m, float(building.max[2]))
    xs = _even_positions(float(subarea.min[0]), float(subarea.max[0]), geo.spacing_max_m)
    xs_roof = _even_positions(float(subarea.min[0]), float(subarea.max[0]), geo.spacing_roof_max_m)
    zs = _even_positions(z_lo, float(building.max[2]), geo.H_max_m)
    ys = _even_positions(float(building.min[1]), float(building.max[1]), geo.H_roof_max_m)
    ys_side = _even_positions(float(building.min[1]), float(building.max[1]), geo.spacing_max_m)
    return ScanGrid(xs, xs_roof, zs, ys, float(building.min[1]) - D, float(building.max[1]) + D,
                    float(building.max[2]) + D, float(building.max[2]) + D, geo.roof_view_offset_m, geo,
                    float(building.min[0]) - D, float(building.max[0]) + D, ys_side, tuple(sides))


def facade_rows(grid: ScanGrid, side: str, row_indices: list[int], left_first: bool = True) -> list[RawPoint]:
    """Snake over facade rows ``row_indices`` (in the given order) on ``side`` ``front`` or ``back``."""
    y = grid.y_front_m if side == "front" else grid.y_back_m
    yaw = (90.0 if side == "front" else -90.0) + grid.geometry.yaw_offset_deg
    out: list[RawPoint] = []
    forward = left_first
    for r in row_indices:
        xs = grid.xs if forward else grid.xs[::-1]
        out.extend(RawPoint(np.array([x, y, grid.zs[r]]), yaw, 0.0, side, True) for x in xs)
        forward = not forward
    return out


def roof_rows(grid: ScanGrid, row_indices: list[int], col_range: tuple[int, int] | None = None,
              left_first: bool = True) -> list[RawPoint]:
    """Snake over roof rows ``row_indices`` using roof columns ``col_range`` (inclusive index pair)."""
    c0, c1 = col_range if col_range is not None else (0, len(grid.xs_roof) - 1)
    cols = grid.xs_roof[c0:c1 + 1]
    pitch = grid.geometry.roof_pitch_deg
    out: list[RawPoint] = []
    forward = left_first
    for r in row_indices:
        xs = cols if forward else cols[::-1]
        y = grid.ys_roof[r] - grid.roof_view_offset_m
        out.extend(RawPoint(np.array([x, y, grid.z_roof_m]), 90.0, pitch, "roof", True) for x in xs)
        forward = not forward
    return out


def side_x_m(grid: ScanGrid, side: str) -> float:
    """x of the rows of side facade ``side``."""
    return grid.x_left_m if side == "left" else grid.x_right_m


def side_rows(grid: ScanGrid, side: str, row_indices: list[int], from_back: bool = True) -> list[RawPoint]:
    """Snake over the rows ``row_indices`` (in the given order) of side facade ``side``; the first row runs
    from the back end to the front end when ``from_back``, else from the front end."""
    x = side_x_m(grid, side)
    yaw = SIDE_YAW_DEG[side] + grid.geometry.yaw_offset_deg
    out: list[RawPoint] = []
    forward = not from_back  # forward: front (y_min) to back (y_max)
    for r in row_indices:
        ys = grid.ys_side if forward else grid.ys_side[::-1]
        out.extend(RawPoint(np.array([x, y, grid.zs[r]]), yaw, 0.0, side, True) for y in ys)
        forward = not forward
    return out


def corner_captures(grid: ScanGrid, side: str, end: str, z_m: float, leaving: bool) -> list[RawPoint]:
    """Captures round the building's vertical edge between side facade ``side`` and facade ``end`` (``front``
    or ``back``) at height ``z_m``, in flight order (``leaving``: from the side towards ``end``).

    The side's images look 90 degrees away from the front's and back's, too far for feature matching, so
    photogrammetry would put each side in a model of its own. Two views turned by 30 and 60 degrees, each
    aimed at the edge, chain them in 30-degree steps like the roof bridges: one on the ``end`` facade's row
    line D/2 beyond the edge, one on the side's row line D/2 beyond the edge. Both are more than D from the
    building, and so is the straight leg between them. Linking captures (``bridge`` flag), segment ``side``;
    the yaw offset A does not apply (they aim at the edge).
    """
    D = grid.geometry.distance_m
    sx = -1.0 if side == "left" else 1.0  # outwards along x
    sy = 1.0 if end == "back" else -1.0  # outwards along y
    x_edge = side_x_m(grid, side) - sx * D
    y_edge = (grid.y_back_m if end == "back" else grid.y_front_m) - sy * D
    end_yaw = -90.0 if end == "back" else 90.0
    turn = (SIDE_YAW_DEG[side] - end_yaw + 180.0) % 360.0 - 180.0  # +-90: from the end facade's view to the side's
    near_end = RawPoint(np.array([x_edge + sx * 0.5 * D, y_edge + sy * D, z_m]), end_yaw + turn / 3.0, 0.0,
                        side, True, True)
    near_side = RawPoint(np.array([x_edge + sx * D, y_edge + sy * 0.5 * D, z_m]), end_yaw + 2.0 * turn / 3.0, 0.0,
                         side, True, True)
    return [near_side, near_end] if leaving else [near_end, near_side]


def side_part(grid: ScanGrid, side: str, from_back: bool, upward: bool, corners: bool = True) -> list[RawPoint]:
    """The scan of side facade ``side``: every row bottom to top (``upward``) or top to bottom, starting at
    its back or front end; with ``corners``, :func:`corner_captures` at the ends where it starts and finishes."""
    rows = list(range(len(grid.zs)))
    if not upward:
        rows = rows[::-1]
    pts = side_rows(grid, side, rows, from_back=from_back)
    if not corners:
        return pts
    end_y = float(pts[-1].position[1])
    finish = "back" if abs(end_y - grid.ys_side[-1]) < abs(end_y - grid.ys_side[0]) else "front"
    entry = corner_captures(grid, side, "back" if from_back else "front", float(grid.zs[rows[0]]), leaving=False)
    leave = corner_captures(grid, side, finish, float(grid.zs[rows[-1]]), leaving=True)
    return [*entry, *pts, *leave]


def _ring(grid: ScanGrid) -> tuple[float, float, float, float]:
    """The ring at distance D round the building, in plan view: (x_lo, y_lo, x_hi, y_hi)."""
    return grid.x_left_m, grid.y_front_m, grid.x_right_m, grid.y_back_m


def on_ring(p: np.ndarray, grid: ScanGrid, tol: float = _EPS) -> bool:
    """Whether ``p`` (3,) lies (in plan view) on the ring round the building at distance D."""
    x0, y0, x1, y1 = _ring(grid)
    x, y = float(p[0]), float(p[1])
    if not (x0 - tol <= x <= x1 + tol and y0 - tol <= y <= y1 + tol):
        return False
    return min(abs(x - x0), abs(x - x1), abs(y - y0), abs(y - y1)) <= tol


def _is_side(p: np.ndarray, grid: ScanGrid) -> bool:
    """On the ring beyond one of the building's x ends (a side facade's row line, or a corner view)."""
    D = grid.geometry.distance_m
    return on_ring(p, grid) and (p[0] < grid.x_left_m + D - _EPS or p[0] > grid.x_right_m - D + _EPS)


def _ring_s(p: np.ndarray, grid: ScanGrid) -> float:
    """Arc length along the ring (counter-clockwise from its front-left corner) of a point on it."""
    x0, y0, x1, y1 = _ring(grid)
    lx, ly = x1 - x0, y1 - y0
    x, y = float(p[0]), float(p[1])
    if abs(y - y0) <= _EPS:
        return x - x0
    if abs(x - x1) <= _EPS:
        return lx + (y - y0)
    if abs(y - y1) <= _EPS:
        return lx + ly + (x1 - x)
    return 2 * lx + ly + (y1 - y)


def ring_route(p: np.ndarray, q: np.ndarray, grid: ScanGrid) -> list[np.ndarray]:
    """Intermediate points (excluding p and q) of the shorter way round the ring from p to q (both on it).

    The drone first climbs (or stays) at the higher of the two heights, follows the ring's sides through its
    corners and changes height only above q: every point of the way is at least D from the building in plan
    view, and it never skims the ground.
    """
    x0, y0, x1, y1 = _ring(grid)
    lx, ly = x1 - x0, y1 - y0
    per = 2.0 * (lx + ly)
    corners = [(0.0, (x0, y0)), (lx, (x1, y0)), (lx + ly, (x1, y1)), (2 * lx + ly, (x0, y1))]
    sp, sq = _ring_s(p, grid), _ring_s(q, grid)
    ccw = (sq - sp) % per
    cw = (sp - sq) % per
    z = max(float(p[2]), float(q[2]))
    pts: list[np.ndarray] = []
    if p[2] < z - _EPS:
        pts.append(np.array([p[0], p[1], z]))
    if ccw <= cw:
        along = sorted(((s_c - sp) % per, xy) for s_c, xy in corners)
        total = ccw
    else:
        along = sorted(((sp - s_c) % per, xy) for s_c, xy in corners)
        total = cw
    pts.extend(np.array([xy[0], xy[1], z]) for d, xy in along if _EPS < d < total - _EPS)
    if q[2] < z - _EPS:
        pts.append(np.array([q[0], q[1], z]))
    return pts


def route(p: np.ndarray, q: np.ndarray, grid: ScanGrid, x_range: tuple[float, float], z_transit_m: float,
          segment: str, yaw_deg: float, pitch_deg: float) -> list[RawPoint]:
    """Intermediate points (excluding p and q) of a safe leg from p to q.

    Straight when both ends are on the same outer side of the building (front or back plane or beyond)
    and inside the drone's x range; otherwise up to the crossing height, across, and down. Legs that
    leave the drone's x range cross at ``z_transit_m`` (above every scan airspace). When the grid has side
    facades and one end is on a side facade, both on the ring at distance D: round the ring (:func:`ring_route`).
    """
    if grid.sides and on_ring(p, grid) and on_ring(q, grid) and (_is_side(p, grid) or _is_side(q, grid)):
        return [RawPoint(x, yaw_deg, pitch_deg, segment, False) for x in ring_route(p, q, grid)]
    lo, hi = x_range
    inside = lo - _EPS <= p[0] <= hi + _EPS and lo - _EPS <= q[0] <= hi + _EPS
    front = p[1] <= grid.y_front_m + _EPS and q[1] <= grid.y_front_m + _EPS
    back = p[1] >= grid.y_back_m - _EPS and q[1] >= grid.y_back_m - _EPS
    if inside and (front or back):
        return []
    z = grid.z_safe_m if inside else z_transit_m
    pts = []
    if p[2] < z - _EPS:
        pts.append(np.array([p[0], p[1], z]))
    if np.hypot(q[0] - p[0], q[1] - p[1]) > _EPS:
        pts.append(np.array([q[0], q[1], max(z, q[2])]))
    if pts and np.linalg.norm(pts[-1] - q) < _EPS:
        pts.pop()
    return [RawPoint(x, yaw_deg, pitch_deg, segment, False) for x in pts]


def path_length_m(points: list[RawPoint]) -> float:
    if len(points) < 2:
        return 0.0
    p = np.array([r.position for r in points])
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def join(parts: list[list[RawPoint]], grid: ScanGrid, x_range: tuple[float, float], z_transit_m: float,
         segments: list[str]) -> list[RawPoint]:
    """Concatenate point lists, inserting a safe :func:`route` between consecutive ones.

    ``segments[i]`` labels the leg that leads into ``parts[i]`` (i >= 1); the camera keeps the attitude of
    the part it arrives at so it is already pointed when capturing starts.
    """
    out: list[RawPoint] = list(parts[0])
    for part, seg in zip(parts[1:], segments[1:], strict=True):
        if not part:
            continue
        a, b = out[-1], part[0]
        out.extend(route(a.position, b.position, grid, x_range, z_transit_m, seg, b.yaw_deg, b.pitch_deg))
        if np.linalg.norm(out[-1].position - b.position) < _EPS and not out[-1].capture:
            out.pop()
        out.extend(part)
    return out


def bridge_points(grid: ScanGrid, x_m: float, side: str) -> list[RawPoint]:
    """Captures at intermediate pitches over the roof edge of facade ``side``, in flight order.

    The paper's plan has no image that sees two of front, roof and back: photogrammetry then splits the
    flight into three models, each placed by the drones' drifting poses alone. Views turned by about 30
    degrees at a time chain the facade's top rows to the roof's first row, so SfM joins them. The points
    lie at the roof snake's height (D above the roof), from D in front of the facade to D/2 in front, so
    the gimbal has the way between two of them to turn.
    """
    pitches = list(grid.geometry.bridge_pitches_deg)
    if not pitches:
        return []
    if side == "front":
        y0, towards, yaw = grid.y_front_m, 1.0, 90.0 + grid.geometry.yaw_offset_deg
    else:
        y0, towards, yaw = grid.y_back_m, -1.0, -90.0 + grid.geometry.yaw_offset_deg
    ys = y0 + towards * np.linspace(0.0, 0.5 * grid.geometry.distance_m, len(pitches))
    pts = [RawPoint(np.array([x_m, y, grid.z_roof_m]), yaw, float(pitch), "roof", True, True)
           for y, pitch in zip(ys, pitches, strict=True)]
    return pts if side == "front" else pts[::-1]  # coming off the roof onto the back: the steepest view first


def scale_climb_points(grid: ScanGrid, first: RawPoint) -> list[RawPoint]:
    """The climb of :attr:`ScanGeometry.scale_climb_m` above the first row's start and back, looking as the
    row will (no captures); empty when it is 0. Labelled ``deploy``: the take-off leg is flown by the adapter's
    take-off and skipped by the follower, and the facade's segment would start edge detection."""
    h = grid.geometry.scale_climb_m
    if h <= 0:
        return []
    p0 = np.asarray(first.position, float)
    return [RawPoint(p0 + np.array([0.0, 0.0, h]), first.yaw_deg, first.pitch_deg, "deploy", False),
            RawPoint(p0.copy(), first.yaw_deg, first.pitch_deg, "deploy", False)]


def single_sortie(grid: ScanGrid, base: np.ndarray, x_range: tuple[float, float],
                  z_transit_m: float) -> list[RawPoint]:
    """The paper's full snake: take off, front bottom->top, roof front->back, back top->bottom, return;
    with bridge captures over the roof edges (:func:`bridge_points`).

    With side facades (``grid.sides``) they are flown after the back facade, on the way home: every order of
    the sides and every start (back or front end, bottom or top) is built and the shortest whole path kept.
    """
    n_rows = len(grid.zs)
    front = facade_rows(grid, "front", list(range(n_rows)), left_first=True)
    right_end = front[-1].position[0] > front[0].position[0]
    roof = roof_rows(grid, list(range(len(grid.ys_roof))), left_first=not right_end)
    roof_right_end = roof[-1].position[0] > roof[0].position[0]
    back = facade_rows(grid, "back", list(range(n_rows))[::-1], left_first=not roof_right_end)
    up = bridge_points(grid, float(front[-1].position[0]), "front")
    down = bridge_points(grid, float(roof[-1].position[0]), "back")
    start = [RawPoint(np.asarray(base, float), front[0].yaw_deg, 0.0, "takeoff", False)]
    end = [RawPoint(np.asarray(base, float), front[0].yaw_deg, 0.0, "return", False)]
    climb = scale_climb_points(grid, front[0])
    pts = join([start, climb, front, up, roof, down, back], grid, x_range, z_transit_m,
               ["takeoff", "takeoff", "deploy" if climb else "takeoff", "roof", "roof", "roof", "back"])
    if not grid.sides:
        return join([pts, end], grid, x_range, z_transit_m, ["back", "return"])
    best: list[RawPoint] | None = None
    best_len = math.inf
    corners = grid.geometry.corner_captures
    variants = [(from_back, upward) for from_back in (True, False) for upward in (True, False)]
    for order in itertools.permutations(grid.sides):
        for choice in itertools.product(variants, repeat=len(order)):
            parts = [side_part(grid, side, fb, up_, corners) for side, (fb, up_) in zip(order, choice, strict=True)]
            cand = join([pts, *parts, end], grid, x_range, z_transit_m, ["back", *order, "return"])
            length = path_length_m(cand)
            if length < best_len - 1e-9:
                best, best_len = cand, length
    assert best is not None
    return best
