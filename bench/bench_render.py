"""Renderer speed and memory: frames per second at 640x480 and 1280x960 for 1 and 3 cameras in one world.

Usage: ``.venv/bin/python bench/bench_render.py [--scenario small] [--backend gl] [--frames 60]``.
Cameras fly short snake-like paths along the facades (as drones do), each rendering in turn with one
shared renderer. Prints texture generation / renderer set-up time, fps per configuration and peak RSS.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import numpy as np


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kilobytes


def main(argv: list[str] | None = None) -> int:
    from swarmscan.geometry import CameraIntrinsics, Pose
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.world import WorldConfig, build_world

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=None, help="scenario preset or YAML (default: a 12x8x6 m world)")
    ap.add_argument("--backend", default="auto", choices=["auto", "gl", "raycast"])
    ap.add_argument("--frames", type=int, default=60, help="frames per camera and configuration")
    ap.add_argument("--effects", action="store_true", help="include the camera model (noise, exposure)")
    ap.add_argument("--anisotropy", type=float, default=16.0, help="GL anisotropic filtering (1 = trilinear only)")
    args = ap.parse_args(argv)

    if args.scenario:
        from swarmscan.sim.scenario import load_scenario

        sc = load_scenario(args.scenario)
        wcfg = sc.world_config()
        K640 = sc.camera
    else:
        wcfg = WorldConfig()
        K640 = CameraIntrinsics.from_fov(640, 480, np.radians(90))
    t0 = time.perf_counter()
    world = build_world(wcfg)
    world.load_all_textures()
    t_tex = time.perf_counter() - t0
    t0 = time.perf_counter()
    renderer = make_renderer(world, args.backend, anisotropy=args.anisotropy)
    t_setup = time.perf_counter() - t0
    print(f"world {tuple(wcfg.size_m)} m, {len(world.parts)} parts, {len(world.texture_specs)} textures "
          f"({sum(s.width_px * s.height_px for s in world.texture_specs.values()) / 1e6:.1f} Mtexels): "
          f"textures {t_tex:.2f} s, renderer '{renderer.name}' set-up {t_setup:.2f} s")

    effects = None
    if args.effects:
        from swarmscan.sim.camera_model import CameraEffects

        effects = CameraEffects(None, np.random.default_rng(0))
    bmin, bmax = world.building_box.min, world.building_box.max
    D = 5.0

    def pose(cam: int, i: int) -> Pose:
        s = (i % 50) / 50.0
        z = bmin[2] + 1.5 + cam * 1.0
        if cam % 3 == 0:
            return Pose.from_yaw_pitch(np.array([bmin[0] + s * (bmax[0] - bmin[0]), bmin[1] - D, z]), np.pi / 2, 0.0)
        if cam % 3 == 1:
            return Pose.from_yaw_pitch(np.array([bmax[0] - s * (bmax[0] - bmin[0]), bmax[1] + D, z]), -np.pi / 2, 0.0)
        return Pose.from_yaw_pitch(np.array([bmin[0] + s * (bmax[0] - bmin[0]), bmin[1] + 2.0, bmax[2] + D]),
                                   np.pi / 2, -np.pi / 2 + 0.3)

    rows = []
    for K in (K640, K640.scaled(2.0)):
        for n_cam in (1, 3):
            renderer.render(pose(0, 0), K)  # warm-up (framebuffer allocation)
            t0 = time.perf_counter()
            c0 = time.process_time()
            for i in range(args.frames):
                for c in range(n_cam):
                    res = renderer.render(pose(c, i), K)
                    if effects is not None:
                        effects.apply(res.rgb, i * 0.1)
            dt = time.perf_counter() - t0
            cpu_ms = (time.process_time() - c0) / (args.frames * n_cam) * 1000.0
            fps = args.frames * n_cam / dt
            rows.append((K.width, K.height, n_cam, fps, fps / n_cam))
            print(f"{K.width}x{K.height}  cameras={n_cam}  {fps:7.1f} frames/s total  "
                  f"{fps / n_cam:6.1f} frames/s per camera  ({cpu_ms:.1f} ms CPU a frame, all threads)")
    renderer.close()
    print(f"peak RSS {_peak_rss_mb():.0f} MB; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          "(other processes slow the wall-clock figures)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
