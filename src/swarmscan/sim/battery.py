"""Battery: drains with airborne time (hover power) and with speed (distance flown).

The model is calibrated so that flying level at ``cruise_speed_mps`` lasts exactly ``battery_s`` — the
planner's trajectory resource v·t_battery (paper formula 1) — while hovering lasts longer
(``battery_s / hover_share``) and climbing costs extra.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarmscan.errors import ConfigError


@dataclass(frozen=True)
class BatteryConfig:
    """Energy model of one drone's battery."""

    battery_s: float = 300.0
    """Flight time when cruising level at ``cruise_speed_mps``, seconds."""
    cruise_speed_mps: float = 1.0
    """Speed at which ``battery_s`` holds, m/s."""
    hover_share: float = 0.8
    """Fraction of the cruise power drawn when hovering (0..1]; the rest grows linearly with speed."""
    climb_share: float = 0.5
    """Extra power when climbing at ``cruise_speed_mps``, as a fraction of cruise power."""
    initial_frac: float = 1.0
    """Charge at start, 0..1."""

    def __post_init__(self) -> None:
        if not self.battery_s > 0:
            raise ConfigError(f"battery_s {self.battery_s} must be positive")
        if not self.cruise_speed_mps > 0:
            raise ConfigError(f"battery cruise_speed_mps {self.cruise_speed_mps} must be positive")
        if not (0 < self.hover_share <= 1):
            raise ConfigError(f"battery hover_share {self.hover_share} must be in (0, 1]")
        if self.climb_share < 0:
            raise ConfigError(f"battery climb_share {self.climb_share} must be >= 0")
        if not (0 < self.initial_frac <= 1):
            raise ConfigError(f"battery initial_frac {self.initial_frac} must be in (0, 1]")

    @staticmethod
    def tello() -> BatteryConfig:
        """DJI Tello as the paper quotes it (section 4.1): 13 minutes at 8 m/s."""
        return BatteryConfig(battery_s=13 * 60.0, cruise_speed_mps=8.0)

    @staticmethod
    def paper() -> BatteryConfig:
        """The paper's simulation (section 4.2): 5 minutes at 1 m/s."""
        return BatteryConfig(battery_s=300.0, cruise_speed_mps=1.0)

    def drain_rate_per_s(self, horizontal_speed_mps: float, climb_rate_mps: float = 0.0) -> float:
        """Fraction of the charge used per airborne second at the given speed and climb rate."""
        speed_share = (1.0 - self.hover_share) * horizontal_speed_mps / self.cruise_speed_mps
        climb = self.climb_share * max(climb_rate_mps, 0.0) / self.cruise_speed_mps
        return (self.hover_share + speed_share + climb) / self.battery_s


class Battery:
    """State of charge of one drone."""

    def __init__(self, config: BatteryConfig):
        self.config = config
        self.frac = config.initial_frac
        """Remaining charge, 0..1 (true value; telemetry reports it quantised)."""

    @property
    def empty(self) -> bool:
        return self.frac <= 0.0

    def drain(self, dt_s: float, horizontal_speed_mps: float, climb_rate_mps: float, airborne: bool) -> float:
        """Use the energy of ``dt_s`` seconds of flight (nothing on the ground); return the new charge."""
        if airborne:
            self.frac = max(0.0, self.frac - dt_s * self.config.drain_rate_per_s(horizontal_speed_mps, climb_rate_mps))
        return self.frac
