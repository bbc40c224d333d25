"""Safety monitor: separation between drones, each drone's geofence, battery reserve.

It works on what the center knows — the *estimated* positions and their uncertainty — and decides per
drone: go on, hold (hover until the conflict clears) or return to start. The true separation is checked
afterwards by the evaluation, from the simulator's truth.

Two estimates drift apart: two drones whose estimates are ``min_separation_m`` apart can truly be much
closer (measured on the paper's scenario: 1.13 m while the estimates said 3.57 m). So the separation
demanded grows with the drones' relative position uncertainty (both localizers' reported standard
deviations, independent: each drone's drift and start placement are its own). Of two drones too close, the
one *further ahead* in plan time yields, as the schedule keeper's rule does, so the drone furthest behind
always moves and no two rules can hold each other's drone forever.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.geometry import Box3


@dataclass(frozen=True)
class SafetyConfig:
    """Limits the monitor enforces."""

    min_separation_m: float = 2.0
    """Smallest allowed true distance between two drones, metres (the center takes the mission's)."""
    uncertainty_sigmas: float = 2.0
    """The estimated separation must exceed ``min_separation_m`` by this many standard deviations of the two
    drones' relative position uncertainty; 0 judges the estimates as if they were the truth."""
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
        self.std_m: dict[str, float] = {}
        self.progress_s: dict[str, float] = {}
        self.active: set[str] = set(priority)

    def update_position(self, drone_id: str, p_world: np.ndarray, pos_std_m: float = 0.0,
                        progress_s: float | None = None) -> None:
        """The drone's estimated position, its standard deviation (metres; NaN or unknown: 0) and its progress
        in plan time (seconds; unknown: the fixed priority alone decides who yields)."""
        self.positions[drone_id] = np.asarray(p_world, float)
        self.std_m[drone_id] = float(pos_std_m) if np.isfinite(pos_std_m) else 0.0
        if progress_s is not None:
            self.progress_s[drone_id] = float(progress_s)

    def required_separation_m(self, a: str, b: str) -> float:
        """Estimated distance drones ``a`` and ``b`` must keep, metres: the limit plus the uncertainty margin."""
        sigma = float(np.hypot(self.std_m.get(a, 0.0), self.std_m.get(b, 0.0)))
        return self.cfg.min_separation_m + self.cfg.uncertainty_sigmas * sigma

    def _yields_to(self, drone_id: str, other: str) -> bool:
        """Whether ``drone_id`` is the one of the two that holds: the one further ahead in plan time, on a tie
        (or without progress) the one of lower priority."""
        pa, pb = self.progress_s.get(drone_id), self.progress_s.get(other)
        if pa is not None and pb is not None and abs(pa - pb) > 1e-6:
            return pa > pb
        return self.priority.get(drone_id, 0) > self.priority.get(other, 0)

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
            need = self.required_separation_m(drone_id, other)
            if d < need and self._yields_to(drone_id, other):
                return SafetyDecision("hold", f"{d:.2f} m from {other} (limit {self.cfg.min_separation_m:.2f} m "
                                              f"+ uncertainty margin = {need:.2f} m)")
        vol = self.volumes.get(drone_id)
        if vol is not None and not vol.contains(p, self.cfg.geofence_margin_m)[0]:
            return SafetyDecision("geofence", f"outside its flight volume by {vol.distance(p)[0]:.2f} m")
        return SafetyDecision("go")
