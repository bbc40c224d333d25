"""Renderers of the simulated world: moderngl/EGL first, the trimesh + embree ray caster otherwise.

``make_renderer(world)`` picks the backend and logs which and why. Both take an ideal pinhole camera
(``T_world_cam``, ``CameraIntrinsics``) and return :class:`RenderResult` (RGB uint8 and true z-depth);
lens distortion, noise and exposure are applied afterwards by :mod:`swarmscan.sim.camera_model`.
"""

from __future__ import annotations

import logging

from swarmscan.errors import DependencyMissingError, RenderError
from swarmscan.sim.render.base import Renderer, RenderResult

log = logging.getLogger(__name__)

BACKENDS = ("auto", "gl", "raycast")

__all__ = ["BACKENDS", "RenderResult", "Renderer", "make_renderer"]


def make_renderer(world, backend: str = "auto", anisotropy: float = 1.0) -> Renderer:
    """A renderer for ``world``: ``gl`` (moderngl EGL), ``raycast`` (trimesh + embree), ``auto`` (GL, else ray cast).

    ``anisotropy`` (GL only): 1 (trilinear, the default) is roughly twice as fast on llvmpipe; 16 keeps
    grazing views sharper (about twice the corners there) but llvmpipe's anisotropic sampler can hang
    for good on a nearly edge-on face (seen here: a nadir camera 3 cm inside a wall's plane, at any
    setting from 2 to 16), so it is only for stills.
    """
    if backend not in BACKENDS:
        raise RenderError(f"unknown renderer backend '{backend}' (choose from {', '.join(BACKENDS)})")
    if backend in ("auto", "gl"):
        try:
            from swarmscan.sim.render.gl import GLRenderer

            r = GLRenderer(world, anisotropy=anisotropy)
            log.info("renderer: OpenGL via moderngl/EGL on %s", r.gl_renderer)
            return r
        except (RenderError, DependencyMissingError) as exc:
            if backend == "gl":
                raise
            log.warning("renderer: OpenGL unavailable (%s); using the CPU ray caster (trimesh + embree, "
                        "about 2 fps at 640x480)", exc)
    from swarmscan.sim.render.raycast import RayCastRenderer

    r = RayCastRenderer(world)
    if backend == "raycast":
        log.info("renderer: CPU ray caster (trimesh + embree), as asked")
    return r
