"""Telemetry noise and bias statistics; the camera renders at the true pose and reports none."""

import dataclasses

import numpy as np
import pytest

from swarmscan.drones.messages import CameraFrame
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim.dynamics import DroneState
from swarmscan.sim.render.base import RenderResult
from swarmscan.sim.sensors import FrameCamera, SensorNoiseConfig, TelemetrySensor


def _state():
    s = DroneState(np.array([3.0, -4.0, 5.0]), np.radians(80.0))
    s.velocity_mps = np.array([0.0, 1.0, 0.2])  # mostly along the heading
    s.roll_rad, s.pitch_rad = 0.02, -0.03
    s.armed = True
    return s


def test_white_noise_levels_match_the_config():
    cfg = SensorNoiseConfig(attitude_noise_deg=0.5, attitude_bias_deg=0.0, height_noise_m=0.07, height_drift_m=0.0,
                            flow_noise_mps=0.04, flow_scale_error=0.0, vertical_speed_noise_mps=0.1,
                            battery_quantum=0.0)
    sen = TelemetrySensor("d", cfg, np.random.default_rng(0))
    s = _state()
    tel = [sen.sample(0.0, s, 0.5) for _ in range(4000)]
    h = np.array([t.height_m for t in tel])
    v = np.array([t.velocity_flu_mps for t in tel])
    rpy = np.array([t.attitude_rpy_rad for t in tel])
    assert h.mean() == pytest.approx(5.0, abs=0.01) and h.std() == pytest.approx(0.07, rel=0.1)
    v_true = np.array([np.cos(np.radians(10)), np.sin(np.radians(10)), 0.2])  # heading 80 deg, moving along +y
    assert np.allclose(v.mean(axis=0), v_true, atol=0.01)
    assert v[:, 0].std() == pytest.approx(0.04, rel=0.1) and v[:, 2].std() == pytest.approx(0.1, rel=0.1)
    assert np.degrees(rpy.std(axis=0)) == pytest.approx([0.5, 0.5, 0.5], rel=0.1)
    assert np.allclose(rpy.mean(axis=0), [0.02, -0.03, np.radians(80)], atol=0.002)


def test_biases_scale_error_and_yaw_offset_vary_per_drone_as_configured():
    cfg = SensorNoiseConfig(attitude_bias_deg=0.4, flow_scale_error=0.05, yaw_drift_rate_dps=0.03)
    sens = [TelemetrySensor(f"d{i}", cfg, np.random.default_rng([9, i]), yaw_offset_rad=0.1) for i in range(400)]
    scales = np.array([x.flow_scale for x in sens])
    bias = np.degrees(np.array([x.attitude_bias_rad for x in sens]))
    rates = np.degrees(np.array([x.yaw_drift_rate_radps for x in sens]))
    assert scales.mean() == pytest.approx(1.0, abs=0.01) and scales.std() == pytest.approx(0.05, rel=0.15)
    assert bias.std() == pytest.approx(0.4, rel=0.15)
    assert rates.std() == pytest.approx(0.03, rel=0.15)
    # the yaw starts off by the placement offset, then drifts at the drawn rate while airborne
    x = sens[0]
    assert x.yaw_error_rad == pytest.approx(0.1)
    for _ in range(500):
        x.step(0.02, airborne=True)
    drift = x.yaw_error_rad - 0.1
    expected = x.yaw_drift_rate_radps * 10.0
    assert abs(drift - expected) < 5 * np.radians(0.02) * np.sqrt(10.0)


def test_height_drift_is_slow_and_bounded():
    cfg = SensorNoiseConfig(height_noise_m=0.0, height_drift_m=0.2, height_drift_tau_s=30.0)
    sen = TelemetrySensor("d", cfg, np.random.default_rng(1))
    d = []
    for _ in range(int(600 / 0.1)):
        sen.step(0.1, airborne=True)
        d.append(sen.height_drift_m)
    d = np.array(d)
    assert d.std() == pytest.approx(0.2, rel=0.35)
    # slow: a step of 0.1 s moves it by the OU increment only, an order of magnitude below its spread
    step_std = 0.2 * np.sqrt(1 - np.exp(-2 * 0.1 / 30.0))
    assert np.diff(d).std() == pytest.approx(step_std, rel=0.1)


def test_battery_is_quantised_to_whole_percent():
    sen = TelemetrySensor("d", SensorNoiseConfig(), np.random.default_rng(0))
    assert sen.sample(0.0, _state(), 0.876).battery_frac == pytest.approx(0.87)


class _RecordingRenderer:
    name = "fake"

    def __init__(self):
        self.poses = []

    def render(self, T_world_cam, intrinsics):
        self.poses.append((T_world_cam, intrinsics))
        img = np.full((intrinsics.height, intrinsics.width, 3), 128, np.uint8)
        img[: intrinsics.height // 2] = 200
        return RenderResult(img, np.ones((intrinsics.height, intrinsics.width), np.float32))

    def close(self):
        pass


def test_camera_renders_at_the_true_pose_and_reports_no_pose():
    r = _RecordingRenderer()
    K = CameraIntrinsics.from_fov(64, 48, np.radians(90))
    cam = FrameCamera("d7", r, K, np.random.default_rng(0), effects_config={}, gimbal_noise_deg=0.0)
    T = Pose.from_yaw_pitch(np.array([1.0, 2.0, 3.0]), 0.5, -0.2)
    f = cam.capture(3, 1.25, T, gimbal_pitch_rad=-0.2)
    assert isinstance(f, CameraFrame) and f.seq == 3 and f.t_s == 1.25 and f.drone_id == "d7"
    assert r.poses[0][0] is T
    assert f.image_rgb.shape == (48, 64, 3) and f.image_rgb.dtype == np.uint8
    assert f.image_rgb[:24].mean() > f.image_rgb[24:].mean() + 40  # effects keep the content
    assert not np.array_equal(f.image_rgb[24:], np.full((24, 64, 3), 128))  # but noise was added
    names = {fl.name for fl in dataclasses.fields(CameraFrame)}
    assert not names & {"pose", "T_world_cam", "position", "true_pose"}
