"""Safety monitor: separation between drones, each drone's geofence, battery reserve.

It works on what the center knows — the *estimated* positions — and decides per drone: go on, hold
(hover until the conflict clears) or return to start. The true separation is checked afterwards by the
evaluation, from the simulator's truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.geometry import Box3


@dataclass(frozen=True)
class SafetyConfig:
    """Limits the monitor enforces."""

    min_separation_m: float = 2.0
    """Smallest allowed distance between two drones' estimated positions, metres (default: the gap G)."""
    geofence_margin_m: float = 1.0
    """How far a drone may stray outside its own flight volume before it is held, metres."""
    battery_reserve_frac: float = 0.10
    """Below this remaining battery fraction the drone returns to its start."""


@dataclass
class SafetyDecision:
    action: str
    """``go``, ``hold`` or ``return``."""
    reason: str = ""


class SafetyMonitor:
    """Keeps the latest estimated position of every drone and judges each drone's next step."""

    def __init__(self, flight_volumes: dict[str, Box3], config: SafetyConfig, priority: list[str]):
        self.volumes = flight_volumes
        self.cfg = config
        self.priority = {d: i for i, d in enumerate(priority)}  # lower index keeps going in a conflict
        self.positions: dict[str, np.ndarray] = {}
        self.active: set[str] = set(priority)

    def update_position(self, drone_id: str, p_world: np.ndarray) -> None:
        self.positions[drone_id] = np.asarray(p_world, float)

    def retire(self, drone_id: str) -> None:
        """A landed drone no longer constrains the others."""
        self.active.discard(drone_id)

    def min_separation_m(self) -> float:
        ids = [d for d in self.active if d in self.positions]
        best = np.inf
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                best = min(best, float(np.linalg.norm(self.positions[a] - self.positions[b])))
        return best

    def judge(self, drone_id: str, battery_frac: float | None, returning: bool) -> SafetyDecision:
        if battery_frac is not None and battery_frac < self.cfg.battery_reserve_frac and not returning:
            reserve = self.cfg.battery_reserve_frac
            return SafetyDecision("return", f"battery {battery_frac:.0%} below reserve {reserve:.0%}")
        p = self.positions.get(drone_id)
        if p is None:
            return SafetyDecision("go")
        for other in self.active:
            if other == drone_id or other not in self.positions:
                continue
            d = float(np.linalg.norm(self.positions[other] - p))
            if d < self.cfg.min_separation_m and self.priority.get(drone_id, 0) > self.priority.get(other, 0):
                return SafetyDecision("hold", f"{d:.2f} m from {other} (limit {self.cfg.min_separation_m:.2f} m)")
        vol = self.volumes.get(drone_id)
        if vol is not None and not vol.contains(p, self.cfg.geofence_margin_m)[0]:
            return SafetyDecision("geofence", f"outside its flight volume by {vol.distance(p)[0]:.2f} m")
        return SafetyDecision("go")
