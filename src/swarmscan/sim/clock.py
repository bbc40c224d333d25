"""The simulated mission clock: integer physics steps, fixed-rate tickers, and wall-clock pacing.

Time is kept as an integer step count so that a run of an hour has exactly the same tick times as the
first minute (no floating-point drift), which is what makes two runs with one seed identical.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from swarmscan.errors import ConfigError


class SimClock:
    """Simulated time, advanced one physics step at a time by the fleet."""

    def __init__(self, physics_rate_hz: float):
        if not physics_rate_hz > 0:
            raise ConfigError(f"physics rate {physics_rate_hz} Hz must be positive")
        self.physics_rate_hz = float(physics_rate_hz)
        self.dt_s = 1.0 / self.physics_rate_hz
        self.step_index = 0

    @property
    def t_s(self) -> float:
        """Current simulated time, seconds since the fleet was created."""
        return self.step_index * self.dt_s

    def now(self) -> float:
        return self.t_s

    def advance(self) -> None:
        self.step_index += 1

    def steps_for(self, seconds: float) -> int:
        """Number of whole physics steps covering ``seconds`` (at least 0)."""
        return max(0, int(math.ceil(seconds * self.physics_rate_hz - 1e-9)))


@dataclass(frozen=True)
class Ticker:
    """A sensor that fires at ``rate_hz`` on a clock stepping at ``physics_rate_hz``.

    Ticks fall on physics steps; when the rates do not divide, spacing alternates between the two nearest
    step counts (deterministically), keeping the average rate exact.
    """

    rate_hz: float
    """Firing rate, Hz; must not exceed the physics rate."""
    physics_rate_hz: float
    """Rate of the clock it rides on, Hz."""

    def __post_init__(self) -> None:
        if not (0 < self.rate_hz <= self.physics_rate_hz):
            raise ConfigError(f"sensor rate {self.rate_hz} Hz must be in (0, physics rate {self.physics_rate_hz} Hz]")

    def _count(self, step: int) -> int:
        return math.floor(step * self.rate_hz / self.physics_rate_hz + 1e-9)

    def is_tick(self, step: int) -> bool:
        """True if the sensor fires at physics step ``step`` (step 0 always fires)."""
        return step == 0 or self._count(step) > self._count(step - 1)


class WallPacer:
    """Maps wall-clock time to simulated time for the real-time mode (optionally faster or slower)."""

    def __init__(self, speed_factor: float = 1.0):
        if not speed_factor > 0:
            raise ConfigError(f"real-time speed factor {speed_factor} must be positive")
        self.speed_factor = float(speed_factor)
        self._wall0: float | None = None
        self._sim0 = 0.0

    def start(self, sim_t_s: float) -> None:
        """Anchor: simulated time ``sim_t_s`` corresponds to the wall clock now."""
        self._wall0 = time.monotonic()
        self._sim0 = float(sim_t_s)

    @property
    def started(self) -> bool:
        return self._wall0 is not None

    def target_t_s(self) -> float:
        """Simulated time that should have been reached by now."""
        if self._wall0 is None:
            return self._sim0
        return self._sim0 + (time.monotonic() - self._wall0) * self.speed_factor

    def wall_delay_s(self, sim_t_s: float) -> float:
        """Wall seconds until simulated time ``sim_t_s`` is due (0 if already due)."""
        return max(0.0, (sim_t_s - self.target_t_s()) / self.speed_factor)
