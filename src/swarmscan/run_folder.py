"""The one registry of output paths of a run folder (DESIGN.md section 2).

Every stage asks this module where its inputs and outputs live, so that names never drift apart
and a stage can tell whether its outputs are already there (to resume an interrupted run).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class RunFolder:
    """Paths of one self-describing run folder."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def config(self) -> Path:
        return self.root / "config.yaml"

    @property
    def mission(self) -> Path:
        return self.root / "mission.json"

    @property
    def frames_db(self) -> Path:
        return self.root / "frames.sqlite"

    @property
    def truth_db(self) -> Path:
        """True poses of the frames, written by the simulator side only (never read by estimators)."""
        return self.root / "truth.sqlite"

    @property
    def images(self) -> Path:
        return self.root / "images"

    def image_path(self, drone_id: str, seq: int) -> Path:
        return self.images / drone_id / f"{seq:06d}.jpg"

    @property
    def trajectories(self) -> Path:
        return self.root / "trajectories"

    def trajectory(self, drone_id: str, kind: str) -> Path:
        """TUM trajectory of a drone; ``kind`` is ``est`` (as estimated in flight), ``gt`` (the simulator's truth) or
        ``smoothed`` (smoothed after the flight on its target sightings, ``swarmscan smooth``) or ``photogrammetry``
        (... and on the georeferenced model's cameras, ``swarmscan smooth --with-model``)."""
        return self.trajectories / f"{drone_id}.{kind}.tum"

    @property
    def corrections(self) -> Path:
        """What corrected each drone's estimate in flight (target sightings, frame shifts), for the smoother."""
        return self.trajectories / "corrections.json"

    @property
    def targets(self) -> Path:
        """The surveyed targets' corners the center was given (absent: none)."""
        return self.root / "targets.json"

    @property
    def online_map(self) -> Path:
        return self.root / "online_map.ply"

    @property
    def true_mesh(self) -> Path:
        return self.root / "true_mesh.ply"

    @property
    def sparse(self) -> Path:
        return self.root / "sparse"

    @property
    def dense(self) -> Path:
        return self.root / "dense"

    @property
    def model_ply(self) -> Path:
        return self.root / "model.ply"

    @property
    def model_glb(self) -> Path:
        return self.root / "model.glb"

    @property
    def metrics(self) -> Path:
        return self.root / "metrics.json"

    @property
    def report(self) -> Path:
        return self.root / "report.html"

    @property
    def events_log(self) -> Path:
        return self.root / "events.jsonl"

    def ensure(self) -> RunFolder:
        self.root.mkdir(parents=True, exist_ok=True)
        return self


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` so that ``path`` holds either the old content or all of the new one, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def merge_metrics(path: Path, section: str, values: dict) -> dict:
    """Update one section of ``metrics.json`` (each stage owns its own section), atomically."""
    path = Path(path)
    data = json.loads(path.read_text()) if path.exists() else {}
    data[section] = values
    atomic_write_json(path, data)
    return data
