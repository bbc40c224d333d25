"""Visual odometry speed and localizer accuracy on rendered facade snakes.

    .venv/bin/python bench/bench_vo.py                       # small scenario, ~33 m snake
    .venv/bin/python bench/bench_vo.py --scenario paper --length 345   # the paper's building, 345 m of facade

Prints: VO front-end frames per second on one core at the scenario's resolution (FAST + KLT with the
forward-backward check, keyframes with essential matrix), the full localizer's frames per second, and the
localizer's position error (MAE +- std, max) over the path, next to VO alone (keyframe essential-matrix
chaining scaled by the flow telemetry). Truth is used only to render, to synthesise telemetry and to score.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "perception"))

from baselines import VOOnly  # noqa: E402
from seqgen import TelemetryNoise, iter_sequence  # noqa: E402

from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig  # noqa: E402
from swarmscan.perception.online_map import OnlineMap  # noqa: E402
from swarmscan.perception.vo import VisualOdometry  # noqa: E402


def snake_waypoints(x0: float, x1: float, z0: float, z_top: float, row_m: float, distance_m: float,
                    length_m: float) -> np.ndarray:
    """Front-facade snake from a take-off at 0.4 m, rows ``row_m`` apart, up then down again, until ``length_m``."""
    rows = list(np.arange(z0, z_top + 1e-6, row_m))
    if rows[-1] < z_top - 0.25 * row_m:
        rows.append(z_top)
    order = rows + rows[-2:0:-1] if len(rows) > 1 else rows  # up, then down again (ping-pong)
    pts = [(x0, -distance_m, 0.4)]
    going_right, total, i = True, 0.0, 0
    while total < length_m:
        z = order[i % len(order)]
        xs = (x0, x1) if going_right else (x1, x0)
        for x in xs:
            p = (x, -distance_m, z)
            total += float(np.linalg.norm(np.subtract(p, pts[-1])))
            pts.append(p)
        going_right = not going_right
        i += 1
    return np.array(pts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="small", help="scenario whose world and camera to use (small, paper)")
    ap.add_argument("--length", type=float, default=33.0, help="path length, metres")
    ap.add_argument("--speed", type=float, default=1.0, help="flight speed, m/s")
    ap.add_argument("--seed", type=int, default=3, help="telemetry noise seed")
    ap.add_argument("--sub-width", type=float, default=10.0, help="width of the snake along the facade, metres")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a LocalizerConfig field (numbers only), e.g. --set pnp_position_std_m=0.05")
    ap.add_argument("--trace", type=Path, default=None, help="write per-frame errors to this .npz")
    args = ap.parse_args()
    overrides = {k: float(v) for k, v in (a.split("=", 1) for a in args.set)}

    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.scenario import load_scenario
    from swarmscan.sim.world import build_world

    scn = load_scenario(args.scenario)
    D = scn.mission.distance_m
    K = scn.camera
    b = 2 * D * np.tan(K.vfov_rad / 2)  # pinhole footprint height at D
    row_m = (1 - scn.mission.overlap) * b
    size = scn.world_config().size_m
    wp = snake_waypoints(1.0, 1.0 + args.sub_width, 1.5, size[2] - 1.0, row_m, D, args.length)
    renderer = make_renderer(build_world(scn.world_config()))
    vo, online_map = VisualOdometry(K), OnlineMap()
    loc = base = None
    cpu = {"render": 0.0, "vo": 0.0, "loc": 0.0}
    err, vo_err, truth = [], [], []
    t = time.process_time()
    # frames are rendered and consumed one at a time, so long paths need no memory for their images
    for f, tm, T, _ in iter_sequence(renderer, K, wp, np.pi / 2, 0.0, speed_mps=args.speed, fps=scn.frame_rate_hz,
                                     telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(),
                                     seed=args.seed):
        if loc is None:  # the drone is placed exactly at the planned start (the path's first point)
            loc, base = DroneLocalizer(K, T, LocalizerConfig(**overrides)), VOOnly(K, T)
        t1 = time.process_time()
        cpu["render"] += t1 - t
        vo.process(f.image_rgb)
        t2 = time.process_time()
        est = loc.update(f, tm)
        t3 = time.process_time()
        cpu["vo"] += t2 - t1
        cpu["loc"] += t3 - t2
        online_map.add_points(f.drone_id, est.new_points_world, est.new_points_rgb)
        err.append(est.T_world_cam.t - T.t)
        vo_err.append(np.linalg.norm(base.update(f, tm).t - T.t))
        truth.append(T.t)
        t = time.process_time()
    renderer.close()
    n = len(err)
    path_m = float(np.linalg.norm(np.diff(np.array(truth), axis=0), axis=1).sum())
    err_xyz = np.array(err)
    err, vo_err = np.linalg.norm(err_xyz, axis=1), np.array(vo_err)
    print(f"scenario {args.scenario}: D = {D} m, rows {row_m:.2f} m apart, {n} frames of {K.width}x{K.height} at "
          f"{scn.frame_rate_hz} Hz, path {path_m:.1f} m (rendering took {cpu['render']:.1f} s CPU)")
    print(f"VO front-end: {n / cpu['vo']:.1f} frames/s on one core ({vo.n_keyframes} keyframes, {vo.n_lost} losses)")
    print(f"localizer: {n / cpu['loc']:.1f} frames/s on one core; error MAE {err.mean():.3f} +- {err.std():.3f} m, "
          f"max {err.max():.3f} m over {path_m:.1f} m; map {len(online_map)} voxels, "
          f"scale correction {loc.scale_observer.total_correction:.4f}, flow scale {loc.flow_scale:.3f}")
    if args.trace:
        np.savez(args.trace, err_xyz=err_xyz, vo_err=vo_err, truth=np.array(truth))
    print(f"VO alone (telemetry-scaled): MAE {vo_err.mean():.3f} +- {vo_err.std():.3f} m, max {vo_err.max():.3f} m")

if __name__ == "__main__":
    main()
