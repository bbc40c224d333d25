"""Multirotor dynamics: waypoints under wind, limits, gimbal, ground, determinism."""

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.sim.dynamics import DroneState, DynamicsConfig, MultirotorModel
from swarmscan.sim.wind import Wind, WindConfig

DT = 0.02


def _fly_waypoints(seed: int, wind_cfg: WindConfig, waypoints, cfg: DynamicsConfig | None = None):
    """A simple P controller that reads the TRUE state (allowed in this test only) and commands FLU velocity."""
    model = MultirotorModel(cfg or DynamicsConfig(max_speed_mps=2.0), np.random.default_rng([seed, 1]))
    wind = Wind(wind_cfg, np.random.default_rng([seed, 2]))
    s = DroneState(np.array([0.0, 0.0, 2.0]), 0.3)
    s.armed = True
    reached, track = [], []
    for wp in waypoints:
        wp = np.asarray(wp, float)
        for _k in range(int(60 / DT)):
            e = wp - s.position_m
            v_world = np.clip(1.0 * e, -1.5, 1.5)
            model.step(s, v_world, 0.0, 0.0, wind.step(DT), DT)
            track.append(s.position_m.copy())
            if np.linalg.norm(e) < 0.15 and np.linalg.norm(s.velocity_mps) < 0.2:
                break
        reached.append(float(np.linalg.norm(wp - s.position_m)))
    return np.array(reached), np.array(track), s


def test_reaches_waypoints_under_wind():
    wind = WindConfig(steady_mps=2.0, direction_deg=45.0, gust_std_mps=0.7, gust_tau_s=2.0)
    wps = [(5, 0, 2), (5, 5, 4), (0, 5, 4), (0, 0, 2)]
    reached, track, _ = _fly_waypoints(3, wind, wps)
    assert np.all(reached < 0.25), reached
    # the wind pushes the drone off the straight first leg (y = 0, z = 2): it never flies the plan exactly
    first_leg = track[: len(track) // 5]
    off = np.abs(first_leg[:, 1]).max()
    assert 0.01 < off < 1.0, off


def test_same_seed_same_run_different_seed_differs():
    wind = WindConfig(steady_mps=1.0, gust_std_mps=0.5)
    cfg = DynamicsConfig(jitter_std_deg=0.2)
    a = _fly_waypoints(11, wind, [(3, 2, 3)], cfg)[1]
    b = _fly_waypoints(11, wind, [(3, 2, 3)], cfg)[1]
    c = _fly_waypoints(12, wind, [(3, 2, 3)], cfg)[1]
    assert np.array_equal(a, b)
    assert not np.array_equal(a[: min(len(a), len(c))], c[: min(len(a), len(c))])


def test_speed_accel_and_yaw_rate_limits():
    cfg = DynamicsConfig(max_speed_mps=3.0, max_vertical_speed_mps=1.0, max_accel_mps2=2.0, max_yaw_rate_dps=30.0,
                         wind_drag_per_s=0.0)
    model = MultirotorModel(cfg, np.random.default_rng(0))
    s = DroneState(np.array([0.0, 0.0, 5.0]), 0.0)
    s.armed = True
    speeds, accels, rates = [], [], []
    for _ in range(int(10 / DT)):
        model.step(s, np.array([50.0, 50.0, 20.0]), 10.0, 0.0, np.zeros(3), DT)
        speeds.append(s.horizontal_speed_mps)
        accels.append(np.linalg.norm(s.accel_mps2))
        rates.append(abs(s.yaw_rate_radps))
    assert max(speeds) <= 3.0 + 1e-6 and speeds[-1] > 2.9
    assert max(accels) <= 2.0 + 1e-6
    assert max(rates) <= np.radians(30.0) + 1e-9
    assert abs(s.velocity_mps[2]) <= 1.0 + 1e-6
    # hard acceleration tilts the drone: nose down (positive FLU pitch) while speeding up
    s2 = DroneState(np.array([0.0, 0.0, 5.0]), 0.0)
    s2.armed = True
    model.step(s2, np.array([3.0, 0.0, 0.0]), 0.0, 0.0, np.zeros(3), DT)
    assert s2.pitch_rad > np.radians(5) and abs(s2.roll_rad) < 1e-9
    cam_pitch = model.camera_pose(s2).yaw_pitch_roll()[1]
    assert cam_pitch < 0  # the residual tilt of the gimbal points the camera slightly down


def test_gimbal_rate_limit_and_range():
    cfg = DynamicsConfig(gimbal_rate_dps=45.0, jitter_std_deg=0.0)
    model = MultirotorModel(cfg, np.random.default_rng(0))
    s = DroneState(np.array([0.0, 0.0, 3.0]), np.pi / 2)
    s.armed = True
    model.step(s, np.zeros(3), 0.0, np.radians(-120), np.zeros(3), 1.0)
    assert s.gimbal_pitch_rad == pytest.approx(np.radians(-45.0))
    for _ in range(3):
        model.step(s, np.zeros(3), 0.0, np.radians(-120), np.zeros(3), 1.0)
    assert s.gimbal_pitch_rad == pytest.approx(np.radians(-90.0))  # clipped to nadir
    yaw, pitch, _ = model.camera_pose(s).yaw_pitch_roll()
    assert pitch == pytest.approx(-np.pi / 2, abs=1e-6)


def test_ground_contact_and_disarmed_rest():
    model = MultirotorModel(DynamicsConfig(), np.random.default_rng(0))
    s = DroneState(np.array([1.0, 2.0, 0.0]), 0.0)
    for _ in range(100):  # disarmed: wind does not move it
        model.step(s, np.array([1.0, 0.0, 0.0]), 0.0, 0.0, np.array([5.0, 0, 0]), DT)
    assert np.allclose(s.position_m, [1.0, 2.0, 0.0])
    s.armed = True
    s.position_m[2] = 1.0
    for _ in range(200):  # armed, descending hard: stops at the ground
        model.step(s, np.array([0.0, 0.0, -2.0]), 0.0, 0.0, np.zeros(3), DT)
        assert s.position_m[2] >= 0.0
    assert s.position_m[2] == 0.0


def test_wind_statistics_and_config_errors():
    cfg = WindConfig(steady_mps=2.0, direction_deg=90.0, gust_std_mps=0.5, gust_tau_s=1.0)
    w = Wind(cfg, np.random.default_rng(5))
    v = np.array([w.step(0.1) for _ in range(20000)])
    assert v[:, 1].mean() == pytest.approx(2.0, abs=0.05)
    assert v[:, 0].std() == pytest.approx(0.5, rel=0.1)
    lag = int(1.0 / 0.1)  # correlation exp(-1) at one time constant
    r = np.corrcoef(v[:-lag, 0], v[lag:, 0])[0, 1]
    assert r == pytest.approx(np.exp(-1), abs=0.06)
    with pytest.raises(ConfigError):
        WindConfig(steady_mps=-1)
    with pytest.raises(ConfigError):
        DynamicsConfig(max_speed_mps=0)
