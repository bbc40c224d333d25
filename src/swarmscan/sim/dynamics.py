"""Multirotor point-mass dynamics with yaw, a pitch gimbal and camera jitter.

What the drone interface commands — a velocity in the yaw-aligned body frame (FLU: forward, left, up)
and a yaw rate — is tracked by an onboard velocity loop (first order plus a little integral action, as a
Tello's vision-positioning or a PX4 velocity controller would do), limited in speed, acceleration and yaw
rate. Wind pulls the drone towards the air's velocity (linear drag), so steady wind is rejected only
slowly and gusts push the drone off the plan. Roll and pitch follow from the thrust the loop asks for;
they tilt the camera a little (residual of a stabilised gimbal) and feed the IMU.

Body attitude uses the ROS/FLU convention: R_world_body = Rz(yaw) Ry(pitch) Rx(roll); positive pitch is
nose *down*, positive roll is right side down. Camera angles follow :mod:`swarmscan.geometry.se3`
(pitch negative down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import Pose, Rz, wrap_angle

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class DynamicsConfig:
    """Limits and time constants of one multirotor and its gimbal."""

    max_speed_mps: float = 8.0
    """Largest horizontal speed the autopilot accepts, m/s."""
    max_vertical_speed_mps: float = 2.0
    """Largest climb or descent rate, m/s."""
    max_accel_mps2: float = 3.0
    """Largest acceleration the velocity loop commands, m/s^2."""
    max_yaw_rate_dps: float = 90.0
    """Largest yaw rate, degrees/s."""
    velocity_tau_s: float = 0.4
    """Time constant of the velocity loop, seconds."""
    velocity_integral_per_s2: float = 1.0
    """Integral gain of the velocity loop (rejects steady wind over a few seconds), 1/s^2."""
    yaw_tau_s: float = 0.15
    """Time constant of the yaw-rate loop, seconds."""
    wind_drag_per_s: float = 0.3
    """Linear drag coefficient: acceleration = drag * (wind - velocity), 1/s."""
    gimbal_rate_dps: float = 60.0
    """Fastest gimbal pitch motion, degrees/s."""
    gimbal_min_deg: float = -90.0
    """Lowest gimbal pitch (nadir), degrees."""
    gimbal_max_deg: float = 30.0
    """Highest gimbal pitch, degrees."""
    gimbal_tilt_residual: float = 0.05
    """Fraction of the body's roll/pitch that reaches the camera (0 = perfect gimbal, 1 = fixed camera)."""
    jitter_std_deg: float = 0.05
    """Standard deviation of the camera's random attitude jitter, each axis, degrees."""
    jitter_tau_s: float = 0.05
    """Correlation time of the jitter, seconds."""

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_vertical_speed_mps", "max_accel_mps2", "max_yaw_rate_dps",
                     "velocity_tau_s", "yaw_tau_s", "gimbal_rate_dps", "jitter_tau_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"drone {name} = {getattr(self, name)} must be positive")
        for name in ("velocity_integral_per_s2", "wind_drag_per_s", "jitter_std_deg"):
            if getattr(self, name) < 0:
                raise ConfigError(f"drone {name} = {getattr(self, name)} must be >= 0")
        if not (-90.0 <= self.gimbal_min_deg < self.gimbal_max_deg <= 90.0):
            raise ConfigError(f"gimbal range [{self.gimbal_min_deg}, {self.gimbal_max_deg}] deg must lie in [-90, 90]")
        if not (0.0 <= self.gimbal_tilt_residual <= 1.0):
            raise ConfigError(f"gimbal_tilt_residual {self.gimbal_tilt_residual} must be in [0, 1]")


def R_world_body(yaw_rad: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """Body (FLU) to world rotation (3, 3), ROS convention: Rz(yaw) Ry(pitch) Rx(roll)."""
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Rz(yaw_rad) @ Ry @ Rx


def _clamp(x: float, lo: float, hi: float) -> float:
    """Scalar clip without numpy's per-call overhead (the physics loop calls it ~10 times a step)."""
    return lo if x < lo else hi if x > hi else x


@dataclass
class DroneState:
    """True state of one drone (simulator only)."""

    position_m: np.ndarray
    """Body origin (3,) in world, metres."""
    yaw_rad: float
    """Heading of the body x axis, counter-clockwise from world +x."""
    velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Velocity (3,) in world, m/s."""
    accel_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Acceleration (3,) in world over the last step, m/s^2."""
    yaw_rate_radps: float = 0.0
    roll_rad: float = 0.0
    """Body roll (FLU, right side down positive)."""
    pitch_rad: float = 0.0
    """Body pitch (FLU, nose down positive)."""
    gimbal_pitch_rad: float = 0.0
    """Gimbal pitch relative to the level body heading (0 horizontal, negative down)."""
    jitter_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Camera jitter (yaw, pitch, roll) added on top of the gimbal, radians."""
    velocity_error_integral: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Integral of the velocity error inside the velocity loop, metres."""
    armed: bool = False
    """Motors running; a disarmed drone rests on the ground."""

    @property
    def horizontal_speed_mps(self) -> float:
        return float(np.hypot(self.velocity_mps[0], self.velocity_mps[1]))

    @property
    def R_world_body(self) -> np.ndarray:
        return R_world_body(self.yaw_rad, self.pitch_rad, self.roll_rad)

    def copy(self) -> DroneState:
        return DroneState(self.position_m.copy(), self.yaw_rad, self.velocity_mps.copy(), self.accel_mps2.copy(),
                          self.yaw_rate_radps, self.roll_rad, self.pitch_rad, self.gimbal_pitch_rad,
                          self.jitter_rad.copy(), self.velocity_error_integral.copy(), self.armed)


class MultirotorModel:
    """Integrates one drone's :class:`DroneState` step by step; owns its jitter random stream."""

    def __init__(self, config: DynamicsConfig, rng: np.random.Generator, ground_z_m: float = 0.0):
        self.config = config
        self._rng = rng
        self.ground_z_m = ground_z_m

    def clip_command(self, v_world_mps: np.ndarray, yaw_rate_radps: float) -> tuple[np.ndarray, float]:
        """Apply the autopilot's speed and yaw-rate limits to a world-frame velocity command."""
        c = self.config
        v = np.array(v_world_mps, dtype=float)
        h = math.hypot(v[0], v[1])
        if h > c.max_speed_mps:
            v[:2] *= c.max_speed_mps / h
        vz_max = c.max_vertical_speed_mps
        v[2] = _clamp(float(v[2]), -vz_max, vz_max)
        w_max = math.radians(c.max_yaw_rate_dps)
        return v, _clamp(float(yaw_rate_radps), -w_max, w_max)

    def step(self, s: DroneState, v_cmd_world_mps: np.ndarray, yaw_rate_cmd_radps: float,
             gimbal_cmd_rad: float, wind_mps: np.ndarray, dt_s: float) -> None:
        """Advance ``s`` in place by ``dt_s`` under a world-frame velocity command and the wind."""
        c = self.config
        self._step_gimbal_and_jitter(s, gimbal_cmd_rad, dt_s)
        on_ground = s.position_m[2] <= self.ground_z_m + 1e-6
        if not s.armed:
            s.velocity_mps[:] = 0.0
            s.accel_mps2[:] = 0.0
            s.yaw_rate_radps = 0.0
            s.roll_rad = s.pitch_rad = 0.0
            s.velocity_error_integral[:] = 0.0
            return
        v_cmd, w_cmd = self.clip_command(v_cmd_world_mps, yaw_rate_cmd_radps)
        # yaw-rate loop
        w_max = math.radians(c.max_yaw_rate_dps)
        s.yaw_rate_radps += (w_cmd - s.yaw_rate_radps) * min(1.0, dt_s / c.yaw_tau_s)
        s.yaw_rate_radps = _clamp(s.yaw_rate_radps, -w_max, w_max)
        s.yaw_rad = wrap_angle(s.yaw_rad + s.yaw_rate_radps * dt_s)
        # velocity loop: what the props are asked to produce (beyond hovering against gravity)
        err = v_cmd - s.velocity_mps
        a_ctrl = err / c.velocity_tau_s + c.velocity_integral_per_s2 * s.velocity_error_integral
        n = math.sqrt(a_ctrl[0] ** 2 + a_ctrl[1] ** 2 + a_ctrl[2] ** 2)
        if n > c.max_accel_mps2:
            a_ctrl *= c.max_accel_mps2 / n
        else:  # integrate only when not saturated (anti-windup)
            s.velocity_error_integral += err * dt_s
            lim = 2.0 * c.max_accel_mps2 / max(c.velocity_integral_per_s2, 1e-9)
            np.clip(s.velocity_error_integral, -lim, lim, out=s.velocity_error_integral)
        a_drag = c.wind_drag_per_s * (np.asarray(wind_mps, dtype=float) - s.velocity_mps)
        if on_ground:
            a_drag[:2] = 0.0  # resting on the ground: friction holds it
        a = a_ctrl + a_drag
        if on_ground and a[2] <= 0.0:
            a[:] = 0.0
            s.velocity_mps[:] = 0.0
        v_prev = s.velocity_mps.copy()
        s.velocity_mps += a * dt_s
        h = math.hypot(s.velocity_mps[0], s.velocity_mps[1])
        if h > c.max_speed_mps:  # the autopilot's speed limiter brakes whatever the wind or the loop do
            s.velocity_mps[:2] *= c.max_speed_mps / h
        vz_max = c.max_vertical_speed_mps
        s.velocity_mps[2] = _clamp(float(s.velocity_mps[2]), -vz_max, vz_max)
        a = (s.velocity_mps - v_prev) / dt_s
        s.position_m += s.velocity_mps * dt_s
        s.accel_mps2[:] = a
        if s.position_m[2] < self.ground_z_m:  # ground contact
            s.position_m[2] = self.ground_z_m
            s.velocity_mps[:] = 0.0
        # attitude from the thrust direction (the control acceleration tilts the drone)
        cy, sy = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        a_fwd = cy * a_ctrl[0] + sy * a_ctrl[1]
        a_left = -sy * a_ctrl[0] + cy * a_ctrl[1]
        up = GRAVITY_MPS2 + float(a_ctrl[2])
        s.pitch_rad = math.atan2(a_fwd, up)
        s.roll_rad = math.atan2(-a_left, up)

    def _step_gimbal_and_jitter(self, s: DroneState, gimbal_cmd_rad: float, dt_s: float) -> None:
        c = self.config
        target = _clamp(float(gimbal_cmd_rad), math.radians(c.gimbal_min_deg), math.radians(c.gimbal_max_deg))
        max_step = math.radians(c.gimbal_rate_dps) * dt_s
        s.gimbal_pitch_rad += _clamp(target - s.gimbal_pitch_rad, -max_step, max_step)
        if c.jitter_std_deg > 0 and s.armed:
            a = math.exp(-dt_s / c.jitter_tau_s)
            std = math.radians(c.jitter_std_deg)
            s.jitter_rad = a * s.jitter_rad + std * math.sqrt(1 - a * a) * self._rng.standard_normal(3)
        elif not s.armed:
            s.jitter_rad[:] = 0.0

    def camera_pose(self, s: DroneState) -> Pose:
        """True T_world_cam: body heading ∘ gimbal pitch ∘ residual body tilt ∘ jitter (camera at body origin)."""
        r = self.config.gimbal_tilt_residual
        yaw = s.yaw_rad + s.jitter_rad[0]
        pitch = s.gimbal_pitch_rad - r * s.pitch_rad + s.jitter_rad[1]
        roll = r * s.roll_rad + s.jitter_rad[2]
        return Pose.from_yaw_pitch(s.position_m.copy(), yaw, pitch, roll)
