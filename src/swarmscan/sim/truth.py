"""The simulator's truth interface: true poses, trajectories, collisions and separations.

Only the simulator and :mod:`swarmscan.evaluation` may import this module; estimators receive
:mod:`swarmscan.drones.messages` types, which have no room for any of it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3, Pose

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TruthConfig:
    """Thresholds of the collision and separation checks."""

    drone_radius_m: float = 0.2
    """Half the size of a drone: closer than this to a surface, or 2x to another drone, is a collision."""
    clearance_warn_m: float = 1.0
    """Closer than this to the building (or a neighbour) is recorded as a proximity event."""
    separation_warn_m: float = 2.0
    """Two airborne drones closer than this are recorded as a proximity event."""

    def __post_init__(self) -> None:
        if not self.drone_radius_m > 0:
            raise ConfigError(f"truth drone_radius_m {self.drone_radius_m} must be positive")
        if self.clearance_warn_m < self.drone_radius_m or self.separation_warn_m < 2 * self.drone_radius_m:
            raise ConfigError("truth warning distances must be at least the collision distances")


@dataclass(frozen=True)
class TruthEvent:
    """Something that happened to the true drones (start of a condition; it is not repeated while it lasts)."""

    t_s: float
    """Simulated time, seconds."""
    kind: str
    """``building_collision``, ``building_proximity``, ``obstacle_collision``, ``drone_collision``,
    ``drone_proximity``, ``battery_empty``, ``placement``, ``landed``."""
    drone_ids: tuple[str, ...]
    """The drone(s) involved."""
    value: float = float("nan")
    """Distance in metres (or the quantity the kind is about)."""
    detail: str = ""


class _Track:
    """Growing (N, 5) float64 buffer of t, x, y, z, yaw: ~40 bytes a step instead of a Python object each."""

    def __init__(self) -> None:
        self._buf = np.empty((1024, 5))
        self.n = 0

    def append(self, t_s: float, p: np.ndarray, yaw: float) -> None:
        if self.n == len(self._buf):
            self._buf = np.concatenate([self._buf, np.empty_like(self._buf)])
        row = self._buf[self.n]
        row[0] = t_s
        row[1:4] = p
        row[4] = yaw
        self.n += 1

    @property
    def data(self) -> np.ndarray:
        return self._buf[: self.n]


class SimTruth:
    """Records what really happened. Fed by the fleet at every physics step and every delivered frame."""

    def __init__(self, building_boxes: list[Box3] | None, config: TruthConfig | None = None,
                 obstacle_boxes: list[Box3] | None = None):
        """``building_boxes``: the solid boxes the real building is made of (its walls, balconies, parapet...);
        ``obstacle_boxes``: other solid boxes (neighbouring buildings)."""
        self.config = config or TruthConfig()
        self.building_boxes = list(building_boxes or [])
        self.obstacle_boxes = list(obstacle_boxes or [])
        self._bmin = np.array([b.min for b in self.building_boxes]).reshape(-1, 3)
        self._bmax = np.array([b.max for b in self.building_boxes]).reshape(-1, 3)
        self.events: list[TruthEvent] = []
        self._tracks: dict[str, _Track] = {}
        self._frames: dict[tuple[str, int], tuple[float, Pose]] = {}
        self._min_sep = float("inf")
        self._min_sep_at: tuple[float, tuple[str, str]] | None = None
        self._min_building = {}
        self._active: set[tuple] = set()  # conditions currently true (edge-triggered events)

    # -- feeding ---------------------------------------------------------------------------------------
    def add_event(self, t_s: float, kind: str, drone_ids: tuple[str, ...], value: float = float("nan"),
                  detail: str = "") -> None:
        ev = TruthEvent(float(t_s), kind, tuple(drone_ids), float(value), detail)
        self.events.append(ev)
        level = logging.WARNING if "collision" in kind or kind == "battery_empty" else logging.DEBUG
        log.log(level, "truth: %s %s at t=%.2f s (%.3f) %s", kind, ",".join(drone_ids), t_s, value, detail)

    def _edge(self, key: tuple, on: bool) -> bool:
        """True when condition ``key`` just became true."""
        if on and key not in self._active:
            self._active.add(key)
            return True
        if not on:
            self._active.discard(key)
        return False

    def record_step(self, t_s: float, positions: dict[str, np.ndarray], yaws: dict[str, float],
                    airborne: dict[str, bool]) -> None:
        """True body positions (3,) and yaws of every drone at one physics step."""
        c = self.config
        ids = sorted(positions)
        for did in ids:
            tr = self._tracks.get(did)
            if tr is None:
                tr = self._tracks[did] = _Track()
            tr.append(t_s, positions[did], yaws[did])
            if not airborne[did]:
                continue
            p = positions[did]
            if len(self._bmin):
                d = self.distance_to_building_m(p)
                self._min_building[did] = min(self._min_building.get(did, np.inf), d)
                if self._edge(("bcol", did), d < c.drone_radius_m):
                    self.add_event(t_s, "building_collision", (did,), d)
                if self._edge(("bprox", did), d < c.clearance_warn_m):
                    self.add_event(t_s, "building_proximity", (did,), d)
            for k, box in enumerate(self.obstacle_boxes):
                d = float(box.distance(p)[0])
                if self._edge(("ocol", did, k), d < c.drone_radius_m):
                    self.add_event(t_s, "obstacle_collision", (did,), d, f"obstacle {k}")
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                if not (airborne[a] or airborne[b]):
                    continue
                d = float(np.linalg.norm(np.asarray(positions[a]) - np.asarray(positions[b])))
                if d < self._min_sep:
                    self._min_sep = d
                    self._min_sep_at = (t_s, (a, b))
                if self._edge(("dcol", a, b), d < 2 * c.drone_radius_m):
                    self.add_event(t_s, "drone_collision", (a, b), d)
                if self._edge(("dprox", a, b), d < c.separation_warn_m):
                    self.add_event(t_s, "drone_proximity", (a, b), d)

    def record_frame(self, drone_id: str, seq: int, t_s: float, T_world_cam: Pose) -> None:
        """The true camera pose of a delivered frame."""
        self._frames[(drone_id, int(seq))] = (float(t_s), T_world_cam)

    @staticmethod
    def from_world(world, config: TruthConfig | None = None) -> SimTruth:
        """Solid boxes of a :class:`swarmscan.sim.world.World`, grouped from its parts (``name/face``)."""
        groups: dict[tuple[str, bool], list[np.ndarray]] = {}
        for part in world.parts:
            if "/" not in part.name:  # the ground quad and other loose surfaces are not solids
                continue
            groups.setdefault((part.name.rsplit("/", 1)[0], bool(part.is_building)), []).append(part.vertices)
        building, obstacles = [], []
        for (_name, is_building), verts in sorted(groups.items()):
            v = np.concatenate(verts).reshape(-1, 3)
            (building if is_building else obstacles).append(Box3(v.min(axis=0), v.max(axis=0)))
        if not building:
            building = [world.building_box]
        return SimTruth(building, config, obstacles)

    def distance_to_building_m(self, p: np.ndarray) -> float:
        """True distance (m) from point p (3,) to the nearest solid of the building (0 inside)."""
        if not len(self._bmin):
            return float("inf")
        d = np.maximum(np.maximum(self._bmin - p, p - self._bmax), 0.0)
        return float(np.sqrt((d * d).sum(axis=1)).min())

    # -- queries ---------------------------------------------------------------------------------------
    @property
    def drone_ids(self) -> list[str]:
        return sorted(self._tracks)

    def frame_pose(self, drone_id: str, seq: int) -> Pose:
        """True T_world_cam of frame ``seq`` of ``drone_id``."""
        try:
            return self._frames[(drone_id, int(seq))][1]
        except KeyError:
            raise KeyError(f"no frame {seq} of drone {drone_id!r} was delivered") from None

    def frame_time(self, drone_id: str, seq: int) -> float:
        return self._frames[(drone_id, int(seq))][0]

    def frame_poses(self, drone_id: str | None = None) -> dict[tuple[str, int], Pose]:
        """All delivered frames' true T_world_cam, keyed by (drone_id, seq)."""
        return {k: v[1] for k, v in sorted(self._frames.items()) if drone_id is None or k[0] == drone_id}

    def trajectory(self, drone_id: str) -> tuple[np.ndarray, np.ndarray]:
        """True body trajectory at every physics step: times (N,) s and positions (N, 3) m."""
        tr = self._tracks.get(drone_id)
        if tr is None:
            raise KeyError(f"unknown drone {drone_id!r}")
        d = tr.data
        return d[:, 0].copy(), d[:, 1:4].copy()

    def yaw_trajectory(self, drone_id: str) -> tuple[np.ndarray, np.ndarray]:
        """True body yaw at every physics step: times (N,) s and yaw (N,) rad."""
        d = self._tracks[drone_id].data
        return d[:, 0].copy(), d[:, 4].copy()

    def path_length_m(self, drone_id: str) -> float:
        _, p = self.trajectory(drone_id)
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0

    def min_separation_m(self) -> float:
        """Minimum true distance between any two drones while at least one was airborne (inf for one drone)."""
        return self._min_sep

    def min_separation_detail(self) -> tuple[float, tuple[str, str]] | None:
        """(time, pair) at which the minimum separation occurred."""
        return self._min_sep_at

    def min_building_distance_m(self, drone_id: str | None = None) -> float:
        """Closest airborne approach to the building's bounds (one drone, or all)."""
        if drone_id is not None:
            return float(self._min_building.get(drone_id, np.inf))
        return float(min(self._min_building.values(), default=np.inf))

    def collisions(self) -> list[TruthEvent]:
        return [e for e in self.events if e.kind.endswith("collision")]

    def write_frame_truth(self, truth_store) -> int:
        """Copy every delivered frame's true pose into a :class:`swarmscan.sim.truth_store.TruthStore`."""
        for (did, seq), (t, pose) in sorted(self._frames.items()):
            truth_store.add(did, seq, t, pose)
        return len(self._frames)
