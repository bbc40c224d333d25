"""Trajectory files in the TUM format (``t x y z qx qy qz qw`` a line, what evo reads): each drone's estimated,
smoothed and true trajectories in a run folder's ``trajectories/``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError
from swarmscan.geometry import Pose
from swarmscan.run_folder import atomic_write_text


@dataclass
class Trajectory:
    """Time-stamped poses: ``t_s`` (N,) seconds and ``poses`` N T_world_body (or T_world_cam)."""

    t_s: np.ndarray
    """Time stamps, seconds, increasing."""
    poses: list[Pose]
    """One pose per time stamp."""

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) positions, metres."""
        return np.array([p.t for p in self.poses]).reshape(-1, 3)


def write_tum(path: Path, t_s, poses: list[Pose]) -> None:
    """Write a TUM trajectory ``t x y z qx qy qz qw`` (one pose a line), atomically.

    Args:
        path: output file, e.g. ``RunFolder.trajectory(drone, "est")``.
        t_s: (N,) time stamps in seconds.
        poses: N poses (``Pose``), e.g. T_world_cam.
    """
    t = np.asarray(t_s, float).reshape(-1)
    if len(t) != len(poses):
        raise ValueError(f"write_tum: {len(t)} time stamps for {len(poses)} poses")
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for ti, p in zip(t, poses, strict=True):
        q = p.quat_xyzw
        lines.append(f"{ti:.6f} " + " ".join(f"{v:.6f}" for v in p.t) + " " + " ".join(f"{v:.9f}" for v in q))
    atomic_write_text(Path(path), "\n".join(lines) + "\n")


def read_tum(path: Path) -> Trajectory:
    """Read a TUM trajectory (comments with '#', blank lines ignored)."""
    path = Path(path)
    if not path.exists():
        raise InputDataError(f"no trajectory file {path}")
    rows = []
    for k, line in enumerate(path.read_text().splitlines()):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise InputDataError(f"{path}:{k + 1}: a TUM line has 8 numbers (t x y z qx qy qz qw), got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise InputDataError(f"{path}:{k + 1}: not a number in '{s}'") from None
    a = np.array(rows, float).reshape(-1, 8)
    poses = [Pose.from_quat_xyzw(r[1:4], r[4:8]) for r in a]
    return Trajectory(a[:, 0], poses)
