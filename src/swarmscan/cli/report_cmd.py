"""``swarmscan report RUN_FOLDER``: a self-contained report.html of a run."""

from __future__ import annotations

from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="write report.html: plan, trajectories, errors, coverage, model, metrics",
                              description="A self-contained HTML page (embedded PNGs) of everything a run measured.")
    p.add_argument("run", help="run folder")
    p.add_argument("--out", help="output HTML (default: RUN/report.html)")
    p.set_defaults(func=run)


def run(args) -> int:
    import logging

    from swarmscan.evaluation.report import write_report

    path = write_report(Path(args.run), Path(args.out) if args.out else None)
    logging.getLogger(__name__).info("report written: %s", path)
    return 0
