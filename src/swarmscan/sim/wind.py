"""Wind: a steady component plus Ornstein-Uhlenbeck gusts, seeded, so drones never fly the plan exactly."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError


@dataclass(frozen=True)
class WindConfig:
    """Wind as felt by one drone; spatially uniform, gusts independent per drone."""

    steady_mps: float = 0.0
    """Mean horizontal wind speed, m/s."""
    direction_deg: float = 0.0
    """Direction the wind blows *towards*, degrees counter-clockwise from world +x."""
    gust_std_mps: float = 0.0
    """Standard deviation of each horizontal gust component, m/s."""
    gust_tau_s: float = 3.0
    """Correlation time of the gusts (Ornstein-Uhlenbeck), seconds."""
    vertical_gust_ratio: float = 0.3
    """Vertical gust standard deviation as a fraction of the horizontal one."""

    def __post_init__(self) -> None:
        if self.steady_mps < 0 or self.gust_std_mps < 0:
            raise ConfigError(f"wind speeds must be >= 0 (steady {self.steady_mps}, gust std {self.gust_std_mps})")
        if not self.gust_tau_s > 0:
            raise ConfigError(f"wind gust_tau_s {self.gust_tau_s} must be positive")
        if self.vertical_gust_ratio < 0:
            raise ConfigError(f"wind vertical_gust_ratio {self.vertical_gust_ratio} must be >= 0")

    @property
    def steady_vector_mps(self) -> np.ndarray:
        """Steady wind (3,) in world, m/s."""
        a = np.radians(self.direction_deg)
        return np.array([np.cos(a), np.sin(a), 0.0]) * self.steady_mps


class Wind:
    """Wind at one drone: call :meth:`step` once per physics step."""

    def __init__(self, config: WindConfig, rng: np.random.Generator):
        self.config = config
        self._rng = rng
        self._std = config.gust_std_mps * np.array([1.0, 1.0, config.vertical_gust_ratio])
        # start in the stationary distribution so the first seconds are as gusty as the rest
        self._gust = self._std * rng.standard_normal(3)

    @property
    def velocity_mps(self) -> np.ndarray:
        """Current wind (3,) in world, m/s."""
        return self.config.steady_vector_mps + self._gust

    def step(self, dt_s: float) -> np.ndarray:
        """Advance the gusts by ``dt_s`` (exact OU discretisation) and return the wind (3,), m/s."""
        a = np.exp(-dt_s / self.config.gust_tau_s)
        self._gust = a * self._gust + self._std * np.sqrt(1.0 - a * a) * self._rng.standard_normal(3)
        return self.velocity_mps
