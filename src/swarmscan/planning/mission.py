"""The mission: typed plan of every drone, and ``mission.json`` (version 1) load/save.

``mission.json`` is the contract between the planner and the control center (issue 2)::

    {"version": 1, "building": {"min": [x,y,z], "max": [x,y,z]}, "parameters": {...},
     "drones": [{"id": "...", "subarea": {"min": [...], "max": [...]},
                 "waypoints": [{"t": s, "position": [x,y,z], "yaw_deg": .., "pitch_deg": ..,
                                "segment": "takeoff|deploy|front|roof|back|left|right|return",
                                "capture": bool}]}]}

plus more fields (camera intrinsics, speed, airspace, sorties, deconfliction figures). Positions are world
metres (z up, building's front-left-bottom corner at the origin by default); yaw/pitch follow
:mod:`swarmscan.geometry.se3` (front facade yaw +90°, back facade −90°, left side facade 0°, right side
facade 180°, nadir pitch −90°). The segments ``left``/``right`` (side facades, not in the paper's plan) were
added within version 1: files without them read as before; a reader older than them rejects them by name.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from swarmscan.errors import ConfigError, InputDataError
from swarmscan.geometry import Box3, CameraIntrinsics, Pose

MISSION_VERSION = 1
SEGMENTS = ("takeoff", "deploy", "front", "roof", "back", "left", "right", "return")
"""Segment labels: ``takeoff`` climbs at the start, ``deploy`` flies from the base to a sub-sub-area
(battery mode) or climbs and descends before the first row to measure the map's scale (``scale_climb_m``),
``front``/``roof``/``back`` scan (transitions into a part carry its label, capture off), ``left``/``right``
scan the side facades x = x_min and x = x_max from D outside (the first and the last sub-area's drone),
``return`` flies back and lands."""

FACADE_YAW_DEG = {"front": 90.0, "back": -90.0, "left": 0.0, "right": 180.0}
"""Wall segments and the camera yaw (before the offset A) that looks straight at each wall: the control
center keeps the distance D on waypoints of these segments that look this way (not on corner views)."""


@dataclass(frozen=True)
class Waypoint:
    """One point of a drone's planned path; the drone flies straight lines between consecutive waypoints."""

    t: float
    """Planned arrival time, seconds since the mission start (constant cruise speed)."""
    position: np.ndarray
    """World position (3,), metres."""
    yaw_deg: float
    """Camera heading, degrees CCW from +x (front facade +90, back facade -90)."""
    pitch_deg: float
    """Camera elevation, degrees (0 horizontal, -90 nadir)."""
    segment: str
    """One of :data:`SEGMENTS`."""
    capture: bool
    """Take an image here."""
    sortie: int = 0
    """Battery sortie index (0 when the whole plan is one flight)."""
    bridge: bool = False
    """A linking capture: at an intermediate gimbal pitch over a roof edge (links facade and roof images), or
    turned 30 or 60 degrees towards a building corner at the end of a side facade (links it to front or back)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=float).reshape(3))

    @property
    def T_world_cam(self) -> Pose:
        """Planned camera pose at this waypoint (OpenCV camera frame, yaw/pitch convention of geometry.se3)."""
        return Pose.from_yaw_pitch(self.position, math.radians(self.yaw_deg), math.radians(self.pitch_deg))

    def to_dict(self) -> dict:
        return {"t": round(float(self.t), 4), "position": [round(float(v), 4) for v in self.position],
                "yaw_deg": round(float(self.yaw_deg), 4), "pitch_deg": round(float(self.pitch_deg), 4),
                "segment": self.segment, "capture": bool(self.capture), "sortie": int(self.sortie),
                "bridge": bool(self.bridge)}

    @staticmethod
    def from_dict(d: dict) -> Waypoint:
        seg = d["segment"]
        if seg not in SEGMENTS:
            raise InputDataError(f"waypoint segment '{seg}' unknown (expected one of {', '.join(SEGMENTS)})")
        return Waypoint(float(d["t"]), np.asarray(d["position"], float), float(d["yaw_deg"]),
                        float(d["pitch_deg"]), seg, bool(d["capture"]), int(d.get("sortie", 0)),
                        bool(d.get("bridge", False)))


@dataclass(frozen=True)
class PlanParameters:
    """The method's parameters the plan was built with (paper §3, DESIGN.md §5); metres and degrees."""

    n_drones: int
    """Number of drones."""
    D_m: float
    """Distance to facades and roof."""
    H_m: float
    """Actual vertical step between facade rows (<= H_max_m, evened over the facade height)."""
    H_max_m: float
    """Largest row step giving the target vertical overlap: (1 - overlap) * b."""
    H_roof_m: float
    """Actual step between roof rows (along y)."""
    capture_spacing_m: float
    """Actual distance between capture points along a facade row."""
    capture_spacing_roof_m: float
    """Actual distance between capture points along a roof row."""
    A_deg: float
    """Camera yaw angle to the facade normal (0: looking straight at the wall)."""
    R_deg: float
    """Camera pitch over the roof (-90: nadir)."""
    G_m: float
    """Gap between neighbouring sub-areas."""
    H_r_m: float
    """Approximate roof height used by the formulas (the building height)."""
    overlap_vertical: float
    """Target overlap between images of adjacent rows."""
    overlap_horizontal: float
    """Target overlap between consecutive images along a row."""
    footprint_model: str
    """``pinhole`` or ``paper``."""
    footprint_m: tuple[float, float]
    """Footprint (a, b) on a facade at distance D."""
    footprint_roof_m: tuple[float, float]
    """Footprint (along x, along y) on the roof."""
    speed_mps: float
    """Planned cruise speed."""
    resource_m: float
    """Trajectory resource v * t_battery of one battery."""
    battery_s: float
    """Battery time of one battery, seconds."""
    reserve_fraction: float
    """Share of each battery kept unused."""
    takeoff_height_m: float
    """Height of the lowest facade row above the building's base."""
    min_separation_m: float
    """Smallest allowed distance between two drones."""
    split_by_battery: bool
    """Sub-sub-areas (paper §3.4) with several sorties per drone."""
    W_f_m: float | None = None
    """Height of a front sub-sub-area band (battery mode)."""
    W_r_m: float | None = None
    """Width (along x) of a roof sub-sub-area strip (battery mode)."""
    W_b_m: float | None = None
    """Height of a back sub-sub-area band (battery mode)."""
    W_s_m: float | None = None
    """Height of a side facade sub-sub-area band (battery mode with side facades)."""
    side_facades: bool = False
    """The outer drones also scan the side facades (segments ``left``/``right``); False in files from before."""
    spiral_turns_formula5: float = 0.0
    """Formula (5)'s turn budget 2N + M for this fleet, for comparison with the built plan."""
    battery_swap_s: float = 0.0
    """Time on the ground between two sorties of a drone."""
    scale_climb_m: float = 0.0
    """Height of the climb before the first row that measures the map's scale (0: none)."""

    @property
    def distance_m(self) -> float:
        """Alias of ``D_m`` under the project's unit-suffix naming."""
        return self.D_m

    @property
    def gap_m(self) -> float:
        """Alias of ``G_m``."""
        return self.G_m

    @property
    def row_step_m(self) -> float:
        """Alias of ``H_m``."""
        return self.H_m

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(distance_m=self.D_m, gap_m=self.G_m, row_step_m=self.H_m)  # aliases for dict readers
        d["footprint_m"] = list(self.footprint_m)
        d["footprint_roof_m"] = list(self.footprint_roof_m)
        return d

    @staticmethod
    def from_dict(d: dict) -> PlanParameters:
        known = {f.name for f in fields(PlanParameters)}
        kw = {k: v for k, v in d.items() if k in known}
        kw["footprint_m"] = tuple(kw.get("footprint_m", (0.0, 0.0)))
        kw["footprint_roof_m"] = tuple(kw.get("footprint_roof_m", (0.0, 0.0)))
        return PlanParameters(**kw)


@dataclass(frozen=True)
class DronePlan:
    """Everything one drone is asked to fly."""

    id: str
    """Drone identifier (``d0``, ``d1``, ...)."""
    subarea: Box3
    """The drone's share of the building box (a slab along x)."""
    airspace: Box3
    """The drone's scan airspace: the sub-area grown by D (+ margin) in y and up; no other drone enters it."""
    base: np.ndarray
    """Take-off and landing point (3,), metres."""
    waypoints: list[Waypoint]
    """The path, in flight order."""
    sortie_lengths_m: list[float] = field(default_factory=list)
    """Path length of every sortie, metres."""

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) waypoint positions."""
        return np.array([w.position for w in self.waypoints]).reshape(-1, 3)

    @property
    def times_s(self) -> np.ndarray:
        return np.array([w.t for w in self.waypoints])

    @property
    def path_length_m(self) -> float:
        p = self.positions
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0

    @property
    def flight_time_s(self) -> float:
        return float(self.waypoints[-1].t - self.waypoints[0].t) if self.waypoints else 0.0

    @property
    def n_images(self) -> int:
        return sum(1 for w in self.waypoints if w.capture)

    def position_at(self, t_s: float) -> np.ndarray:
        """Planned position (3,) at mission time ``t_s`` (straight legs; held before the start and after the end)."""
        t, p = self.times_s, self.positions
        return np.array([np.interp(t_s, t, p[:, k]) for k in range(3)])

    @property
    def n_sorties(self) -> int:
        return max(1, len(self.sortie_lengths_m))

    def to_dict(self) -> dict:
        return {"id": self.id, "subarea": self.subarea.to_dict(), "airspace": self.airspace.to_dict(),
                "base": [float(v) for v in self.base], "sortie_lengths_m": [float(v) for v in self.sortie_lengths_m],
                "path_length_m": self.path_length_m, "flight_time_s": self.flight_time_s, "n_images": self.n_images,
                "waypoints": [w.to_dict() for w in self.waypoints]}

    @staticmethod
    def from_dict(d: dict) -> DronePlan:
        sub = Box3.from_dict(d["subarea"])
        wps = [Waypoint.from_dict(w) for w in d["waypoints"]]
        base = np.asarray(d.get("base", wps[0].position if wps else sub.min), float)
        return DronePlan(str(d["id"]), sub, Box3.from_dict(d.get("airspace", d["subarea"])), base, wps,
                         [float(v) for v in d.get("sortie_lengths_m", [])])


@dataclass(frozen=True)
class Mission:
    """A complete plan for the fleet."""

    building: Box3
    """Rough building bounds, world metres."""
    parameters: PlanParameters
    """The method parameters used."""
    camera: CameraIntrinsics
    """Camera every drone carries."""
    drones: list[DronePlan]
    """One plan per drone, in sub-area order along x."""
    feasible: bool = True
    """Every sortie fits its battery with the reserve."""
    messages: list[str] = field(default_factory=list)
    """Human-readable findings: why infeasible, what would help, warnings."""
    deconfliction: dict = field(default_factory=dict)
    """Figures of the planned-motion check: min_separation_m, min_distance_to_building_m, ..."""
    version: int = MISSION_VERSION
    """File format version."""
    request: dict = field(default_factory=dict)
    """The planner request as plain data, to rerun the plan."""

    @property
    def speed_mps(self) -> float:
        return self.parameters.speed_mps

    def drone(self, drone_id: str) -> DronePlan:
        for d in self.drones:
            if d.id == drone_id:
                return d
        raise KeyError(drone_id)

    def to_dict(self) -> dict:
        return {"version": self.version, "building": self.building.to_dict(),
                "parameters": self.parameters.to_dict(), "camera": self.camera.to_dict(),
                "speed_mps": self.speed_mps, "feasible": self.feasible, "messages": list(self.messages),
                "deconfliction": _jsonable(self.deconfliction), "request": _jsonable(self.request),
                "drones": [d.to_dict() for d in self.drones]}

    @staticmethod
    def from_dict(d: dict) -> Mission:
        if d.get("version") != MISSION_VERSION:
            raise InputDataError(f"mission version {d.get('version')!r} is not supported (expected {MISSION_VERSION})")
        try:
            return Mission(Box3.from_dict(d["building"]), PlanParameters.from_dict(d["parameters"]),
                           CameraIntrinsics.from_dict(d["camera"]), [DronePlan.from_dict(x) for x in d["drones"]],
                           bool(d.get("feasible", True)), list(d.get("messages", [])), dict(d.get("deconfliction", {})),
                           int(d["version"]), dict(d.get("request", {})))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise InputDataError(f"mission is malformed: {exc!r}") from None


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def mission_to_json(mission: Mission) -> str:
    return json.dumps(mission.to_dict(), indent=1) + "\n"


def save_mission(mission: Mission, path: Path | str) -> Path:
    """Write ``mission.json`` atomically."""
    from swarmscan.run_folder import atomic_write_text

    path = Path(path)
    atomic_write_text(path, mission_to_json(mission))
    return path


def load_mission(path: Path | str) -> Mission:
    """Read a ``mission.json``; :class:`InputDataError` if missing, unreadable or of another version."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputDataError(f"mission file {path} does not exist; run 'swarmscan plan' first") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputDataError(f"mission file {path} is unreadable: {exc}") from None
    return Mission.from_dict(data)
