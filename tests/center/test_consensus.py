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
from swarmscan.perception.targets import MapScaleMeasurement, TargetConfig, TargetFix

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

    baro_drift_m = 0.0  # the barometer's drift since the start (its height is the truth plus this)

    def barometric_z_m(self):
        # as the real localizer's: the barometer's z in the drone's frame, its start offset moved with the shifts
        return self.p_true[2] + self.baro_drift_m + float(sum(s[2] for s in self.shifts))

    def shift_frame(self, d):
        self.e = self.e + d
        self.landmarks.xyz[:self.landmarks.n] += d
        self.shifts.append(np.asarray(d))

    def locate_in(self, other, gray, T, radius_px, max_view):
        return self.p_true + (other.xyz[0] - _LANDMARK_TRUE), 30, 30

    def estimate(self, t_s):
        return SimpleNamespace(is_keyframe=True, keyframe_gray=np.zeros((4, 4), np.uint8),
                               T_world_cam=Pose(np.eye(3), self.p_true + self.e), t_s=t_s)


class FakeTargets:
    """Stands in for the surveyed targets' locator: a drone whose true x is below ``seen_below_x_m`` sees them and
    is given its true camera centre (what a sighting measures, to its few centimetres)."""

    def __init__(self, locs, seen_below_x_m=2.5):
        self.locs = locs
        self.seen_below_x_m = seen_below_x_m

    def locate(self, gray, T_guess):
        for loc in self.locs.values():
            if np.allclose(T_guess.t, loc.p_true + loc.e) and loc.p_true[0] < self.seen_below_x_m:
                return TargetFix(Pose(np.eye(3), loc.p_true.copy()), (0, 1), 0.3)
        return None


    def map_scale(self, fix, T_map, points, px):
        return MapScaleMeasurement(1.04, 0.01, len(points))


class ScaledFakeLocalizer(FakeLocalizer):
    """One whose map's scale the targets can measure: it records what it is told."""

    def __init__(self, p_true, e):
        super().__init__(p_true, e)
        self.scales = []

    def observe_map_scale(self, ratio, rel_std, pivot, since_s=None):
        self.scales.append((ratio, rel_std, np.asarray(pivot).copy()))
        return ratio

    def estimate(self, t_s):
        est = super().estimate(t_s)
        est.visible_points_world, est.visible_points_px = np.zeros((20, 3)), np.zeros((20, 2))
        return est


def _fly(errors, order_by_tick, config=None, t_end_s=20.0, targets=False, localizer=FakeLocalizer):
    locs = {f"d{k}": localizer([5.0 * k, -5.0, 3.0], e) for k, e in enumerate(errors)}
    cons = MapConsensus(locs, config or ConsensusConfig(enabled=True, skip_first_s=0.0),
                        FakeTargets(locs) if targets else None)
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


class OnceWrongLocalizer(FakeLocalizer):
    """One of its searches of another's map goes wrong (a bad match on a low-texture roof): 1.4 m off."""

    searches = 0
    wrong_search = 1

    def locate_in(self, other, gray, T, radius_px, max_view):
        centre, n, m = super().locate_in(other, gray, T, radius_px, max_view)
        self.searches += 1
        return (centre + [-1.2, 0.7, 0.0] if self.searches == self.wrong_search else centre), n, m


class LaterWrongLocalizer(OnceWrongLocalizer):
    wrong_search = 3


@pytest.mark.parametrize("localizer", [OnceWrongLocalizer, LaterWrongLocalizer])
def test_a_map_observation_is_taken_only_once_a_later_one_of_the_pair_agrees(localizer):
    e0, e1 = np.array([0.0, 0.3, 0.0]), np.array([0.15, -0.29, 0.05])
    locs, cons, _ = _fly([e0, e1], lambda k, ids: ids, localizer=localizer)
    assert cons.health()["unconfirmed"] >= 1 and cons.n_observations >= 2
    assert np.linalg.norm(locs["d0"].e - locs["d1"].e) < 0.02
    assert np.allclose(locs["d0"].e + locs["d1"].e, e0 + e1, atol=0.02)  # the wrong one moved nothing
    for d in locs:
        assert max(np.linalg.norm(s) for s in locs[d].shifts) < 0.35
    # taken at once, as before, it pulls both frames by half a metre
    locs, cons, _ = _fly([e0, e1], lambda k, ids: ids, localizer=OnceWrongLocalizer,
                         config=ConsensusConfig(enabled=True, skip_first_s=0.0, confirm_map_observations=False))
    assert max(np.linalg.norm(s) for s in locs["d0"].shifts) > 0.45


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


def test_a_drone_that_sees_the_targets_takes_its_frame_to_the_world_and_the_others_follow():
    e0, e1 = np.array([0.25, -0.3, 0.05]), np.array([-0.2, 0.35, -0.05])
    locs, cons, _ = _fly([e0, e1], lambda k, ids: ids, targets=True, t_end_s=30.0)
    assert cons.n_target_observations >= 5 and cons.n_observations >= 2
    # d0 (at x = 0) sees the targets; d1 only d0's map: both end in the world frame itself, not at their mean
    assert np.linalg.norm(locs["d0"].e) < 0.03
    assert np.linalg.norm(locs["d1"].e) < 0.05
    h = cons.health()
    assert h["target_observations"] == cons.n_target_observations and h["target_refused"] == 0


def test_the_sightings_and_the_shifts_taken_are_kept_for_after_the_flight():
    e0, e1 = np.array([0.25, -0.3, 0.05]), np.array([-0.2, 0.35, -0.05])
    locs, cons, _ = _fly([e0, e1], lambda k, ids: ids, targets=True, t_end_s=30.0)
    rec = cons.corrections()
    seen = rec["d0"].target_sightings
    assert len(seen) >= cons.n_target_observations and not rec["d1"].target_sightings  # d1 never sees them
    first = seen[0]  # where the targets put the camera, and where the drone thought it was, placement and all
    assert np.allclose(first.position_world_m, locs["d0"].p_true) and np.allclose(first.estimate_world_m,
                                                                                  locs["d0"].p_true + e0)
    for d, e in (("d0", e0), ("d1", e1)):  # each shift as its localizer took it: together its whole correction
        shifts = rec[d].frame_shifts
        assert len(shifts) == len(locs[d].shifts) > 0
        assert np.allclose(sum(s for _, s in shifts), locs[d].e - e)
        assert all(t1 >= t0 for (t0, _), (t1, _) in zip(shifts, shifts[1:], strict=False))


def test_one_drone_alone_is_corrected_by_the_targets():
    e0 = np.array([0.4, 0.2, -0.1])
    locs, cons, _ = _fly([e0], lambda k, ids: ids, targets=True)
    assert cons.n_observations == 0 and cons.n_target_observations > 0
    assert np.linalg.norm(locs["d0"].e) < 0.03


def test_a_sighting_also_tells_the_drone_its_maps_scale_about_its_camera():
    e0 = np.array([0.4, 0.2, -0.1])
    on = ConsensusConfig(enabled=True, skip_first_s=0.0, targets=TargetConfig(observe_map_scale=True))
    locs, cons, _ = _fly([e0], lambda k, ids: ids, on, targets=True, localizer=ScaledFakeLocalizer)
    told = locs["d0"].scales
    assert len(told) >= cons.n_target_observations > 0  # the last sightings may still wait in the queue
    assert cons.health()["target_scale_fixes"] == len(told)
    assert told[0][:2] == (1.04, 0.01) and np.allclose(told[0][2], [0.0, -5.0, 3.0] + e0)  # its estimate then
    off = ConsensusConfig(enabled=True, skip_first_s=0.0, targets=TargetConfig(observe_map_scale=False))
    locs, cons, _ = _fly([e0], lambda k, ids: ids, off, targets=True, localizer=ScaledFakeLocalizer)
    assert cons.n_target_observations > 0 and locs["d0"].scales == []


@pytest.mark.parametrize("baro_drift_m", [0.0, 0.12])
def test_the_barometer_pulls_a_drifted_height_back_to_within_its_own_drift(baro_drift_m):
    FakeLocalizer.baro_drift_m = baro_drift_m
    try:
        cfg = ConsensusConfig(height_reference=True, height_every_s=10.0, height_drift_m_per_sqrt_s=0.04)
        on, cons, _ = _fly([np.array([0.0, 0.0, 0.8])], lambda k, ids: ids, config=cfg, t_end_s=300.0)
        off, _, _ = _fly([np.array([0.0, 0.0, 0.8])], lambda k, ids: ids, config=ConsensusConfig(), t_end_s=300.0)
    finally:
        FakeLocalizer.baro_drift_m = 0.0
    assert cons.health()["height_observations"] >= 20
    assert abs(on["d0"].e[2] - baro_drift_m) < 0.08 and np.allclose(on["d0"].e[:2], 0.0)
    assert off["d0"].e[2] == 0.8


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
    assert options_from_args(p.parse_args([])).use_targets
    assert not options_from_args(p.parse_args(["--targets", "off"])).use_targets
