"""How far the VO's tracks drift from where their corners really are, on a facade and over a roof.

    .venv/bin/python bench/bench_tracking.py                      # the paper's building, 20 m of each
    .venv/bin/python bench/bench_tracking.py --frames 5,10,24 --length 30

A track's pixel is what triangulation, PnP and the map's re-finds are built on; KLT from frame to frame takes each
frame's patch as the next template, so its sub-pixel errors add up along the track, and on the roof's gravel a
track slips by a grain now and then. Renders a level row along the front facade (the camera D from the wall) and a
row across the roof looking straight down (D above it) at the scenario's speed and frame rate, through the
simulator's camera effects (exposure, vignetting, sensor noise); runs the VO front-end on them with and without
``vo.refine_on_birth`` (each track refined on the image it was born in); every ``--every`` frames it takes the
VO's live tracks born on that frame, finds each corner's true 3D point from the rendered depth, and after each of
``--frames`` frames compares the track's pixel with that point projected by the true pose. Prints, per surface
and variant, the share of tracks still alive and their error (median, p90, share over 2 px), and the VO
front-end's frames per second on one core (noisy on a shared machine: compare the two variants of one run). The
truth is used only to render and to score.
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

from seqgen import TelemetryNoise, make_sequence  # noqa: E402

from swarmscan.perception.vo import VisualOdometry, VOConfig  # noqa: E402


def _fail(msg: str) -> None:
    print(f"bench_tracking: {msg}", file=sys.stderr)
    raise SystemExit(2)


def track_errors(seq, effects_config, effects_seed: int, refine: bool, horizons: list[int],
                 every: int) -> tuple[dict[int, tuple], float]:
    """For each horizon: (alive share, errors (M,) px) of the tracks born on every ``every``-th frame; and the VO
    front-end's frames per second on one core."""
    from swarmscan.sim.camera_model import CameraEffects

    K = seq.intrinsics
    effects = CameraEffects(effects_config, np.random.default_rng(effects_seed))
    images = [effects.apply(f.image_rgb, f.t_s) for f in seq.frames]  # the same noisy images for both variants
    vo = VisualOdometry(K, VOConfig(refine_on_birth=refine))
    starts: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # frame -> (track ids, true 3D points)
    out: dict[int, list] = {h: [0, 0, []] for h in horizons}
    busy_s = 0.0
    for k, img in enumerate(images):
        before = set(vo.tracks.ids.tolist())
        t0 = time.perf_counter()
        vo.process(img)
        busy_s += time.perf_counter() - t0
        tr = vo.tracks
        if k % every == 0 and k + max(horizons) < len(images):
            born = np.array([i not in before for i in tr.ids.tolist()], bool)
            px = tr.px[born].astype(float)
            depth = seq.depth_true[k][np.round(px[:, 1]).astype(int), np.round(px[:, 0]).astype(int)]
            finite = np.isfinite(depth) & (depth > 0)
            starts[k] = (tr.ids[born][finite], seq.T_world_cam_true[k].apply(K.unproject(px[finite], depth[finite])))
        at = {int(i): j for j, i in enumerate(tr.ids)}
        for k0, (ids, X) in starts.items():
            h = k - k0
            if h not in out:
                continue
            alive = np.array([int(i) in at for i in ids], bool)
            uv, _ = K.project(seq.T_world_cam_true[k].inverse().apply(X[alive]))
            tracked = tr.px[[at[int(i)] for i in ids[alive]]]
            out[h][0] += int(alive.sum())
            out[h][1] += len(ids)
            out[h][2].extend(np.linalg.norm(tracked - uv, axis=1).tolist())
    return {h: (a / max(n, 1), np.array(e)) for h, (a, n, e) in out.items()}, len(images) / max(busy_s, 1e-9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper", help="scenario whose world, camera, speed and D to use")
    ap.add_argument("--length", type=float, default=20.0, help="length of each row, metres")
    ap.add_argument("--frames", default="5,10,20", help="horizons, frames after a track's birth (comma-separated)")
    ap.add_argument("--every", type=int, default=10, help="take the tracks born on every this many frames")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    try:
        horizons = sorted({int(x) for x in args.frames.split(",")})
    except ValueError:
        _fail(f"--frames {args.frames!r}: expected comma-separated whole numbers of frames, e.g. 5,10,20")
    if not horizons or horizons[0] < 1 or args.every < 1 or not args.length > 0:
        _fail("--frames must be >= 1, --every >= 1 and --length > 0")

    from swarmscan.errors import SwarmScanError
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.scenario import load_scenario
    from swarmscan.sim.world import build_world

    try:
        scn = load_scenario(args.scenario)
    except SwarmScanError as e:
        _fail(str(e))
    L, W, H = scn.world_config().size_m
    D, speed = float(scn.mission.distance_m), float(scn.mission.speed_mps)
    if args.length > L - 2:
        _fail(f"--length {args.length} m does not fit on the {L:.0f} m building: at most {L - 2:.0f}")
    from swarmscan.sim.camera_model import CameraEffectsConfig

    effects_config = CameraEffectsConfig.from_dict(scn.camera_model)
    renderer = make_renderer(build_world(scn.world_config()))
    x0 = 1.0
    rows = {
        "facade": (np.array([(x0, -D, 0.4 * H), (x0 + args.length, -D, 0.4 * H)]), np.pi / 2, 0.0),
        "roof": (np.array([(x0 + 0.3 * L, 2.0, H + D), (x0 + 0.3 * L, 2.0 + min(args.length, W - 4), H + D)]),
                 np.pi / 2, -np.pi / 2),
    }
    print(f"{args.scenario}: rows of {args.length:.0f} m at {speed:g} m/s, {scn.frame_rate_hz:g} frames/s, D = {D:g} m")
    print(f"{'surface':8s} {'variant':16s} {'frames':>6s} {'alive':>6s} {'median px':>9s} {'p90 px':>7s} "
          f"{'> 2 px':>7s}")
    try:
        for name, (wp, yaw, pitch) in rows.items():
            seq = make_sequence(renderer, scn.camera, wp, yaw, pitch, speed_mps=speed, fps=scn.frame_rate_hz,
                                telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(), seed=args.seed,
                                keep_depth=True)
            for refine in (False, True):
                res, fps = track_errors(seq, effects_config, args.seed + 1, refine, horizons, args.every)
                for h in horizons:
                    alive, e = res[h]
                    if not len(e):
                        continue
                    print(f"{name:8s} {'refined on birth' if refine else 'frame to frame':16s} {h:6d} {alive:6.0%} "
                          f"{np.median(e):9.2f} {np.percentile(e, 90):7.2f} {np.mean(e > 2):7.1%}", flush=True)
                print(f"{name:8s} {'refined on birth' if refine else 'frame to frame':16s} VO front-end {fps:.0f} "
                      "frames/s on one core", flush=True)
    finally:
        renderer.close()


if __name__ == "__main__":
    main()
