"""The first facade's map scale from the height climbed: a map a few per cent off is corrected about the start to
within the barometer's drift (and the flow's scale learnt with it), and nothing happens once the camera has looked
down at a roof."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.perception.flow_scale import FlowMapScaleFilter
from swarmscan.perception.scale import HeightScaleConfig, HeightScaleObserver

LEVEL = 0.0
"""Camera pitch on a facade (looking at the wall), radians."""


def _climb(map_scale: float, flow_scale: float, rng: np.random.Generator, top_m: float = 30.0,
           drift_std_m: float = 0.15, drift_tau_s: float = 60.0) -> tuple[float, FlowMapScaleFilter]:
    """A facade snake at 1 m/s sampled at 5 Hz: climbs of 4.5 m between rows of 20 s, a flow window every 2 s of
    row; the barometer drifts (Ornstein-Uhlenbeck) and is noisy. The filter's correction is applied to the map as
    the localizer applies it. Returns the map's scale at the top and the filter."""
    obs, flt = HeightScaleObserver(), FlowMapScaleFilter()
    z, drift, dt, row_left, since_window = 0.0, 0.0, 0.2, 0.0, 0.0
    a = np.exp(-dt / drift_tau_s)
    while z < top_m:
        if row_left > 0:
            row_left -= dt
            since_window += dt
            if since_window >= 2.0:
                since_window = 0.0
                flt.predict(2.0, 2.0)
                flt.observe_flow_window(flow_scale / map_scale * (1 + 0.015 * rng.standard_normal()), 2.0)
        else:
            z += dt * 1.0
            if z % 4.5 < dt:
                row_left = 20.0
        drift = a * drift + drift_std_m * np.sqrt(1 - a * a) * rng.standard_normal()
        res = obs.observe(map_scale * z + 0.01 * rng.standard_normal(), z + drift + 0.05 * rng.standard_normal(),
                          LEVEL)
        b = None if res is None else flt.absolute_correction(*res, HeightScaleConfig().min_correction)
        if b is not None:  # what the localizer does: the whole map scaled by the filter's posterior
            map_scale *= b
    return map_scale, flt


def test_a_map_three_percent_too_large_is_corrected_on_the_climb_and_the_flow_scale_learnt():
    """Over 20 drift realisations: 0.2 m of barometric drift over 30 m is 0.7 %; the map was 3 % off, the flow 2 %."""
    map_err, flow_err = [], []
    for seed in range(20):
        top_scale, flt = _climb(1.03, 0.98, np.random.default_rng(seed))
        map_err.append(top_scale - 1.0)
        flow_err.append(flt.flow_scale / 0.98 - 1.0)
    map_err, flow_err = np.abs(map_err), np.abs(flow_err)
    assert map_err.max() < 0.015 and map_err.mean() < 0.006, map_err  # from 3 %
    assert flow_err.max() < 0.02 and flow_err.mean() < 0.007, flow_err


def test_observations_only_when_markedly_better_than_the_last():
    obs = HeightScaleObserver(HeightScaleConfig(min_span_m=5.0, refine_factor=0.5))
    assert obs.observe(4.0, 4.0, LEVEL) is None  # below the minimum climb: the drift is 5 % of it
    slope, rel = obs.observe(5.0 * 1.02, 5.0, LEVEL)
    assert slope == pytest.approx(1 / 1.02) and rel == pytest.approx(0.2 / 5.0)
    assert obs.observe(8.0, 8.0, LEVEL) is None  # 2.5 % is not half of 4 %
    assert obs.observe(10.0, 10.0, LEVEL) is not None
    assert obs.n_observations == 2


def test_nothing_after_the_camera_looked_down_nor_from_an_implausible_pair():
    obs = HeightScaleObserver()
    assert obs.observe(20.0 * 1.4, 20.0, LEVEL) is None
    assert obs.observe(10.0 * 1.05, 10.0, np.radians(-80.0)) is None  # over the roof
    assert not obs.active
    assert obs.observe(20.0 * 1.05, 20.0, LEVEL) is None  # and for good: the map is no longer one facade
    assert obs.n_observations == 0
    with pytest.raises(ConfigError, match="height_abs_std_m"):
        HeightScaleConfig(height_abs_std_m=0.0)
    with pytest.raises(ConfigError, match="refine_factor"):
        HeightScaleConfig(refine_factor=1.0)
