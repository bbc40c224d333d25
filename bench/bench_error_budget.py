"""Where a flight's trajectory error comes from: the same mission flown with chosen error sources switched off.

    .venv/bin/python bench/bench_error_budget.py --scenario paper --set placement.position_std_m=0 \
        --set placement.yaw_std_deg=0 --out runs/paper-exact-start
    .venv/bin/python bench/bench_error_budget.py --scenario small --set sensors.flow_scale_error=0
    .venv/bin/python bench/bench_error_budget.py --scenario paper --set seed=7      # another realisation
    .venv/bin/python bench/bench_error_budget.py --scenario paper --localizer height_scale.enabled=false
    .venv/bin/python bench/bench_error_budget.py --scenario paper --consensus off   # each drone on its own
    .venv/bin/python bench/bench_error_budget.py --scenario paper --consensus-set height_reference=true
    .venv/bin/python bench/bench_error_budget.py --scenario paper-targets --targets off   # markers, no survey

Each ``--set section.field=value`` overrides one field of the scenario (``placement``, ``sensors``, ``wind``,
``mission``, ``camera``, ...), and ``--set seed=N`` the seed of every random process, validated like the
scenario file. The simulator's random draws stay the same (an error's size is a standard deviation times a
draw), so a variant differs from the plain flight only by the sources switched off; ``--localizer
[section.]field=value`` changes the localizer instead (to compare its options on one realisation). A
diagnostic of the estimators' error budget: the perfect sensors are still only sensors — no ground truth
reaches the estimators.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from swarmscan.center.consensus import ConsensusConfig
from swarmscan.center.runner import CenterConfig
from swarmscan.errors import ConfigError
from swarmscan.evaluation.trajectory import run_trajectory_errors
from swarmscan.perception.localizer import LocalizerConfig
from swarmscan.pipeline.simulate import SimulationOptions, run_simulation, table1
from swarmscan.sim.scenario import Scenario, load_scenario


def _assignment(a: str, flag: str, example: str) -> tuple[str, str, object]:
    """``section.field=value`` or ``field=value`` as (section or "", field, value); values are JSON where they
    parse (true, 1.5, "text"), else the text itself."""
    key, sep, raw = a.partition("=")
    if not sep or not key:
        raise ValueError(f"{flag} {a!r}: expected [section.]field=value, e.g. {example}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    section, dot, name = key.partition(".")
    return (section, name, value) if dot else ("", key, value)


def with_overrides(scenario: Scenario, assignments: list[str]) -> Scenario:
    """``scenario`` with ``section.field=value`` (or top-level ``seed=N``) assignments applied."""
    d = scenario.to_dict()
    for a in assignments:
        section, name, value = _assignment(a, "--set", "sensors.flow_scale_error=0")
        (d.setdefault(section, {}) if section else d)[name] = value
    return Scenario.from_dict(d)


def config_with_overrides(assignments: list[str], base, flag: str, example: str):
    """The dataclass config ``base`` with ``field=value`` or ``section.field=value`` assignments."""
    cfg = base
    for a in assignments:
        section, name, value = _assignment(a, flag, example)
        if section and not hasattr(cfg, section):
            raise ValueError(f"{flag} {a!r}: {type(cfg).__name__} has no section {section!r}")
        current = getattr(getattr(cfg, section) if section else cfg, name, None)
        if isinstance(value, str) and current is not None and not isinstance(current, str):
            raise ValueError(f"{flag} {a!r}: {name} is {type(current).__name__}, not text")
        if section:
            cfg = replace(cfg, **{section: replace(getattr(cfg, section), **{name: value})})
        else:
            cfg = replace(cfg, **{name: value})
    return cfg


def localizer_with_overrides(assignments: list[str], base: LocalizerConfig | None = None) -> LocalizerConfig:
    """``base`` (the default localizer config if None) with ``field=value`` or ``section.field=value``
    assignments."""
    return config_with_overrides(assignments, base or LocalizerConfig(), "--localizer", "height_scale.enabled=false")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--localizer", action="append", default=[], metavar="[SECTION.]FIELD=VALUE",
                    help="override a LocalizerConfig field, e.g. height_scale.enabled=false")
    ap.add_argument("--consensus", choices=("on", "off"),
                    help="the center pulls the drones' frames together where their maps meet (center.consensus; "
                         "default: its default)")
    ap.add_argument("--consensus-set", action="append", default=[], metavar="[SECTION.]FIELD=VALUE",
                    help="override a ConsensusConfig field, e.g. height_reference=true or targets.min_markers=1")
    ap.add_argument("--center-set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a CenterConfig field, e.g. localizer_threads=false")
    ap.add_argument("--targets", choices=("on", "off"), default="on",
                    help="hand the center the survey of the scenario's targets, if it has any (paper-targets)")
    ap.add_argument("--out", help="run folder (default: a temporary folder)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    try:
        scenario = with_overrides(load_scenario(args.scenario), args.set)
        localizer = localizer_with_overrides(args.localizer)
        consensus = config_with_overrides(args.consensus_set, ConsensusConfig(), "--consensus-set",
                                          "height_reference=true")
        center = config_with_overrides(args.center_set, CenterConfig(), "--center-set", "localizer_threads=false")
    except (ConfigError, TypeError, ValueError) as exc:  # a bad field name or value: one line, exit 2
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix=f"bench_budget_{scenario.name}_"))
    t0 = time.perf_counter()
    if args.consensus:
        consensus = replace(consensus, enabled=args.consensus == "on")
    opts = SimulationOptions(mode="lockstep", localizer=localizer, use_targets=args.targets == "on",
                             center=replace(center, consensus=consensus))
    flight = run_simulation(scenario, out, opts)
    changes = (args.set + args.localizer + ([f"consensus {args.consensus}"] if args.consensus else [])
               + [f"consensus {a}" for a in args.consensus_set] + [f"center {a}" for a in args.center_set]
               + (["targets off"] if args.targets == "off" else []))
    print(f"scenario {scenario.name} with {', '.join(changes) or 'no change'}: run folder {out}, "
          f"{time.perf_counter() - t0:.0f} s wall")
    print(table1(flight))
    for align in ("se3", "sim3"):
        errs = run_trajectory_errors(out, align=align)
        print(f"after {align} alignment: MAE / max, m: "
              + ", ".join(f"{d} {e['mae_m']:.3f} / {e['max_m']:.3f}" for d, e in errs.items()))


if __name__ == "__main__":
    main()
