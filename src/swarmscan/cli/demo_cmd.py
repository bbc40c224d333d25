"""``swarmscan demo``: the whole chain on the embedded simulator — plan, fly, reconstruct, evaluate, report."""

from __future__ import annotations

import sys
from pathlib import Path

from swarmscan.cli.simulate_cmd import add_flight_arguments, options_from_args, scenario_from_args


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="plan, fly, reconstruct, evaluate and report a scenario end to end",
                              description="The main job end to end on the embedded simulator. The default "
                                          "scenario is 'small' (a first look in minutes); '--scenario paper' "
                                          "is the paper's 60x40x30 m experiment and takes much longer.")
    add_flight_arguments(p)
    p.add_argument("--no-dense", action="store_true", help="sparse reconstruction only (faster)")
    p.set_defaults(func=run)


def run(args) -> int:
    from swarmscan.pipeline.demo import run_demo

    scenario = scenario_from_args(args)
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    summary = run_demo(scenario, out, options_from_args(args), dense=not args.no_dense)
    sys.stdout.write(summary + "\n")
    return 0
