"""The paper's Kalman filter (section 3.2): constant-velocity model on [position, velocity], velocity observed.

State ``x = [p_world (3), v_world (3)]`` in metres and m/s. The model is a constant velocity driven by white
acceleration noise; observations are linear: the drone's optical-flow velocity (rotated to world with the
estimated yaw), the barometric / time-of-flight height, and — when the localizer has one — a metric position
from tracking against the map. Every update is gated on the Mahalanobis distance of its innovation, so one bad
measurement (a flow glitch, the height jumping when the drone crosses the roof edge, a wrong PnP) cannot pull
the estimate away.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError

logger = logging.getLogger(__name__)

# chi-square 99.7 % quantiles by degrees of freedom, for innovation gating
_CHI2_GATE = {1: 8.81, 2: 11.62, 3: 14.16, 6: 20.06}


@dataclass(frozen=True)
class KalmanConfig:
    """Noise model of the constant-velocity filter."""

    accel_noise_mps2: float = 0.6
    """Standard deviation of the unmodelled acceleration (white noise density, m/s^2/sqrt(Hz))."""
    velocity_obs_std_mps: float = 0.08
    """Standard deviation of one optical-flow velocity sample, per axis, m/s."""
    height_obs_std_m: float = 0.15
    """Standard deviation of one height sample, metres."""
    gate_sigma: float | None = None
    """Innovation gate; None uses the 99.7 % chi-square quantile for the observation's dimension."""
    initial_position_std_m: float = 0.05
    """Uncertainty of the planned start position (drones are placed by hand), metres."""
    initial_velocity_std_mps: float = 0.1
    """Uncertainty of the initial velocity (the drone starts at rest), m/s."""

    def __post_init__(self) -> None:
        for name in ("accel_noise_mps2", "velocity_obs_std_mps", "height_obs_std_m",
                     "initial_position_std_m", "initial_velocity_std_mps"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"KalmanConfig.{name} must be positive, got {getattr(self, name)}")


class ConstantVelocityKF:
    """Linear Kalman filter on ``[p_world, v_world]`` (6,) with a constant-velocity model."""

    def __init__(self, p0_world: np.ndarray, config: KalmanConfig | None = None,
                 v0_world: np.ndarray | None = None) -> None:
        self.config = config or KalmanConfig()
        c = self.config
        self.x = np.zeros(6)
        self.x[:3] = np.asarray(p0_world, float).reshape(3)
        if v0_world is not None:
            self.x[3:] = np.asarray(v0_world, float).reshape(3)
        self.P = np.diag([c.initial_position_std_m ** 2] * 3 + [c.initial_velocity_std_mps ** 2] * 3)
        self.n_rejected = 0
        """How many observations the innovation gate has rejected so far."""

    @property
    def position(self) -> np.ndarray:
        return self.x[:3].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.x[3:].copy()

    @property
    def position_cov(self) -> np.ndarray:
        return self.P[:3, :3].copy()

    def predict(self, dt_s: float) -> None:
        """Propagate the state ``dt_s`` seconds under constant velocity."""
        if dt_s <= 0.0:
            return
        F = np.eye(6)
        F[:3, 3:] = np.eye(3) * dt_s
        q = self.config.accel_noise_mps2 ** 2
        Q = np.zeros((6, 6))
        Q[:3, :3] = np.eye(3) * q * dt_s ** 3 / 3.0
        Q[:3, 3:] = Q[3:, :3] = np.eye(3) * q * dt_s ** 2 / 2.0
        Q[3:, 3:] = np.eye(3) * q * dt_s
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, gate: bool = True) -> bool:
        """Generic linear update ``z = H x + noise(R)``; returns False (and changes nothing) if gated out."""
        z = np.atleast_1d(np.asarray(z, float))
        H = np.atleast_2d(H)
        R = np.atleast_2d(R)
        y = z - H @ self.x
        S = H @ self.P @ H.T + R
        S_inv = np.linalg.inv(S)
        if gate:
            d2 = float(y @ S_inv @ y)
            limit = (self.config.gate_sigma ** 2 if self.config.gate_sigma is not None
                     else _CHI2_GATE.get(len(z), 3.0 ** 2 * len(z)))
            if d2 > limit:
                self.n_rejected += 1
                logger.debug("gated out observation (d2=%.1f > %.1f, dim %d)", d2, limit, len(z))
                return False
        K = self.P @ H.T @ S_inv
        self.x = self.x + K @ y
        I_KH = np.eye(6) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        return True

    def update_velocity(self, v_world_mps: np.ndarray, std_mps: float | np.ndarray | None = None,
                        gate: bool = True) -> bool:
        """Observe the velocity (3,) in world coordinates (the paper's observation)."""
        s = self.config.velocity_obs_std_mps if std_mps is None else std_mps
        R = np.diag(np.broadcast_to(np.asarray(s, float) ** 2, (3,)))
        H = np.hstack([np.zeros((3, 3)), np.eye(3)])
        return self.update(v_world_mps, H, R, gate)

    def update_height(self, z_m: float, std_m: float | None = None, gate: bool = True) -> bool:
        """Observe the height (world z) of the drone."""
        s = self.config.height_obs_std_m if std_m is None else std_m
        H = np.zeros((1, 6))
        H[0, 2] = 1.0
        return self.update(np.array([z_m]), H, np.array([[s ** 2]]), gate)

    def update_position(self, p_world_m: np.ndarray, cov_m2: np.ndarray, gate: bool = True) -> bool:
        """Observe the position (3,) with covariance (3, 3), e.g. from PnP against the map."""
        H = np.hstack([np.eye(3), np.zeros((3, 3))])
        return self.update(p_world_m, H, cov_m2, gate)
