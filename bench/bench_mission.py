"""A whole simulated mission: the paper's Table 1 for our run, real-time factor, VO frames per second.

    .venv/bin/python bench/bench_mission.py                       # the paper's scenario (long)
    .venv/bin/python bench/bench_mission.py --scenario small      # a few minutes
    .venv/bin/python bench/bench_mission.py --scenario paper --realtime   # can the center keep up?

In lock-step mode the real-time factor is how much faster than real time the whole simulation (rendering
included) runs; in real-time mode the simulated clock follows the wall clock and the figure to read is
whether the drones still finish with the same errors (the center keeps up).
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import tempfile
import time
from pathlib import Path

from swarmscan.center.runner import CenterConfig
from swarmscan.evaluation.trajectory import run_segment_errors
from swarmscan.pipeline.simulate import SimulationOptions, run_simulation, table1
from swarmscan.sim.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--out", help="run folder (default: a temporary folder)")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--no-distance-keeping", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix=f"bench_{scenario.name}_"))
    opts = SimulationOptions(mode="realtime" if args.realtime else "lockstep",
                             center=CenterConfig(keep_distance=not args.no_distance_keeping))
    t0 = time.perf_counter()
    flight = run_simulation(scenario, out, opts)
    wall = time.perf_counter() - t0
    print(f"scenario {scenario.name}: {scenario.mission.n_drones} drones, run folder {out}")
    print(table1(flight))
    print("mean / max position error per flight segment (stored frames), m:")
    for drone, by_seg in run_segment_errors(out).items():
        print(f"  {drone}: " + ", ".join(f"{seg} {st['mae_m']:.2f} / {st['max_m']:.2f}" for seg, st in by_seg.items()))
    vo = {d: round(s["localizer_fps_per_core"], 1) for d, s in flight["drones"].items()}
    print(f"mission {flight['mission_time_s']:.1f} s simulated in {wall:.1f} s wall "
          f"(real-time factor {flight['real_time_factor']:.2f}); localizer frames per CPU-second: {vo}")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    print(json.dumps({"events": flight["events"]}))


if __name__ == "__main__":
    main()
