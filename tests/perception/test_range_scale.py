"""The rangefinder's windows against the map's height below the camera: what counts, and what one says."""

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.perception.range_scale import RangeScaleConfig, RangeScaleObserver, map_height_below


def _roof(rng, n=200, z=0.0, radius=4.0):
    xy = rng.uniform(-radius, radius, (n, 2))
    return np.column_stack([xy, np.full(n, z) + 0.005 * rng.standard_normal(n)])


def test_the_height_below_is_the_level_surface_in_the_cone():
    rng = np.random.default_rng(0)
    cfg = RangeScaleConfig()
    c = np.array([0.0, 0.0, 5.0])
    assert map_height_below(c, _roof(rng), cfg) == pytest.approx(5.0, abs=0.01)
    # landmarks far to the side (the ground past an edge, a facade) are outside the cone and do not count
    side = np.array([[20.0, 0.0, -30.0]] * 50)
    assert map_height_below(c, np.vstack([_roof(rng), side]), cfg) == pytest.approx(5.0, abs=0.01)
    # two levels in the cone (a roof unit's top and the roof), as many on each: no one surface; most on one: that
    # one (whether the sensor sees it too is the window's check)
    mixed = np.vstack([_roof(rng, 100, 0.0, 1.0), _roof(rng, 100, 0.6, 1.0)])
    assert map_height_below(c, mixed, cfg) is None
    mostly_unit = np.vstack([_roof(rng, 40, 0.0, 1.0), _roof(rng, 160, 0.6, 1.0)])
    assert map_height_below(c, mostly_unit, cfg) == pytest.approx(4.4, abs=0.01)
    assert map_height_below(c, _roof(rng, 5), cfg) is None  # too few


def test_two_windows_that_agree_give_the_maps_scale_and_a_frame_that_does_not_fit_starts_the_next():
    rng = np.random.default_rng(1)
    cfg = RangeScaleConfig(window_s=2.0, min_frames=5)
    obs = RangeScaleObserver(cfg)
    got = []
    for k in range(25):  # 5 s at 5 frames/s over a map 3 % large, the rangefinder 4 samples a frame
        true_h = 5.0 + 0.05 * np.sin(k / 3)
        r = obs.add(0.2 * k, true_h + 0.03 * rng.standard_normal(), 4, 1.03 * true_h)
        if r is not None:
            got.append(r)
    assert obs.n_windows == 2 and len(got) == 1  # the second window confirmed the first: one observation
    ratio, rel_std = got[0]
    assert ratio == pytest.approx(1 / 1.03, abs=0.005)
    assert 0.004 < rel_std < 0.008  # the offset's 2 cm in 5 m dominates, and does not average out
    # something under the sensor or the landmarks part way (the range 5 % short) ends the window in progress
    obs.reset()
    for k in range(6):
        obs.add(10 + 0.2 * k, 5.0, 4, 5.0)
    assert obs.add(11.2, 4.75, 4, 5.0) is None and obs.n_broken == 1 and len(obs._frames) == 1
    # a frame far from any map scale does not count at all; a gap drops the window
    assert obs.add(11.4, 5.0, 4, 3.0) is None
    assert obs.add(13.0, 5.0, 4, 5.0) is None and len(obs._frames) == 1 and obs._frames[0][0] == 13.0
    assert obs.samples_agree([5.0, 5.02, 4.97]) and not obs.samples_agree([5.0, 4.4])


def test_a_window_the_next_does_not_confirm_is_not_used():
    obs = RangeScaleObserver(RangeScaleConfig(window_s=1.0, min_frames=3))
    out = [obs.add(0.25 * k, 5.0, 4, 5.0 if k < 5 else 5.6) for k in range(10)]  # 1.00, then 0.89
    assert obs.n_windows == 2 and obs.n_unconfirmed == 1 and all(o is None for o in out)


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="cone_deg"):
        RangeScaleConfig(cone_deg=0)
    with pytest.raises(ConfigError, match="noise_frac"):
        RangeScaleConfig(noise_frac=-1)
