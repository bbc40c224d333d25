"""A flight's trajectory error as flown, smoothed on its target sightings, and on the photogrammetry put on the
targets: per drone, MAE and max over the whole flight and within the scan (first stored image to last).

    .venv/bin/python bench/bench_after_flight.py --run RUN [--smooth [--jumps] [--recon DIR]]

RUN is a simulated run folder of a flight with surveyed targets (``bench/bench_error_budget.py --scenario
paper-targets --set seed=N --out RUN``). ``--smooth`` (re)runs ``swarmscan smooth`` first, and with
``--with-model`` too when the folder holds a georeferenced reconstruction (``swarmscan reconstruct RUN``); each
kind of trajectory present (``est``, ``smoothed``, ``photogrammetry``) is then judged against ``gt``. ``--jumps``
smooths with the localizer's own corrections taken as jumps (``smoother.jump_kinds``), ``--recon`` takes the
reconstruction from another folder (the same flight re-flown). The way
home and the take-off have no stored images: "within the scan" leaves them out.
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
