"""``plan_mission``: from building bounds, fleet and goals to a checked :class:`Mission`.

Steps: validate the request; divide the building into sub-areas with gap G; build each drone's snake
(or, in battery mode, its sub-sub-area sorties); time the waypoints at the cruise speed; check every
sortie against the battery *as built*; simulate all drones together (separation, distance to the
building, airspace intrusions) and refuse an unsafe plan. A plan that only lacks battery is returned
with ``feasible = False`` and messages saying what would make it feasible.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields

import numpy as np

from swarmscan.errors import ConfigError, InfeasiblePlanError
from swarmscan.geometry import Box3, CameraIntrinsics
from swarmscan.planning import formulas as fm
from swarmscan.planning.battery import plan_sorties
from swarmscan.planning.deconfliction import check_plans
from swarmscan.planning.division import airspace_of, divide_building
from swarmscan.planning.mission import DronePlan, Mission, PlanParameters, Waypoint
from swarmscan.planning.trajectory import (
    BRIDGE_PITCHES_DEG,
    RawPoint,
    ScanGeometry,
    make_grid,
    path_length_m,
    roof_footprint,
    side_rows,
    single_sortie,
)

log = logging.getLogger(__name__)

DEFAULT_IMAGE_SIZE = (640, 480)
"""Image size used when the camera is given by its fields of view only."""


@dataclass(frozen=True)
class PlanRequest:
    """Everything the planner needs; lengths in metres, times in seconds, angles in degrees."""

    building: Box3
    """Rough building bounds (axis-aligned box, world frame)."""
    n_drones: int
    """Number of drones; each gets one sub-area."""
    speed_mps: float
    """Cruise speed along the path."""
    distance_m: float
    """D: distance to facades and roof."""
    overlap: float = 0.4
    """Target vertical overlap between rows, [0, 1)."""
    battery_s: float | None = None
    """Usable flight time of one battery (give this or ``resource_m``)."""
    resource_m: float | None = None
    """Trajectory resource of one battery, v * t (give this or ``battery_s``)."""
    overlap_horizontal: float | None = None
    """Target overlap along rows; None: the same as ``overlap``."""
    gap_m: float = 2.0
    """G: gap between sub-areas."""
    camera: CameraIntrinsics | None = None
    """The drones' camera; None: an ideal 640x480 camera with ``hfov_deg`` x ``vfov_deg``."""
    hfov_deg: float = 90.0
    """Horizontal field of view when ``camera`` is None."""
    vfov_deg: float = 60.0
    """Vertical field of view when ``camera`` is None."""
    footprint_model: str = "pinhole"
    """``pinhole`` (real camera) or ``paper`` (formulas 6-8 as printed)."""
    reserve_fraction: float = 0.1
    """Share of every battery to keep unused, [0, 1)."""
    takeoff_height_m: float = 2.0
    """Height of the lowest facade row above the building's base; lowered to b/2 when larger so the foot
    of the wall stays in view."""
    split_by_battery: bool = False
    """Use sub-sub-areas and several sorties per drone (paper §3.4) so each sortie fits one battery."""
    base_m: tuple[float, float, float] | None = None
    """Common base (launch pad area) outside the scan airspace; None: each drone starts at the lower-left
    corner of its sub-area, D in front of the facade, on the ground."""
    min_separation_m: float | None = None
    """Smallest allowed distance between drones; None: the gap G."""
    yaw_offset_deg: float = 0.0
    """A: camera yaw to the facade normal (0 looks straight at the wall; footprints assume 0)."""
    roof_pitch_deg: float = -90.0
    """R: camera pitch over the roof (-90 nadir, the default: even footprint on a flat roof)."""
    bridge_captures: bool = True
    """Captures at -30 and -60 degrees over the roof edges so photogrammetry joins facades and roof into one
    model (not in the paper; battery sorties have none)."""
    battery_swap_s: float = 60.0
    """Ground time between two sorties of a drone (battery mode)."""
    side_facades: bool = True
    """Also scan the two side facades (x ends; not in the paper, whose plan leaves them ~5 % covered although
    they are a quarter of the surface): the first sub-area's drone the left one, the last one's the right one."""
    corner_captures: bool = True
    """With side facades: two captures of the building's corner (views turned 30 and 60 degrees) at both ends
    of each side snake, so photogrammetry can chain the side to the front and back (battery sorties have none)."""
    scale_climb_m: float = 0.0
    """Climb this far straight up before the first row and come back down, camera on the facade, so the
    barometer measures the monocular map's scale before the first row is flown (0: none, as in the paper;
    single-sortie plans only). See :attr:`swarmscan.planning.trajectory.ScanGeometry.scale_climb_m`."""

    def resolved_camera(self) -> CameraIntrinsics:
        if self.camera is not None:
            return self.camera
        for name, v in (("HFOV", self.hfov_deg), ("VFOV", self.vfov_deg)):
            if not (0.0 < v < 180.0):
                raise ConfigError(f"{name} {v:g} deg must be inside (0, 180) degrees")
        return CameraIntrinsics.from_fov(*DEFAULT_IMAGE_SIZE, math.radians(self.hfov_deg), math.radians(self.vfov_deg))

    def resolved_resource_m(self) -> float:
        if (self.battery_s is None) == (self.resource_m is None):
            raise ConfigError("give exactly one of battery_s (seconds) or resource_m (metres)")
        if self.resource_m is not None:
            return _pos("trajectory resource", self.resource_m)
        return _pos("speed", self.speed_mps) * _pos("battery time", self.battery_s)


def request_to_dict(req: PlanRequest) -> dict:
    """The request as plain JSON data (saved in mission.json so a plan can be rerun)."""
    d = {f.name: getattr(req, f.name) for f in fields(req)}
    d["building"] = req.building.to_dict()
    d["camera"] = req.camera.to_dict() if req.camera is not None else None
    d["base_m"] = list(req.base_m) if req.base_m is not None else None
    return d


def _pos(name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {v!r}") from None
    if not (f > 0.0) or math.isinf(f):
        raise ConfigError(f"{name} must be a positive finite number, got {v}")
    return f


def validate(req: PlanRequest) -> None:
    """Raise :class:`ConfigError` (one clear line) for any bad input."""
    size = req.building.size
    if not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise ConfigError(f"building size {size.tolist()} must be positive in x, y and z")
    if not isinstance(req.n_drones, (int, np.integer)) or req.n_drones < 1:
        raise ConfigError(f"the number of drones must be a whole number >= 1, got {req.n_drones}")
    _pos("speed", req.speed_mps)
    _pos("distance D", req.distance_m)
    req.resolved_resource_m()
    fm.check_overlap(req.overlap, "overlap")
    if req.overlap_horizontal is not None:
        fm.check_overlap(req.overlap_horizontal, "horizontal overlap")
    if not (req.gap_m >= 0.0) or math.isinf(req.gap_m):
        raise ConfigError(f"gap G must be a finite number >= 0 metres, got {req.gap_m}")
    if req.n_drones > 1 and req.gap_m <= 0.0:
        raise ConfigError("gap G must be > 0 with several drones: sub-areas must not touch (paper §3.1)")
    if req.footprint_model not in fm.FOOTPRINT_MODELS:
        raise ConfigError(f"footprint model '{req.footprint_model}' unknown; choose pinhole or paper")
    if not (0.0 <= req.reserve_fraction < 1.0):
        raise ConfigError(f"battery reserve {req.reserve_fraction} must be a fraction in [0, 1)")
    if not (req.takeoff_height_m >= 0.0) or math.isinf(req.takeoff_height_m):
        raise ConfigError(f"takeoff height {req.takeoff_height_m} must be >= 0 metres")
    if req.min_separation_m is not None:
        _pos("minimum separation", req.min_separation_m)
    if not (-45.0 <= req.yaw_offset_deg <= 45.0):
        raise ConfigError(f"camera yaw angle A {req.yaw_offset_deg:g} deg must be within [-45, 45]")
    if not (-90.0 <= req.roof_pitch_deg <= -30.0):
        raise ConfigError(f"roof camera pitch R {req.roof_pitch_deg:g} deg must be within [-90, -30]")
    if not (req.scale_climb_m >= 0.0) or math.isinf(req.scale_climb_m):
        raise ConfigError(f"scale climb {req.scale_climb_m} must be a finite number >= 0 metres (0: none)")
    if not (req.battery_swap_s >= 0.0) or math.isinf(req.battery_swap_s):
        raise ConfigError(f"battery swap time {req.battery_swap_s} must be >= 0 seconds")
    for name in ("side_facades", "corner_captures", "bridge_captures", "split_by_battery"):
        if not isinstance(getattr(req, name), (bool, np.bool_)):
            raise ConfigError(f"{name} must be true or false, got {getattr(req, name)!r}")
    if req.base_m is not None:
        b = np.asarray(req.base_m, float)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise ConfigError(f"base point {req.base_m} must be three finite numbers x,y,z")
    divide_building(req.building, int(req.n_drones), req.gap_m)  # raises when the gap leaves no room
    req.resolved_camera()


def scan_geometry(req: PlanRequest, camera: CameraIntrinsics) -> ScanGeometry:
    """Footprints and steps of the request (facade and roof)."""
    hfov, vfov = camera.hfov_rad, camera.vfov_rad
    if req.footprint_model == "pinhole" and req.camera is not None:
        a, b = camera.footprint_m(req.distance_m)
    else:
        a, b = fm.footprint_m(req.distance_m, hfov, vfov, req.footprint_model)
    pa, pb = fm.footprint_pinhole_m(req.distance_m, hfov, vfov)
    roof_fp, offset = roof_footprint(hfov, vfov, req.distance_m, req.roof_pitch_deg, scale=(a / pa, b / pb))
    o_h = req.overlap if req.overlap_horizontal is None else req.overlap_horizontal
    lowest = min(req.takeoff_height_m, b / 2.0)
    return ScanGeometry(req.distance_m, (a, b), roof_fp, offset, req.overlap, o_h, req.yaw_offset_deg,
                        req.roof_pitch_deg, lowest, BRIDGE_PITCHES_DEG if req.bridge_captures else (),
                        bool(req.corner_captures), float(req.scale_climb_m))


def sides_of(k: int, n_drones: int, side_facades: bool) -> tuple[str, ...]:
    """The side facades drone ``k`` of ``n_drones`` flies: the outer drones the building's x ends next to them
    (a single drone both), so no drone crosses another's sub-area to reach one."""
    if not side_facades:
        return ()
    return tuple(s for s, mine in (("left", k == 0), ("right", k == n_drones - 1)) if mine)


def x_range_of(sub: Box3, sides: tuple[str, ...], distance_m: float) -> tuple[float, float]:
    """x extent of a drone's flight: its sub-area, grown by D on the side facades it scans."""
    lo, hi = float(sub.min[0]), float(sub.max[0])
    return (lo - distance_m if "left" in sides else lo, hi + distance_m if "right" in sides else hi)


def _check_gap_coverage(req: PlanRequest, geo: ScanGeometry) -> None:
    """Neighbours' edge images must overlap across the gap as much as images along a row do."""
    if req.n_drones < 2:
        return
    limit = min(geo.spacing_max_m, geo.spacing_roof_max_m)
    if req.gap_m > limit + 1e-9:
        raise InfeasiblePlanError(
            f"gap G = {req.gap_m:g} m is wider than neighbouring drones' images can bridge at "
            f"{geo.overlap_horizontal:.0%} overlap ({limit:.2f} m); use --gap <= {limit:.2f} or a larger distance D")


def _pads(req: PlanRequest, subareas: list[Box3]) -> list[np.ndarray]:
    """Take-off points: own corner of each sub-area, or a row of pads around the common base."""
    D = req.distance_m
    zmin = float(req.building.min[2])
    if req.base_m is None:
        return [np.array([s.min[0], req.building.min[1] - D, zmin]) for s in subareas]
    base = np.asarray(req.base_m, float)
    spacing = 1.5 * max(req.min_separation_m or req.gap_m, 1.0)
    return [base + np.array([(k - (req.n_drones - 1) / 2.0) * spacing, 0.0, 0.0]) for k in range(req.n_drones)]


def _timed(points: list[RawPoint], speed_mps: float, t0_s: float, sortie: int) -> list[Waypoint]:
    out: list[Waypoint] = []
    t = t0_s
    prev = None
    for p in points:
        if prev is not None:
            t += float(np.linalg.norm(p.position - prev)) / speed_mps
        out.append(Waypoint(t, p.position, p.yaw_deg, p.pitch_deg, p.segment, p.capture, sortie, p.bridge))
        prev = p.position
    return out


@dataclass
class _Built:
    sorties: list[list[RawPoint]]
    lengths: list[float]
    W: tuple[float | None, float | None, float | None]
    W_s: float | None = None


def _build_drone(req: PlanRequest, geo: ScanGeometry, sub: Box3, pad: np.ndarray, z_transit_m: float,
                 budget_m: float, sides: tuple[str, ...] = ()) -> _Built:
    grid = make_grid(sub, req.building, geo, sides)
    x_range = x_range_of(sub, sides, req.distance_m)
    pts = single_sortie(grid, pad, x_range, z_transit_m)
    length = path_length_m(pts)
    if req.split_by_battery and length > budget_m:  # split only what one battery cannot cover
        sp = plan_sorties(grid, pad, x_range, z_transit_m, budget_m)
        return _Built(sp.sorties, sp.lengths_m, (sp.W_f_m, sp.W_r_m, sp.W_b_m), sp.W_s_m)
    return _Built([pts], [length], (None, None, None))


def _advice(req: PlanRequest, geo: ScanGeometry, worst_m: float, resource_m: float) -> list[str]:
    """What would make a battery-infeasible plan feasible."""
    tips = []
    need = worst_m / (1.0 - req.reserve_fraction)
    tips.append(f"a battery of {need / req.speed_mps:.0f} s at {req.speed_mps:g} m/s ({need:.0f} m of resource, "
                f"{req.reserve_fraction:.0%} reserve)")
    if not req.split_by_battery:
        budget = (1.0 - req.reserve_fraction) * resource_m
        side_m = 0.0
        if req.side_facades:  # a side facade is the whole building's depth x height whatever the fleet
            grid = make_grid(req.building, req.building, geo, ("left",))
            side_m = path_length_m(side_rows(grid, "left", list(range(len(grid.zs)))))
        found = False
        for n in range(req.n_drones + 1, req.n_drones + 200):
            if side_m > budget:
                break
            try:
                subs = divide_building(req.building, n, req.gap_m)
            except ConfigError:
                break
            sides = sides_of(0, n, req.side_facades)
            grid = make_grid(subs[0], req.building, geo, sides)
            pad = np.array([subs[0].min[0], req.building.min[1] - req.distance_m, req.building.min[2]])
            length = path_length_m(single_sortie(grid, pad, x_range_of(subs[0], sides, req.distance_m), 0.0))
            if length <= budget:
                tips.append(f"or {n} drones")
                found = True
                break
        if req.side_facades and not found:
            tips.append(f"or no side facades (--no-side-facades): the outer drones scan them, and more drones do not "
                        f"shorten them (a side facade alone is a {side_m:.0f} m snake)")
        tips.append("or sub-sub-areas with several sorties per drone (--split-by-battery)")
    tips.append("or a lower overlap, a larger distance D, or a camera with a wider field of view")
    return tips


def plan_mission(req: PlanRequest) -> Mission:
    """Plan the whole fleet. Raises ConfigError for bad input, InfeasiblePlanError for unsafe or impossible plans."""
    validate(req)
    camera = req.resolved_camera()
    resource = req.resolved_resource_m()
    geo = scan_geometry(req, camera)
    _check_gap_coverage(req, geo)
    n = int(req.n_drones)
    sep = req.min_separation_m if req.min_separation_m is not None else (req.gap_m if n > 1 else 0.0)
    subareas = divide_building(req.building, n, req.gap_m)
    margin = 0.5 * sep
    sides = [sides_of(k, n, req.side_facades) for k in range(n)]
    airspaces = [airspace_of(s, req.building, req.distance_m, margin, sides[k]) for k, s in enumerate(subareas)]
    pads = _pads(req, subareas)
    for k, pad in enumerate(pads):
        for j, a in enumerate(airspaces):
            if (req.base_m is not None or j != k) and a.contains(pad[None, :])[0]:
                raise ConfigError(f"base pad ({pad[0]:.1f}, {pad[1]:.1f}, {pad[2]:.1f}) m of drone {k} lies inside "
                                  f"the scan airspace of drone {j}; put the base more than D + {margin:g} m in front "
                                  "of or behind the building")
    top = float(req.building.max[2]) + req.distance_m + margin
    budget = (1.0 - req.reserve_fraction) * resource
    built = [_build_drone(req, geo, s, pads[k], top + sep * (k + 1) + 1.0, budget, sides[k])
             for k, s in enumerate(subareas)]

    ids = [f"d{k}" for k in range(n)]
    stagger_step = (2.0 * max(sep, 1.0) / req.speed_mps) if req.base_m is not None else 0.0
    report = None
    for attempt in range(60 if req.base_m is not None else 1):
        plans = []
        for k, (b, sub) in enumerate(zip(built, subareas, strict=True)):
            wps: list[Waypoint] = []
            t0 = attempt * stagger_step * k
            for s_idx, pts in enumerate(b.sorties):
                sw = _timed(pts, req.speed_mps, t0, s_idx)
                wps.extend(sw)
                t0 = sw[-1].t + req.battery_swap_s
            plans.append(DronePlan(ids[k], sub, airspaces[k], pads[k], wps, list(b.lengths)))
        report = check_plans(ids, [p.times_s for p in plans], [p.positions for p in plans], req.building,
                             airspaces)
        if report.ok(sep):
            break
    assert report is not None
    if not report.ok(sep):
        why = report.intrusions[0] if report.intrusions else (
            f"drones {report.closest_pair[0]} and {report.closest_pair[1]} come {report.min_separation_m:.2f} m "
            f"close at t = {report.closest_time_s:.0f} s (limit {sep:g} m)")
        raise InfeasiblePlanError(f"plan refused by deconfliction: {why}")

    worst = max(max(b.lengths) for b in built)
    feasible = worst <= budget + 1e-9
    messages: list[str] = []
    if not feasible:
        messages.append(f"battery too small: the longest sortie is {worst:.0f} m but one battery allows "
                        f"{budget:.0f} m ({resource:.0f} m minus {req.reserve_fraction:.0%} reserve)")
        messages.append("would be feasible with " + "; ".join(_advice(req, geo, worst, resource)))
    if req.yaw_offset_deg:
        messages.append("camera yaw A != 0: footprints and overlaps are computed for A = 0")
    grid0 = make_grid(subareas[0], req.building, geo)
    size = req.building.size
    W = next((b.W for b in built if b.W[0] is not None), built[0].W)
    W_s = next((b.W_s for b in built if b.W_s is not None), None)
    params = PlanParameters(
        n_drones=n, D_m=req.distance_m, H_m=grid0.H_m, H_max_m=geo.H_max_m, H_roof_m=grid0.H_roof_m,
        capture_spacing_m=grid0.spacing_m, capture_spacing_roof_m=grid0.spacing_roof_m, A_deg=req.yaw_offset_deg,
        R_deg=req.roof_pitch_deg, G_m=req.gap_m, H_r_m=float(size[2]), overlap_vertical=req.overlap,
        overlap_horizontal=geo.overlap_horizontal, footprint_model=req.footprint_model,
        footprint_m=tuple(geo.footprint_m), footprint_roof_m=tuple(geo.footprint_roof_m), speed_mps=req.speed_mps,
        resource_m=resource, battery_s=resource / req.speed_mps, reserve_fraction=req.reserve_fraction,
        takeoff_height_m=geo.takeoff_height_m, min_separation_m=sep, split_by_battery=req.split_by_battery,
        W_f_m=W[0], W_r_m=W[1], W_b_m=W[2], W_s_m=W_s, side_facades=bool(req.side_facades),
        spiral_turns_formula5=fm.max_turns_multi(resource, size[0], size[1], size[2], n),
        battery_swap_s=req.battery_swap_s if req.split_by_battery else 0.0, scale_climb_m=geo.scale_climb_m)
    deconf = report.to_dict()
    deconf["limit_m"] = sep
    if req.split_by_battery and W[0] is None:
        messages.append("every drone's whole snake fits one battery: no sub-sub-areas needed")
    if req.split_by_battery and W[0] is not None and req.side_facades:
        log.info("battery mode: the side facades are flown in their own sorties (bands of W_s = %.2f m)",
                 W_s if W_s is not None else float("nan"))
    mission = Mission(req.building, params, camera, plans, feasible, messages, deconf, request=request_to_dict(req))
    log.info("planned %d drone(s): longest sortie %.0f m of %.0f m allowed, min separation %.2f m", n, worst, budget,
             report.min_separation_m)
    return mission
