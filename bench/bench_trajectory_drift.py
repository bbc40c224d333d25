"""Where a flight's position and heading errors grow: per drone, the mean error vector (estimate minus truth)
and the heading error over consecutive stretches of the flight, with the true height and y to say where.

    .venv/bin/python bench/bench_trajectory_drift.py --run runs/paper [--stretches 24] [--window 18-108]

Reads only the run folder's TUM trajectories (``trajectories/<drone>.est.tum`` / ``.gt.tum``). A growing x
error with a growing heading error is heading drift; a y error growing row after row over the roof with the
heading steady is the map's scale. The first pose's error is the start's hand placement (the estimate starts at
the planned start): the floor of the un-aligned MAE. ``--window T0-T1`` adds each drone's MAE and maximum
within that stretch of mission time, also from the true start (the first pose's error taken off), to compare a
part of two flights whose timetables differ (e.g. the first rows with and without a scale climb before them).
``--legs`` adds every straight leg (level row or climb) with the estimate's displacement over the truth's, the
corrections (jumps) left out (``evaluation.trajectory.leg_scale_errors``): the map's scale where the drone flew, and
whether the barometer's climbs saw what the rows ran on.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    from swarmscan.evaluation.trajectory import associate, leg_scale_errors, read_tum
    from swarmscan.geometry import camera_yaw_rad
    from swarmscan.run_folder import RunFolder

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=Path("runs/paper"), help="a simulated run folder")
    ap.add_argument("--stretches", type=int, default=24, help="how many stretches to split each flight into")
    ap.add_argument("--window", metavar="T0-T1", help="also the errors within this mission-time window, seconds")
    ap.add_argument("--legs", action="store_true", help="also each level row's and climb's scale error")
    args = ap.parse_args()
    window = None
    if args.window:
        try:
            window = tuple(float(x) for x in args.window.split("-"))
            if len(window) != 2 or not window[0] < window[1]:
                raise ValueError
        except ValueError:
            ap.error(f"--window {args.window!r}: give two times T0-T1 in seconds, T0 < T1")
    rf = RunFolder(args.run)
    for est_path in sorted(rf.trajectories.glob("*.est.tum")):
        drone = est_path.name.split(".")[0]
        est, gt = read_tum(est_path), read_tum(rf.trajectory(drone, "gt"))
        ie, ig = associate(est.t_s, gt.t_s)
        err = est.positions[ie] - gt.positions[ig]
        yaw_err = np.degrees([np.angle(np.exp(1j * (camera_yaw_rad(est.poses[a].R) - camera_yaw_rad(gt.poses[b].R))))
                              for a, b in zip(ie, ig, strict=True)])
        norm = np.linalg.norm(err, axis=1)
        t = est.t_s[ie]
        print(f"{drone}: {len(ie)} poses, MAE {norm.mean():.3f} m, max {norm.max():.3f} m at t "
              f"{t[np.argmax(norm)]:.0f} s; first pose's error "
              f"{np.round(err[0], 3)} m, {norm[0]:.3f} m (the hand placement, which nothing on board observes)")
        if window is not None:
            sel = (t >= window[0]) & (t <= window[1])
            if not sel.any():
                print(f"  window {args.window} s: no pose")
            else:
                drift = np.linalg.norm(err - err[0], axis=1)[sel]
                print(f"  window {args.window} s: MAE {norm[sel].mean():.3f} m, max {norm[sel].max():.3f} m; from the "
                      f"true start MAE {drift.mean():.3f} m, max {drift.max():.3f} m at t "
                      f"{t[sel][np.argmax(drift)]:.0f} s")
        if args.legs:
            legs = leg_scale_errors(t, est.positions[ie], gt.positions[ig])
            for g in legs:
                print(f"  leg t {g.t0_s:6.1f}-{g.t1_s:6.1f} s  {g.kind:5s} along {'xyz'[g.axis]} {g.true_m:+6.1f} m  "
                      f"estimate/true - 1 {100 * g.scale_error:+6.2f} %  ({g.n_jumps} jumps left out)")
            for kind in ("level", "climb"):
                e = [g.scale_error for g in legs if g.kind == kind]
                if e:
                    print(f"  {kind} legs: {len(e)}, mean {100 * np.mean(e):+.2f} %, median |.| "
                          f"{100 * np.median(np.abs(e)):.2f} %")
        for w in np.array_split(np.arange(len(ie)), args.stretches):
            if len(w) == 0:
                continue
            p = gt.positions[ig[w[0]]]
            print(f"  t {est.t_s[ie[w[0]]]:7.1f} s  true z {p[2]:5.1f} y {p[1]:5.1f} m  "
                  f"error {np.round(err[w].mean(axis=0), 2)} m  heading {yaw_err[w].mean():+.2f} deg")


if __name__ == "__main__":
    main()
