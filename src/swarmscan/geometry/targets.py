"""Surveyed targets (ground control points): square fiducial markers fixed to the building at measured places.

Photogrammetry's standard absolute reference. A drone's own sensors cannot see where it was put down by hand (0.3 m
per axis in the paper scenario) nor its map's drift; a target whose corners were measured (a total station or RTK
GNSS gives ~1 cm) is seen in an image and solved for the camera's pose in the world frame itself.

A target is an ArUco marker (``dictionary`` names OpenCV's predefined one) on a plate, facing out of the wall (or up
from the roof). Its corners are listed in ArUco's order: top-left, top-right, bottom-right, bottom-left as seen
from the front of the marker, "up" being +z on a wall and +y on the roof (see :data:`FACINGS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError

FACINGS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "-y": ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
    "+y": ((-1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
    "-x": ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
    "+x": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
    "+z": ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
}
"""Outward normal name -> (u, v): the marker's "right" and "down" directions in the world, seen from outside
(the world's facade textures use the same)."""

DEFAULT_DICTIONARY = "DICT_4X4_50"


@dataclass(frozen=True)
class TargetPlacement:
    """Where a target is: what a scenario (or the person fixing it) states."""

    id: int
    """Marker id in the dictionary."""
    center_m: tuple[float, float, float]
    """World position of the marker's centre, on the plate's face, metres."""
    facing: str
    """Outward normal of the plate: ``-y`` (front facade), ``+y`` (back), ``-x``, ``+x`` (sides), ``+z`` (roof)."""
    size_m: float = 0.8
    """Side of the black marker square, metres (the white plate around it is larger)."""

    def __post_init__(self) -> None:
        if self.facing not in FACINGS:
            raise ConfigError(f"target {self.id}: facing {self.facing!r} must be one of {', '.join(FACINGS)}")
        c = tuple(float(v) for v in self.center_m)
        if len(c) != 3 or not all(np.isfinite(c)):
            raise ConfigError(f"target {self.id}: center_m {self.center_m} must be three finite numbers")
        object.__setattr__(self, "center_m", c)
        if not (np.isfinite(self.size_m) and 0.05 <= self.size_m <= 10.0):
            raise ConfigError(f"target {self.id}: size_m {self.size_m} must be in [0.05, 10] metres")
        if not (isinstance(self.id, int | np.integer) and 0 <= int(self.id) < 1000):
            raise ConfigError(f"target id {self.id!r} must be an integer in [0, 1000)")

    @property
    def normal(self) -> np.ndarray:
        u, v = (np.asarray(a) for a in FACINGS[self.facing])
        return np.cross(v, u)

    def corners_m(self, scale: float = 1.0) -> np.ndarray:
        """(4, 3) corners TL, TR, BR, BL of the square of side ``scale * size_m`` about the centre."""
        u, v = (np.asarray(a) for a in FACINGS[self.facing])
        h = 0.5 * scale * self.size_m
        c = np.asarray(self.center_m)
        return np.stack([c - h * u - h * v, c + h * u - h * v, c + h * u + h * v, c - h * u + h * v])

    @staticmethod
    def from_dict(d: dict) -> TargetPlacement:
        if not isinstance(d, dict):
            raise ConfigError(f"a target must be a mapping with id, center_m, facing, size_m; got {d!r}")
        unknown = sorted(set(d) - {"id", "center_m", "facing", "size_m"})
        if unknown or "id" not in d or "center_m" not in d or "facing" not in d:
            raise ConfigError(f"target {d!r}: needs id, center_m and facing (optional size_m); unknown: {unknown}")
        try:
            return TargetPlacement(int(d["id"]), tuple(d["center_m"]), str(d["facing"]),
                                   float(d.get("size_m", 0.8)))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"target {d!r}: {exc}") from None


@dataclass(frozen=True)
class TargetSurvey:
    """The measured corners of the targets: what the control center is given."""

    corners_m: dict[int, np.ndarray]
    """Marker id -> (4, 3) world corners TL, TR, BR, BL, metres."""
    dictionary: str = DEFAULT_DICTIONARY
    """OpenCV predefined ArUco dictionary the markers come from."""

    def __post_init__(self) -> None:
        for i, c in self.corners_m.items():
            c = np.asarray(c, float)
            if c.shape != (4, 3) or not np.all(np.isfinite(c)):
                raise ConfigError(f"target {i}: corners must be four finite (x, y, z) points, got shape {c.shape}")
            side = np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1)
            if side.min() < 0.03:
                raise ConfigError(f"target {i}: corners closer than 3 cm to each other ({side.round(3)} m)")

    def to_dict(self) -> dict:
        return {"dictionary": self.dictionary,
                "targets": [{"id": int(i), "corners_m": np.round(np.asarray(c, float), 4).tolist()}
                            for i, c in sorted(self.corners_m.items())]}

    @staticmethod
    def from_dict(d) -> TargetSurvey:
        if not isinstance(d, dict) or not isinstance(d.get("targets"), list):
            raise ConfigError("a target survey must be a mapping with a list 'targets' of {id, corners_m}")
        corners: dict[int, np.ndarray] = {}
        for t in d["targets"]:
            try:
                i = int(t["id"])
                c = np.asarray(t["corners_m"], float)
            except (KeyError, TypeError, ValueError):
                raise ConfigError(f"target survey entry {t!r}: needs an integer id and corners_m "
                                  "(four [x, y, z] in metres)") from None
            if i in corners:
                raise ConfigError(f"target survey: id {i} appears twice")
            corners[i] = c
        return TargetSurvey(corners, str(d.get("dictionary", DEFAULT_DICTIONARY)))
