"""Scenario YAML: presets, round trip, inheritance, and one-line errors for bad input."""

import numpy as np
import pytest
import yaml

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3
from swarmscan.sim.scenario import PRESETS, Scenario, load_scenario


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_and_round_trip(name, tmp_path):
    s = load_scenario(name)
    assert s.name == name
    assert Scenario.from_dict(s.to_dict()) == s
    path = s.save(tmp_path / f"{name}.yaml")
    assert load_scenario(path) == s
    wc = s.world_config()
    assert all(v > 0 for v in wc.size_m)
    assert s.camera.width == s.camera_config.width


def test_paper_preset_is_section_4_2():
    s = load_scenario("paper")
    assert s.world_config().size_m == (60.0, 40.0, 30.0)
    m = s.mission
    assert (m.n_drones, m.speed_mps, m.distance_m, m.overlap) == (3, 1.0, 5.0, 0.4)
    assert s.drone.battery.cruise_speed_mps == 1.0
    # the one documented departure: the paper's 5-minute battery cannot fly 40 % overlap with a real camera
    from swarmscan.pipeline.simulate import plan_for_scenario
    from swarmscan.sim.world import build_world

    mission = plan_for_scenario(s, build_world(s.world_config()).building_box)
    assert mission.feasible and s.drone.battery.battery_s == m.battery_s
    assert min(p.path_length_m for p in mission.drones) > 300.0 * m.speed_mps


def test_small_and_tello_presets():
    s = load_scenario("small")
    assert s.world_config().size_m == (12.0, 8.0, 6.0) and s.mission.n_drones == 2
    assert 3.0 <= s.mission.distance_m <= 5.0
    t = load_scenario("tello-300x200x50")
    assert t.world_config().size_m == (300.0, 200.0, 50.0)
    assert t.drone.dynamics.max_speed_mps == 8.0 and t.drone.battery.battery_s == 13 * 60
    assert np.degrees(t.camera.vfov_rad) == pytest.approx(60.0, abs=0.5)
    assert np.degrees(t.camera.hfov_rad) == pytest.approx(90.0)


def test_extends_overrides_only_what_differs(tmp_path):
    p = tmp_path / "windy.yaml"
    p.write_text(yaml.safe_dump({"extends": "small", "name": "windy", "wind": {"steady_mps": 4.0},
                                 "drone": {"max_speed_mps": 3.0}, "camera": {"distortion": [-0.1, 0.01, 0, 0, 0]}}))
    s = load_scenario(p)
    base = load_scenario("small")
    assert s.name == "windy" and s.wind.steady_mps == 4.0
    assert s.wind.gust_std_mps == base.wind.gust_std_mps
    assert s.drone.dynamics.max_speed_mps == 3.0 and s.drone.battery == base.drone.battery
    assert s.camera.has_distortion and s.camera.dist[0] == -0.1
    assert s.world == base.world


def test_rough_bounds_are_larger_than_the_building():
    s = load_scenario("small")
    box = Box3.from_size((12, 8, 6))
    r = s.rough_bounds(box)
    m = s.mission.rough_bounds_margin_m
    assert np.allclose(r.min, [-m, -m, 0.0]) and np.allclose(r.max, [12 + m, 8 + m, 6 + m])


def test_explicit_intrinsics():
    s = Scenario.from_dict({"camera": {"width": 320, "height": 240, "fx": 200.0}})
    K = s.camera
    assert (K.fx, K.fy, K.cx, K.cy) == (200.0, 200.0, 159.5, 119.5)


@pytest.mark.parametrize("bad, words", [
    ({"wind": {"steady_mps": -2}}, "wind"),
    ({"mission": {"overlap": 1.5}}, "overlap"),
    ({"mission": {"n_drones": 0}}, "n_drones"),
    ({"mission": {"n_drones": 2.5}}, "n_drones"),
    ({"mission": {"speed_mps": "fast"}}, "speed_mps"),
    ({"mission": {"speed_mps": 20}}, "exceeds"),
    ({"drone": {"max_sped_mps": 2}}, "max_sped_mps"),
    ({"drone": {"preset": "dji-mavic"}}, "dji-mavic"),
    ({"camera": {"hfov_deg": 200}}, "HFOV"),
    ({"camera": {"distortion": [0.1]}}, "distortion"),
    ({"sensors": {"height_noise_m": -0.1}}, "height_noise_m"),
    ({"frame_rate_hz": 500}, "frame_rate_hz"),
    ({"colour": "red"}, "colour"),
    ({"camera_model": {"read_noise_dn": -1}}, "camera"),
    ({"wind": [1, 2]}, "wind"),
    ({"extends": "nope"}, "nope"),
])
def test_bad_values_are_one_line_config_errors(bad, words):
    with pytest.raises(ConfigError) as ei:
        Scenario.from_dict(bad)
    msg = str(ei.value)
    assert words in msg and "\n" not in msg


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "missing.yaml")
    p = tmp_path / "broken.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(p)
    p.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("no-such-preset")
    bad_world = tmp_path / "w.yaml"
    bad_world.write_text(yaml.safe_dump({"world": {"size_m": [1, 2]}}))
    with pytest.raises(ConfigError, match="size_m"):
        load_scenario(bad_world).world_config()
