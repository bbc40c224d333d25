"""What corrected each drone's estimate during the flight, kept for after it.

In flight the center can only correct a drone's estimate from the moment a reference is seen onwards; after the
flight a smoother (:mod:`swarmscan.perception.smoother`) can also correct what came before it. It needs the
references (the surveyed-target sightings: where the targets put the camera, and where the drone thought it was)
and the jumps of the estimate that were not motion (the frame shifts the consensus filter made, and the
localizer's own corrections). They are saved with the trajectories as ``trajectories/corrections.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError
from swarmscan.run_folder import atomic_write_text


@dataclass(frozen=True)
class TargetSighting:
    """One keyframe's camera pose solved on the surveyed targets."""

    t_s: float
    """The keyframe's time, seconds."""
    position_world_m: np.ndarray
    """The camera centre the targets put it at, in the world frame (3,), metres."""
    estimate_world_m: np.ndarray
    """The drone's own estimate of it then (3,), metres."""
    ids: tuple[int, ...]
    """The markers it rests on."""
    rms_px: float
    """Reprojection error of their corners, pixels."""


@dataclass
class DroneCorrections:
    """One drone's corrections of a flight."""

    target_sightings: list[TargetSighting] = field(default_factory=list)
    """Every target fix, in time order."""
    frame_shifts: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(frame time, shift (3,) in metres) for each shift of its frame it took: its estimate jumped by the shift at
    that frame, the drone did not move."""
    estimate_jumps: list[tuple[float, np.ndarray, str]] = field(default_factory=list)
    """(frame time, jump (3,) in metres, kind) for each correction the localizer made to its own estimate
    (``DroneLocalizer.corrections_taken``: ``rescale``, ``heading``, ``anchor``, ``window``): not motion either."""
    camera_fixes: list[tuple[float, np.ndarray]] = field(default_factory=list)
    """(frame time, camera centre (3,) in the world frame, metres) of stored images as a photogrammetry model put
    on the surveyed targets has them (not saved with the flight: added after the reconstruction)."""


def save_corrections(path: Path, corrections: dict[str, DroneCorrections]) -> None:
    doc = {"drones": {d: {
        "target_sightings": [{"t_s": s.t_s, "position_world_m": np.round(s.position_world_m, 5).tolist(),
                              "estimate_world_m": np.round(s.estimate_world_m, 5).tolist(), "ids": list(s.ids),
                              "rms_px": round(s.rms_px, 4)} for s in c.target_sightings],
        "frame_shifts": [{"t_s": t, "shift_m": np.round(v, 5).tolist()} for t, v in c.frame_shifts],
        "estimate_jumps": [{"t_s": t, "jump_m": np.round(v, 5).tolist(), "kind": k} for t, v, k in c.estimate_jumps]}
        for d, c in corrections.items()}}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(path), json.dumps(doc, indent=1) + "\n")


def load_corrections(path: Path) -> dict[str, DroneCorrections]:
    """Read ``corrections.json``; a missing or malformed file is an :class:`InputDataError` saying which."""
    path = Path(path)
    if not path.is_file():
        raise InputDataError(f"{path} not found: no corrections were recorded (fly with targets and consensus on)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        return {d: DroneCorrections(
            [TargetSighting(float(s["t_s"]), np.asarray(s["position_world_m"], float).reshape(3),
                            np.asarray(s["estimate_world_m"], float).reshape(3), tuple(int(i) for i in s["ids"]),
                            float(s["rms_px"])) for s in c.get("target_sightings", [])],
            [(float(f["t_s"]), np.asarray(f["shift_m"], float).reshape(3)) for f in c.get("frame_shifts", [])],
            [(float(f["t_s"]), np.asarray(f["jump_m"], float).reshape(3), str(f["kind"]))
             for f in c.get("estimate_jumps", [])])
            for d, c in doc["drones"].items()}
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise InputDataError(f"{path} is not a corrections file ({type(e).__name__}: {e}); re-run the flight") from None
