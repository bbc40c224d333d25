"""Ground truth of a simulated run, written by the simulator side into ``truth.sqlite``.

Kept in its own database so that the frame store the estimators and photogrammetry read contains no
truth at all; only :mod:`swarmscan.evaluation` opens this file.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from swarmscan.errors import StoreError
from swarmscan.geometry import Pose

SCHEMA = """
CREATE TABLE IF NOT EXISTS frame_truth (
    drone_id TEXT NOT NULL, seq INTEGER NOT NULL, t_s REAL NOT NULL,
    tx REAL, ty REAL, tz REAL, qx REAL, qy REAL, qz REAL, qw REAL,
    PRIMARY KEY (drone_id, seq)
);
"""


class TruthStore:
    """True T_world_cam of every stored frame of a simulated run."""

    def __init__(self, db_path: Path, readonly: bool = False):
        self.db_path = Path(db_path)
        if readonly and not self.db_path.exists():
            raise StoreError(f"no ground truth at {self.db_path}: only simulated runs have one")
        uri = f"file:{self.db_path}?mode=ro" if readonly else str(self.db_path)
        self._db = sqlite3.connect(uri, uri=readonly, check_same_thread=False)
        if not readonly:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(SCHEMA)

    def add(self, drone_id: str, seq: int, t_s: float, T_world_cam: Pose) -> None:
        q = T_world_cam.quat_xyzw
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO frame_truth VALUES (?,?,?,?,?,?,?,?,?,?)",
                             (drone_id, int(seq), float(t_s), *map(float, T_world_cam.t), *map(float, q)))

    def frame_poses(self) -> dict[tuple[str, int], Pose]:
        out = {}
        for did, seq, _t, tx, ty, tz, qx, qy, qz, qw in self._db.execute("SELECT * FROM frame_truth"):
            out[(did, seq)] = Pose.from_quat_xyzw(np.array([tx, ty, tz]), np.array([qx, qy, qz, qw]))
        return out

    def close(self) -> None:
        self._db.close()
