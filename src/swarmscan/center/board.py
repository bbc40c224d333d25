"""What one drone's pilot may know of the others at a given time: their states of the previous tick.

The pilots run concurrently: each localizer works in its own thread and its pilot decides as soon as it
returns, so within one frame tick some drones have already published this tick's position and progress when
another reads them, and some have not — which one depends on the threads' timing. Decisions that read
neighbours (who waits for whom on the timetable, who yields when two come close) then differ from run to run,
and so does the flight (measured on the paper's scenario: the two drones that wait for the middle one flew
different paths in two runs of the same seed, d0's MAE 0.89 and 0.53 m, while the middle one, which never waits,
flew the same to the last digit; with this board two runs at different machine loads wrote byte-identical
trajectories). Reading each neighbour's newest state published *strictly before* one's own frame time removes
the race: in lock-step every drone finishes tick k-1 before the clock reaches tick k, so a read at tick k
always sees tick k-1, in whatever order the pilots run. In real time the information is at most one frame
older than the newest.
"""

from __future__ import annotations

from collections import deque
from typing import Any


class PreviousTickBoard:
    """Each drone's published states with their times, and the retirements."""

    def __init__(self, depth: int = 3) -> None:
        """``depth``: how many states are kept per drone (two suffice in lock-step: this tick's and the last)."""
        self._states: dict[str, deque[tuple[float, Any]]] = {}
        self._retired_at: dict[str, float] = {}
        self._depth = depth

    def publish(self, drone_id: str, t_s: float | None, value: Any) -> None:
        """Drone ``drone_id``'s state at its frame time ``t_s`` (None: timeless, seen by every later read)."""
        q = self._states.setdefault(drone_id, deque(maxlen=self._depth))
        q.append((float("-inf") if t_s is None else float(t_s), value))

    def latest(self, drone_id: str) -> Any | None:
        """The newest state of a drone, for the drone itself."""
        q = self._states.get(drone_id)
        return q[-1][1] if q else None

    def seen_at(self, drone_id: str, t_s: float | None) -> Any | None:
        """The state of ``drone_id`` another drone may use at time ``t_s``: the newest published strictly
        before it (None: the newest of all), or None if there is none yet."""
        q = self._states.get(drone_id)
        if not q:
            return None
        if t_s is None:
            return q[-1][1]
        for t, v in reversed(q):
            if t < t_s:
                return v
        return None

    def retire(self, drone_id: str, t_s: float | None = None) -> None:
        """The drone stops counting for reads after ``t_s`` (None: for every read from now on)."""
        self._retired_at.setdefault(drone_id, float("-inf") if t_s is None else float(t_s))

    def active_at(self, drone_id: str, t_s: float | None) -> bool:
        """Whether a read at ``t_s`` (None: now) still counts the drone."""
        r = self._retired_at.get(drone_id)
        if r is None:
            return True
        return t_s is not None and t_s <= r

    def drones(self) -> list[str]:
        return list(self._states)
