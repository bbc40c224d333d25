"""A tiny ray-cast test scene (trimesh + embree) used when the simulator's renderer is not available.

A box building with a procedural, multi-scale texture evaluated at the 3D hit point, on a textured ground.
Only for tests: it gives SIFT something real to match without depending on the GL renderer.
"""

from __future__ import annotations

import numpy as np
import trimesh

from swarmscan.geometry import Box3, CameraIntrinsics, Pose


def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791) ^ (seed * 2654435761)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 65535.0


def value_noise(p: np.ndarray, scale_m: float, seed: int) -> np.ndarray:
    """Trilinear value noise (N,) in [0, 1] at points (N, 3), feature size ``scale_m``."""
    q = p / scale_m
    i0 = np.floor(q).astype(np.int64)
    f = q - i0
    f = f * f * (3 - 2 * f)
    out = np.zeros(len(p))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = ((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1])
                     * (f[:, 2] if dz else 1 - f[:, 2]))
                out += w * _hash3(i0[:, 0] + dx, i0[:, 1] + dy, i0[:, 2] + dz, seed)
    return out


def texture_rgb(p: np.ndarray) -> np.ndarray:
    """Colour (N, 3) uint8 of surface points (N, 3): several octaves of noise per channel."""
    rgb = np.zeros((len(p), 3))
    for c in range(3):
        v = np.zeros(len(p))
        for k, s in enumerate((0.8, 0.3, 0.12, 0.05)):
            v += value_noise(p, s, seed=c * 10 + k) * (0.6 ** k)
        rgb[:, c] = v / 2.0
    return np.clip(rgb * 255 * 1.1, 0, 255).astype(np.uint8)


class RaycastScene:
    """Building box ``size_m`` at the origin on a ground square; render(T_world_cam, K) -> (rgb, depth)."""

    def __init__(self, size_m=(12.0, 8.0, 6.0), ground_half_m: float = 30.0):
        self.building_box = Box3.from_size(size_m)
        b = trimesh.creation.box(extents=size_m)
        b.apply_translation(np.asarray(size_m) / 2.0)
        g = trimesh.Trimesh(vertices=[[-ground_half_m, -ground_half_m, 0], [ground_half_m, -ground_half_m, 0],
                                      [ground_half_m, ground_half_m, 0], [-ground_half_m, ground_half_m, 0]],
                            faces=[[0, 1, 2], [0, 2, 3]])
        self.mesh = trimesh.util.concatenate([b, g])

    def true_mesh(self) -> trimesh.Trimesh:
        return self.mesh.copy()

    def render(self, T_world_cam: Pose, K: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
        u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
        d_cam = K.unproject(np.stack([u.ravel(), v.ravel()], 1), 1.0)
        d_world = d_cam @ T_world_cam.R.T
        d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
        origins = np.broadcast_to(T_world_cam.t, d_world.shape)
        loc, idx_ray, _ = self.mesh.ray.intersects_location(origins, d_world, multiple_hits=False)
        rgb = np.full((K.height * K.width, 3), 170, np.uint8)
        depth = np.full(K.height * K.width, np.inf)
        rgb[idx_ray] = texture_rgb(loc)
        depth[idx_ray] = (loc - T_world_cam.t) @ T_world_cam.R[:, 2]
        return rgb.reshape(K.height, K.width, 3), depth.reshape(K.height, K.width)
