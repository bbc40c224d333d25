"""Shared rendered sequences of the ``small`` scenario's world (rendered once per test session)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from seqgen import Sequence, TelemetryNoise, front_snake, make_sequence  # noqa: E402

DISTANCE_M = 4.0
"""Distance of the scripted path from the front facade, metres (the small scenario's D)."""


@pytest.fixture(scope="session")
def small_world():
    scenario_mod = pytest.importorskip("swarmscan.sim.scenario")
    world_mod = pytest.importorskip("swarmscan.sim.world")
    render_mod = pytest.importorskip("swarmscan.sim.render")
    scn = scenario_mod.load_scenario("small")
    world = world_mod.build_world(scn.world_config())
    renderer = render_mod.make_renderer(world)
    yield scn, world, renderer
    renderer.close()


@pytest.fixture(scope="session")
def snake_sequence(small_world) -> Sequence:
    """A ~33 m snake on the front facade: take-off climb, then three rows 1.5 m apart, 1 m/s, 5 frames/s."""
    scn, world, renderer = small_world
    wp = front_snake(1.0, 11.0, 1.5, 3, 1.5, DISTANCE_M, takeoff_z_m=0.4)
    return make_sequence(renderer, scn.camera, wp, np.pi / 2, 0.0, speed_mps=1.0, fps=scn.frame_rate_hz,
                         telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(), seed=3,
                         keep_depth=True)


@pytest.fixture(scope="session")
def localized(snake_sequence):
    """The localizer run once over the snake; every estimate, and an online map fed from its keyframes."""
    from swarmscan.perception.localizer import DroneLocalizer
    from swarmscan.perception.online_map import OnlineMap

    seq = snake_sequence
    loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0])
    online_map = OnlineMap()
    estimates = []
    for frame, tm in zip(seq.frames, seq.telemetry, strict=True):
        est = loc.update(frame, tm)
        estimates.append(est)
        if len(est.new_points_world):
            online_map.add_points(frame.drone_id, est.new_points_world, est.new_points_rgb)
    return loc, estimates, online_map
