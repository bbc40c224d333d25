"""Emulated sensors of a low-cost drone: IMU attitude, barometric height, optical-flow velocity, battery,
and the camera.

Each error has the structure a real sensor has, so the estimators face the real problem:

* IMU roll/pitch: white noise plus a constant per-drone bias; yaw is *relative* (no magnetometer): it is
  initialised to the heading the drone was told it starts with, so a hand-placement error in yaw shows up
  as a constant offset, and it drifts (constant rate plus random walk).
* Height: barometric, above the take-off ground (z = 0), white noise plus a slow Ornstein-Uhlenbeck drift.
* Optical-flow velocity in the yaw-aligned body frame (FLU): a per-drone scale error plus white noise;
  the vertical component comes from the barometer and is noisier.
* Battery: quantised to whole percent, as a Tello reports it.
* Range to the surface below: a downward time-of-flight sensor (:mod:`swarmscan.sim.rangefinder`), within its
  range only.

The camera is rendered at the *true* camera pose, then the camera model's effects are applied; the
resulting :class:`~swarmscan.drones.messages.CameraFrame` carries no pose.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose, wrap_angle
from swarmscan.sim.dynamics import DroneState, Rz
from swarmscan.sim.rangefinder import DownwardRangefinder

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SensorNoiseConfig:
    """Noise and bias levels of the emulated telemetry (standard deviations unless said otherwise)."""

    telemetry_rate_hz: float = 20.0
    """How often a telemetry sample is produced, Hz."""
    attitude_noise_deg: float = 0.3
    """White noise on each reported attitude angle, degrees."""
    attitude_bias_deg: float = 0.3
    """Constant per-drone roll and pitch bias (drawn once), degrees."""
    yaw_drift_rate_dps: float = 0.02
    """Constant per-drone yaw drift rate (drawn once), degrees/s."""
    yaw_random_walk_deg_rt_s: float = 0.02
    """Yaw random walk, degrees per square-root second."""
    height_noise_m: float = 0.05
    """White noise of the barometric height, metres."""
    height_drift_m: float = 0.15
    """Standard deviation of the slow barometric drift, metres."""
    height_drift_tau_s: float = 60.0
    """Correlation time of the barometric drift, seconds."""
    flow_noise_mps: float = 0.05
    """White noise of the horizontal optical-flow velocity, each axis, m/s."""
    flow_scale_error: float = 0.03
    """Per-drone scale error of the optical flow (drawn once, relative), e.g. 0.03 = 3 %."""
    vertical_speed_noise_mps: float = 0.08
    """White noise of the vertical speed, m/s."""
    battery_quantum: float = 0.01
    """Resolution of the reported battery fraction (0.01 = whole percent); 0 reports it exactly."""
    gimbal_noise_deg: float = 0.1
    """White noise of the gimbal pitch the drone reports with each frame, degrees."""
    range_max_m: float = 10.0
    """Farthest surface the downward time-of-flight rangefinder reports, metres (the Tello's vision positioning
    works to 10 m); 0: no rangefinder."""
    range_min_m: float = 0.1
    """Nearest surface it reports, metres."""
    range_offset_m: float = 0.02
    """Standard deviation of each unit's constant range error (drawn once), metres."""
    range_noise_m: float = 0.02
    """White noise of the range at zero distance, metres ..."""
    range_noise_frac: float = 0.01
    """... plus this fraction of the range (less light returns from farther)."""

    def __post_init__(self) -> None:
        if not self.telemetry_rate_hz > 0:
            raise ConfigError(f"telemetry_rate_hz {self.telemetry_rate_hz} must be positive")
        if not self.height_drift_tau_s > 0:
            raise ConfigError(f"height_drift_tau_s {self.height_drift_tau_s} must be positive")
        for name in ("attitude_noise_deg", "attitude_bias_deg", "yaw_drift_rate_dps", "yaw_random_walk_deg_rt_s",
                     "height_noise_m", "height_drift_m", "flow_noise_mps", "flow_scale_error",
                     "vertical_speed_noise_mps", "battery_quantum", "gimbal_noise_deg", "range_max_m", "range_min_m",
                     "range_offset_m", "range_noise_m", "range_noise_frac"):
            if getattr(self, name) < 0:
                raise ConfigError(f"sensor noise {name} = {getattr(self, name)} must be >= 0")

    @staticmethod
    def noiseless() -> SensorNoiseConfig:
        """Perfect telemetry (for tests that isolate other effects)."""
        return SensorNoiseConfig(attitude_noise_deg=0, attitude_bias_deg=0, yaw_drift_rate_dps=0,
                                 yaw_random_walk_deg_rt_s=0, height_noise_m=0, height_drift_m=0, flow_noise_mps=0,
                                 flow_scale_error=0, vertical_speed_noise_mps=0, battery_quantum=0,
                                 gimbal_noise_deg=0, range_offset_m=0, range_noise_m=0, range_noise_frac=0)


class TelemetrySensor:
    """Telemetry of one drone: call :meth:`step` every physics step and :meth:`sample` at the telemetry rate."""

    def __init__(self, drone_id: str, config: SensorNoiseConfig, rng: np.random.Generator,
                 yaw_offset_rad: float = 0.0, rangefinder: DownwardRangefinder | None = None):
        """``yaw_offset_rad``: reported minus true heading at start (the IMU is told the planned heading);
        ``rangefinder``: the downward ToF (None: the drone has none, its range is reported as NaN)."""
        self.drone_id = drone_id
        self.rangefinder = rangefinder
        self.config = config
        self._rng = rng
        c = config
        self.attitude_bias_rad = np.radians(c.attitude_bias_deg) * rng.standard_normal(2)
        self.yaw_drift_rate_radps = np.radians(c.yaw_drift_rate_dps) * rng.standard_normal()
        self.flow_scale = 1.0 + c.flow_scale_error * rng.standard_normal()
        self.yaw_error_rad = float(yaw_offset_rad)
        """Current reported-minus-true yaw, radians (offset + drift)."""
        self.height_drift_m = c.height_drift_m * rng.standard_normal()

    def step(self, dt_s: float, airborne: bool) -> None:
        """Advance the slowly varying errors (yaw drift, barometric drift) by one physics step."""
        c = self.config
        if airborne:  # a gyro integrates (and drifts) only while the motors spin and the IMU is in use
            self.yaw_error_rad += self.yaw_drift_rate_radps * dt_s
            if c.yaw_random_walk_deg_rt_s > 0:
                walk = np.radians(c.yaw_random_walk_deg_rt_s) * np.sqrt(dt_s)
                self.yaw_error_rad += walk * self._rng.standard_normal()
        if c.height_drift_m > 0:
            a = np.exp(-dt_s / c.height_drift_tau_s)
            kick = c.height_drift_m * np.sqrt(1 - a * a) * self._rng.standard_normal()
            self.height_drift_m = a * self.height_drift_m + kick

    def sample(self, t_s: float, s: DroneState, battery_frac: float) -> Telemetry:
        """One noisy telemetry sample of the true state ``s`` at time ``t_s``."""
        c = self.config
        rng = self._rng
        att_noise = np.radians(c.attitude_noise_deg) * rng.standard_normal(3)
        roll = s.roll_rad + self.attitude_bias_rad[0] + att_noise[0]
        pitch = s.pitch_rad + self.attitude_bias_rad[1] + att_noise[1]
        yaw = wrap_angle(s.yaw_rad + self.yaw_error_rad + att_noise[2])
        height = float(s.position_m[2] + self.height_drift_m + c.height_noise_m * rng.standard_normal())
        v_flu = Rz(s.yaw_rad).T @ s.velocity_mps
        v_meas = np.empty(3)
        v_meas[:2] = v_flu[:2] * self.flow_scale + c.flow_noise_mps * rng.standard_normal(2)
        v_meas[2] = v_flu[2] + c.vertical_speed_noise_mps * rng.standard_normal()
        q = c.battery_quantum
        batt = float(np.floor(battery_frac / q + 1e-9) * q) if q > 0 else float(battery_frac)
        range_m = float("nan") if self.rangefinder is None else self.rangefinder.measure(s)
        return Telemetry(drone_id=self.drone_id, t_s=float(t_s), attitude_rpy_rad=np.array([roll, pitch, yaw]),
                         height_m=height, velocity_flu_mps=v_meas, battery_frac=min(1.0, max(0.0, batt)),
                         range_down_m=range_m)


class FrameCamera:
    """The camera of one drone: renders at the true pose, applies the camera model, reports no pose."""

    def __init__(self, drone_id: str, renderer, intrinsics: CameraIntrinsics, rng: np.random.Generator,
                 effects_config: dict | None = None, gimbal_noise_deg: float = 0.0):
        """``intrinsics``: the calibrated camera, distortion included (reported with each frame).

        ``effects_config``: :class:`swarmscan.sim.camera_model.CameraEffectsConfig` options (exposure drift,
        vignetting, noise); None renders ideal images (lens distortion still applies)."""
        from swarmscan.sim.camera_model import CameraEffects, CameraEffectsConfig

        self.drone_id = drone_id
        self.renderer = renderer
        self.intrinsics = intrinsics
        self._rng = rng
        self._effects = None if effects_config is None else CameraEffects(
            CameraEffectsConfig.from_dict(effects_config), rng)
        self._gimbal_noise_rad = np.radians(gimbal_noise_deg)

    def capture(self, seq: int, t_s: float, T_world_cam: Pose, gimbal_pitch_rad: float) -> CameraFrame:
        """Render and post-process one frame seen from the true pose ``T_world_cam``."""
        from swarmscan.sim.camera_model import render_camera

        rgb = render_camera(self.renderer, T_world_cam, self.intrinsics).rgb
        if self._effects is not None:
            rgb = self._effects.apply(rgb, t_s)
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        g = float(gimbal_pitch_rad + self._gimbal_noise_rad * self._rng.standard_normal())
        return CameraFrame(drone_id=self.drone_id, seq=int(seq), t_s=float(t_s), image_rgb=rgb,
                           intrinsics=self.intrinsics, gimbal_pitch_rad=g)
