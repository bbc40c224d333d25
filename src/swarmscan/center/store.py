"""The frame store: every captured image with its drone, sequence, time and *estimated* pose.

SQLite in WAL mode with ``synchronous=FULL``; the JPEG is written atomically (temp file + rename)
before its row is committed, so a crash of the center at any moment loses nothing already stored:
either a frame has its row and its complete image, or it is not in the store at all.

True poses never go here: in simulation they are written apart, by the simulator side
(:mod:`swarmscan.sim.truth_store`), so that nothing reading this store can see ground truth.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import StoreError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.run_folder import atomic_write_bytes

SCHEMA = """
CREATE TABLE IF NOT EXISTS frames (
    drone_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    t_s REAL NOT NULL,
    image TEXT NOT NULL,
    tx REAL, ty REAL, tz REAL, qx REAL, qy REAL, qz REAL, qw REAL,
    pos_std_m REAL,
    status TEXT,
    segment TEXT,
    intrinsics TEXT NOT NULL,
    PRIMARY KEY (drone_id, seq)
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
"""


@dataclass(frozen=True)
class StoredFrame:
    """One row of the store. ``T_world_cam`` is the control center's estimate, never the truth."""

    drone_id: str
    seq: int
    t_s: float
    image_path: Path
    T_world_cam: Pose
    pos_std_m: float
    status: str
    segment: str
    intrinsics: CameraIntrinsics


def encode_jpeg(image_rgb: np.ndarray, quality: int = 92) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image_rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise StoreError("JPEG encoding failed")
    return buf.tobytes()


class FrameStore:
    """Append-only store of captured frames in a run folder (``frames.sqlite`` + ``images/``)."""

    def __init__(self, db_path: Path, images_root: Path | None = None, readonly: bool = False):
        self.db_path = Path(db_path)
        self.root = self.db_path.parent
        self.images_root = Path(images_root) if images_root else self.root / "images"
        if readonly and not self.db_path.exists():
            raise StoreError(f"no frame store at {self.db_path}: run 'swarmscan simulate' first")
        try:
            uri = f"file:{self.db_path}?mode=ro" if readonly else str(self.db_path)
            self._db = sqlite3.connect(uri, uri=readonly, check_same_thread=False)
            if not readonly:
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute("PRAGMA synchronous=FULL")
                self._db.executescript(SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"frame store {self.db_path} is unreadable ({exc}); move it away and rerun") from exc

    def add(self, drone_id: str, seq: int, t_s: float, image_rgb: np.ndarray, T_world_cam: Pose,
            intrinsics: CameraIntrinsics, pos_std_m: float = float("nan"), status: str = "ok",
            segment: str = "", jpeg_quality: int = 92) -> Path:
        """Store one frame: image first (atomic), then its row (one committed transaction)."""
        rel = Path("images") / drone_id / f"{seq:06d}.jpg"
        atomic_write_bytes(self.root / rel, encode_jpeg(image_rgb, jpeg_quality))
        q = T_world_cam.quat_xyzw
        with self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO frames VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (drone_id, int(seq), float(t_s), str(rel), *map(float, T_world_cam.t), *map(float, q),
                 float(pos_std_m), status, segment, json.dumps(intrinsics.to_dict())),
            )
        return self.root / rel

    def set_meta(self, key: str, value) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def meta(self) -> dict:
        return {k: json.loads(v) for k, v in self._db.execute("SELECT key, value FROM meta")}

    def frames(self, drone_id: str | None = None) -> Iterator[StoredFrame]:
        sql = "SELECT * FROM frames"
        args: tuple = ()
        if drone_id is not None:
            sql += " WHERE drone_id = ?"
            args = (drone_id,)
        for row in self._db.execute(sql + " ORDER BY drone_id, seq", args):
            (did, seq, t_s, image, tx, ty, tz, qx, qy, qz, qw, std, status, segment, intr) = row
            yield StoredFrame(did, seq, t_s, self.root / image, Pose.from_quat_xyzw([tx, ty, tz], [qx, qy, qz, qw]),
                              std, status, segment, CameraIntrinsics.from_dict(json.loads(intr)))

    def drone_ids(self) -> list[str]:
        return [r[0] for r in self._db.execute("SELECT DISTINCT drone_id FROM frames ORDER BY drone_id")]

    def digest(self) -> str:
        """A hash of every stored row (frames and metadata): what the store holds, whatever its files' times.

        Why not the files' modification times: a reader of a WAL database may create or truncate its ``-wal``
        file, so evaluating a run would make its reconstruction look stale and redo it from the start."""
        h = hashlib.sha256()
        for table in ("frames", "meta"):
            for row in self._db.execute(f"SELECT * FROM {table} ORDER BY 1, 2"):
                h.update(repr(row).encode())
        return h.hexdigest()[:16]

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM frames").fetchone()[0])

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> FrameStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
