import pytest
import yaml

from swarmscan.sim.scenario import Scenario


def tiny_dict(**mission) -> dict:
    """The `small` preset shrunk so that a whole mission simulates in about a minute of CPU."""
    return {
        "extends": "small",
        "name": "tiny",
        "world": {"size_m": [8.0, 4.0, 3.5], "ground_floor_height_m": 0.0, "balcony_every": 2},
        "mission": {"n_drones": 2, "distance_m": 3.0, "gap_m": 2.0, "speed_mps": 1.5,
                    "rough_bounds_margin_m": 0.5, "min_separation_m": 1.5, **mission},
    }


def tiny_scenario(**mission) -> Scenario:
    return Scenario.from_dict(tiny_dict(**mission))


def write_tiny_yaml(path, **mission):
    path.write_text(yaml.safe_dump(tiny_dict(**mission)))
    return path


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """One simulated tiny mission, shared by the tests that only read its run folder."""
    from swarmscan.perception.localizer import DroneLocalizer
    from swarmscan.pipeline.simulate import run_simulation

    class CountingLocalizer(DroneLocalizer):
        """The plain localizer, counting the frames it gets (how a bench records a flight's inputs)."""

        frames: dict[str, int] = {}

        def update(self, frame, telemetry):
            CountingLocalizer.frames[frame.drone_id] = CountingLocalizer.frames.get(frame.drone_id, 0) + 1
            return super().update(frame, telemetry)

    out = tmp_path_factory.mktemp("tiny_run")
    scenario = tiny_scenario()
    flight = run_simulation(scenario, out, localizer_type=CountingLocalizer)
    flight["frames_localized"] = dict(CountingLocalizer.frames)
    return out, flight, scenario
