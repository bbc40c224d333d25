"""The control center on side facades: distance keeping, corner/roof-line trimming, geofence."""

import numpy as np
import pytest

from swarmscan.center.bounds_update import trim_path
from swarmscan.center.controller import FollowerConfig, WaypointFollower
from swarmscan.center.runner import _flight_volume
from swarmscan.geometry import Box3
from swarmscan.planning import PlanRequest, plan_mission

BUILDING = Box3.from_size((14.0, 10.0, 7.0))
D = 4.0


@pytest.fixture(scope="module")
def mission():
    return plan_mission(PlanRequest(BUILDING, 2, 1.5, D, overlap=0.4, battery_s=300.0, gap_m=1.0,
                                    takeoff_height_m=1.5, min_separation_m=2.0))


def _follower(plan, gain=1.0):
    w = plan.waypoints
    return WaypointFollower(np.array([x.position for x in w]), np.radians([x.yaw_deg for x in w]),
                            np.radians([x.pitch_deg for x in w]), [x.segment for x in w],
                            np.array([x.capture for x in w]), FollowerConfig(distance_gain=gain))


def _arrays(f):
    return f.positions, f.yaw_rad, f.pitch_rad, f.segments, f.capture


def test_side_rows_keep_distance_but_corner_views_do_not(mission):
    for plan, side, normal in ((mission.drones[0], "left", np.array([1.0, 0.0])),
                               (mission.drones[1], "right", np.array([-1.0, 0.0]))):
        f = _follower(plan)
        rows = [i for i, w in enumerate(plan.waypoints) if w.segment == side and w.capture and not w.bridge]
        corners = [i for i, w in enumerate(plan.waypoints) if w.segment == side and w.bridge]
        assert rows and len(corners) == 4
        assert all(f.keeps_distance(i) for i in rows)
        assert not any(f.keeps_distance(i) for i in corners)
        f.index = rows[0]
        p = f.positions[f.index]
        f.observe_wall_distance(D + 1.0, wanted_m=D, p_world_est=p)  # the wall is 1 m farther: move in
        np.testing.assert_allclose(f.target()[:2], p[:2] + normal, atol=1e-9)
        np.testing.assert_allclose(f.target(corners[0]), f.positions[corners[0]])  # corner views stay put
        f.index = corners[0]
        f.observe_wall_distance(D * 1.3, wanted_m=D, p_world_est=f.positions[corners[0]])
        assert f._offset_m[side] == pytest.approx(1.0)  # a diagonal reading does not feed the wall's offset
        front = next(i for i, w in enumerate(plan.waypoints) if w.segment == "front")
        np.testing.assert_allclose(f.target(front), f.positions[front])  # the front keeps its own offset


def test_corner_trim_moves_the_side_facade_in_with_the_wall(mission):
    d0, d1 = mission.drones
    f = _follower(d0)
    before = np.array([p for p, s in zip(f.positions, f.segments, strict=True) if s == "left"])
    t = trim_path(*_arrays(f), start=0, x_min=1.0, distance_m=D, rough_x_min=0.0, rough_x_max=14.0)
    left = np.array([p for p, s in zip(t.positions, t.segments, strict=True) if s == "left"])
    np.testing.assert_allclose(left[:, 0], before[:, 0] + 1.0)  # in with the wall, not cut to x_min
    assert t.capture.sum() == f.capture.sum()
    rows = [p for p, s, y in zip(t.positions, t.segments, t.yaw_rad, strict=True) if s == "left" and abs(y) < 1e-9]
    assert np.allclose(np.array(rows)[:, 0], 1.0 - D)  # the rows D from the detected wall
    t = trim_path(*_arrays(f), start=0, x_min=1.0, distance_m=D)  # without the rough bound: no nearer than D
    left = np.array([p for p, s in zip(t.positions, t.segments, strict=True) if s == "left"])
    assert left[:, 0].max() <= 1.0 - 0.5 * D + 1e-9 and np.isclose(left[:, 0].min(), 1.0 - D)
    g = _follower(d1)
    before = np.array([p for p, s in zip(g.positions, g.segments, strict=True) if s == "right"])
    t = trim_path(*_arrays(g), start=0, x_min=1.0, x_max=12.5, distance_m=D, rough_x_min=0.0, rough_x_max=14.0)
    right = np.array([p for p, s in zip(t.positions, t.segments, strict=True) if s == "right"])
    np.testing.assert_allclose(right[:, 0], before[:, 0] - 1.5)
    front = np.array([p for p, s in zip(t.positions, t.segments, strict=True) if s == "front"])
    assert front[:, 0].max() <= 12.5 + 1e-9


def test_roof_line_trim_drops_side_rows_above_it_but_keeps_the_way_round_the_corners(mission):
    d0 = mission.drones[0]
    f = _follower(d0)
    wall_view = np.array([f.keeps_distance(i) for i in range(len(f.positions))])
    roof_z = 5.0
    t = trim_path(*_arrays(f), start=0, roof_z=roof_z, row_step_m=mission.parameters.H_m, distance_m=D,
                  wall_view=wall_view)
    side = [(p, c) for p, s, c in zip(t.positions, t.segments, t.capture, strict=True) if s == "left"]
    assert max(p[2] for p, _ in side) <= roof_z + 1e-9
    # every non-row point of the side (legs round the corners, the corner views) survives, lowered
    n_other = sum(1 for i, s in enumerate(f.segments) if s == "left" and not (f.capture[i] and wall_view[i]))
    kept_other = [p for p, s, y in zip(t.positions, t.segments, t.yaw_rad, strict=True)
                  if s == "left" and not np.isclose(np.cos(y), 1.0)]
    assert len(kept_other) == n_other
    # no leg of the trimmed path comes closer than D to the building as it turned out (within the sampling)
    P = t.positions
    s = np.linspace(0.0, 1.0, 50)[:, None]
    pts = np.concatenate([a + s * (b - a) for a, b in zip(P[:-1], P[1:], strict=True)])
    lower = Box3(BUILDING.min, np.array([14.0, 10.0, roof_z]))
    assert lower.distance(pts).min() >= D - 1e-6


def test_geofence_covers_the_side_facade_flight(mission):
    for plan in mission.drones:
        vol = _flight_volume(plan, mission.building, D)
        assert vol.contains(plan.positions).all()
    v0 = _flight_volume(mission.drones[0], mission.building, D)
    assert not v0.contains(mission.drones[1].positions[mission.drones[1].positions[:, 0] > 8.0]).any()


def test_wall_distance_is_ignored_while_the_camera_still_turns_towards_the_wall(mission):
    plan = mission.drones[0]
    f = _follower(plan)
    first_row = next(i for i, w in enumerate(plan.waypoints) if w.segment == "left" and not w.bridge and w.capture)
    f.index = first_row
    p = f.positions[first_row]
    # coming from a corner view: the reading along the slanted view is long, not the wall's distance
    f.observe_wall_distance(D * 1.4, wanted_m=D, p_world_est=p, yaw_est_rad=np.radians(-40.0))
    assert f._offset_m["left"] == 0.0
    f.observe_wall_distance(D + 0.5, wanted_m=D, p_world_est=p, yaw_est_rad=np.radians(3.0))
    assert f._offset_m["left"] == pytest.approx(0.5)


def test_a_neighbouring_facade_seen_aslant_is_not_taken_for_the_wall():
    from types import SimpleNamespace

    from swarmscan.center.runner import MissionRunner
    from swarmscan.geometry import CameraIntrinsics, Pose
    from swarmscan.perception.wall_distance import WallDistanceConfig

    cam = CameraIntrinsics.from_fov(640, 480, np.radians(90.0), np.radians(70.0))
    runner = SimpleNamespace(online_map=None, ground_z_m=0.0, roof_clearance_m=0.15, distance_m=D,
                             wall_config=WallDistanceConfig(max_depth_m=12.0), wall_normal_tol_rad=np.radians(35.0),
                             rough_bounds=Box3(np.zeros(3), np.array([14.0, 10.0, 7.0])))
    runner._axis_meets_wall = lambda T, seg: MissionRunner._axis_meets_wall(runner, T, seg)
    rng = np.random.default_rng(0)
    T = Pose.from_yaw_pitch(np.array([-D, 10.0, 2.0]), 0.0, 0.0)  # on the left side, past the back corner
    left = np.stack([np.zeros(300), rng.uniform(8.0, 10.0, 300), rng.uniform(0.5, 4.0, 300)], 1)
    back = np.stack([rng.uniform(0.0, 6.0, 300), np.full(300, 10.0 - 2.5), rng.uniform(0.5, 4.0, 300)], 1)
    wall = SimpleNamespace(visible_points_world=left)
    aslant = SimpleNamespace(visible_points_world=back)
    assert MissionRunner.wall_distance(runner, T, cam, wall, None, "left") == pytest.approx(D, abs=0.05)
    assert MissionRunner.wall_distance(runner, T, cam, aslant, None, None) is not None  # read as a far wall ...
    assert MissionRunner.wall_distance(runner, T, cam, aslant, None, "left") is None  # ... unless its normal is checked
    # beyond the wall's end (a corner view's leg), balconies of the back facade seen end-on face the camera like
    # the wall does but lie farther: no reading while the optical axis misses the wall
    T_out = Pose.from_yaw_pitch(np.array([-D, 11.5, 2.0]), 0.0, 0.0)
    ends = SimpleNamespace(visible_points_world=np.stack([np.full(300, 2.5), rng.uniform(9.5, 13.5, 300),
                                                          rng.uniform(0.5, 4.0, 300)], 1))
    assert MissionRunner.wall_distance(runner, T_out, cam, ends, None, None) is not None
    assert MissionRunner.wall_distance(runner, T_out, cam, ends, None, "left") is None
