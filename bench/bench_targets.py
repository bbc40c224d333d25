"""How well surveyed targets give a camera's centre: rendered views near the ``paper-targets`` pairs.

Usage: ``.venv/bin/python bench/bench_targets.py [--views 60] [--seed 0]``.

Cameras are put at random near each kind of pair where the drones of six ``paper-targets`` flights saw them (front
facade from 5.8-7.4 m, roof from 5.4-6.1 m above it looking down, back facade from 4.7-5.8 m), with 1 deg of yaw and
up to 5 deg of pitch noise, the simulator's camera effects (exposure, vignetting, sensor noise), and a guess of the
pose 0.3 m off, tilted by ``--tilt-error-deg`` and turned by ``--heading-error-deg`` (the drone's estimate decides
which targets to search, and its roll and pitch, ``--tilt-prior-deg``, and its heading, ``--heading-prior-deg``,
weigh in). Each view is solved with the
pair (the default, ``min_markers=2``) and, for comparison, on one marker alone (the pair's left one hidden from
the survey). Prints per kind and mode the share of views that gave a pose and the camera centre's |error| per
axis (median, 90th percentile, max) against the true pose, with the survey's 1 cm noise, and its mean signed
error per axis (a bias the fixes would hand to every drone that sees the pair).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np


def main(argv: list[str] | None = None) -> int:
    import cv2
    from scipy.spatial.transform import Rotation

    from swarmscan.geometry import Pose
    from swarmscan.geometry.targets import TargetSurvey
    from swarmscan.perception.targets import TargetConfig, TargetLocator
    from swarmscan.sim.camera_model import CameraEffects
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.scenario import load_scenario
    from swarmscan.sim.world import build_world

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=60, help="views per kind of pair")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tilt-prior-deg", type=float, default=TargetConfig().tilt_prior_deg,
                    help="the drone's roll/pitch prior on the pose (0: the markers alone)")
    ap.add_argument("--tilt-error-deg", type=float, default=0.3,
                    help="error of the guess's roll and pitch (the IMU's bias), degrees")
    ap.add_argument("--heading-prior-deg", type=float, default=TargetConfig().heading_prior_deg,
                    help="the drone's heading prior on the pose (0: not used)")
    ap.add_argument("--heading-error-deg", type=float, default=0.15,
                    help="error of the guess's heading, degrees (the flights' drones: 0.09-0.14 median at the "
                         "facades' sightings)")
    args = ap.parse_args(argv)
    scn = load_scenario("paper-targets")
    world = build_world(scn.world_config())
    renderer = make_renderer(world, "gl")
    K = scn.camera
    survey = world.target_survey()
    cfg = TargetConfig(tilt_prior_deg=args.tilt_prior_deg, heading_prior_deg=args.heading_prior_deg)
    pair = TargetLocator(survey, K, cfg)
    single = TargetLocator(TargetSurvey({i: c for i, c in survey.corners_m.items() if i % 2 == 1}, survey.dictionary),
                           K, replace(cfg, min_markers=1))
    effects = CameraEffects(None, np.random.default_rng(args.seed + 1))
    rng = np.random.default_rng(args.seed)
    kinds = {  # position ranges (x, y, z), yaw, pitch of the camera
        "front": (((4.0, 13.0), (-7.4, -5.8), (1.0, 4.0)), 90.0, 0.0),
        "roof": (((4.0, 13.0), (15.0, 21.0), (35.4, 36.1)), 90.0, -90.0),
        "back": (((23.0, 32.0), (44.7, 45.8), (1.0, 4.0)), -90.0, 0.0),
    }
    print(f"{args.views} views per kind, tilt prior {args.tilt_prior_deg} deg, heading prior "
          f"{args.heading_prior_deg} deg (the guess's tilt off by {args.tilt_error_deg} deg, its heading by "
          f"{args.heading_error_deg} deg); camera centre |error| per axis x / y / z, cm")
    for i_kind, (kind, (box, yaw, pitch)) in enumerate(kinds.items()):
        errs: dict[str, list] = {"pair": [], "one marker": []}
        for k in range(args.views):
            pos = np.array([rng.uniform(*r) for r in box])
            T = Pose.from_yaw_pitch(pos, np.radians(yaw + rng.normal(0, 1.0)),
                                    np.radians(pitch + rng.uniform(-5.0, 5.0) * (1 if pitch == 0 else 0.6)))
            rgb = renderer.render(T, K).rgb
            t_s = 10.0 * (i_kind * args.views + k)  # the exposure drift wants non-decreasing times
            gray = cv2.cvtColor(effects.apply(rgb, t_s), cv2.COLOR_RGB2GRAY)
            off = np.append(np.radians(args.tilt_error_deg) * rng.standard_normal(2),
                            np.radians(args.heading_error_deg) * rng.standard_normal())
            guess = Pose(Rotation.from_rotvec(off).as_matrix() @ T.R, T.t + rng.normal(0, 0.3, 3))
            for mode, loc in (("pair", pair), ("one marker", single)):
                fix = loc.locate(gray, guess)
                if fix is not None:
                    errs[mode].append(fix.T_world_cam.t - T.t)
        for mode, e in errs.items():
            signed = np.array(e).reshape(-1, 3) * 100
            e = np.abs(signed)
            if not len(e):
                print(f"  {kind:5s} {mode:10s}: no pose in {args.views} views")
                continue
            f = lambda a: " / ".join(f"{v:.1f}" for v in a)  # noqa: E731
            print(f"  {kind:5s} {mode:10s}: {len(e):3d}/{args.views} views, median {f(np.median(e, 0))}, "
                  f"p90 {f(np.percentile(e, 90, 0))}, max {f(e.max(0))}, mean signed {f(signed.mean(0))}")
    renderer.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
