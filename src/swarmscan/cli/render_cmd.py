"""``swarmscan render`` (one view of a scenario's world) and ``swarmscan gallery`` (a handful of views).

So a person can look at the simulated world: each facade, a roof oblique, a corner, a grazing view
and an overview. Heavy modules (renderer, world, scenario) are imported inside the command functions.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from swarmscan.cli.common import parse_triple, parse_vector
from swarmscan.errors import ConfigError

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser("render", help="render one view of a scenario's world to a PNG",
                              description="Render one camera view of the simulated world.")
    _add_world_args(p)
    p.add_argument("--position", required=True, help="camera position x,y,z in metres (world frame)")
    p.add_argument("--yaw-deg", type=float, default=90.0,
                   help="heading of the optical axis, CCW from +x (90: looking at the front facade)")
    p.add_argument("--pitch-deg", type=float, default=0.0, help="elevation of the optical axis (negative: down)")
    p.add_argument("--roll-deg", type=float, default=0.0, help="roll about the optical axis")
    p.add_argument("--out", required=True, help="output image (.png or .jpg)")
    p.add_argument("--depth-out", help="also write the true depth: .npy (float32 metres) or .png (uint16 mm)")
    p.set_defaults(func=run_render)

    g = subparsers.add_parser("gallery", help="render a handful of views of a scenario's world",
                              description="Write views of every facade, the roof, a corner, a grazing view.")
    _add_world_args(g)
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument("--distance-m", type=float, default=None, help="camera distance to the walls (default: the "
                   "scenario's D, else 5 m)")
    g.set_defaults(func=run_gallery)


def _add_world_args(p) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", help="scenario preset name or YAML file")
    src.add_argument("--building", help="instead of a scenario: a default world with this box, e.g. 12x8x6")
    p.add_argument("--seed", type=int, default=None, help="world seed (default: the scenario's)")
    p.add_argument("--backend", choices=["auto", "gl", "raycast"], default="auto", help="renderer backend")
    p.add_argument("--size", default=None, help="image size WxH, e.g. 640x480 or 1280x960 (default: the camera's)")
    p.add_argument("--effects", action="store_true", help="apply the camera model's noise, exposure and vignetting")


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size '{text}' must be WxH, e.g. 640x480") from None
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise ConfigError(f"--size '{text}': width and height must be in [16, 8192]")
    return w, h


def load_world_and_camera(args):
    """(WorldConfig, CameraIntrinsics, scenario or None, effects dict) from --scenario / --building."""
    from swarmscan.geometry import CameraIntrinsics
    from swarmscan.sim.world import WorldConfig

    scenario = None
    effects: dict = {}
    if getattr(args, "scenario", None):
        from swarmscan.sim.scenario import load_scenario

        scenario = load_scenario(args.scenario)
        if hasattr(scenario, "world_config"):
            wcfg = scenario.world_config()
        else:
            w = scenario.world
            wcfg = w if isinstance(w, WorldConfig) else WorldConfig.from_dict(w)
        camera = scenario.camera
        effects = dict(getattr(scenario, "camera_model", {}) or {})
    else:
        size = parse_triple(args.building or "12x8x6", "--building")
        wcfg = WorldConfig(size_m=size)
        camera = CameraIntrinsics.from_fov(640, 480, np.radians(90.0))
    if args.seed is not None:
        d = wcfg.to_dict()
        d["seed"] = args.seed
        wcfg = WorldConfig.from_dict(d)
    if args.size:
        w, h = _parse_size(args.size)
        if abs(w / h - camera.width / camera.height) < 1e-6:
            camera = camera.scaled(w / camera.width)
        else:
            camera = CameraIntrinsics.from_fov(w, h, camera.hfov_rad)
    return wcfg, camera, scenario, effects


def _write_image(path: Path, rgb: np.ndarray) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), rgb[:, :, ::-1]):
        raise ConfigError(f"cannot write image {path} (unknown extension or unwritable folder)")


def _write_depth(path: Path, depth_m: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npy":
        np.save(path, depth_m.astype(np.float32))
    elif path.suffix == ".png":
        import cv2

        mm = np.where(np.isfinite(depth_m), np.clip(depth_m * 1000.0, 0, 65535), 0).astype(np.uint16)
        cv2.imwrite(str(path), mm)
    else:
        raise ConfigError(f"--depth-out {path}: use .npy (float32 metres) or .png (uint16 millimetres)")


def _renderer_and_effects(args, wcfg, effects_cfg: dict):
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.world import build_world

    world = build_world(wcfg)
    renderer = make_renderer(world, args.backend)
    effects = None
    if args.effects:
        from swarmscan.sim.camera_model import CameraEffects, CameraEffectsConfig

        known = set(CameraEffectsConfig.__dataclass_fields__)
        effects = CameraEffects(CameraEffectsConfig.from_dict({k: v for k, v in effects_cfg.items() if k in known}),
                                np.random.default_rng(wcfg.seed))
    return world, renderer, effects


def _render_one(renderer, effects, T_world_cam, camera):
    from swarmscan.sim.camera_model import render_camera

    res = render_camera(renderer, T_world_cam, camera)
    rgb = effects.apply(res.rgb, 0.0) if effects is not None else res.rgb
    return rgb, res.depth_m


def run_render(args) -> int:
    from swarmscan.geometry import Pose

    wcfg, camera, _sc, eff = load_world_and_camera(args)
    pos = np.asarray(parse_vector(args.position, "--position", 3))
    T = Pose.from_yaw_pitch(pos, np.radians(args.yaw_deg), np.radians(args.pitch_deg), np.radians(args.roll_deg))
    world, renderer, effects = _renderer_and_effects(args, wcfg, eff)
    try:
        rgb, depth = _render_one(renderer, effects, T, camera)
    finally:
        renderer.close()
    out = Path(args.out)
    _write_image(out, rgb)
    if args.depth_out:
        _write_depth(Path(args.depth_out), depth)
    seen = np.isfinite(depth)
    log.info("wrote %s (%dx%d, %s renderer); building box %s .. %s; median depth %.2f m", out, camera.width,
             camera.height, renderer.name, np.round(world.building_box.min, 2), np.round(world.building_box.max, 2),
             float(np.median(depth[seen])) if seen.any() else float("inf"))
    return 0


def gallery_views(building_box, distance_m: float) -> dict[str, object]:
    """Named T_world_cam poses: each facade at ``distance_m``, roof oblique, a corner, a grazing view, overview."""
    from swarmscan.geometry import Pose, look_at

    bmin, bmax = building_box.min, building_box.max
    c = building_box.center
    size = building_box.size
    zc = min(c[2], bmin[2] + 1.7 + 0.5 * size[2])
    D = distance_m
    views = {
        "front": Pose.from_yaw_pitch(np.array([c[0], bmin[1] - D, zc]), np.pi / 2, 0.0),
        "back": Pose.from_yaw_pitch(np.array([c[0], bmax[1] + D, zc]), -np.pi / 2, 0.0),
        "left": Pose.from_yaw_pitch(np.array([bmin[0] - D, c[1], zc]), 0.0, 0.0),
        "right": Pose.from_yaw_pitch(np.array([bmax[0] + D, c[1], zc]), np.pi, 0.0),
        "roof_oblique": look_at(np.array([c[0], bmin[1] - 0.5 * D, bmax[2] + D]),
                                np.array([c[0], bmin[1] + min(size[1] / 2, 2 * D), bmax[2]])),
        "corner": look_at(np.array([bmin[0] - 0.8 * D, bmin[1] - 0.8 * D, zc + 0.5]),
                          np.array([bmin[0], bmin[1], zc])),
        "grazing": look_at(np.array([bmin[0] - 1.0, bmin[1] - 1.5, zc]),
                           np.array([bmin[0] + min(size[0], 6 * D), bmin[1], zc])),
    }
    r = 0.5 * float(np.linalg.norm(size))
    eye = c + np.array([-0.6, -1.6, 0.9]) / np.linalg.norm([-0.6, -1.6, 0.9]) * (2.6 * r + 5.0)
    views["overview"] = look_at(eye, c)
    return views


def run_gallery(args) -> int:
    wcfg, camera, scenario, eff = load_world_and_camera(args)
    D = args.distance_m
    if D is None:
        D = 5.0
        mission = getattr(scenario, "mission", None)
        for name in ("distance_m", "D_m", "distance_to_wall_m"):
            if mission is not None and isinstance(getattr(mission, name, None), int | float):
                D = float(getattr(mission, name))
                break
    if not D > 0:
        raise ConfigError(f"--distance-m {D} must be positive")
    world, renderer, effects = _renderer_and_effects(args, wcfg, eff)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        for name, T in gallery_views(world.building_box, D).items():
            rgb, _depth = _render_one(renderer, effects, T, camera)
            _write_image(out / f"{name}.png", rgb)
            log.info("wrote %s", out / f"{name}.png")
    finally:
        renderer.close()
    return 0
