"""The mission event log: every safety decision, edge detection and state change, as JSON lines."""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    """One thing worth knowing afterwards."""

    t_s: float
    """Mission clock time, seconds."""
    drone_id: str
    """Drone concerned ('' for fleet-wide events)."""
    kind: str
    """Short machine-readable kind, e.g. ``separation_hold``, ``corner_detected``, ``battery_return``."""
    message: str
    """One human-readable line."""
    data: dict = field(default_factory=dict)
    """Numbers behind the decision."""


class EventLog:
    """Appends events to ``events.jsonl`` (flushed per line) and keeps them in memory."""

    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path else None
        self.events: list[Event] = []
        self._lock = threading.Lock()
        self._fh = open(self.path, "a", encoding="utf-8") if self.path else None  # noqa: SIM115

    def emit(self, t_s: float, drone_id: str, kind: str, message: str, **data) -> Event:
        ev = Event(float(t_s), drone_id, kind, message, {k: _plain(v) for k, v in data.items()})
        with self._lock:
            self.events.append(ev)
            if self._fh:
                self._fh.write(json.dumps(asdict(ev)) + "\n")
                self._fh.flush()
        log.info("[t=%.1fs %s] %s", ev.t_s, drone_id or "fleet", message)
        return ev

    def of_kind(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]

    def close(self) -> None:
        if self._fh:
            self._fh.close()
            self._fh = None


def _plain(v):
    try:
        import numpy as np

        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, np.generic):
            return v.item()
    except ImportError:  # pragma: no cover
        pass
    return v
