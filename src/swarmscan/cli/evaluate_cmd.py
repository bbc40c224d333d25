"""``swarmscan evaluate RUN_FOLDER``: the model and trajectories against ground truth (simulated runs)."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate", help="measure the reconstruction against ground truth (metrics.json section 'reconstruction')",
        description="Registered images, camera errors, accuracy/completeness/F-score of the model against the true "
                    "mesh, trajectory errors per drone and facade coverage.")
    p.add_argument("run", help="run folder (simulated, with truth.sqlite and true_mesh.ply)")
    p.add_argument("--recon", help="folder the reconstruction was written to (default: the run folder)")
    p.add_argument("--no-align", action="store_true",
                   help="skip the second measurement of the dense model after similarity alignment to the truth")
    p.add_argument("--no-coverage", action="store_true", help="skip the facade coverage picture")
    p.set_defaults(func=run)


def run(args) -> int:
    from swarmscan.evaluation.evaluate import evaluate_run, print_tables

    result = evaluate_run(Path(args.run), Path(args.recon) if args.recon else None, align=not args.no_align,
                          coverage=not args.no_coverage)
    print_tables(result)
    return 0
