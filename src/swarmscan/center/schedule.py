"""Schedule keeping: neighbouring drones stay on the plan's common timetable.

Why: the planner proves separation in time, not in space. Neighbouring sub-areas are only the gap G apart,
so two drones keep their distance (22 m in the paper's plan) because each is at a different place of its
snake *at the same time*. In flight the timetables slip: a drone that trims its path to a detected corner
or roof line, or that flies faster than planned, gets ahead of its neighbour, and with enough slip two
drones scan the shared border at once (measured on the paper's scenario: 1.13 m apart on the roof while the
estimates said 3.57 m). The keeper measures each drone's progress in *plan time* (the planned arrival time
interpolated along the current leg) and makes a drone more than ``max_lead_s`` ahead of an active
neighbour wait, hovering, until the neighbour has caught up to within ``resume_lead_s``.

The drone furthest behind never waits (it has no neighbour behind it), so the rule cannot deadlock; the
safety monitor uses the same progress to decide which of two drones too close to each other yields.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.center.board import PreviousTickBoard
from swarmscan.geometry import Box3


@dataclass(frozen=True)
class ScheduleConfig:
    """How closely neighbouring drones keep to the plan's timetable."""

    enabled: bool = True
    """Keep neighbouring drones on the common timetable (off: each drone flies its plan as fast as it can)."""
    max_lead_s: float = 8.0
    """A drone this far ahead of an active neighbour in plan time waits, seconds (at the paper's 1 m/s, a lead
    of 8 s eats 8 m of the plan's separation)."""
    resume_lead_s: float = 4.0
    """A waiting drone goes on once its lead is down to this, seconds: without the hysteresis it would stop and
    go at every frame (jerky images, an event per frame)."""
    neighbour_distance_m: float = 10.0
    """Drones whose airspaces come closer than this are neighbours, metres (adjacent sub-areas are the gap G
    apart; the next-but-one are a whole sub-area away and need no common timetable)."""


def plan_progress_s(plan_t_s: np.ndarray, positions: np.ndarray, index: int, p_world: np.ndarray) -> float:
    """Plan time reached by a drone at ``p_world`` flying towards waypoint ``index``, seconds.

    The planned arrival time of the last waypoint reached, plus the fraction of the current leg already
    flown (projected on the leg) times the leg's planned duration.
    """
    t = np.asarray(plan_t_s, float)
    n = len(t)
    if n == 0:
        return 0.0
    if index <= 0:
        return float(t[0])
    if index >= n:
        return float(t[-1])
    a, b = np.asarray(positions[index - 1], float), np.asarray(positions[index], float)
    leg = b - a
    length2 = float(leg @ leg)
    frac = 0.0 if length2 < 1e-12 else float(np.clip((np.asarray(p_world, float) - a) @ leg / length2, 0.0, 1.0))
    return float(t[index - 1] + frac * (t[index] - t[index - 1]))


def neighbours(airspaces: dict[str, Box3], distance_m: float) -> dict[str, set[str]]:
    """Pairs of drones whose airspaces come closer than ``distance_m`` (boxes touching or overlapping: 0)."""
    ids = list(airspaces)
    out: dict[str, set[str]] = {d: set() for d in ids}
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            if airspaces[a].gap(airspaces[b]) < distance_m:
                out[a].add(b)
                out[b].add(a)
    return out


class ScheduleKeeper:
    """Keeps every drone's plan progress and tells a drone that is too far ahead of a neighbour to wait.

    Progress is published with the drone's frame time and a neighbour's is read as it was before one's own
    frame time (:mod:`swarmscan.center.board`), so the decisions do not depend on which pilot ran first."""

    def __init__(self, airspaces: dict[str, Box3], config: ScheduleConfig):
        self.cfg = config
        self.neighbours = neighbours(airspaces, config.neighbour_distance_m)
        self._board = PreviousTickBoard()
        self.waiting: set[str] = set()

    def update(self, drone_id: str, progress_s: float, t_s: float | None = None) -> None:
        """Drone ``drone_id`` has reached ``progress_s`` of plan time at its frame time ``t_s``."""
        self._board.publish(drone_id, t_s, float(progress_s))

    def retire(self, drone_id: str, t_s: float | None = None) -> None:
        """A drone that has landed, or left the plan (returning on low battery), no longer sets the pace (for
        reads after ``t_s``)."""
        self._board.retire(drone_id, t_s)
        self.waiting.discard(drone_id)

    def wait_for(self, drone_id: str, t_s: float | None = None) -> tuple[str, float] | None:
        """The neighbour ``drone_id`` must wait for at its frame time ``t_s`` and by how much it leads it (s),
        or None to go on."""
        mine = self._board.latest(drone_id)
        if not self.cfg.enabled or mine is None or not self._board.active_at(drone_id, None):
            return None
        limit = self.cfg.resume_lead_s if drone_id in self.waiting else self.cfg.max_lead_s
        worst: tuple[str, float] | None = None
        for other in sorted(self.neighbours.get(drone_id, ())):
            theirs = self._board.seen_at(other, t_s)
            if theirs is None or not self._board.active_at(other, t_s):
                continue
            lead = mine - theirs
            if lead > limit and (worst is None or lead > worst[1]):
                worst = (other, lead)
        if worst is None:
            self.waiting.discard(drone_id)
        else:
            self.waiting.add(drone_id)
        return worst
