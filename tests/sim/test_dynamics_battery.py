"""Battery: drains with time and with speed, as configured; presets match the paper."""

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.sim.battery import Battery, BatteryConfig


def _fly(cfg: BatteryConfig, speed_mps: float, climb_mps: float = 0.0, dt: float = 0.02) -> float:
    """Seconds until empty at a constant speed."""
    b = Battery(cfg)
    t = 0.0
    while not b.empty:
        b.drain(dt, speed_mps, climb_mps, airborne=True)
        t += dt
    return t


def test_presets_last_as_the_paper_says_at_cruise():
    assert _fly(BatteryConfig.tello(), 8.0) == pytest.approx(13 * 60, abs=0.1)
    assert _fly(BatteryConfig.paper(), 1.0) == pytest.approx(300, abs=0.1)
    # the trajectory resource v * t of formula (1): 6240 m for the Tello
    cfg = BatteryConfig.tello()
    assert cfg.cruise_speed_mps * _fly(cfg, 8.0) == pytest.approx(6240, abs=1)


def test_hover_lasts_longer_faster_and_climbing_cost_more():
    cfg = BatteryConfig(battery_s=300, cruise_speed_mps=1.0, hover_share=0.8, climb_share=0.5)
    assert _fly(cfg, 0.0) == pytest.approx(300 / 0.8, abs=0.1)
    assert _fly(cfg, 2.0) == pytest.approx(300 / 1.2, abs=0.1)
    assert _fly(cfg, 1.0, climb_mps=1.0) == pytest.approx(300 / 1.5, abs=0.1)


def test_no_drain_on_the_ground_and_never_negative():
    b = Battery(BatteryConfig(battery_s=10))
    b.drain(100.0, 5.0, 0.0, airborne=False)
    assert b.frac == 1.0
    b.drain(100.0, 5.0, 0.0, airborne=True)
    assert b.frac == 0.0 and b.empty


@pytest.mark.parametrize("bad", [dict(battery_s=0), dict(cruise_speed_mps=-1), dict(hover_share=0),
                                 dict(hover_share=1.5), dict(climb_share=-0.1), dict(initial_frac=0)])
def test_bad_battery_config(bad):
    with pytest.raises(ConfigError):
        BatteryConfig(**bad)


def test_drain_rate_is_linear_in_distance_beyond_hover():
    cfg = BatteryConfig(battery_s=100, cruise_speed_mps=2.0, hover_share=0.6)
    r = [cfg.drain_rate_per_s(v) for v in (0.0, 1.0, 2.0, 4.0)]
    assert np.allclose(np.diff(r)[:2], np.diff(r)[0])
    assert r[2] == pytest.approx(1 / 100)
