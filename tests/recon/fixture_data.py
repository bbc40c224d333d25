"""Builds a small simulated run folder for the recon and evaluation tests (and the bench).

Cameras fly two snake rows in front of the front facade, turn the corner and fly two rows along the
right facade. Images are rendered by the simulator's renderer when it is available, else by the tiny
ray-cast scene of this package. The frame store gets the *estimated* poses (truth + a few cm of noise),
the truth store the true ones, and the true mesh is exported, like a simulated mission would do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmscan.geometry import Box3, CameraIntrinsics, Pose
from swarmscan.run_folder import RunFolder, atomic_write_json


def snake_poses(box: Box3, distance_m: float, rows_z_m: tuple[float, ...], step_m: float) -> list[Pose]:
    """True T_world_cam along the front facade (yaw 90 deg) then round the corner along the right facade."""
    poses = []
    x0, y0, _ = box.min
    x1, y1, _ = box.max
    xs = np.arange(x0 - 1.0, x1 + 1.0 + 1e-9, step_m)
    ys = np.arange(y0 - 1.0, y1 + 1.0 + 1e-9, step_m)
    for r, z in enumerate(rows_z_m):
        row = xs if r % 2 == 0 else xs[::-1]
        poses += [Pose.from_yaw_pitch([x, y0 - distance_m, z], np.pi / 2, 0.0) for x in row]
    # round the corner: diagonal views linking the two facades
    z = rows_z_m[-1] if len(rows_z_m) % 2 == 0 else rows_z_m[0]
    for a in np.radians([105.0, 120.0, 135.0, 150.0, 165.0]):
        c = np.array([x1, y0, z]) + distance_m * np.array([np.cos(a - np.pi), np.sin(a - np.pi), 0.0])
        poses.append(Pose.from_yaw_pitch(c, a, 0.0))
    for r, z in enumerate(rows_z_m[::-1]):
        row = ys if r % 2 == 0 else ys[::-1]
        poses += [Pose.from_yaw_pitch([x1 + distance_m, y, z], np.pi, 0.0) for y in row]
    return poses


def orbit_poses(box: Box3, distance_m: float, rows_z_m: tuple[float, ...], step_m: float) -> list[Pose]:
    """True T_world_cam circling all four facades (one ring per row), with 5 views round every corner."""
    c = [np.array([box.min[0], box.min[1]]), np.array([box.max[0], box.min[1]]),
         np.array([box.max[0], box.max[1]]), np.array([box.min[0], box.max[1]])]
    poses = []
    for z in rows_z_m:
        for k in range(4):
            th = np.radians(90.0 + 90.0 * k)
            d = np.array([np.cos(th), np.sin(th)])
            move = np.array([np.sin(th), -np.cos(th)])
            a_pt, b_pt = c[k], c[(k + 1) % 4]
            length = float(np.linalg.norm(b_pt - a_pt))
            for t in np.arange(-1.0, length + 1.0 + 1e-9, step_m):
                xy = a_pt + t * move - distance_m * d
                poses.append(Pose.from_yaw_pitch([xy[0], xy[1], z], th, 0.0))
            for a in th + np.radians([15.0, 30.0, 45.0, 60.0, 75.0]):
                xy = b_pt + distance_m * np.array([np.cos(a - np.pi), np.sin(a - np.pi)])
                poses.append(Pose.from_yaw_pitch([xy[0], xy[1], z], a, 0.0))
    return poses


def _make_render():
    """(render(T, K) -> rgb, true_mesh, building_box, name) from the simulator if present, else ray casting."""
    try:
        from swarmscan.sim.render import make_renderer
        from swarmscan.sim.scenario import load_scenario
        from swarmscan.sim.world import build_world

        world = build_world(load_scenario("small").world_config())
        renderer = make_renderer(world)

        def render(T: Pose, K: CameraIntrinsics) -> np.ndarray:
            return renderer.render(T, K).rgb

        return render, world.true_mesh(), world.building_box, "sim"
    except Exception:  # noqa: BLE001 - the simulator is optional for these tests
        import sys

        sys.path.insert(0, str(Path(__file__).parent))
        from raycast_scene import RaycastScene

        scene = RaycastScene()
        return (lambda T, K: scene.render(T, K)[0]), scene.true_mesh(), scene.building_box, "raycast"


def build_run_folder(root: Path, width: int = 640, height: int = 480, hfov_deg: float = 75.0,
                     distance_m: float = 5.0, step_m: float = 1.5, pos_noise_m: float = 0.03,
                     rot_noise_deg: float = 0.3, seed: int = 0, all_facades: bool = False,
                     n_rows: int = 2) -> dict:
    """Render the set into a new run folder at ``root``; returns a dict with the truth for the tests."""
    from scipy.spatial.transform import Rotation

    from swarmscan.center.store import FrameStore
    from swarmscan.sim.truth_store import TruthStore

    rf = RunFolder(Path(root)).ensure()
    render, mesh, box, renderer_name = _make_render()
    h = float(box.size[2])
    rows = tuple(np.linspace(0.25, 0.75, n_rows) * h) if n_rows > 1 else (0.5 * h,)
    true_poses = (orbit_poses if all_facades else snake_poses)(box, distance_m, rows, step_m)
    K = CameraIntrinsics.from_fov(width, height, np.radians(hfov_deg))
    rng = np.random.default_rng(seed)
    store = FrameStore(rf.frames_db)
    truth = TruthStore(rf.truth_db)
    half = len(true_poses) // 2
    est = []
    for k, T in enumerate(true_poses):
        drone = "d0" if k < half else "d1"
        seq = k if k < half else k - half
        dR = Rotation.from_rotvec(rng.normal(0, np.radians(rot_noise_deg), 3)).as_matrix()
        T_est = Pose(T.R @ dR, T.t + rng.normal(0, pos_noise_m, 3))
        est.append(T_est)
        rgb = render(T, K)
        store.add(drone, seq, float(k), rgb, T_est, K, pos_std_m=pos_noise_m, segment="front" if k < half else "right")
        truth.add(drone, seq, float(k), T)
    store.close()
    truth.close()
    mesh.export(rf.true_mesh)
    atomic_write_json(rf.mission, {"building_box": box.to_dict(), "distance_m": distance_m, "fixture": True})
    return {"root": rf.root, "true_poses": true_poses, "est_poses": est, "K": K, "box": box,
            "renderer": renderer_name, "n": len(true_poses)}
