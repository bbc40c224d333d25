"""Pinhole camera model (OpenCV convention) with optional Brown-Conrady distortion.

One model serves the planner (footprints), the simulator (rendering), perception (VO) and
reconstruction (COLMAP cameras), so intrinsics never get re-derived differently in two places.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmscan.errors import ConfigError


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels; pixel centres at integer coordinates (OpenCV)."""

    width: int
    """Image width, pixels."""
    height: int
    """Image height, pixels."""
    fx: float
    """Focal length along x, pixels."""
    fy: float
    """Focal length along y, pixels."""
    cx: float
    """Principal point x, pixels."""
    cy: float
    """Principal point y, pixels."""
    dist: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))
    """OpenCV distortion (k1, k2, p1, p2, k3); all zero for an ideal pinhole."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"camera size {self.width}x{self.height} must be positive")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"focal lengths fx={self.fx}, fy={self.fy} must be positive")

    @staticmethod
    def from_fov(width: int, height: int, hfov_rad: float, vfov_rad: float | None = None) -> CameraIntrinsics:
        """Ideal camera with the principal point at the image centre; square pixels if ``vfov_rad`` is None."""
        for name, v in (("HFOV", hfov_rad), ("VFOV", vfov_rad)):
            if v is not None and not (0.0 < v < np.pi):
                raise ConfigError(f"{name} {np.degrees(v):.3g} deg must be inside (0, 180) degrees")
        fx = (width / 2.0) / np.tan(hfov_rad / 2.0)
        fy = fx if vfov_rad is None else (height / 2.0) / np.tan(vfov_rad / 2.0)
        return CameraIntrinsics(width, height, fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        """Camera matrix (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=float)

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist_coeffs != 0.0))

    @property
    def hfov_rad(self) -> float:
        return float(2.0 * np.arctan(self.width / (2.0 * self.fx)))

    @property
    def vfov_rad(self) -> float:
        return float(2.0 * np.arctan(self.height / (2.0 * self.fy)))

    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera at ``factor`` times the resolution (e.g. 2 for 640x480 -> 1280x960)."""
        return CameraIntrinsics(
            int(round(self.width * factor)), int(round(self.height * factor)),
            self.fx * factor, self.fy * factor,
            (self.cx + 0.5) * factor - 0.5, (self.cy + 0.5) * factor - 0.5, self.dist,
        )

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project camera-frame points (N, 3) to pixels (N, 2) (ideal pinhole); also depth z (N,)."""
        p = np.atleast_2d(points_cam).astype(float)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * p[:, 0] / z + self.cx
            v = self.fy * p[:, 1] / z + self.cy
        return np.stack([u, v], axis=1), z

    def unproject(self, uv: np.ndarray, depth: np.ndarray | float = 1.0) -> np.ndarray:
        """Camera-frame points (N, 3) of pixels (N, 2) at depth z (ideal pinhole)."""
        uv = np.atleast_2d(uv).astype(float)
        z = np.broadcast_to(np.asarray(depth, dtype=float), (uv.shape[0],))
        x = (uv[:, 0] - self.cx) / self.fx * z
        y = (uv[:, 1] - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=1)

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """Width x height (metres) seen on a plane facing the camera at ``distance_m``: (a, b)."""
        return (distance_m * self.width / self.fx, distance_m * self.height / self.fy)

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy, "dist": list(self.dist)}

    @staticmethod
    def from_dict(d: dict) -> CameraIntrinsics:
        return CameraIntrinsics(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                                float(d["cx"]), float(d["cy"]), tuple(d.get("dist", (0.0,) * 5)))
