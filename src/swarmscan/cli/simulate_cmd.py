"""``swarmscan simulate``: plan and fly a scenario on the embedded simulator, write the run folder."""

from __future__ import annotations

import sys
from pathlib import Path


def add_flight_arguments(p) -> None:
    """Options shared by ``simulate`` and ``demo``."""
    p.add_argument("--scenario", default="small",
                   help="preset name (small, paper, paper-sides, paper-targets, tello-300x200x50) or YAML file")
    p.add_argument("--out", help="run folder (default: runs/<scenario name>)")
    p.add_argument("--backend", default="auto", choices=["auto", "gl", "raycast"], help="renderer")
    p.add_argument("--realtime", action="store_true", help="run the simulated clock at wall-clock speed")
    p.add_argument("--speed-factor", type=float, default=1.0, help="real-time mode: simulated s per wall s")
    p.add_argument("--no-distance-keeping", action="store_true", help="fly the planned distance, ignore the map")
    p.add_argument("--no-edge-detection", action="store_true", help="do not shorten paths at detected edges")
    p.add_argument("--consensus", choices=["on", "off"],
                   help="pull the drones' frames together where their maps meet (default: the center's default)")
    p.add_argument("--targets", choices=["on", "off"], default="on",
                   help="hand the center the survey of the scenario's targets, if it has any (off: fly the same "
                        "world without it)")
    p.add_argument("--rough-margin-m", type=float, help="override the scenario's rough-bounds margin, metres")
    p.add_argument("--drones", type=int, help="override the scenario's number of drones")


def register(subparsers) -> None:
    p = subparsers.add_parser("simulate", help="plan and fly a scenario on the simulator (run folder, Table 1)",
                              description="Plans the scenario's mission, flies all drones at once with the "
                                          "control center on the simulator, and writes the run folder: images "
                                          "and estimated poses, TUM trajectories, online map, metrics, figures.")
    add_flight_arguments(p)
    p.set_defaults(func=run)


def scenario_from_args(args):
    from dataclasses import replace

    from swarmscan.errors import ConfigError
    from swarmscan.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    overrides = {}
    if args.rough_margin_m is not None:
        if args.rough_margin_m < 0:
            raise ConfigError(f"--rough-margin-m {args.rough_margin_m} must be >= 0")
        overrides["rough_bounds_margin_m"] = args.rough_margin_m
    if args.drones is not None:
        if args.drones < 1:
            raise ConfigError(f"--drones {args.drones} must be at least 1")
        overrides["n_drones"] = args.drones
    if overrides:
        scenario = replace(scenario, mission=replace(scenario.mission, **overrides))
    return scenario


def options_from_args(args):
    from dataclasses import replace

    from swarmscan.center.runner import CenterConfig
    from swarmscan.errors import ConfigError
    from swarmscan.pipeline.simulate import SimulationOptions

    if not args.speed_factor > 0:
        raise ConfigError(f"--speed-factor {args.speed_factor} must be positive")
    center = CenterConfig(keep_distance=not args.no_distance_keeping, detect_edges=not args.no_edge_detection)
    if args.consensus is not None:
        center = replace(center, consensus=replace(center.consensus, enabled=args.consensus == "on"))
    return SimulationOptions(backend=args.backend, mode="realtime" if args.realtime else "lockstep",
                             speed_factor=args.speed_factor, center=center, use_targets=args.targets == "on")


def run(args) -> int:
    from swarmscan.pipeline.simulate import run_simulation, table1

    scenario = scenario_from_args(args)
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    flight = run_simulation(scenario, out, options_from_args(args))
    sys.stdout.write(f"Flight of scenario '{scenario.name}' ({out}):\n{table1(flight)}\n")
    return 0
