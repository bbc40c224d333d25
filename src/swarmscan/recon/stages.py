"""A resumable chain of stages (after OpenDroneMap's): skip what is done, rerun from a named stage.

A stage is up to date when its completion marker exists, was written with the same stage settings, all
its outputs exist, and no input is newer than the marker. Markers are written only after a stage
succeeded, and deleted before it runs again, so a half-written output is never taken for a result.
A failing stage raises an error naming the stage; outputs of earlier stages are left untouched.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from swarmscan.errors import ReconstructionError, SwarmScanError
from swarmscan.run_folder import atomic_write_json

log = logging.getLogger(__name__)


@dataclass
class Stage:
    """One step of the chain."""

    name: str
    """Name used by ``--rerun-from`` and in error messages."""
    run: Callable[[], dict | None]
    """Does the work; returns a JSON-able summary."""
    inputs: Callable[[], Sequence[Path]]
    """Files whose change makes the stage stale (evaluated lazily, when the stage is reached)."""
    outputs: Sequence[Path]
    """Files or folders the stage produces."""
    settings: dict = field(default_factory=dict)
    """Configuration the stage depends on; a change makes it stale."""


def _fingerprint(settings: dict) -> str:
    return hashlib.sha1(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except FileNotFoundError:
        return float("inf")


class StageChain:
    """Runs stages in order, resuming from markers in ``state_dir``."""

    def __init__(self, stages: list[Stage], state_dir: Path):
        self.stages = stages
        self.state_dir = Path(state_dir)
        names = [s.name for s in stages]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate stage names {names}")

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.stages]

    def marker(self, name: str) -> Path:
        return self.state_dir / f"{name}.json"

    def is_up_to_date(self, stage: Stage) -> bool:
        m = self.marker(stage.name)
        if not m.exists():
            return False
        try:
            info = json.loads(m.read_text())
        except (OSError, ValueError):
            return False
        if info.get("settings") != _fingerprint(stage.settings):
            return False
        if not all(Path(o).exists() for o in stage.outputs):
            return False
        t_done = _mtime(m)
        return all(_mtime(Path(i)) <= t_done for i in stage.inputs() if Path(i).exists())

    def run(self, rerun_from: str | None = None, until: str | None = None) -> dict[str, dict]:
        """Run the chain; returns {stage: {"skipped": bool, "seconds": float, "summary": dict}}."""
        if rerun_from is not None and rerun_from not in self.names:
            raise ReconstructionError(f"--rerun-from {rerun_from}: no such stage (stages: {', '.join(self.names)})")
        forced = False
        report: dict[str, dict] = {}
        self.state_dir.mkdir(parents=True, exist_ok=True)
        for stage in self.stages:
            forced = forced or stage.name == rerun_from
            if not forced and self.is_up_to_date(stage):
                info = json.loads(self.marker(stage.name).read_text())
                log.info("stage %s: up to date, skipped", stage.name)
                report[stage.name] = {"skipped": True, "seconds": info.get("seconds", 0.0),
                                      "summary": info.get("summary", {})}
            else:
                # Everything after a rerun stage is rerun as well (its inputs are about to change).
                forced = True
                self.marker(stage.name).unlink(missing_ok=True)
                log.info("stage %s: running", stage.name)
                t0 = time.perf_counter()
                try:
                    summary = stage.run() or {}
                except SwarmScanError as exc:
                    msg = str(exc)
                    if msg.startswith(f"{stage.name}: "):
                        msg = msg[len(stage.name) + 2:]
                    raise type(exc)(f"stage '{stage.name}' failed: {msg}") from exc
                except (RuntimeError, ValueError, OSError, MemoryError) as exc:
                    raise ReconstructionError(f"stage '{stage.name}' failed: {type(exc).__name__}: {exc}") from exc
                dt = time.perf_counter() - t0
                atomic_write_json(self.marker(stage.name), {"stage": stage.name, "settings": _fingerprint(
                    stage.settings), "seconds": dt, "summary": summary, "finished": time.time()})
                log.info("stage %s: done in %.1f s", stage.name, dt)
                report[stage.name] = {"skipped": False, "seconds": dt, "summary": summary}
            if until is not None and stage.name == until:
                break
        return report
