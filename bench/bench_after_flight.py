"""A flight's trajectory error as flown, smoothed on its target sightings, and on the photogrammetry put on the
targets: per drone, MAE and max over the whole flight and within the scan (first stored image to last).

    .venv/bin/python bench/bench_after_flight.py --run RUN [--smooth [--jumps] [--recon DIR]] [--causal]

RUN is a simulated run folder of a flight with surveyed targets (``bench/bench_error_budget.py --scenario
paper-targets --set seed=N --out RUN``). ``--smooth`` (re)runs ``swarmscan smooth`` first, and with
``--with-model`` too when the folder holds a georeferenced reconstruction (``swarmscan reconstruct RUN``); each
kind of trajectory present (``est``, ``smoothed``, ``photogrammetry``) is then judged against ``gt``. ``--jumps``
smooths with the localizer's own corrections taken as jumps (``smoother.jump_kinds``), ``--recon`` takes the
reconstruction from another folder (the same flight re-flown). The way
home and the take-off have no stored images: "within the scan" leaves them out.

``--causal`` asks what the smoother could do *in flight*: at each frame, the trajectory smoothed on the sightings
made before it only (its scale and heading error extrapolated from the last sighting on), and, as ``hold``, the
correction found at the last sighting held constant — what the consensus's frame shift already does. One solve
per sighting: a few minutes a flight.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np


def main() -> int:
    from swarmscan.center.store import FrameStore
    from swarmscan.errors import InputDataError
    from swarmscan.evaluation.trajectory import read_tum, trajectory_errors
    from swarmscan.perception.smoother import SmootherConfig
    from swarmscan.pipeline.smooth import smooth_run
    from swarmscan.run_folder import RunFolder

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True, help="a simulated run folder with targets")
    ap.add_argument("--smooth", action="store_true", help="(re)run the smoother first")
    ap.add_argument("--jumps", action="store_true", help="... taking the localizer's own corrections as jumps")
    ap.add_argument("--recon", type=Path, help="the reconstruction's folder (default: the run folder)")
    ap.add_argument("--causal", action="store_true", help="also the smoother on the sightings before each frame only")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    run = RunFolder(args.run)
    if args.smooth:
        config = SmootherConfig(jump_kinds=("rescale", "heading", "anchor", "window") if args.jumps else ())
        smooth_run(run.root, config)
        try:
            smooth_run(run.root, config, with_model=True, recon_root=args.recon)
        except InputDataError as exc:
            print(f"no smoothing on the model: {exc}")
    with FrameStore(run.frames_db, readonly=True) as store:
        stored = {d: [f.t_s for f in store.frames(d)] for d in store.drone_ids()}
    print(f"{run.root}: MAE / max, m — whole flight | within the scan")
    for kind in ("est", "smoothed", "photogrammetry"):
        cells, maes = [], []
        for d in sorted(stored):
            path = run.trajectory(d, kind)
            if not path.exists():
                continue
            tr = read_tum(path)
            gt = run.trajectory(d, "gt")
            sel = (tr.t_s >= min(stored[d]) - 1e-6) & (tr.t_s <= max(stored[d]) + 1e-6)
            whole = trajectory_errors(tr, gt)
            scan = trajectory_errors((tr.t_s[sel], [p for p, k in zip(tr.poses, sel, strict=True) if k]), gt)
            maes.append(whole["mae_m"])
            cells.append(f"{d} {whole['mae_m']:.3f} / {whole['max_m']:.2f} | {scan['mae_m']:.3f} / {scan['max_m']:.2f}")
        if cells:
            print(f"  {kind:15s} " + "   ".join(cells) + f"   mean MAE {np.mean(maes):.3f}")
    if args.causal:
        from swarmscan.perception.corrections import load_corrections

        corrections = load_corrections(run.corrections)
        for mode in ("extrapolated", "hold"):
            cells, maes = [], []
            for d in sorted(stored):
                tr = read_tum(run.trajectory(d, "est"))
                p = _causal(tr.t_s, tr.positions, corrections[d], hold=mode == "hold")
                e = trajectory_errors((tr.t_s, [type(q)(q.R, x) for q, x in zip(tr.poses, p, strict=True)]),
                                      run.trajectory(d, "gt"))
                maes.append(e["mae_m"])
                cells.append(f"{d} {e['mae_m']:.3f} / {e['max_m']:.2f}")
            print(f"  causal, {mode:12s} " + "   ".join(cells) + f"   mean MAE {np.mean(maes):.3f}")
    return 0


def _causal(t_s, est_m, corrections, hold: bool):
    """Each frame's centre smoothed on the sightings up to it (the estimate itself before the first)."""
    from swarmscan.perception.corrections import DroneCorrections
    from swarmscan.perception.smoother import smooth_trajectory

    out = est_m.copy()
    times = [s.t_s for s in corrections.target_sightings]
    for j, t_j in enumerate(times):
        lo = int(np.searchsorted(t_s, t_j))
        hi = int(np.searchsorted(t_s, times[j + 1])) if j + 1 < len(times) else len(t_s)
        if hi <= lo:
            continue
        past = DroneCorrections(corrections.target_sightings[:j + 1],
                                [f for f in corrections.frame_shifts if f[0] <= t_s[hi - 1]])
        corr = smooth_trajectory(t_s[:hi], est_m[:hi], past).positions_m - est_m[:hi]
        out[lo:hi] = est_m[lo:hi] + (corr[lo] if hold else corr[lo:hi])
    return out


if __name__ == "__main__":
    raise SystemExit(main())
