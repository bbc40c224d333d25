"""Axis-aligned boxes: rough building bounds, sub-areas, geofences."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box3:
    """Axis-aligned box in world coordinates, metres. ``min`` and ``max`` are (3,) corners."""

    min: np.ndarray
    max: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "min", np.asarray(self.min, dtype=float).reshape(3))
        object.__setattr__(self, "max", np.asarray(self.max, dtype=float).reshape(3))

    @staticmethod
    def from_size(size_xyz: tuple[float, float, float], origin=(0.0, 0.0, 0.0)) -> Box3:
        o = np.asarray(origin, dtype=float)
        return Box3(o, o + np.asarray(size_xyz, dtype=float))

    @property
    def size(self) -> np.ndarray:
        return self.max - self.min

    @property
    def center(self) -> np.ndarray:
        return 0.5 * (self.min + self.max)

    def contains(self, points: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Boolean mask (N,) of points (N, 3) inside the box grown by ``margin_m``."""
        p = np.atleast_2d(points)
        return np.all((p >= self.min - margin_m) & (p <= self.max + margin_m), axis=1)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Euclidean distance (N,) from points (N, 3) to the box (0 inside)."""
        p = np.atleast_2d(points)
        d = np.maximum(np.maximum(self.min - p, p - self.max), 0.0)
        return np.linalg.norm(d, axis=1)

    def gap(self, other: Box3) -> float:
        """Euclidean distance between this box and ``other``, metres (0 when they touch or overlap)."""
        d = np.maximum(np.maximum(self.min - other.max, other.min - self.max), 0.0)
        return float(np.linalg.norm(d))

    def to_dict(self) -> dict:
        return {"min": [float(v) for v in self.min], "max": [float(v) for v in self.max]}

    @staticmethod
    def from_dict(d: dict) -> Box3:
        return Box3(np.asarray(d["min"], float), np.asarray(d["max"], float))
