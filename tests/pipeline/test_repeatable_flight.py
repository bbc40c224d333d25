"""A simulated flight is repeatable: the same scenario flown twice gives the same estimated trajectories to the bit,
whether the drones' localizers run in worker threads or one after the other.

Every comparison in ``bench/`` (one option against another on the same seeds) rests on this: a closed-loop flight is
chaotic (a drone flies where its estimate says), so any difference that is not the option's own, such as which
thread served which drone first, would grow into a different flight. Across machines or library builds the floating
point differs and so do the flights (``paper-targets`` seed 42: 0.405 m one session, 0.212 m the next, same code);
on one machine they must not.
"""

import json
from dataclasses import replace

from conftest import tiny_scenario

from swarmscan.center.runner import CenterConfig
from swarmscan.pipeline.simulate import SimulationOptions, run_simulation


def test_the_same_flight_twice_is_the_same_to_the_bit_threads_or_not(tmp_path):
    scenario = tiny_scenario()
    runs = {}
    for threads in (True, False):
        out = tmp_path / f"threads_{threads}"
        # map offsets taken at once (not waiting for a second to agree): one drone's search in the other's map
        # then moves its frame, the path where thread order could leak in
        consensus = replace(CenterConfig().consensus, confirm_map_observations=False)
        center = replace(CenterConfig(), localizer_threads=threads, consensus=consensus)
        run_simulation(scenario, out, SimulationOptions(center=center))
        runs[threads] = out
    a, b = runs[True], runs[False]
    drones = sorted(p.name for p in (a / "trajectories").glob("*.est.tum"))
    assert len(drones) == 2
    for name in drones:
        est_a = (a / "trajectories" / name).read_text()
        assert len(est_a.splitlines()) > 100  # a whole flight, not an empty file twice
        assert est_a == (b / "trajectories" / name).read_text(), name
    consensus = [json.loads((r / "metrics.json").read_text())["consensus"] for r in (a, b)]
    assert consensus[0]["observations"] > 0
    assert consensus[0] == consensus[1]
