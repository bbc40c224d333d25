"""The downward time-of-flight rangefinder of a low-cost drone (a Tello's vision-positioning ToF).

It measures the distance along the body's down axis to the first surface below — the ground, a roof, a roof
unit — within its range, and nothing beyond it (the Tello reports its ``tof`` reading out of range then). Its
errors have the structure a ToF module's have: a constant offset per unit (the mounting and the surface's
reflectivity; it does not cancel in a ratio of heights) plus white noise that grows with the range (less
returned light). The range goes with the body's tilt, like the real sensor's; the estimator sees the attitude
and may correct for it.

The ray is cast against the world's own triangles (trimesh, with Embree where installed) so that a roof's
parapet, a unit on it or the ground past the roof's edge are seen as they are.
"""

from __future__ import annotations

import logging

import numpy as np

from swarmscan.sim.dynamics import DroneState

log = logging.getLogger(__name__)


class SceneRays:
    """First hits of rays on the world's triangles (shared by every drone's rangefinder)."""

    def __init__(self, world) -> None:
        """``world``: a :class:`swarmscan.sim.world.World`."""
        import trimesh

        vertices, faces, _, _, _ = world.scene_arrays()
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector

            self._intersector = RayMeshIntersector(mesh)
        except Exception:  # noqa: BLE001 — no Embree here: trimesh's own (slower) triangle intersector
            from trimesh.ray.ray_triangle import RayMeshIntersector

            self._intersector = RayMeshIntersector(mesh)
            log.info("rangefinder rays cast without Embree (slower)")

    def first_hit_m(self, origin: np.ndarray, direction: np.ndarray) -> float:
        """Distance from ``origin`` (3,) along the unit ``direction`` (3,) to the nearest surface; inf if none."""
        locations, _, _ = self._intersector.intersects_location(origin[None], direction[None],
                                                                        multiple_hits=False)
        if len(locations) == 0:
            return float("inf")
        return float(np.min(np.linalg.norm(locations - origin, axis=1)))


class DownwardRangefinder:
    """One drone's downward ToF: call :meth:`measure` with the true state at each telemetry sample."""

    def __init__(self, rays: SceneRays | None, ground_z_m: float, config, rng: np.random.Generator) -> None:
        """``rays``: the world's ray caster (None: an empty world, the ground plane at ``ground_z_m`` only);
        ``config``: the :class:`swarmscan.sim.sensors.SensorNoiseConfig` (its ``range_*`` fields);
        ``rng``: this sensor's own stream, so that adding it changes no other sensor's noise."""
        self._rays = rays
        self._ground_z_m = float(ground_z_m)
        self.config = config
        self._rng = rng
        self.offset_m = float(config.range_offset_m * rng.standard_normal())
        """This unit's constant range error, metres."""

    def measure(self, s: DroneState) -> float:
        """The reported range (m), or NaN when no surface lies between the sensor's minimum and maximum range."""
        c = self.config
        if not c.range_max_m > 0:
            return float("nan")
        down = -s.R_world_body[:, 2]
        true_m = self._true_range_m(np.asarray(s.position_m, float), down)
        if not (c.range_min_m <= true_m <= c.range_max_m):
            return float("nan")
        noise = (c.range_noise_m + c.range_noise_frac * true_m) * self._rng.standard_normal()
        return float(max(true_m + self.offset_m + noise, 0.0))

    def _true_range_m(self, origin: np.ndarray, down: np.ndarray) -> float:
        if self._rays is not None:
            return self._rays.first_hit_m(origin, down)
        if down[2] >= -1e-6:
            return float("inf")
        return float((self._ground_z_m - origin[2]) / down[2])

