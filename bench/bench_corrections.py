"""Which of a flight's corrections made its drones' error better and which made it worse.

    .venv/bin/python bench/bench_corrections.py --run runs/seeds/base/seed42 runs/seeds/base/seed7

A drone's estimate jumps whenever something corrects it: the center's consensus shifts its frame (on a target
sighting or where two drones' maps meet), and the localizer moves its own estimate (a heading fix turning what
was built since the last one, a rescale of the map in view, an anchor on an older part of the map). Each of those
is recorded with the flight (``trajectories/corrections.json``). A closed-loop flight's MAE is dominated by a few
such events (docs/localization.md), and a correction that is right on average may still make most flights worse.

For every recorded correction this bench takes the drone's true error on the frame before it and adds the jump:
how much the correction changed the error's norm (negative: it helped). Frame shifts are split into ``target``
(a sighting within half a second) and ``consensus``. Jumps of the estimate that nothing recorded (the estimate's
step between two frames more than ``--unlogged-m`` away from the truth's, beyond the recorded jumps: e.g. the
filter taking the map's PnP again after refusing it) are counted as ``unlogged``. Prints, per kind over all the
runs' drones: how many, their mean size, their summed change of the error norm and the share that made it worse,
and the same for the jumps of more than 0.1 m alone. The truth is read only to score.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def _fail(msg: str) -> None:
    print(f"bench_corrections: {msg}", file=sys.stderr)
    raise SystemExit(2)


def drone_events(est_t: np.ndarray, est_p: np.ndarray, gt_p: np.ndarray, corr, unlogged_m: float) -> list:
    """(kind, jump (3,), change of the error norm) of each correction of one drone, in time order."""
    events = []
    per_frame: dict[int, list[tuple[str, np.ndarray]]] = defaultdict(list)
    sightings = np.array([s.t_s for s in corr.target_sightings]) if corr.target_sightings else np.zeros(0)

    def frame_of(t_s: float) -> int | None:
        i = int(np.searchsorted(est_t, t_s - 1e-6))
        return i if 0 < i < len(est_t) and abs(est_t[i] - t_s) < 0.05 else None

    for t_s, shift in corr.frame_shifts:
        kind = "target" if sightings.size and np.min(np.abs(sightings - t_s)) <= 0.5 else "consensus"
        i = frame_of(t_s)
        if i is not None:
            per_frame[i].append((kind, np.asarray(shift, float)))
    for t_s, jump, kind in corr.estimate_jumps:
        i = frame_of(t_s)
        if i is not None:
            per_frame[i].append((kind, np.asarray(jump, float)))
    step_err = np.diff(est_p, axis=0) - np.diff(gt_p, axis=0)  # [i - 1]: frame i - 1 -> i, beyond the motion
    for i in range(1, len(est_t)):
        logged = sum((j for _, j in per_frame.get(i, [])), np.zeros(3))
        rest = step_err[i - 1] - logged
        if np.linalg.norm(rest) > unlogged_m:
            per_frame[i].append(("unlogged", rest))
    for i in sorted(per_frame):
        e = est_p[i - 1] - gt_p[i - 1]
        for kind, jump in per_frame[i]:
            events.append((kind, jump, float(np.linalg.norm(e + jump) - np.linalg.norm(e))))
            e = e + jump
    return events


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", nargs="+", required=True, help="simulated run folders")
    ap.add_argument("--unlogged-m", type=float, default=0.1,
                    help="an unrecorded jump of the estimate larger than this between two frames counts, metres")
    args = ap.parse_args()
    if not args.unlogged_m > 0:
        _fail(f"--unlogged-m {args.unlogged_m} must be positive")

    from swarmscan.errors import SwarmScanError
    from swarmscan.evaluation.trajectory import associate
    from swarmscan.perception.corrections import load_corrections
    from swarmscan.trajectory_file import read_tum

    events = []
    n_drones = 0
    for run in map(Path, args.run):
        try:
            corrections = load_corrections(run / "trajectories" / "corrections.json")
            for drone, corr in sorted(corrections.items()):
                est = read_tum(run / "trajectories" / f"{drone}.est.tum")
                gt = read_tum(run / "trajectories" / f"{drone}.gt.tum")
                ia, ib = associate(est.t_s, gt.t_s)
                p_est = np.array([est.poses[i].t for i in ia])
                p_gt = np.array([gt.poses[i].t for i in ib])
                events += drone_events(est.t_s[ia], p_est, p_gt, corr, args.unlogged_m)
                n_drones += 1
        except SwarmScanError as e:
            _fail(f"{run}: {e}")
    print(f"{len(args.run)} run(s), {n_drones} drones: per kind of correction, how it changed the drone's true "
          "error norm")
    print(f"{'kind':10s} {'count':>6s} {'mean size m':>11s} {'sum change m':>12s} {'worse':>6s}   "
          f"{'> 0.1 m: count':>14s} {'sum change m':>12s} {'worse':>6s}")
    for kind in sorted({k for k, _, _ in events}):
        size = np.array([np.linalg.norm(j) for k, j, _ in events if k == kind])
        d = np.array([c for k, _, c in events if k == kind])
        big = size > 0.1
        print(f"{kind:10s} {len(d):6d} {size.mean():11.3f} {d.sum():+12.2f} {np.mean(d > 0):6.0%}   "
              f"{int(big.sum()):14d} {d[big].sum():+12.2f} {np.mean(d[big] > 0) if big.any() else 0:6.0%}")


if __name__ == "__main__":
    main()
