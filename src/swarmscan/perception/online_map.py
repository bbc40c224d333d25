"""The online map: a rough, voxel-filtered point cloud of the building, shared by every drone.

Each drone's localizer triangulates the FAST features of its keyframes; the control center adds them here, all
in the one world frame (the drones start at planned, hand-placed poses, so no sub-map merging is needed — the
paper's reason to separate localization from reconstruction). One voxel keeps the running mean of the points
that fell into it, their mean colour, how many observations it has and the drone that first saw it.
A lock makes it safe to feed from several drones' tasks or threads in one process.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import ConfigError, InputDataError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class OnlineMapConfig:
    """Voxel filter of the online map."""

    voxel_size_m: float = 0.10
    """Edge of one voxel, metres; all points within a voxel merge into one."""
    min_observations: int = 1
    """A voxel is reported (points(), save_ply) once it has at least this many points."""

    def __post_init__(self) -> None:
        if self.voxel_size_m <= 0:
            raise ConfigError(f"voxel_size_m must be positive, got {self.voxel_size_m}")
        if self.min_observations < 1:
            raise ConfigError(f"min_observations must be >= 1, got {self.min_observations}")


@dataclass(frozen=True)
class MapPoints:
    """A snapshot of the map. All arrays have the same length N."""

    xyz_world: np.ndarray
    """(N, 3) voxel means, metres."""
    rgb: np.ndarray
    """(N, 3) uint8 mean colours."""
    drone_ids: list[str]
    """(N,) drone that first added a point to the voxel."""
    n_obs: np.ndarray
    """(N,) number of points merged into the voxel."""

    def __len__(self) -> int:
        return int(self.xyz_world.shape[0])


class OnlineMap:
    """Voxel-filtered point cloud from every drone, in the world frame."""

    def __init__(self, config: OnlineMapConfig | None = None) -> None:
        self.config = config or OnlineMapConfig()
        self._lock = threading.Lock()
        self._index: dict[tuple[int, int, int], int] = {}
        cap = 1024
        self._sum = np.zeros((cap, 3))
        self._rgb_sum = np.zeros((cap, 3))
        self._count = np.zeros(cap, dtype=np.int64)
        self._drone = np.zeros(cap, dtype=np.int32)
        self._drone_names: list[str] = []
        self._n = 0

    def __len__(self) -> int:
        with self._lock:
            return int(np.count_nonzero(self._count[: self._n] >= self.config.min_observations))

    def _grow(self, need: int) -> None:
        cap = self._sum.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        self._sum = np.vstack([self._sum, np.zeros((new - cap, 3))])
        self._rgb_sum = np.vstack([self._rgb_sum, np.zeros((new - cap, 3))])
        self._count = np.concatenate([self._count, np.zeros(new - cap, dtype=np.int64)])
        self._drone = np.concatenate([self._drone, np.zeros(new - cap, dtype=np.int32)])

    def add_points(self, drone_id: str, xyz_world: np.ndarray, rgb: np.ndarray | None = None) -> int:
        """Merge points (N, 3) with optional colours (N, 3) uint8 seen by ``drone_id``; returns new voxels."""
        p = np.asarray(xyz_world, float).reshape(-1, 3)
        if rgb is None:
            c = np.full((p.shape[0], 3), 128.0)
        else:
            c = np.asarray(rgb, float).reshape(-1, 3)
            if c.shape[0] != p.shape[0]:
                raise InputDataError(f"{p.shape[0]} points but {c.shape[0]} colours")
        ok = np.all(np.isfinite(p), axis=1)
        p, c = p[ok], c[ok]
        if p.shape[0] == 0:
            return 0
        keys = np.floor(p / self.config.voxel_size_m).astype(np.int64)
        with self._lock:
            if drone_id not in self._drone_names:
                self._drone_names.append(drone_id)
            d_idx = self._drone_names.index(drone_id)
            self._grow(self._n + p.shape[0])
            slots = np.empty(p.shape[0], dtype=np.int64)
            n_new = 0
            for i, k in enumerate(map(tuple, keys.tolist())):
                s = self._index.get(k)
                if s is None:
                    s = self._n
                    self._index[k] = s
                    self._drone[s] = d_idx
                    self._n += 1
                    n_new += 1
                slots[i] = s
            np.add.at(self._sum, slots, p)
            np.add.at(self._rgb_sum, slots, c)
            np.add.at(self._count, slots, 1)
        return n_new

    def points(self) -> MapPoints:
        """A consistent snapshot of the voxels with at least ``min_observations`` points."""
        with self._lock:
            n = self._n
            cnt = self._count[:n].copy()
            keep = cnt >= self.config.min_observations
            cnt_k = cnt[keep].astype(float)[:, None]
            xyz = self._sum[:n][keep] / cnt_k if n else np.zeros((0, 3))
            rgb = np.clip(np.round(self._rgb_sum[:n][keep] / cnt_k), 0, 255).astype(np.uint8) if n \
                else np.zeros((0, 3), np.uint8)
            drones = [self._drone_names[i] for i in self._drone[:n][keep]]
        return MapPoints(xyz.reshape(-1, 3), rgb.reshape(-1, 3), drones, cnt[keep])

    def points_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Map points (M, 3) inside the axis-aligned box [lo, hi]."""
        xyz = self.points().xyz_world
        m = np.all((xyz >= np.asarray(lo, float)) & (xyz <= np.asarray(hi, float)), axis=1)
        return xyz[m]

    def save_ply(self, path: str | Path) -> Path:
        """Write the map as a binary little-endian PLY (x y z float, red green blue uchar, drone uchar).

        The file is written to a temporary name and renamed, so a reader never sees half a map.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        snap = self.points()
        with self._lock:
            names = list(self._drone_names)
        n = len(snap)
        rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                 ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("drone", "u1")])
        rec["x"], rec["y"], rec["z"] = snap.xyz_world[:, 0], snap.xyz_world[:, 1], snap.xyz_world[:, 2]
        rec["red"], rec["green"], rec["blue"] = snap.rgb[:, 0], snap.rgb[:, 1], snap.rgb[:, 2]
        rec["drone"] = [names.index(d) % 256 for d in snap.drone_ids]
        header = ["ply", "format binary_little_endian 1.0",
                  "comment SwarmScan online map, world frame (z up, metres)"]
        header += [f"comment drone {i} {name}" for i, name in enumerate(names)]
        header += [f"element vertex {n}", "property float x", "property float y", "property float z",
                   "property uchar red", "property uchar green", "property uchar blue",
                   "property uchar drone", "end_header"]
        tmp = path.with_suffix(path.suffix + ".tmp")
        with open(tmp, "wb") as f:
            f.write(("\n".join(header) + "\n").encode("ascii"))
            f.write(rec.tobytes())
        tmp.replace(path)
        logger.info("online map: %d points written to %s", n, path)
        return path
