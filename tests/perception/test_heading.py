"""Absolute heading from the walls: the wall-line fit, the IMU bias filter, and the localizer with a misplaced yaw."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.geometry import Pose, camera_yaw_rad, wrap_angle
from swarmscan.perception.heading import HeadingConfig, YawBiasFilter, wall_heading_error
from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig


def _wall_points(rng, angle_deg: float, n: int = 150, length_m: float = 6.0, noise_m: float = 0.02) -> np.ndarray:
    """Landmarks on a front wall (along x) turned by ``angle_deg`` in the map, with pilasters and ground clutter."""
    a = math.radians(angle_deg)
    s = rng.uniform(-length_m / 2, length_m / 2, n)
    off = rng.normal(0.0, noise_m, n)
    pil = rng.random(n) < 0.15  # pilaster fronts 30 cm proud of the wall
    off[pil] -= 0.3
    xy = np.c_[s * math.cos(a) - off * math.sin(a), s * math.sin(a) + off * math.cos(a)] + [10.0, 0.0]
    z = rng.uniform(0.0, 4.0, n)
    ground = np.c_[rng.uniform(7, 13, 30), rng.uniform(-4, -0.5, 30), np.zeros(30)]
    return np.vstack([np.c_[xy, z], ground])


@pytest.mark.parametrize("angle_deg", [-4.0, 0.0, 2.5, 90.0 + 3.0, 180.0 - 1.5])
def test_wall_heading_error_recovers_the_map_rotation(angle_deg):
    rng = np.random.default_rng(1)
    fix = wall_heading_error(_wall_points(rng, angle_deg), HeadingConfig())
    assert fix is not None
    expected = (angle_deg + 45.0) % 90.0 - 45.0  # walls are along x or y: the error is modulo 90 degrees
    assert abs(math.degrees(fix.error_rad) - expected) < 0.15
    assert fix.extent_m > 4.0 and fix.n_inliers > 100


def test_no_wall_fix_from_a_roof_or_from_too_little():
    rng = np.random.default_rng(2)
    cfg = HeadingConfig()
    roof = np.c_[rng.uniform(0, 6, 200), rng.uniform(0, 4, 200), np.full(200, 10.0)]
    assert wall_heading_error(roof, cfg) is None
    assert wall_heading_error(_wall_points(rng, 1.0, n=15)[:15], cfg) is None
    short = _wall_points(rng, 1.0, length_m=1.5)
    assert wall_heading_error(short, cfg) is None
    assert wall_heading_error(_wall_points(rng, 20.0), cfg) is None  # no wall of an axis-aligned box


def test_bias_filter_learns_offset_and_drift_rate_and_gates_outliers():
    cfg = HeadingConfig(wall_fix_std_deg=0.5)
    rng = np.random.default_rng(3)
    offset, rate = math.radians(3.0), math.radians(0.02)
    f = YawBiasFilter(0.0, cfg)  # told the planned heading: the 3 degree placement error is unknown
    for k in range(200):  # one fix a second for 200 s
        f.predict(1.0)
        truth = offset + rate * (k + 1)
        f.update(truth + math.radians(0.5) * rng.standard_normal(), math.radians(0.5))
    assert abs(math.degrees(f.bias_rad - (offset + rate * 200))) < 0.25
    assert abs(math.degrees(f.rate_radps - rate)) < 0.005
    # 100 s without any fix (over the roof): the drift rate carries the bias on
    f.predict(100.0)
    assert abs(math.degrees(f.bias_rad - (offset + rate * 300))) < 0.6
    # a wrong wall (a corner seen at an angle) is gated out ...
    before = f.bias_rad
    assert f.update(f.bias_rad + math.radians(10.0), math.radians(0.5)) is None
    assert f.bias_rad == before
    assert f.update(f.bias_rad, math.radians(0.5)) is not None  # a good fix: the rejections were not in a row
    # ... but a filter that is truly wrong (a jump it did not model) gives in after a few rejections
    jump = f.bias_rad + math.radians(8.0)
    changes = [f.update(jump, math.radians(0.5)) for _ in range(cfg.reset_after_rejects)]
    assert changes[:-1] == [None] * (cfg.reset_after_rejects - 1) and changes[-1] is not None
    assert abs(f.bias_rad - jump) < math.radians(1.0)


def test_heading_config_rejects_nonsense():
    with pytest.raises(ConfigError):
        HeadingConfig(wall_fix_std_deg=0.0)
    with pytest.raises(ConfigError):
        HeadingConfig(min_points=2)


def _localize_with_yaw_error(seq, yaw_error_deg: float, use_wall_fixes: bool, **heading):
    """Placed with a yaw error the drone does not know of: its IMU reports the planned heading at start."""
    off = math.radians(yaw_error_deg)
    T0 = seq.T_world_cam_true[0]
    yaw, pitch, _ = T0.yaw_pitch_roll()
    loc = DroneLocalizer(seq.intrinsics, Pose.from_yaw_pitch(T0.t, yaw + off, pitch),
                         LocalizerConfig(heading=HeadingConfig(use_wall_fixes=use_wall_fixes, **heading)))
    pos_err, yaw_err = [], []
    for f, tms, T in zip(seq.frames, seq.telemetry, seq.T_world_cam_true, strict=True):
        tms = [dataclasses.replace(tm, attitude_rpy_rad=np.asarray(tm.attitude_rpy_rad) + [0.0, 0.0, off])
               for tm in tms]
        e = loc.update(f, tms)
        pos_err.append(float(np.linalg.norm(e.T_world_cam.t - T.t)))
        yaw_err.append(math.degrees((e.yaw_rad - T.yaw_pitch_roll()[0] + math.pi) % (2 * math.pi) - math.pi))
    return loc, np.array(pos_err), np.array(yaw_err)


def test_wall_fixes_remove_a_placement_yaw_error(snake_sequence):
    seq = snake_sequence
    loc, err, yaw_err = _localize_with_yaw_error(seq, 3.0, use_wall_fixes=True)
    _, err_off, yaw_err_off = _localize_with_yaw_error(seq, 3.0, use_wall_fixes=False)
    late = slice(len(err) // 4, None)  # after the first fixes
    print(f"3 deg placement error: with wall fixes MAE {err.mean():.3f} m, |yaw err| {np.abs(yaw_err[late]).mean():.2f}"
          f" deg; without MAE {err_off.mean():.3f} m, |yaw err| {np.abs(yaw_err_off[late]).mean():.2f} deg")
    assert loc.heading.n_wall_fixes >= 10
    assert np.abs(yaw_err[late]).mean() < 1.0
    assert np.abs(yaw_err_off[late]).mean() > 2.0  # the map alone keeps the heading it was told
    assert err.mean() < 0.8 * err_off.mean()


def test_the_first_wall_fix_is_not_refused_for_a_heading_only_the_map_vouched_for(snake_sequence):
    """Placed 6 degrees off: before the first wall fix the map's heading is the placement's, so the PnP yaw on it
    must not make the bias look known, or the first fixes are gated out as outliers."""
    seq = snake_sequence
    first = slice(len(seq.frames) // 16, len(seq.frames) // 4)  # the first row, after the first fix (1.8 s)
    _, err, yaw_err = _localize_with_yaw_error(seq, 6.0, use_wall_fixes=True)
    _, err_old, yaw_err_old = _localize_with_yaw_error(seq, 6.0, use_wall_fixes=True, pnp_yaw_before_first_fix=True)
    print(f"6 deg placement error, first row: MAE {err[first].mean():.3f} m, |yaw err| "
          f"{np.abs(yaw_err[first]).mean():.2f} deg; with the PnP yaw before the first fix {err_old[first].mean():.3f}"
          f" m, {np.abs(yaw_err_old[first]).mean():.2f} deg")
    # measured 0.73 against 1.26 deg, MAE 0.062 against 0.097 m: the first fix is weighed as the placement's
    # uncertainty says (at 8 degrees off the first three fixes were gated out)
    assert np.abs(yaw_err[first]).mean() < 0.75 * np.abs(yaw_err_old[first]).mean()
    assert err[first].mean() < err_old[first].mean()


def test_wall_rejections_are_counted_apart_from_pnp_observations():
    # In flight every frame brings a loose PnP observation between two wall fixes: they must not reset the count
    # by which the filter admits that every wall disagrees with it.
    cfg = HeadingConfig()
    f = YawBiasFilter(0.0, cfg)
    for _ in range(100):
        f.predict(0.2)
        f.update(0.0, math.radians(0.3), source="wall")
    jump = math.radians(8.0)
    taken = []
    for _ in range(cfg.reset_after_rejects):
        assert f.update(f.bias_rad, math.radians(cfg.pnp_yaw_std_deg), source="pnp") is not None
        taken.append(f.update(jump, math.radians(cfg.wall_fix_std_deg), source="wall"))
    assert taken[:-1] == [None] * (cfg.reset_after_rejects - 1) and taken[-1] is not None
    assert abs(f.bias_rad - jump) < math.radians(1.5)


# ----------------------------------------------------------------------------- the roof's edges, looking down
def _nadir_view(small_world, x_m: float, y_m: float, above_roof_m: float = 4.0, yaw_rad: float = math.pi / 2):
    scn, world, renderer = small_world
    top = scn.world_config().size_m[2]
    T = Pose.from_yaw_pitch(np.array([x_m, y_m, top + above_roof_m]), yaw_rad, -math.pi / 2)
    return T, renderer.render(T, scn.camera).rgb


@pytest.mark.parametrize("yaw_error_deg", [-2.5, 0.0, 0.7, 4.0])
def test_nadir_lines_give_the_heading_error_over_the_roof_edge(small_world, yaw_error_deg):
    from swarmscan.geometry import Rz
    from swarmscan.perception.features import to_gray
    from swarmscan.perception.heading import nadir_line_heading_error

    T, rgb = _nadir_view(small_world, 6.0, 0.8)  # over the front edge (y = 0): roof, coping, ground below
    R_est = Rz(math.radians(yaw_error_deg)) @ T.R
    fix = nadir_line_heading_error(to_gray(rgb), R_est, HeadingConfig())
    assert fix is not None
    assert abs(math.degrees(fix.error_rad) - yaw_error_deg) < 0.1
    assert fix.length_px > 0.4 * rgb.shape[1]


def test_no_line_fix_when_not_looking_down_or_on_bare_gravel(small_world):
    from swarmscan.perception.features import to_gray
    from swarmscan.perception.heading import nadir_line_heading_error

    T, rgb = _nadir_view(small_world, 6.0, 0.8)
    tilted = Pose.from_yaw_pitch(T.t, math.pi / 2, -math.radians(70.0))
    assert nadir_line_heading_error(to_gray(rgb), tilted.R, HeadingConfig()) is None
    rng = np.random.default_rng(0)
    gravel = np.clip(128 + 40 * rng.standard_normal((480, 640)), 0, 255).astype(np.uint8)
    assert nadir_line_heading_error(gravel, T.R, HeadingConfig()) is None


def test_line_fixes_remove_a_yaw_error_along_the_roof_edge(small_world):
    """Flying along the roof's front edge looking down, placed with a 2.5 deg yaw error: the coping's line fixes
    the heading (no wall is in view for the wall fixes)."""
    from seqgen import make_sequence

    scn, world, renderer = small_world
    top = scn.world_config().size_m[2]
    wp = np.array([[1.5, 1.0, top + 4.0], [10.5, 1.0, top + 4.0]])
    seq = make_sequence(renderer, scn.camera, wp, math.pi / 2, -math.pi / 2, speed_mps=1.0, fps=scn.frame_rate_hz,
                        telemetry_hz=scn.sensors.telemetry_rate_hz, seed=5)
    late = slice(len(seq.frames) // 2, None)

    def run(use_line_fixes: bool):
        off = math.radians(2.5)
        T0 = seq.T_world_cam_true[0]
        yaw, pitch, _ = T0.yaw_pitch_roll()
        cfg = LocalizerConfig(heading=HeadingConfig(use_line_fixes=use_line_fixes))
        loc = DroneLocalizer(seq.intrinsics, Pose.from_yaw_pitch(T0.t, yaw + off, pitch), cfg)
        yaw_err = []
        for f, tms, T in zip(seq.frames, seq.telemetry, seq.T_world_cam_true, strict=True):
            tms = [dataclasses.replace(tm, attitude_rpy_rad=np.asarray(tm.attitude_rpy_rad) + [0.0, 0.0, off])
                   for tm in tms]
            e = loc.update(f, tms)
            x_est, x_true = e.T_world_cam.R[:, 0], T.R[:, 0]
            d = math.atan2(x_est[1], x_est[0]) - math.atan2(x_true[1], x_true[0])
            yaw_err.append(math.degrees((d + math.pi) % (2 * math.pi) - math.pi))
        return loc, np.abs(np.array(yaw_err)[late])

    loc, err = run(True)
    _, err_off = run(False)
    print(f"line fixes: {loc.heading.n_line_fixes}, |yaw err| {err.mean():.2f} deg; without {err_off.mean():.2f} deg")
    assert loc.heading.n_line_fixes >= 3
    assert err.mean() < 0.5
    assert err_off.mean() > 1.5


def test_line_fixes_from_several_localizer_threads_at_once(small_world):
    # The center runs every drone's localizer in a thread of its own: one line segment detector shared by them
    # corrupted its memory (an abort mid-flight); each call has its own.
    import threading

    from swarmscan.perception.features import to_gray
    from swarmscan.perception.heading import nadir_line_heading_error

    views = [_nadir_view(small_world, x, 0.8) for x in (3.0, 6.0, 9.0)]
    results: dict[int, list] = {}

    def work(k: int) -> None:
        T, rgb = views[k]
        g = to_gray(rgb)
        results[k] = [nadir_line_heading_error(g, T.R, HeadingConfig()) for _ in range(15)]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(f is not None and abs(math.degrees(f.error_rad)) < 0.1 for k in range(3) for f in results[k])


def test_re_found_rows_hold_the_heading_over_a_roof_without_edges(small_world):
    """A snake looking down over the middle of the roof, its gyro drifting 0.1 deg/s that the filter does not know
    and no edge used: each row re-finds the previous one, and the yaw of that pose on the older map ties its
    heading to the older row's; without it the heading drifts with the gyro."""
    from seqgen import TelemetryNoise, make_sequence

    scn, world, renderer = small_world
    z = scn.world_config().size_m[2] + 4.0
    wp = np.array([[2.5, 3.0, z], [9.5, 3.0, z], [9.5, 4.5, z], [2.5, 4.5, z], [2.5, 6.0, z], [9.5, 6.0, z]])
    seq = make_sequence(renderer, scn.camera, wp, math.pi / 2, -math.pi / 2, speed_mps=1.0, fps=scn.frame_rate_hz,
                        telemetry_hz=scn.sensors.telemetry_rate_hz, noise=TelemetryNoise(yaw_drift_dps=0.1), seed=6)
    late = slice(2 * len(seq.frames) // 3, None)  # the last row

    def run(anchor_yaw_std_deg: float):
        cfg = LocalizerConfig(anchor_yaw_std_deg=anchor_yaw_std_deg,
                              heading=HeadingConfig(use_line_fixes=False, use_wall_fixes=False))
        loc = DroneLocalizer(seq.intrinsics, seq.T_world_cam_true[0], cfg)
        yaw_err, refound = [], 0
        for f, tms, T in zip(seq.frames, seq.telemetry, seq.T_world_cam_true, strict=True):
            e = loc.update(f, tms)
            refound += e.n_refound
            yaw_err.append(math.degrees(wrap_angle(camera_yaw_rad(e.T_world_cam.R) - camera_yaw_rad(T.R))))
        return np.abs(np.array(yaw_err)[late]).mean(), refound

    err, refound = run(0.3)
    err_off, _ = run(0.0)
    print(f"re-found {refound} landmarks; last row |yaw err| {err:.2f} deg, without the anchors' yaw {err_off:.2f} deg")
    assert refound >= 50
    # measured 0.58 and 1.16 deg (0.26 and 0.90 before the first map took its rotation from the essential matrix:
    # its heading then started 0.25 deg off, against the gyro's drift, which happened to help)
    assert err < 0.75
    assert err_off > 1.0
    assert err < 0.6 * err_off
    with pytest.raises(ConfigError):
        LocalizerConfig(anchor_yaw_std_deg=-0.5)
