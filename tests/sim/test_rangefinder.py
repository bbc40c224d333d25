"""The downward time-of-flight rangefinder: it sees the surface below as the world has it, within its range."""

import numpy as np
import pytest

from swarmscan.sim.dynamics import DroneState
from swarmscan.sim.rangefinder import DownwardRangefinder, SceneRays
from swarmscan.sim.scenario import load_scenario
from swarmscan.sim.sensors import SensorNoiseConfig, TelemetrySensor
from swarmscan.sim.world import build_world


@pytest.fixture(scope="module")
def world():
    return build_world(load_scenario("small").world_config())


def _state(x, y, z, roll=0.0, pitch=0.0):
    s = DroneState(np.array([x, y, z]), 0.3)
    s.roll_rad, s.pitch_rad = roll, pitch
    return s


def test_range_is_the_distance_to_the_roof_or_the_ground_below(world):
    cfg = SensorNoiseConfig.noiseless()
    rf = DownwardRangefinder(SceneRays(world), 0.0, cfg, np.random.default_rng(0))
    box = world.building_box
    mid = (box.min + box.max) / 2
    roof_z = _roof_height(world, mid[0], mid[1])
    assert rf.measure(_state(mid[0], mid[1], roof_z + 4.0)) == pytest.approx(4.0, abs=1e-6)
    assert rf.measure(_state(box.min[0] - 3.0, mid[1], 2.5)) == pytest.approx(2.5, abs=1e-6)  # the ground
    # tilted 10 deg over a flat surface: the slant range
    assert rf.measure(_state(box.min[0] - 3.0, mid[1], 2.5, roll=np.radians(10))) == \
        pytest.approx(2.5 / np.cos(np.radians(10)), abs=1e-6)
    # beyond its range, or resting on the ground: nothing reported
    assert np.isnan(rf.measure(_state(box.min[0] - 3.0, mid[1], cfg.range_max_m + 0.5)))
    assert np.isnan(rf.measure(_state(box.min[0] - 3.0, mid[1], 0.0)))


def _roof_height(world, x, y):
    """The highest roof triangle's height over (x, y), from the world's parts (independent of the ray caster)."""
    vertices, faces, _, normals, _ = world.scene_arrays()
    up = normals[faces[:, 0], 2] > 0.99
    best = -np.inf
    for f in faces[up]:
        v = vertices[f]
        lo, hi = v.min(axis=0), v.max(axis=0)
        if lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]:
            best = max(best, float(v[:, 2].mean()))
    return best


def test_noise_and_offset_match_the_config_and_use_their_own_stream(world):
    cfg = SensorNoiseConfig(range_offset_m=0.05, range_noise_m=0.02, range_noise_frac=0.01)
    rays = SceneRays(world)
    x, y = world.building_box.min[0] - 3.0, 0.0
    offsets, spreads = [], []
    for seed in range(40):
        rf = DownwardRangefinder(rays, 0.0, cfg, np.random.default_rng(seed))
        r = np.array([rf.measure(_state(x, y, 5.0)) for _ in range(200)])
        offsets.append(r.mean() - 5.0)
        spreads.append(r.std())
    assert np.std(offsets) == pytest.approx(0.05, rel=0.3)
    assert np.mean(spreads) == pytest.approx(0.02 + 0.01 * 5.0, rel=0.1)
    # the telemetry's other noise does not change with the rangefinder (its own random stream)
    s = _state(x, y, 5.0)
    plain = TelemetrySensor("d", cfg, np.random.default_rng(3)).sample(0.0, s, 1.0)
    with_rf = TelemetrySensor("d", cfg, np.random.default_rng(3),
                              rangefinder=DownwardRangefinder(rays, 0.0, cfg, np.random.default_rng(9))).sample(
        0.0, s, 1.0)
    assert np.isnan(plain.range_down_m) and np.isfinite(with_rf.range_down_m)
    assert with_rf.height_m == plain.height_m
    assert np.array_equal(with_rf.velocity_flu_mps, plain.velocity_flu_mps)


def test_an_empty_world_has_its_ground_plane_only():
    rf = DownwardRangefinder(None, 1.0, SensorNoiseConfig.noiseless(), np.random.default_rng(0))
    assert rf.measure(_state(0.0, 0.0, 4.0)) == pytest.approx(3.0)
