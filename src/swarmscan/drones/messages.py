"""What a drone sends to the control center, and nothing more.

These are the only types the estimators receive. They carry what a low-cost (Tello-class) drone
really reports — camera frames, IMU attitude, time-of-flight height, optical-flow velocity, battery —
and deliberately no true position or orientation: ground truth lives in ``swarmscan.sim`` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.geometry.camera import CameraIntrinsics


@dataclass(frozen=True)
class Telemetry:
    """One telemetry sample, as reported by the drone (noisy, biased)."""

    drone_id: str
    """Which drone sent it."""
    t_s: float
    """Time of the sample on the mission clock, seconds."""
    attitude_rpy_rad: np.ndarray
    """IMU roll, pitch, yaw of the body (3,), radians; yaw drifts like a magnetometer-less IMU."""
    height_m: float
    """Barometric height above the take-off ground, metres (it drifts slowly)."""
    velocity_flu_mps: np.ndarray
    """Optical-flow velocity (3,) in the yaw-aligned body frame: x forward, y left, z up; m/s."""
    battery_frac: float
    """Remaining battery, 0..1."""
    range_down_m: float = float("nan")
    """Distance to the surface below along the body's down axis (downward time-of-flight sensor), metres; NaN
    when nothing lies within its range or the drone has none."""


@dataclass(frozen=True)
class CameraFrame:
    """One RGB image from a drone's camera."""

    drone_id: str
    """Which drone sent it."""
    seq: int
    """Frame sequence number within this drone's stream, from 0."""
    t_s: float
    """Exposure time on the mission clock, seconds."""
    image_rgb: np.ndarray
    """(H, W, 3) uint8 RGB image."""
    intrinsics: CameraIntrinsics
    """Calibrated intrinsics of the camera that took it."""
    gimbal_pitch_rad: float
    """Gimbal pitch reported by the drone (0 horizontal, negative down), radians."""
