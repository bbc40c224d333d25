"""CPU ray caster: trimesh + embree ray casting with barycentric UV texture lookup.

The fallback when no OpenGL context can be made (no system packages needed) and the GL renderer's
test oracle: same world arrays, same projection (:func:`base.pixel_rays_cam`), same shading and sky.
Hits are refined in float64 against the hit triangle's plane, so depth is exact to float64 precision.
Texture lookup is bilinear on a mip pyramid with the level chosen from the pixel's footprint on the
surface, so it does not alias either (isotropic, hence blurrier than GL's anisotropic filter at grazing).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim.render import base

log = logging.getLogger(__name__)


def _mip_pyramid(img: np.ndarray) -> list[np.ndarray]:
    import cv2

    levels = [img]  # uint8: a float pyramid of the paper-size world would take over a gigabyte
    while min(levels[-1].shape[:2]) > 1:
        h, w = levels[-1].shape[:2]
        levels.append(cv2.resize(levels[-1], (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA))
    return levels


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray, wrap: bool) -> np.ndarray:
    """Sample (N, 3) from img (H, W, 3) at texture coords u, v (N,) with GL's texel-centre convention."""
    H, W = img.shape[:2]
    x = u * W - 0.5
    y = v * H - 0.5
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    if wrap:
        xa, xb = x0 % W, (x0 + 1) % W
        ya, yb = y0 % H, (y0 + 1) % H
    else:
        xa, xb = np.clip(x0, 0, W - 1), np.clip(x0 + 1, 0, W - 1)
        ya, yb = np.clip(y0, 0, H - 1), np.clip(y0 + 1, 0, H - 1)
    top = img[ya, xa].astype(np.float32) * (1 - fx) + img[ya, xb] * fx
    bot = img[yb, xa].astype(np.float32) * (1 - fx) + img[yb, xb] * fx
    return top * (1 - fy) + bot * fy


class RayCastRenderer:
    """Renders a :class:`~swarmscan.sim.world.World` by casting one ray per pixel; see the module docstring."""

    name = "raycast"

    def __init__(self, world) -> None:
        import trimesh

        t0 = time.perf_counter()
        self.world = world
        V, F, UV, N, part_of_face = world.scene_arrays()
        self.V, self.F, self.UV, self.N, self.part_of_face = V, F, UV, N, part_of_face
        self.mesh = trimesh.Trimesh(V, F, process=False)
        if trimesh.ray.has_embree:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
        else:
            from trimesh.ray.ray_triangle import RayMeshIntersector

            log.warning("embreex not installed: ray casting falls back to trimesh's slow pure-numpy intersector; "
                        "install the render extra (pip install 'swarmscan[render]')")
        self.intersector = RayMeshIntersector(self.mesh)
        self.face_normals = N[F[:, 0]].astype(np.float64)
        # Texture coordinates are affine on each (planar) triangle: uv = uv0 + (p - v0) @ G, G (3, 2) per face.
        v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        E = np.stack([v1 - v0, v2 - v0], axis=2)  # (M, 3, 2)
        uv0, uv1, uv2 = (UV[F[:, k]].astype(np.float64) for k in range(3))
        dUV = np.stack([uv1 - uv0, uv2 - uv0], axis=2)  # (M, 2, 2)
        self.uv_grad = np.transpose(dUV @ np.linalg.pinv(E), (0, 2, 1))  # (M, 3, 2)
        self.uv0, self.v0 = uv0, v0
        self.tex_keys = sorted({p.texture for p in world.parts})
        key_index = {k: i for i, k in enumerate(self.tex_keys)}
        self.tex_of_face = np.array([key_index[p.texture] for p in world.parts], np.int64)[part_of_face]
        self.light_of_face = base.shade_factor(self.face_normals, world.sun_dir_world)
        self._pyramids: dict[str, list[np.ndarray]] = {}
        log.info("ray-cast renderer ready: %d triangles in %.2f s", len(F), time.perf_counter() - t0)

    def _pyramid(self, key: str) -> list[np.ndarray]:
        pyr = self._pyramids.get(key)
        if pyr is None:
            pyr = _mip_pyramid(self.world.texture_image(key, keep=False))
            self._pyramids[key] = pyr
        return pyr

    def cast(self, T_world_cam: Pose, intrinsics: CameraIntrinsics, d_cam: np.ndarray | None = None):
        """Hits of the pixel rays: pixel index (K,), triangle (K,), world point (K, 3) and ray (K, 3), float64.

        ``d_cam`` (H*W, 3): camera-frame rays with z = 1 (default: through every pixel centre).
        """
        if d_cam is None:
            d_cam = base.pixel_rays_cam(intrinsics).reshape(-1, 3)
        d_world = d_cam @ T_world_cam.R.T
        d_unit = d_world / np.linalg.norm(d_world, axis=1, keepdims=True)
        origins = np.broadcast_to(T_world_cam.t, d_unit.shape)
        tri, ray = self.intersector.intersects_id(origins, d_unit, multiple_hits=False, return_locations=False)
        tri = np.asarray(tri, np.int64)
        ray = np.asarray(ray, np.int64)
        # Refine in float64: intersect each ray with its triangle's plane (the ray's z = 1 makes s the z-depth).
        n = self.face_normals[tri]
        d = d_world[ray]
        s = np.einsum("ij,ij->i", n, self.v0[tri] - T_world_cam.t) / np.einsum("ij,ij->i", n, d)
        keep = s > base.NEAR_M
        ray, tri, d, s = ray[keep], tri[keep], d[keep], s[keep]
        return ray, tri, T_world_cam.t + d * s[:, None], d

    def render(self, T_world_cam: Pose, intrinsics: CameraIntrinsics) -> base.RenderResult:
        W, H = intrinsics.width, intrinsics.height
        d_cam = base.pixel_rays_cam(intrinsics).reshape(-1, 3)
        ray, tri, pts, d_world = self.cast(T_world_cam, intrinsics, d_cam)
        dirs_world = d_cam @ T_world_cam.R.T
        dirs_world /= np.linalg.norm(dirs_world, axis=1, keepdims=True)
        rgb = base.sky_rgb(dirs_world)
        depth = np.full(W * H, np.inf, np.float32)
        z = (pts - T_world_cam.t) @ T_world_cam.R[:, 2]
        depth[ray] = z.astype(np.float32)
        if len(tri):
            uv = self.uv0[tri] + np.einsum("ij,ijk->ik", pts - self.v0[tri], self.uv_grad[tri])
            n = self.face_normals[tri]
            cos_inc = np.clip(np.abs(np.einsum("ij,ij->i", n, dirs_world[ray])), 1e-3, 1.0)
            # Pixel footprint on the surface, metres (minor axis z/f, stretched by 1/sqrt(cos) as a compromise).
            foot_m = z / (0.5 * (intrinsics.fx + intrinsics.fy)) / np.sqrt(cos_inc)
            tex = self.tex_of_face[tri]
            colour = np.zeros((len(tri), 3))
            order = np.argsort(tex, kind="stable")
            bounds = np.flatnonzero(np.diff(tex[order])) + 1
            for idx in np.split(order, bounds):
                key = self.tex_keys[int(tex[idx[0]])]
                spec = self.world.texture_specs[key]
                pyr = self._pyramid(key)
                tpm = spec.width_px / spec.size_m[0]
                lod = np.log2(np.maximum(foot_m[idx] * tpm, 1.0))
                l0 = np.clip(np.floor(lod).astype(int), 0, len(pyr) - 1)
                frac = np.clip(lod - l0, 0, 1)
                out = np.zeros((len(idx), 3))
                for lvl in np.unique(l0):
                    sel = l0 == lvl
                    u, v = uv[idx[sel], 0], uv[idx[sel], 1]
                    a = _bilinear(pyr[lvl], u, v, spec.tiled)
                    b = _bilinear(pyr[min(lvl + 1, len(pyr) - 1)], u, v, spec.tiled)
                    f = frac[sel][:, None]
                    out[sel] = a * (1 - f) + b * f
                colour[idx] = out / 255.0
            light = self.light_of_face[tri]
            if getattr(self.world.config, "shadows", False):
                light = light.copy()
                sun = np.asarray(self.world.sun_dir_world, float)
                facing = np.flatnonzero(self.face_normals[tri] @ sun > 0)
                if len(facing):
                    origins = pts[facing] + self.face_normals[tri[facing]] * 1e-3
                    blocked = self.intersector.intersects_any(origins, np.broadcast_to(sun, origins.shape))
                    sh = facing[np.asarray(blocked, bool)]
                    light[sh] = base.AMBIENT
            rgb[ray] = np.minimum(colour * light[:, None], 1.0)
        img = np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8).reshape(H, W, 3)
        return base.RenderResult(img, depth.reshape(H, W))

    def close(self) -> None:
        self._pyramids.clear()
