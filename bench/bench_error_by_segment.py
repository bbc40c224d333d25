"""Where a flight's trajectory error lies: the share of flight time and of the MAE spent in front of the front and
back facades, over the roof and in between, over one or more run folders together.

    .venv/bin/python bench/bench_error_by_segment.py --run RUN [RUN ...]

Each pose is placed by the *true* camera position against the mission's rough building box (``mission.json``):
in front of the front facade (y below the box), of the back facade (y above it), over the roof (z above it),
else elsewhere (the sides, the climbs round the box's edges, take-off and landing). For each, the mean error per
axis and in norm, and its contribution to the MAE over every pose of every drone of every run. Reads the TUM
trajectories (``<drone>.est.tum`` against ``.gt.tum``).

``--since-sighting`` (flights with surveyed targets) also splits the poses by the time since the drone's last
target sighting (``trajectories/corrections.json``): how far the estimate is from the truth right after an
absolute fix, and how much of the MAE comes from the stretches far from one. ``--by-height`` gives the mean
signed height error in front of each facade by the true height, 4 m at a time, and on how many drones it is
positive (a map too tall or too short shows as an error growing with the height, of one sign on most drones).
``--fixes`` gives the error of the sightings themselves (where the targets put the camera) against the true
position at each sighting's time (interpolated), per segment: median and 90th percentile of |error| per axis and
the mean signed error, centimetres.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

SINCE_S = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0, 80.0, 160.0, np.inf)
"""Bins of the time since the last target sighting, seconds."""
HEIGHT_BIN_M = 4.0
"""Bins of the true height for ``--by-height``, metres."""


def main() -> None:
    from swarmscan.errors import SwarmScanError

    try:
        _report()
    except SwarmScanError as exc:  # not a run folder, or one without what an option needs: one line, exit 2
        print(f"bench_error_by_segment: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def _report() -> None:
    from swarmscan.evaluation.trajectory import associate, read_tum
    from swarmscan.perception.corrections import load_corrections
    from swarmscan.run_folder import RunFolder

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, nargs="+", required=True, help="simulated run folders")
    ap.add_argument("--since-sighting", action="store_true",
                    help="also split the error by the time since the drone's last target sighting")
    ap.add_argument("--by-height", action="store_true",
                    help="also the mean signed height error in front of each facade by the true height")
    ap.add_argument("--fixes", action="store_true",
                    help="also the target sightings' own error against the truth, per segment")
    args = ap.parse_args()
    fix_err: dict[str, list[np.ndarray]] = {k: [] for k in ("front", "back", "roof", "elsewhere")}
    by_height: dict[tuple[str, int], list[float]] = {}  # (facade, bin) -> each drone's mean signed z error
    sums: dict[str, list] = {k: [0, np.zeros(4)] for k in ("front", "back", "roof", "elsewhere")}
    since_label = [f"{a:.0f}-{b:.0f} s" for a, b in zip(SINCE_S[:-1], SINCE_S[1:], strict=True)] + ["none yet"]
    since_n, since_sum = np.zeros(len(since_label), int), np.zeros(len(since_label))
    for root in args.run:
        run = RunFolder(root)
        sightings = load_corrections(run.corrections) if args.since_sighting or args.fixes else {}
        box = json.loads(run.mission.read_text(encoding="utf-8"))["building"]
        lo, hi = np.asarray(box["min"], float), np.asarray(box["max"], float)
        for est_path in sorted(run.trajectories.glob("*.est.tum")):
            drone = est_path.name[: -len(".est.tum")]
            est, gt = read_tum(est_path), read_tum(run.trajectory(drone, "gt"))
            ie, ig = associate(est.t_s, gt.t_s)
            g = gt.positions[ig]
            e = est.positions[ie] - g
            where = _segments(g, lo, hi)
            for k, m in where.items():
                sums[k][0] += int(m.sum())
                sums[k][1] += np.concatenate([np.abs(e[m]).sum(axis=0), [np.linalg.norm(e[m], axis=1).sum()]])
            if args.by_height:
                for k in ("front", "back"):
                    bins = np.floor(g[where[k], 2] / HEIGHT_BIN_M).astype(int)
                    for b in np.unique(bins):
                        by_height.setdefault((k, int(b)), []).append(float(e[where[k], 2][bins == b].mean()))
            fixes = sightings[drone].target_sightings if drone in sightings else []
            if args.fixes and fixes:
                t_f = np.array([f.t_s for f in fixes])
                inside = (t_f >= gt.t_s[0]) & (t_f <= gt.t_s[-1])
                g_f = np.stack([np.interp(t_f, gt.t_s, gt.positions[:, k]) for k in range(3)], axis=1)
                e_f = np.array([f.position_world_m for f in fixes]) - g_f
                for k, m in _segments(g_f, lo, hi).items():
                    fix_err[k].extend(e_f[m & inside])
            if args.since_sighting:
                t_fix = np.array([-np.inf] + sorted(f.t_s for f in fixes))  # -inf: before the first one
                t = gt.t_s[ig]
                since = t - t_fix[np.searchsorted(t_fix, t, side="right") - 1]
                b = np.where(np.isfinite(since), np.digitize(since, SINCE_S[1:-1]), len(since_label) - 1)
                np.add.at(since_n, b, 1)
                np.add.at(since_sum, b, np.linalg.norm(e, axis=1))
    total = sum(n for n, _ in sums.values())
    print(f"{len(args.run)} run(s), {total} poses: segment, share of time, mean |error| x / y / z / norm (m), "
          "contribution to the MAE (m)")
    for k, (n, s) in sums.items():
        if n:
            print(f"  {k:10s} {n / total:5.0%}   {s[0] / n:.3f} / {s[1] / n:.3f} / {s[2] / n:.3f} / {s[3] / n:.3f}"
                  f"   {s[3] / total:.3f}")
    print(f"  MAE {sum(s[3] for _, s in sums.values()) / total:.3f} m")
    if args.since_sighting:
        print("time since the last target sighting: share of time, mean |error| (m), share of the MAE")
        for label, n, s in zip(since_label, since_n, since_sum, strict=True):
            if n:
                print(f"  {label:12s} {n / total:5.1%}   {s / n:.3f}   {s / since_sum.sum():5.1%}")
    if args.fixes:
        print("target sightings' own error against the truth: fixes, |error| median / p90 per axis x / y / z, mean "
              "signed (cm)")
        for k, v in fix_err.items():
            if v:
                a = 100 * np.array(v)
                f = lambda x: " / ".join(f"{c:.1f}" for c in x)  # noqa: E731
                print(f"  {k:10s} {len(a):4d}   median {f(np.median(np.abs(a), 0))}   p90 "
                      f"{f(np.percentile(np.abs(a), 90, 0))}   mean signed {f(a.mean(0))}")
    if args.by_height:
        print(f"mean signed height error (m) by true height, {HEIGHT_BIN_M:.0f} m bins: mean over the drones "
              "(drones above zero / drones)")
        for k in ("front", "back"):
            cells = [f"{b * HEIGHT_BIN_M:.0f} m {np.mean(v):+.3f} ({sum(x > 0 for x in v)}/{len(v)})"
                     for (kk, b), v in sorted(by_height.items()) if kk == k]
            print(f"  {k:6s} " + ", ".join(cells))


def _segments(g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict[str, np.ndarray]:
    """Which of the true positions ``g`` (N, 3) are in front of the front or back facade, over the roof, or
    elsewhere, against the rough building box ``lo``..``hi``: masks (N,)."""
    below_roof = g[:, 2] <= hi[2]
    where = {"front": (g[:, 1] < lo[1]) & below_roof, "back": (g[:, 1] > hi[1]) & below_roof, "roof": g[:, 2] > hi[2]}
    where["elsewhere"] = ~(where["front"] | where["back"] | where["roof"])
    return where


if __name__ == "__main__":
    main()
