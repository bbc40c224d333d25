import numpy as np
import pytest
import trimesh
from baselines import VOOnly

from swarmscan.errors import InputDataError
from swarmscan.sim.rangefinder import SceneRays


def _errors(estimates, seq):
    return np.array([np.linalg.norm(e.T_world_cam.t - T.t) for e, T in zip(estimates, seq.T_world_cam_true,
                                                                            strict=True)])


def test_localizer_error_over_a_snake_segment(snake_sequence, localized):
    seq = snake_sequence
    loc, estimates, _ = localized
    path_m = float(np.linalg.norm(np.diff(seq.positions_true, axis=0), axis=1).sum())
    assert path_m > 30.0
    err = _errors(estimates, seq)
    mae, mx = float(err.mean()), float(err.max())
    print(f"localizer over {path_m:.1f} m: MAE {mae:.3f} m, max {mx:.3f} m")
    assert mae < 0.20 and mx < 0.50
    assert sum(e.status == "map" for e in estimates) > 0.9 * len(estimates)
    rot_err = [np.degrees(np.arccos(np.clip((np.trace(e.T_world_cam.R.T @ T.R) - 1) / 2, -1, 1)))
               for e, T in zip(estimates, seq.T_world_cam_true, strict=True)]
    assert np.mean(rot_err) < 0.7 and np.max(rot_err) < 2.5
    # the returned covariance is a real covariance and the velocity the real speed (1 m/s) when cruising
    assert all(np.all(np.linalg.eigvalsh(e.position_cov_m2) > 0) for e in estimates)
    speeds = [np.linalg.norm(e.velocity_world_mps) for e in estimates[20:45]]
    assert abs(np.median(speeds) - 1.0) < 0.1


def test_vo_plus_filter_beats_vo_alone(snake_sequence, localized):
    seq = snake_sequence
    _, estimates, _ = localized
    vo = VOOnly(seq.intrinsics, seq.T_world_cam_true[0])
    vo_err = np.array([np.linalg.norm(vo.update(f, tm).t - T.t)
                       for f, tm, T in zip(seq.frames, seq.telemetry, seq.T_world_cam_true, strict=True)])
    err = _errors(estimates, seq)
    print(f"VO alone: MAE {vo_err.mean():.3f} max {vo_err.max():.3f}; VO + filter + map: MAE {err.mean():.3f}")
    assert err.mean() < 0.85 * vo_err.mean()


def test_online_map_from_keyframes_is_on_the_facade_and_saved(tmp_path, localized):
    _, estimates, online_map = localized
    path = online_map.save_ply(tmp_path / "online_map.ply")
    cloud = trimesh.load(path)
    xyz = np.asarray(cloud.vertices)
    assert len(xyz) > 2000
    front = xyz[(xyz[:, 0] > 0.5) & (xyz[:, 0] < 11.5) & (xyz[:, 2] > 0.5) & (xyz[:, 2] < 5.5)]
    on_facade = (front[:, 1] > -1.15) & (front[:, 1] < 0.15)  # wall y = 0, pilasters, balconies 1 m out
    print(f"online map: {len(xyz)} points, {on_facade.mean():.1%} of the facade-box points on the facade")
    assert len(front) > 1000 and on_facade.mean() > 0.8


def test_recovers_from_tracking_loss(snake_sequence):
    """Four black frames (camera blocked) mid-row: the filter coasts on telemetry, then tracking resumes."""
    import dataclasses

    from swarmscan.perception.localizer import DroneLocalizer

    seq = snake_sequence
    loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0])
    blocked = range(70, 74)
    statuses, err = [], []
    for k, (f, tm, T) in enumerate(zip(seq.frames, seq.telemetry, seq.T_world_cam_true, strict=True)):
        if k in blocked:
            f = dataclasses.replace(f, image_rgb=np.zeros_like(f.image_rgb))
        est = loc.update(f, tm)
        statuses.append(est.status)
        err.append(np.linalg.norm(est.T_world_cam.t - T.t))
    err = np.array(err)
    assert "lost" in statuses[70:75]
    assert all(s == "map" for s in statuses[80:90])  # tracking against the map again within 2 s
    # ... by re-finding the older landmarks: the old map, not a new piece whose scale would be learnt afresh
    assert loc.flow_filter.n_new_maps == 0
    print(f"with a 0.8 s blackout: MAE {err.mean():.3f} m, max {err.max():.3f} m")
    assert err[70:80].max() < 0.4 and err.mean() < 0.25


def _localizer_after(seq, n_frames):
    """A localizer run over the first ``n_frames`` of ``seq``, and all of its inputs."""
    from swarmscan.perception.localizer import DroneLocalizer

    loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0])
    inputs = list(zip(seq.frames, seq.telemetry, strict=True))
    for f, tm in inputs[:n_frames]:
        loc.update(f, tm)
    return loc, inputs


def test_a_localizer_pickled_mid_flight_goes_on_exactly_as_the_original(snake_sequence):
    """What the replay bench (bench/bench_localizer_replay.py) rests on: the whole estimator state survives a
    pickle (OpenCV's detector is rebuilt from its config), so a snapshot fed the same inputs computes the same
    poses and landmarks as the localizer it was taken from."""
    import pickle

    loc, inputs = _localizer_after(snake_sequence, 40)
    copy = pickle.loads(pickle.dumps(loc))
    assert copy.landmarks.n == loc.landmarks.n > 0
    for f, tm in inputs[40:70]:
        a, b = loc.update(f, tm), copy.update(f, tm)
        assert np.array_equal(a.T_world_cam.t, b.T_world_cam.t) and np.array_equal(a.T_world_cam.R, b.T_world_cam.R)
        assert a.status == b.status and np.array_equal(a.new_points_world, b.new_points_world)
    assert copy.landmarks.n == loc.landmarks.n


def _bootstrap_depth_ratio(seq, config) -> float:
    """Median over the first triangulated tracks of estimated over true depth (the first map's scale)."""
    from swarmscan.perception.localizer import DroneLocalizer

    loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0], config)
    for k, (frame, tm) in enumerate(zip(seq.frames, seq.telemetry, strict=True)):
        est = loc.update(frame, tm)
        if len(est.track_px):
            px = np.round(est.track_px).astype(int)
            z_true = seq.depth_true[k][px[:, 1], px[:, 0]]
            ok = np.isfinite(z_true) & (z_true > 0) & (est.track_inv_depth > 1e-6)
            return float(np.median(1.0 / est.track_inv_depth[ok] / z_true[ok]))
    raise AssertionError("no landmark was triangulated")


def test_the_first_map_takes_its_rotation_from_the_essential_matrix_not_the_imu(small_world):
    """The first map's scale is the telemetry's over the bootstrap baseline only if the two views' relative
    rotation is right: the IMU's, off by tenths of a degree at a parallax of a few degrees, puts every depth off
    by per cents; the essential matrix's is right to hundredths."""
    import dataclasses

    from seqgen import TelemetryNoise, front_snake, make_sequence

    from swarmscan.perception.localizer import LocalizerConfig

    scn, _, renderer = small_world  # 4 m from the facade below: the scenario's D
    # the flow exact, the IMU's attitude noisy: only the rotation can put the first map off scale
    noise = dataclasses.replace(TelemetryNoise(), flow_scale_error=0.0, flow_noise_mps=0.01, attitude_noise_deg=0.6)
    worst_e, worst_imu = 0.0, 0.0
    for seed in (1, 2, 3):
        seq = make_sequence(renderer, scn.camera, front_snake(1.0, 5.0, 1.5, 1, 1.5, 4.0), np.pi / 2, 0.0,
                            speed_mps=1.0, fps=scn.frame_rate_hz, telemetry_hz=scn.sensors.telemetry_rate_hz,
                            noise=noise, seed=seed, keep_depth=True)
        r_e = _bootstrap_depth_ratio(seq, LocalizerConfig())
        r_imu = _bootstrap_depth_ratio(seq, LocalizerConfig(two_view_from_essential=False))
        print(f"seed {seed}: first map's depth / true depth {r_e:.4f} (essential matrix), {r_imu:.4f} (IMU)")
        worst_e, worst_imu = max(worst_e, abs(r_e - 1)), max(worst_imu, abs(r_imu - 1))
    assert worst_e < 0.02
    assert worst_e < 0.5 * worst_imu


def _bare_localizer(config=None):
    """A localizer that has seen no frame, its filter at the start (for the bookkeeping of its pose fusion)."""
    from swarmscan.geometry import CameraIntrinsics, Pose
    from swarmscan.perception.localizer import DroneLocalizer

    K = CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
    return DroneLocalizer(K, Pose.from_yaw_pitch(np.zeros(3), np.pi / 2, 0.0), config)


def test_an_anchor_moves_the_pose_by_the_drift_the_younger_map_can_have_gathered():
    """The filter's covariance is relative to the map it tracks (centimetres); relative to the older map an anchor
    re-finds it is as uncertain as the drift since the last anchor: after 20 m a 0.3 m anchor moves the pose
    nearly all the way, one right after it about half of the way, and a 1.5 m one is refused."""
    loc = _bare_localizer()
    p0 = loc.kf.position
    loc.path_m = 20.0  # 2 % of it: 0.4 m of drift allowed
    shift = loc._fuse_anchor(p0 + np.array([0.3, 0.0, 0.0]))
    assert shift is not None and 0.26 < shift[0] < 0.3 and abs(shift[1]) < 1e-9
    p1 = loc.kf.position
    shift2 = loc._fuse_anchor(p1 + np.array([0.1, 0.0, 0.0]))  # no distance since: the 5 cm floor
    assert shift2 is not None and 0.03 < shift2[0] < 0.07  # about half: the two anchors weigh alike
    assert loc._fuse_anchor(loc.kf.position + np.array([1.5, 0.0, 0.0])) is None
    assert loc.n_anchors == 2 and loc.n_anchors_refused == 1


def test_the_snake_rows_anchor_on_each_other_without_losing_the_map(localized):
    loc, _, _ = localized
    """Each row re-finds the one before; the anchors move the pose and the younger map together, so PnP on the
    tracked landmarks goes on agreeing with the filter (before, a refused anchor still moved the map, and PnP was
    then refused frame after frame)."""
    print(f"anchors {loc.n_anchors}, refused {loc.n_anchors_refused}; observations the filter refused "
          f"{loc.kf.n_rejected}")
    assert loc.n_anchors >= 10 and loc.n_anchors_refused <= 0.2 * loc.n_anchors
    assert loc.kf.n_rejected <= 10


def test_an_anchor_farther_than_the_drift_allowance_is_refused_even_inside_the_gate():
    """After 20 m the allowance is at its 0.3 m cap: 0.7 m is within the chi-square gate (2.3 sigma) but more than
    the allowance plus three anchor stds (0.6 m) — a wrong re-find or a wrong older map, as at seed 7's roof edge;
    0.55 m is still taken."""
    loc = _bare_localizer()
    loc.path_m = 20.0
    p0 = loc.kf.position
    assert loc._fuse_anchor(p0 + np.array([0.0, 0.7, 0.0])) is None
    assert loc.n_anchors_refused == 1 and np.allclose(loc.kf.position, p0)
    shift = loc._fuse_anchor(p0 + np.array([0.0, 0.55, 0.0]))
    assert shift is not None and shift[1] > 0.45


def test_landmarks_all_triangulated_since_the_gimbal_turned_are_a_new_piece_of_map():
    """Tracking can go on through the gimbal's turn from a facade to the roof, so no gap tells the scale filter
    that the landmarks it now tracks came from keyframes a rotation apart: the turn does. While a landmark from
    before the turn is still tracked it is the same map; the turn counts once."""
    from swarmscan.perception.localizer import LocalizerConfig

    for turn_deg, expected in ((20.0, 1), (0.0, 0)):
        loc = _bare_localizer(LocalizerConfig(new_map_turn_deg=turn_deg))
        t = 0.0
        for pitch_deg in np.linspace(0.0, -90.0, 19):  # 0.2 s apart, PnP all along on the facade's landmarks
            t += 0.2
            loc._note_gimbal_turn(np.radians(pitch_deg), t)
            loc._check_new_map(np.array([0.5, t - 0.1]), t)
        assert loc.flow_filter.n_new_maps == 0  # a landmark from before the turn is still in view
        for _ in range(3):  # now only landmarks triangulated after the turn
            t += 0.2
            loc._note_gimbal_turn(np.radians(-90.0), t)
            loc._check_new_map(np.array([t - 0.3, t - 0.1]), t)
        assert loc.flow_filter.n_new_maps == expected



def test_a_measured_map_scale_rescales_the_piece_of_map_being_tracked_about_the_camera():
    """A scale measured from outside (surveyed targets in view) rescales the current piece of map about the camera
    (the pose stays put), even when the filter believes its map right; the older piece stays, an implausible
    measurement is not taken."""
    from swarmscan.geometry import Pose

    loc = _bare_localizer()
    pts = np.array([[5.0, 5.0, 2.0], [6.0, 5.0, 3.0], [7.0, 5.0, 2.0]])
    for k, t in enumerate((1.0, 2.0, 30.0)):
        loc.landmarks.add(pts[k:k + 1], np.zeros((1, 3), np.uint8), np.zeros((1, 15, 15), np.uint8),
                          Pose.identity(), t)
    loc._check_new_map(np.array([1.0, 2.0]), 2.5)  # PnP on the first two
    loc._check_new_map(np.array([30.0]), 30.5)  # it resumes after a gap on the third: a new piece (5 % prior)
    pivot = np.array([6.0, 0.0, 2.0])
    assert loc.observe_map_scale(1.3, 0.01, pivot) is None
    b = loc.observe_map_scale(1.05, 0.01, pivot)
    assert b is not None and 1.045 < b < 1.05  # weighed: the measurement's 1 % against the new piece's 5 %
    assert np.allclose(loc.landmarks.xyz[:2], pts[:2])  # the older piece
    assert np.allclose(loc.landmarks.xyz[2], pivot + b * (pts[2] - pivot))
    assert abs(loc.flow_filter.map_scale_error) < 1e-9  # booked: the filter believes the map right again
    loc.flow_filter.P[1, 1] = 0.005 ** 2  # now sure of it to 0.5 %: a 5 % measurement is 4.5 sigma off
    b2 = loc.observe_map_scale(1.05, 0.01, pivot)
    assert b2 is not None and 1.005 < b2 < 1.015  # not gated out, weighed
    loc.landmarks.add(np.array([[8.0, 5.0, 2.0]]), np.zeros((1, 3), np.uint8), np.zeros((1, 15, 15), np.uint8),
                      Pose.identity(), 40.0)
    before = loc.landmarks.xyz[:4].copy()
    b3 = loc.observe_map_scale(1.05, 0.01, pivot, since_s=35.0)  # only the map near the camera: created since 35 s
    assert b3 is not None and np.allclose(loc.landmarks.xyz[:3], before[:3])
    assert np.allclose(loc.landmarks.xyz[3], pivot + b3 * (before[3] - pivot))


@pytest.fixture(scope="module")
def tall_facade():
    """The ``small`` scenario's textures on a 30 x 10 x 16 m building: room for a 20 m row and a 9 m climb."""
    import dataclasses

    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.scenario import load_scenario
    from swarmscan.sim.world import build_world

    scn = load_scenario("small")
    scn = dataclasses.replace(scn, world={**scn.world, "size_m": [30.0, 10.0, 16.0]})
    renderer = make_renderer(build_world(scn.world_config()))
    yield scn, renderer
    renderer.close()


def test_a_climb_before_the_first_row_gives_the_row_the_barometers_scale(tall_facade):
    """Flown from a hover, the first row takes the map's scale from the optical flow over the bootstrap's baseline
    (4 % off here) and its end is off by that share of the row; a 9 m climb and descent first, which the planner's
    ``scale_climb_m`` adds, lets the barometer fix the map's scale before the row. Four drones (flow 4 % long or
    short); on one of them (seed 3) the row's new landmarks still came out ~10 % deep (triangulated from keyframe
    pairs 0.6 m apart with poses a few centimetres off), so the test asks for a lower median, not for every drone."""
    import dataclasses

    from seqgen import TelemetryNoise, make_sequence

    from swarmscan.perception.localizer import DroneLocalizer

    scn, renderer = tall_facade
    D, z0, x0, x1 = 5.0, 2.0, 1.0, 21.0
    noise = dataclasses.replace(TelemetryNoise(), flow_scale_error=0.04)
    end_errors = {}
    for climb_m in (0.0, 9.0):
        path = [(x0, -D, z0)] + ([(x0, -D, z0 + climb_m), (x0, -D, z0)] if climb_m else []) + [(x1, -D, z0)]
        for seed in (1, 2, 3, 4):
            seq = make_sequence(renderer, scn.camera, np.array(path), np.pi / 2, 0.0, speed_mps=1.0,
                                fps=scn.frame_rate_hz, telemetry_hz=scn.sensors.telemetry_rate_hz, noise=noise,
                                seed=seed)
            loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0])
            for frame, tm in zip(seq.frames, seq.telemetry, strict=True):
                est = loc.update(frame, tm)
            end_errors[climb_m, seed] = float(np.linalg.norm(est.T_world_cam.t - seq.T_world_cam_true[-1].t))
    plain = np.array([end_errors[0.0, s] for s in (1, 2, 3, 4)])
    climbed = np.array([end_errors[9.0, s] for s in (1, 2, 3, 4)])
    print(f"row end error, m: from a hover {np.round(plain, 3)}, after a 9 m climb {np.round(climbed, 3)}")
    assert np.median(plain) > 0.4  # the flow's 4 % over the 20 m row, or most of it
    assert np.median(climbed) < 0.4 * np.median(plain)
    assert np.count_nonzero(climbed < plain) >= 3


def test_the_climbs_take_the_vertical_speed_when_asked_and_not_through_a_gap(tall_facade):
    """With ``scale.climb_vz_std_m`` the localizer integrates the reported vertical speed and the climb's window
    takes it with the barometer; a telemetry sample without one (NaN) leaves it out of the window it falls in,
    rather than integrating a speed that was not reported."""
    import dataclasses

    from seqgen import TelemetryNoise, make_sequence

    from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig
    from swarmscan.perception.scale import ScaleConfig

    scn, renderer = tall_facade
    path = np.array([(1.0, -5.0, 2.0), (1.0, -5.0, 8.0), (6.0, -5.0, 8.0)])
    seq = make_sequence(renderer, scn.camera, path, np.pi / 2, 0.0, speed_mps=1.0, fps=scn.frame_rate_hz,
                        telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(), seed=1)
    config = LocalizerConfig(scale=ScaleConfig(climb_vz_std_m=0.04))
    for gap in (False, True):
        loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0], config)
        for i, (frame, tm) in enumerate(zip(seq.frames, seq.telemetry, strict=True)):
            if gap and i == 15 and tm:  # mid-climb: one sample without a vertical speed
                v = np.array(tm[0].velocity_flu_mps, float)
                v[2] = np.nan
                tm = [dataclasses.replace(tm[0], velocity_flu_mps=v), *tm[1:]]
            loc.update(frame, tm)
        obs = loc.scale_observer
        assert obs.n_windows >= 1
        assert obs.n_vz_windows == (0 if gap else obs.n_windows)


def test_a_shifted_frame_goes_on_shifted(snake_sequence):
    """What the center's consensus rests on (``DroneLocalizer.shift_frame``): everything metric moves together,
    so the localizer goes on as it would have, displaced — no jump back towards the old frame from a landmark,
    a window or the barometer left behind."""
    import pickle

    loc, inputs = _localizer_after(snake_sequence, 40)
    shifted = pickle.loads(pickle.dumps(loc))
    d = np.array([0.3, -0.2, 0.1])
    shifted.shift_frame(d)
    assert np.allclose(shifted.landmarks.xyz[:loc.landmarks.n] - loc.landmarks.xyz[:loc.landmarks.n], d)
    # the barometer's z since the start moves with the frame (the consensus takes the shifts back out of it)
    assert loc.barometric_z_m() is not None
    assert shifted.barometric_z_m() - loc.barometric_z_m() == pytest.approx(d[2])
    diffs, statuses = [], []
    for f, tm in inputs[40:110]:
        a, b = loc.update(f, tm), shifted.update(f, tm)
        diffs.append(b.T_world_cam.t - a.T_world_cam.t)
        statuses.append(b.status)
    err = np.linalg.norm(np.array(diffs) - d, axis=1)
    assert err.max() < 0.03, err.max()
    assert statuses.count("map") > 0.8 * len(statuses)
    with pytest.raises(InputDataError):
        shifted.shift_frame(np.array([np.nan, 0.0, 0.0]))


def test_the_camera_is_located_in_another_drones_map(localized):
    """``DroneLocalizer.locate_in``: another drone's map (here this one's, displaced as a hand placement would
    displace it) searched in a keyframe's image gives the camera's centre in that map."""
    loc, estimates, _ = localized
    kf = [e for e in estimates[len(estimates) // 2:] if e.is_keyframe and e.keyframe_gray is not None][3]
    offset = np.array([0.35, -0.25, 0.1])
    other = loc.landmarks.subset(np.arange(loc.landmarks.n))
    other.xyz[:other.n] += offset
    found = loc.locate_in(other, kf.keyframe_gray, kf.T_world_cam, 40, np.radians(45))
    assert found is not None
    centre, n_inliers, n_found = found
    assert n_found >= n_inliers
    assert n_inliers >= 20
    assert np.linalg.norm(centre - kf.T_world_cam.t - offset) < 0.05


def test_two_fixes_far_apart_measure_the_flows_scale():
    """The flow reports 3 % too fast. A drone flying a 20 m row and back (net zero: nothing to learn) and then 25 m
    on sees fixes at its ends: the first pair closer than the baseline measures nothing, the far one measures the
    flow's scale to about its 0.6 % error, whatever the drone's own estimate (the fixes are absolute; here it is
    1 m off), and the filter's flow scale moves to it from its 1.0 prior."""
    from swarmscan.drones.messages import Telemetry

    loc = _bare_localizer()
    yaw0 = float(loc._yaw0)
    rng = np.random.default_rng(3)
    t, p = 0.0, np.array([0.0, 0.0])
    fixes = []

    def fly(v_world: np.ndarray, seconds: float) -> None:
        nonlocal t, p
        c, s = np.cos(yaw0), np.sin(yaw0)
        v_flu = np.array([c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1], 0.0])
        batch = []
        for _ in range(int(round(seconds * 20))):
            t += 0.05
            p = p + v_world * 0.05
            batch.append(Telemetry("d0", t, np.array([0.0, 0.0, yaw0]), 5.0,
                                   1.03 * v_flu + 0.05 * rng.standard_normal(3) * [1, 1, 0], 1.0))
        loc._apply_telemetry(batch)

    fixes.append(loc.calibrate_flow_on_fix(np.r_[p + 0.03, 5.0], t))  # the reference
    fly(np.array([1.0, 0.0]), 20.0)
    fly(np.array([-1.0, 0.0]), 20.0)
    fixes.append(loc.calibrate_flow_on_fix(np.r_[p - 0.03, 5.0], t))  # back where it started: too close
    fly(np.array([0.0, 1.0]), 25.0)
    loc.shift_frame(np.array([1.0, 0.0, 0.0]))  # the drone's own frame is off: nothing to do with the fixes
    before = loc.flow_filter.flow_scale
    fixes.append(loc.calibrate_flow_on_fix(np.r_[p + [-0.02, 0.04], 5.0], t))  # 25 m on
    assert fixes == [None, None, True]
    assert before == 1.0 and abs(loc.flow_filter.flow_scale - 1.03) < 0.01
    assert loc.flow_filter.n_flow_fixes == 1 and loc.health()["flow_scale_fixes"] == 1
    with pytest.raises(InputDataError):
        loc.calibrate_flow_on_fix(np.array([np.nan, 0.0, 5.0]), t)


def test_the_window_adjustment_runs_on_the_rendered_snake_within_the_localizers_bounds(snake_sequence, localized):
    """``local_ba`` on the rendered snake: every keyframe once the window is full is adjusted, none refused, and the
    error stays within the localizer's bounds. It does not help here (MAE 0.086 against 0.068 m without; with the
    orientations free 0.073, soft-L1 0.079, three fixed keyframes 0.080, twelve in the window 0.089, the filter
    left where it is 0.097): the snake's error is not a scale drift along long rows."""
    import dataclasses

    from swarmscan.perception.local_ba import LocalBAConfig
    from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig

    seq = snake_sequence
    loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0],
                         dataclasses.replace(LocalizerConfig(), local_ba=LocalBAConfig(enabled=True)))
    estimates = [loc.update(f, tm) for f, tm in zip(seq.frames, seq.telemetry, strict=True)]
    err, err_default = _errors(estimates, seq), _errors(localized[1], seq)
    h = loc.health()
    print(f"window adjustments {h['window_adjustments']} ({h['window_adjustments_refused']} refused) over "
          f"{loc.vo.n_keyframes} keyframes: MAE {err.mean():.3f} m (max {err.max():.3f}) against "
          f"{err_default.mean():.3f} m (max {err_default.max():.3f}) without")
    assert h["window_adjustments"] >= 0.5 * loc.vo.n_keyframes and h["window_adjustments_refused"] <= 2
    assert err.mean() < 0.20 and err.max() < 0.50


def test_a_run_of_refused_pnp_positions_is_counted_and_timed_for_the_metrics():
    """A map the filter disagrees with is gated out frame after frame (the drone flies on the flow meanwhile):
    health() says how often and for how long at most, the one thing that tells such a stretch from the outside."""
    loc = _bare_localizer()
    p0 = loc.kf.position
    for k, t in enumerate((10.0, 10.2, 10.4, 10.6)):
        loc._t_s = t
        loc._fuse_pnp(loc.R_world_cam, p0 + np.array([2.0, 0.0, 0.0]), 0.03)
        assert loc.n_pnp_refused == k + 1
    loc._t_s = 10.8
    loc._fuse_pnp(loc.R_world_cam, loc.kf.position, 0.03)  # agrees: taken, the run ends
    loc._t_s = 11.0
    loc._fuse_pnp(loc.R_world_cam, p0 + np.array([2.0, 0.0, 0.0]), 0.03)
    h = loc.health()
    assert h["pnp_refused"] == 5 and h["longest_pnp_refusal_s"] == pytest.approx(0.6)


def test_a_piece_of_map_refused_for_long_is_let_go_and_a_new_one_built_on_the_filter(snake_sequence):
    """The tracked landmarks moved 1 m (a piece of map gone wrong, as over the roof): the filter refuses PnP on
    them every frame. By default the piece goes on being extended in its own frame and stays refused; with
    ``drop_refused_map_after_s`` the tracks let go of it after that long, the next keyframe builds a new piece on
    the filter's pose, and PnP on that piece is taken again."""
    import dataclasses
    import pickle

    loc, inputs = _localizer_after(snake_sequence, 40)
    loc.landmarks.xyz[:loc.landmarks.n] += np.array([1.0, 0.0, 0.0])
    runs = {}
    for limit in (0.0, 2.0):
        copy = pickle.loads(pickle.dumps(loc))
        copy.config = dataclasses.replace(copy.config, drop_refused_map_after_s=limit)
        refused, err = [], []
        for (f, tm), T in zip(inputs[40:110], snake_sequence.T_world_cam_true[40:110], strict=True):
            n = copy.n_pnp_refused
            est = copy.update(f, tm)
            refused.append(copy.n_pnp_refused > n)
            err.append(float(np.linalg.norm(est.T_world_cam.t - T.t)))
        runs[limit] = (copy, np.array(refused), np.array(err))
    off, on = runs[0.0], runs[2.0]
    assert off[0].n_maps_dropped == 0 and on[0].n_maps_dropped >= 1
    print(f"refused frames of the last 7 s: kept {off[1][35:].sum()}, let go {on[1][35:].sum()}; "
          f"max error {off[2].max():.2f} / {on[2].max():.2f} m")
    assert off[1][35:].mean() > 0.8  # the moved piece, extended in its own frame, is refused to the end
    assert on[1][35:].mean() < 0.2  # the new piece, on the filter, is taken
    assert on[2].max() < 0.5
    assert on[0].health()["maps_dropped"] == on[0].n_maps_dropped


@pytest.fixture(scope="module")
def roof_sequence(small_world):
    """Two 10 m rows over the small building's roof, 4 m above it, the camera straight down, 1 m/s."""
    from seqgen import TelemetryNoise, make_sequence

    scn, world, renderer = small_world
    top = scn.world_config().size_m[2]
    wp = np.array([(1.0, 2.5, top + 4.0), (11.0, 2.5, top + 4.0), (11.0, 5.5, top + 4.0), (1.0, 5.5, top + 4.0)])
    return make_sequence(renderer, scn.camera, wp, np.pi / 2, -np.pi / 2, speed_mps=1.0, fps=scn.frame_rate_hz,
                         telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(), seed=5,
                         range_rays=SceneRays(world))


def test_pnp_left_out_while_looking_down_flies_the_roof_on_the_flow(roof_sequence):
    """With ``pnp_off_within_nadir_deg`` the tracked landmarks' PnP is never fused while the camera looks down
    (the filter on the flow, the barometer and the heading), the map still built from the filter's poses.
    Rendered: MAE 0.125 m on the map, 0.227 m on the flow (max 0.21 / 0.37 m)."""
    from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig

    seq = roof_sequence
    runs = {}
    for deg in (0.0, 20.0):
        loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0], LocalizerConfig(pnp_off_within_nadir_deg=deg))
        ests = [loc.update(f, tm) for f, tm in zip(seq.frames, seq.telemetry, strict=True)]
        err = np.array([np.linalg.norm(e.T_world_cam.t - T.t) for e, T in zip(ests, seq.T_world_cam_true,
                                                                              strict=True)])
        runs[deg] = (loc, ests, err)
        print(f"pnp_off_within_nadir_deg={deg}: MAE {err.mean():.3f} m, max {err.max():.3f} m, landmarks "
              f"{loc.landmarks.n}, PnP refused {loc.n_pnp_refused}")
    on_map = sum(e.status == "map" and not e.is_keyframe for e in runs[0.0][1])
    assert on_map > 0.5 * len(seq.frames)  # by default the roof is flown on its map
    loc, ests, err = runs[20.0]
    assert not any(e.status == "map" and not e.is_keyframe for e in ests)  # only a keyframe's anchor, if any
    assert loc.n_pnp_refused == 0 and loc.landmarks.n > 0
    assert err.max() < 0.5  # 25 m on the flow from the true start, its scale not learnt yet
    # where the roof's map is good, as on this short clean stretch, PnP on it is the better: the option is for the
    # flights' roofs, whose maps are not
    assert runs[0.0][2].mean() < err.mean()


def test_the_rangefinder_over_the_roof_gives_the_roof_map_its_scale(roof_sequence):
    """Looking down on the roof, the rangefinder's height over the map's below the camera is the scale of the map
    in view: the roof's map, whose scale came from a flow 3 % off, is brought to the rangefinder's (its offset
    2 cm in 4 m)."""
    from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig
    from swarmscan.perception.range_scale import RangeScaleConfig

    seq = roof_sequence
    runs = {}
    for on in (False, True):
        loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0],
                             LocalizerConfig(range_scale=RangeScaleConfig(enabled=on)))
        ests = [loc.update(f, tm) for f, tm in zip(seq.frames, seq.telemetry, strict=True)]
        err = _errors(ests, seq)
        runs[on] = (loc, err)
        print(f"range_scale {on}: MAE {err.mean():.3f} m, max {err.max():.3f} m, last 10 s {err[-50:].mean():.3f} m, "
              f"flow scale {loc.flow_scale:.4f}, windows {loc.range_scale.n_windows} "
              f"(taken {loc.n_range_windows_taken}, broken {loc.range_scale.n_broken})")
    off, on = runs[False], runs[True]
    assert off[0].range_scale.n_windows == 0 and on[0].n_range_windows_taken >= 1
    assert on[0].health()["range_scale_taken"] == on[0].n_range_windows_taken
    # rendered: MAE 0.125 -> 0.101 m, max 0.211 -> 0.130 m
    assert on[1].mean() < 0.9 * off[1].mean() and on[1].max() < 0.7 * off[1].max()


def test_a_roof_map_far_off_scale_is_rescaled_whole_and_the_rangefinder_refutes_anchors_on_one(small_world):
    """A flow 10 % off gives the roof's first piece of map its error (no climb to learn it from): the rangefinder's
    windows rescale the whole piece about where it began, in one correction, and the filter, following it, with
    it. An anchor on landmarks whose height below the camera the range contradicts is refused."""
    from seqgen import TelemetryNoise, make_sequence

    from swarmscan.geometry import Pose
    from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig
    from swarmscan.perception.range_scale import RangeScaleConfig

    scn, world, renderer = small_world
    top = scn.world_config().size_m[2]
    wp = np.array([(1.0, 2.5, top + 4.0), (11.0, 2.5, top + 4.0)])
    seq = make_sequence(renderer, scn.camera, wp, np.pi / 2, -np.pi / 2, speed_mps=1.0, fps=scn.frame_rate_hz,
                        telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(flow_scale_error=0.1),
                        seed=5, range_rays=SceneRays(world))
    runs = {}
    for on in (False, True):
        loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0],
                             LocalizerConfig(range_scale=RangeScaleConfig(enabled=on)))
        ests = [loc.update(f, tm) for f, tm in zip(seq.frames, seq.telemetry, strict=True)]
        runs[on] = (loc, _errors(ests, seq))
        print(f"range_scale {on}: MAE {runs[on][1].mean():.3f} m, last 2 s {runs[on][1][-10:].mean():.3f} m, "
              f"pieces rescaled {loc.n_range_rescales}, correction {loc.flow_filter.total_correction:.4f}")
    err_off, (on, err_on) = runs[False][1], runs[True]
    assert on.n_range_rescales >= 1 and on.health()["range_rescales"] == on.n_range_rescales
    assert abs(on.flow_filter.total_correction - 1.0) > 0.05  # one large correction, not 2 % steps
    assert err_on[-10:].mean() < 0.5 * err_off[-10:].mean()
    # the anchor check: landmarks 4 m below in the map while the range says 4.6 m
    on._frame_ranges_m = [4.6, 4.61, 4.59]
    rng = np.random.default_rng(0)
    below = np.column_stack([rng.uniform(-3, 3, (60, 2)), np.full(60, 6.0)])
    R_down = Pose.from_yaw_pitch(np.zeros(3), np.pi / 2, -np.pi / 2).R
    assert on._range_refutes(np.array([0.0, 0.0, 10.0]), below, R_down)
    assert not on._range_refutes(np.array([0.0, 0.0, 10.6]), below, R_down)
