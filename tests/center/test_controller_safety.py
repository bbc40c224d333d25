import numpy as np
import pytest

from swarmscan.center.bounds_update import path_length_m, trim_path
from swarmscan.center.controller import FollowerConfig, WaypointFollower, world_to_flu
from swarmscan.center.safety import SafetyConfig, SafetyMonitor
from swarmscan.geometry import Box3


def _row_path():
    # two facade rows at y=-5 (front, yaw +90 deg), 0..10 m along x, 1 m apart, then a roof point
    xs = np.arange(0.0, 10.5, 1.0)
    row1 = np.stack([xs, np.full_like(xs, -5.0), np.full_like(xs, 1.0)], 1)
    row2 = np.stack([xs[::-1], np.full_like(xs, -5.0), np.full_like(xs, 2.0)], 1)
    roof = np.array([[0.0, 0.0, 9.0]])
    P = np.vstack([row1, row2, roof])
    segs = ["front"] * (len(row1) + len(row2)) + ["roof"]
    yaw = np.where(np.array(segs) == "front", np.pi / 2, 0.0)
    return P, yaw, np.zeros(len(P)), segs, np.ones(len(P), bool)


def test_follower_flies_a_point_mass_through_all_waypoints():
    P, yaw, pitch, segs, cap = _row_path()
    f = WaypointFollower(P, yaw, pitch, segs, cap, FollowerConfig(speed_mps=2.0))
    p, heading, dt = P[0] + [0.05, 0.0, 0.0], np.pi / 2, 0.05
    reached_all = []
    for _ in range(5000):
        cmd, reached = f.update(p, heading)
        reached_all += reached
        if cmd.done:
            break
        c, s = np.cos(heading), np.sin(heading)
        v = np.array([c * cmd.v_flu_mps[0] - s * cmd.v_flu_mps[1], s * cmd.v_flu_mps[0] + c * cmd.v_flu_mps[1],
                      cmd.v_flu_mps[2]])
        assert np.linalg.norm(v) <= 2.0 + 1e-9
        p = p + v * dt
        heading += cmd.yaw_rate_radps * dt
    assert f.done and reached_all == list(range(len(P)))


def test_world_to_flu_forward_when_facing_plus_y():
    np.testing.assert_allclose(world_to_flu(np.array([0.0, 1.0, 0.5]), np.pi / 2), [1.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(world_to_flu(np.array([1.0, 0.0, 0.0]), np.pi / 2), [0.0, -1.0, 0.0], atol=1e-12)


def test_distance_keeping_moves_target_towards_a_far_wall():
    P, yaw, pitch, segs, cap = _row_path()
    f = WaypointFollower(P, yaw, pitch, segs, cap, FollowerConfig(distance_gain=1.0))
    f.observe_wall_distance(6.0, wanted_m=5.0, p_world_est=P[0])  # wall 1 m too far -> move +y by 1 m
    np.testing.assert_allclose(f.target(), P[0] + [0.0, 1.0, 0.0], atol=1e-12)
    f.observe_wall_distance(None, wanted_m=5.0, p_world_est=P[0])
    np.testing.assert_allclose(f.target(), P[0] + [0.0, 1.0, 0.0], atol=1e-12)
    # measured again from where the drone got to: the target does not move on (no wind-up)
    for _ in range(20):
        f.observe_wall_distance(5.0, wanted_m=5.0, p_world_est=P[0] + [0.0, 1.0, 0.0])
    np.testing.assert_allclose(f.target(), P[0] + [0.0, 1.0, 0.0], atol=1e-9)


def test_distance_keeping_never_moves_the_target_in_by_most_of_the_distance():
    """At D = 3 m a reading 2.5 m too far moves the target in by 1.2 m (0.4 D), not the 2 m absolute cap; at
    D = 5 m the 2 m cap holds; backing off from a wall 2 m closer than planned is not limited by the fraction."""
    P, yaw, pitch, segs, cap = _row_path()
    f = WaypointFollower(P, yaw, pitch, segs, cap, FollowerConfig(distance_gain=1.0))
    f.observe_wall_distance(5.5, wanted_m=3.0, p_world_est=P[0])
    assert f.distance_offset_m == pytest.approx(1.2)
    f.observe_wall_distance(8.0, wanted_m=5.0, p_world_est=P[0])
    assert f.distance_offset_m == pytest.approx(2.0)
    f.observe_wall_distance(1.0, wanted_m=3.0, p_world_est=P[0])
    assert f.distance_offset_m == pytest.approx(-2.0)


def test_the_front_correction_does_not_carry_over_to_the_back():
    P, yaw, pitch, segs, cap = _row_path()
    back = np.array([[10.0, 15.0, 2.0], [0.0, 15.0, 2.0]])  # the back facade, looking -y
    P = np.vstack([P, back])
    segs = segs + ["back", "back"]
    yaw = np.concatenate([yaw, [-np.pi / 2, -np.pi / 2]])
    f = WaypointFollower(P, yaw, np.zeros(len(P)), segs, np.ones(len(P), bool), FollowerConfig(distance_gain=1.0))
    f.observe_wall_distance(6.5, wanted_m=5.0, p_world_est=P[0])  # front wall 1.5 m farther than planned
    assert f.distance_offset_m == pytest.approx(1.5)
    f.index = len(P) - 2  # on the back facade now
    assert f.distance_offset_m == 0.0
    np.testing.assert_allclose(f.target(), back[0], atol=1e-12)
    f.observe_wall_distance(4.0, wanted_m=5.0, p_world_est=back[0])  # back wall 1 m too close: back off (+y)
    np.testing.assert_allclose(f.target(), back[0] + [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(f.target(0), P[0] + [0.0, 1.5, 0.0], atol=1e-12)  # the front keeps its own


def test_trim_shortens_path_when_building_is_smaller():
    P, yaw, pitch, segs, cap = _row_path()
    t = trim_path(P, yaw, pitch, segs, cap, start=0, x_max=6.0, roof_z=1.2, row_step_m=1.0, distance_m=5.0)
    assert t.positions[:, 0].max() <= 6.0
    assert not any((s == "front" and p[2] > 1.7) for s, p in zip(t.segments, t.positions, strict=True))
    assert t.positions[-1, 2] == 1.2 + 5.0
    assert path_length_m(t.positions) < path_length_m(P)
    assert t.capture.sum() >= 1


def test_safety_holds_lower_priority_drone_and_returns_on_low_battery():
    vols = {"d0": Box3([-10, -10, 0], [5, 10, 20]), "d1": Box3([6, -10, 0], [20, 10, 20])}
    mon = SafetyMonitor(vols, SafetyConfig(min_separation_m=2.0), priority=["d0", "d1"])
    mon.update_position("d0", [4.5, -5, 3])
    mon.update_position("d1", [6.0, -5, 3])
    assert mon.judge("d0", 0.9, False).action == "go"
    assert mon.judge("d1", 0.9, False).action == "hold"
    assert mon.judge("d1", 0.05, False).action == "return"
    mon.update_position("d1", [30.0, -5, 3])
    assert mon.judge("d1", 0.9, False).action == "geofence"
    assert mon.min_separation_m() > 20
