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

from swarmscan.center.board import PreviousTickBoard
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
    """Keeps the estimated position of every drone and judges each drone's next step.

    Positions are published with the drone's frame time and the others' are read as they were before one's
    own frame time (:mod:`swarmscan.center.board`), so who yields does not depend on which pilot ran first."""

    def __init__(self, flight_volumes: dict[str, Box3], config: SafetyConfig, priority: list[str]):
        self.volumes = flight_volumes
        self.cfg = config
        self.priority = {d: i for i, d in enumerate(priority)}  # lower index keeps going in a conflict
        self._board = PreviousTickBoard()

    @property
    def positions(self) -> dict[str, np.ndarray]:
        """The newest estimated position of every drone, world metres."""
        return {d: self._board.latest(d)[0] for d in self._board.drones()}

    def update_position(self, drone_id: str, p_world: np.ndarray, pos_std_m: float = 0.0,
                        progress_s: float | None = None, t_s: float | None = None) -> None:
        """The drone's estimated position, its standard deviation (metres; NaN or unknown: 0) and its progress
        in plan time (seconds; unknown: the fixed priority alone decides who yields), at its frame time ``t_s``."""
        std = float(pos_std_m) if np.isfinite(pos_std_m) else 0.0
        self._board.publish(drone_id, t_s, (np.asarray(p_world, float), std,
                                            None if progress_s is None else float(progress_s)))

    def required_separation_m(self, a: str, b: str, t_s: float | None = None) -> float:
        """Estimated distance drones ``a`` (reading at ``t_s``) and ``b`` must keep, metres: the limit plus the
        uncertainty margin."""
        sa, sb = self._board.latest(a), self._board.seen_at(b, t_s)
        sigma = float(np.hypot(sa[1] if sa else 0.0, sb[1] if sb else 0.0))
        return self.cfg.min_separation_m + self.cfg.uncertainty_sigmas * sigma

    def _yields_to(self, mine: tuple, theirs: tuple, drone_id: str, other: str) -> bool:
        """Whether ``drone_id`` is the one of the two that holds: the one further ahead in plan time, on a tie
        (or without progress) the one of lower priority."""
        pa, pb = mine[2], theirs[2]
        if pa is not None and pb is not None and abs(pa - pb) > 1e-6:
            return pa > pb
        return self.priority.get(drone_id, 0) > self.priority.get(other, 0)

    def retire(self, drone_id: str, t_s: float | None = None) -> None:
        """A landed drone no longer constrains the others (for reads after ``t_s``)."""
        self._board.retire(drone_id, t_s)

    def min_separation_m(self) -> float:
        ids = [d for d in self._board.drones() if self._board.active_at(d, None)]
        pos = self.positions
        best = np.inf
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                best = min(best, float(np.linalg.norm(pos[a] - pos[b])))
        return best

    def judge(self, drone_id: str, battery_frac: float | None, returning: bool,
              t_s: float | None = None) -> SafetyDecision:
        """Go, hold, geofence or return for ``drone_id`` at its frame time ``t_s``."""
        if battery_frac is not None and battery_frac < self.cfg.battery_reserve_frac and not returning:
            reserve = self.cfg.battery_reserve_frac
            return SafetyDecision("return", f"battery {battery_frac:.0%} below reserve {reserve:.0%}")
        mine = self._board.latest(drone_id)
        if mine is None:
            return SafetyDecision("go")
        p = mine[0]
        for other in sorted(self._board.drones()):
            theirs = self._board.seen_at(other, t_s)
            if other == drone_id or theirs is None or not self._board.active_at(other, t_s):
                continue
            d = float(np.linalg.norm(theirs[0] - p))
            need = self.required_separation_m(drone_id, other, t_s)
            if d < need and self._yields_to(mine, theirs, drone_id, other):
                return SafetyDecision("hold", f"{d:.2f} m from {other} (limit {self.cfg.min_separation_m:.2f} m "
                                              f"+ uncertainty margin = {need:.2f} m)")
        vol = self.volumes.get(drone_id)
        if vol is not None and not vol.contains(p, self.cfg.geofence_margin_m)[0]:
            return SafetyDecision("geofence", f"outside its flight volume by {vol.distance(p)[0]:.2f} m")
        return SafetyDecision("go")
