"""Surveyed targets in a closed-loop flight: the drone's hand-placement error, which nothing on board observes, is
gone after its first sighting of a target pair (``small``, one drone badly placed, the first 20 s of its flight:
seen at 4 s; under 8 cm from 5 to 9 s, where without the survey they stay near the placement's 0.5 m); smoothed
after the flight, also before it."""

import json
from dataclasses import replace

import numpy as np
import pytest

from swarmscan.center.runner import CenterConfig
from swarmscan.pipeline.simulate import SimulationOptions, run_simulation
from swarmscan.sim.scenario import Scenario

_SCENARIO = {
    "extends": "small", "name": "small-targets",
    "world": {"targets": [{"id": 0, "center_m": [1.2, -0.02, 1.4], "facing": "-y", "size_m": 0.6},
                          {"id": 1, "center_m": [3.6, -0.02, 1.4], "facing": "-y", "size_m": 0.6}]},
    "mission": {"n_drones": 1},
    "placement": {"position_std_m": 0.6},
}


def _mean_error(out, t0_s, t1_s, kind="est"):
    est = np.loadtxt(out / "trajectories" / f"d0.{kind}.tum")
    gt = np.loadtxt(out / "trajectories" / "d0.gt.tum")
    k = np.searchsorted(gt[:, 0], est[:, 0]).clip(0, len(gt) - 1)
    err = np.linalg.norm(est[:, 1:4] - gt[k, 1:4], axis=1)
    sel = (est[:, 0] >= t0_s) & (est[:, 0] <= t1_s)
    return float(err[sel].mean())


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    scenario = Scenario.from_dict(_SCENARIO)
    opts = SimulationOptions(center=replace(CenterConfig(), max_mission_s=20.0))
    runs = {}
    for use in (True, False):
        out = tmp_path_factory.mktemp(f"targets_{'on' if use else 'off'}")
        run_simulation(scenario, out, replace(opts, use_targets=use))
        runs[use] = out
    return runs


def test_the_placement_error_is_gone_after_the_first_sighting(flights):
    on, off = flights[True], flights[False]
    cons = json.loads((on / "metrics.json").read_text())["consensus"]
    assert cons["target_observations"] >= 3
    assert _mean_error(off, 5.0, 9.0) > 0.3  # the placement (0.5 m here) stays without the survey
    # seen from t = 4 s; the drift along the first row afterwards (its bootstrap scale) is the localizer's
    assert _mean_error(on, 5.0, 9.0) < 0.08


def test_the_center_is_handed_the_survey_and_nothing_else(flights):
    survey = json.loads((flights[True] / "targets.json").read_text())
    assert sorted(t["id"] for t in survey["targets"]) == [0, 1]
    assert set(survey) == {"dictionary", "targets"} and set(survey["targets"][0]) == {"id", "corners_m"}
    assert not (flights[False] / "targets.json").exists()


def test_after_the_flight_the_sightings_also_correct_what_came_before_them(flights):
    on, off = flights[True], flights[False]
    rec = json.loads((on / "trajectories" / "corrections.json").read_text())["drones"]["d0"]
    first_s, shifted_s = rec["target_sightings"][0]["t_s"], rec["frame_shifts"][0]["t_s"]
    assert len(rec["target_sightings"]) >= 3 and first_s < shifted_s < 6.0
    assert rec["estimate_jumps"]  # the localizer's own corrections (its heading fixes at least)
    assert {j["kind"] for j in rec["estimate_jumps"]} <= {"rescale", "heading", "anchor", "window"}
    sm = json.loads((on / "metrics.json").read_text())["smoothing"]["d0"]
    assert sm["sightings_used"] >= 3 and sm["mae_m"] < sm["est_mae_m"]
    # in flight the first sighting corrects the estimate only once its shift is taken (a second later, the
    # consensus's lag): until then it keeps the placement's error; smoothed, it does not
    assert _mean_error(on, 0.0, shifted_s - 0.1) > 0.3
    assert _mean_error(on, 0.0, shifted_s - 0.1, kind="smoothed") < 0.12
    assert not (off / "trajectories" / "corrections.json").exists()
    assert "smoothing" not in json.loads((off / "metrics.json").read_text())


def test_the_smooth_command_reruns_it_and_says_when_it_cannot(flights, capsys):
    from swarmscan.cli.main import main

    on, off = flights[True], flights[False]
    (on / "trajectories" / "d0.smoothed.tum").unlink()
    assert main(["-q", "smooth", str(on)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("d0: ") and "target sightings" in out and (on / "trajectories" / "d0.smoothed.tum").exists()
    assert main(["-q", "smooth", str(off)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "corrections.json not found" in err
    assert main(["-q", "smooth", str(on), "--with-model"]) == 2  # not reconstructed
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no georeferenced model" in err
    assert not (on / "trajectories" / "d0.photogrammetry.tum").exists()
    assert not (off / "trajectories" / "d0.smoothed.tum").exists()
