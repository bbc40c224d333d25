"""What both renderers share: the result type, the protocol, the projection, the light and the sky.

Keeping one definition of the camera projection, the shading and the sky here is what lets the ray
caster act as the GL renderer's oracle: any disagreement is a bug in one of them, not a convention.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from swarmscan.geometry import CameraIntrinsics, Pose

AMBIENT = 0.55
"""Share of the albedo lit by sky light regardless of orientation."""
DIFFUSE = 0.55
"""Share added by the sun for a surface facing it squarely (Lambert)."""
NEAR_M = 0.05
"""Near clipping distance, metres: anything closer to the camera is not drawn."""
FAR_M = 2000.0
"""Far clipping distance, metres."""

SKY_HORIZON_RGB = (0.86, 0.89, 0.93)
"""Sky colour at the horizon."""
SKY_ZENITH_RGB = (0.33, 0.53, 0.84)
"""Sky colour straight up."""
SKY_BELOW_RGB = (0.62, 0.64, 0.66)
"""Colour of the haze below the horizon (beyond the ground plane)."""


@dataclass
class RenderResult:
    """One rendered view."""

    rgb: np.ndarray
    """(H, W, 3) uint8 colour image, row 0 at the top (OpenCV layout)."""
    depth_m: np.ndarray
    """(H, W) float32 z-depth in the camera frame, metres; inf where only sky is seen. Ground truth:
    for evaluation and tests only, never for estimation."""


@runtime_checkable
class Renderer(Protocol):
    """Renders pinhole views of one world; one instance serves many drones and cameras in turn."""

    name: str
    """Short backend name: ``gl`` or ``raycast``."""

    def render(self, T_world_cam: Pose, intrinsics: CameraIntrinsics) -> RenderResult:
        """Render the view of a camera at ``T_world_cam`` (ideal pinhole; distortion is applied afterwards)."""
        ...

    def close(self) -> None:
        """Release resources (GL context, buffers)."""
        ...


def gl_projection(intrinsics: CameraIntrinsics, near_m: float = NEAR_M, far_m: float = FAR_M) -> np.ndarray:
    """(4, 4) projection from OpenCV camera coordinates to GL clip space, exact for the intrinsics.

    Pixel (u, v) with centres at integers maps to NDC x = 2(u + 0.5)/W - 1 and y = 2(v + 0.5)/H - 1, so
    image row v = 0 lands in framebuffer row 0 and a framebuffer read-back is already top-row-first.
    """
    W, H = intrinsics.width, intrinsics.height
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    n, f = near_m, far_m
    return np.array([
        [2 * fx / W, 0.0, 2 * (cx + 0.5) / W - 1.0, 0.0],
        [0.0, 2 * fy / H, 2 * (cy + 0.5) / H - 1.0, 0.0],
        [0.0, 0.0, (f + n) / (f - n), -2 * f * n / (f - n)],
        [0.0, 0.0, 1.0, 0.0],
    ])


def pixel_rays_cam(intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame ray directions with z = 1 through every pixel centre."""
    u = np.arange(intrinsics.width, dtype=np.float64)
    v = np.arange(intrinsics.height, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    return np.stack([(uu - intrinsics.cx) / intrinsics.fx, (vv - intrinsics.cy) / intrinsics.fy,
                     np.ones_like(uu)], axis=-1)


def sky_rgb(dir_world: np.ndarray) -> np.ndarray:
    """Sky colour (..., 3) float in [0, 1] for unit view directions (..., 3); same formula as the GL shader."""
    s = dir_world[..., 2:3]
    up = np.clip(s, 0.0, 1.0) ** 0.6
    hz, zn, bl = (np.asarray(c) for c in (SKY_HORIZON_RGB, SKY_ZENITH_RGB, SKY_BELOW_RGB))
    above = hz + (zn - hz) * up
    below = hz + (bl - hz) * np.clip(-s * 4.0, 0.0, 1.0)
    return np.where(s >= 0, above, below)


def shade_factor(normals_world: np.ndarray, sun_dir_world: np.ndarray) -> np.ndarray:
    """Lighting factor (...,) = ambient + diffuse * max(0, n . sun); same formula as the GL shader."""
    return AMBIENT + DIFFUSE * np.clip(normals_world @ np.asarray(sun_dir_world, float), 0.0, None)
