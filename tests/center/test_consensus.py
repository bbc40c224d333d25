"""MapConsensus: the drones' frames pulled together from where each sees itself in the other's map.

Fake localizers stand in for the perception's: each has a true position, a frame error ``e`` (its estimate is
the truth plus ``e``) and one landmark, stored in its own frame; locating a camera in another's copy of that
landmark gives the truth plus the other's error, as a real search of the other map would."""

from types import SimpleNamespace

import numpy as np
import pytest

from swarmscan.center.consensus import ConsensusConfig, MapConsensus
from swarmscan.errors import ConfigError
from swarmscan.geometry import Pose
from swarmscan.perception.landmarks import LandmarkStore

_LANDMARK_TRUE = np.array([10.0, 0.0, 5.0])


class FakeLocalizer:
    def __init__(self, p_true, e):
        self.p_true = np.asarray(p_true, float)
        self.e = np.asarray(e, float)
        self.landmarks = LandmarkStore(1)
        self.shifts = []
        for _ in range(25):
            self.landmarks.add((_LANDMARK_TRUE + self.e)[None], np.zeros((1, 3), np.uint8),
                               np.zeros((1, 3, 3), np.uint8), Pose.identity(), 0.0)

    def shift_frame(self, d):
        self.e = self.e + d
        self.landmarks.xyz[:self.landmarks.n] += d
        self.shifts.append(np.asarray(d))

    def locate_in(self, other, gray, T, radius_px, max_view):
        return self.p_true + (other.xyz[0] - _LANDMARK_TRUE), 30, 30

    def estimate(self, t_s):
        return SimpleNamespace(is_keyframe=True, keyframe_gray=np.zeros((4, 4), np.uint8),
                               T_world_cam=Pose(np.eye(3), self.p_true + self.e), t_s=t_s)


def _fly(errors, order_by_tick, config=None, t_end_s=20.0):
    locs = {f"d{k}": FakeLocalizer([5.0 * k, -5.0, 3.0], e) for k, e in enumerate(errors)}
    cons = MapConsensus(locs, config or ConsensusConfig(enabled=True, skip_first_s=0.0))
    applied_at = []
    for tick, t in enumerate(np.arange(0.0, t_end_s, 0.2)):
        for d in order_by_tick(tick, sorted(locs)):
            n = len(locs[d].shifts)
            cons.before_update(d, float(t))
            if len(locs[d].shifts) > n:
                applied_at.append(float(t))
            cons.after_update(d, locs[d].estimate(float(t)), float(t))
    return locs, cons, applied_at


def test_two_frames_meet_halfway_and_keep_their_mean():
    e0, e1 = np.array([0.0, 0.3, 0.0]), np.array([0.15, -0.29, 0.05])
    locs, cons, applied_at = _fly([e0, e1], lambda k, ids: ids)
    assert cons.n_observations >= 2
    assert np.linalg.norm(locs["d0"].e - locs["d1"].e) < 0.02  # the frames agree
    assert np.allclose(locs["d0"].e + locs["d1"].e, e0 + e1, atol=0.02)  # their mean is not observed: it stays
    # the first observation is made once a copy is at least lag_s old, its shifts take effect lag_s after it
    assert min(applied_at) >= 2.0 - 1e-9


def test_three_frames_go_to_their_common_mean():
    errors = [np.array([-0.06, 0.3, 0.0]), np.array([0.145, -0.288, 0.02]), np.array([0.172, 0.284, -0.03])]
    locs, cons, _ = _fly(errors, lambda k, ids: ids, t_end_s=40.0)
    mean = np.mean(errors, axis=0)
    for loc in locs.values():
        assert np.linalg.norm(loc.e - mean) < 0.03
    assert set(cons.health()["shift_m"]) == {"d0", "d1", "d2"}


def test_the_result_does_not_depend_on_which_drone_runs_first():
    errors = [np.array([0.0, 0.3, 0.0]), np.array([0.2, -0.3, 0.1]), np.array([-0.2, 0.1, 0.0])]
    a, _, _ = _fly(errors, lambda k, ids: ids)
    b, _, _ = _fly(errors, lambda k, ids: ids[::-1] if k % 2 else ids[1:] + ids[:1])
    for d in a:
        assert np.array_equal(a[d].e, b[d].e)


def test_an_offset_beyond_the_limit_is_refused():
    locs, cons, _ = _fly([np.zeros(3), np.array([0.0, 3.0, 0.0])], lambda k, ids: ids)
    assert cons.n_observations == 0 and cons.n_refused > 0
    assert not locs["d0"].shifts and not locs["d1"].shifts


def test_bad_configuration_is_a_clear_error():
    with pytest.raises(ConfigError):
        ConsensusConfig(observation_std_m=0.0)
    with pytest.raises(ConfigError):
        ConsensusConfig(lag_s=0.0)


def test_the_simulate_command_switches_it():
    import argparse

    from swarmscan.center.runner import CenterConfig
    from swarmscan.cli.simulate_cmd import add_flight_arguments, options_from_args

    p = argparse.ArgumentParser()
    add_flight_arguments(p)
    default = CenterConfig().consensus.enabled
    assert options_from_args(p.parse_args([])).center.consensus.enabled == default
    assert options_from_args(p.parse_args(["--consensus", "on"])).center.consensus.enabled
    assert not options_from_args(p.parse_args(["--consensus", "off"])).center.consensus.enabled
    with pytest.raises(SystemExit):
        p.parse_args(["--consensus", "maybe"])
