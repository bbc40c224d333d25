"""``swarmscan smooth RUN_FOLDER``: each drone's trajectory smoothed after the flight on all its target sightings."""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "smooth", help="smooth the flown trajectories on every target sighting (trajectories/<drone>.smoothed.tum)",
        description="In flight a surveyed-target sighting corrects a drone's estimate only from then on; after the "
                    "flight this corrects what came before it too (the map's scale and heading error between "
                    "sightings). Needs trajectories/corrections.json, written by flights with targets.")
    p.add_argument("run", help="run folder of a flight")
    p.add_argument("--sighting-std-m", type=float, help="error of one target sighting per axis, metres")
    p.add_argument("--with-model", action="store_true",
                   help="also on the camera centres of the photogrammetry model put on the targets (run swarmscan "
                        "reconstruct first; writes trajectories/<drone>.photogrammetry.tum)")
    p.add_argument("--recon", help="folder the reconstruction was written to (default: the run folder)")
    p.add_argument("--jumps", action="store_true",
                   help="take the localizer's own corrections of its estimate as jumps, not motion "
                        "(smoother.jump_kinds; flights recorded since the twenty-first session)")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from swarmscan.perception.smoother import SmootherConfig
    from swarmscan.pipeline.smooth import smooth_run, smoothing_table

    config = SmootherConfig()
    if args.sighting_std_m is not None:
        config = replace(config, sighting_std_m=args.sighting_std_m)
    if args.jumps:
        config = replace(config, jump_kinds=("rescale", "heading", "anchor", "window"))
    rows = smooth_run(Path(args.run), config, with_model=args.with_model,
                      recon_root=Path(args.recon) if args.recon else None)
    sys.stdout.write(smoothing_table(rows) + "\n")
    return 0
