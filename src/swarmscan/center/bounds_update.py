"""Update a drone's remaining trajectory when the building turns out smaller than its rough bounds.

The paper (section 3): when a drone sees the building's vertical border (a corner) or its horizontal
border (the roof line), the center compares it with the pre-set bounds and updates the trajectory so
the drone does not fly far past the building. Here the update is a pure function on waypoints, so it
is easy to test and the same for every drone adapter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrimmedPath:
    positions: np.ndarray
    yaw_rad: np.ndarray
    pitch_rad: np.ndarray
    segments: list[str]
    capture: np.ndarray
    removed: int


def trim_path(positions: np.ndarray, yaw_rad: np.ndarray, pitch_rad: np.ndarray, segments: list[str],
              capture: np.ndarray, start: int, x_min: float | None = None, x_max: float | None = None,
              roof_z: float | None = None, row_step_m: float = 1.0, distance_m: float = 5.0,
              min_spacing_m: float = 0.05) -> TrimmedPath:
    """Clip the waypoints from index ``start`` on to the detected building extent.

    * ``x_min`` / ``x_max``: detected vertical borders; facade and roof waypoints are clipped to them.
    * ``roof_z``: detected roof height; facade rows more than half a row above it are dropped, the roof
      snake is lowered to ``roof_z + distance_m``.
    Consecutive waypoints that end up closer than ``min_spacing_m`` merge (keeping any capture flag).
    """
    P = np.asarray(positions, float).copy()
    keep = np.ones(len(P), bool)
    for i in range(start, len(P)):
        seg = segments[i]
        if seg in ("front", "back", "roof"):
            if x_max is not None:
                P[i, 0] = min(P[i, 0], x_max)
            if x_min is not None:
                P[i, 0] = max(P[i, 0], x_min)
        if roof_z is not None:
            if seg in ("front", "back") and P[i, 2] > roof_z + 0.5 * row_step_m:
                keep[i] = False
            elif seg == "roof":
                P[i, 2] = min(P[i, 2], roof_z + distance_m)
    out_idx: list[int] = []
    cap = np.asarray(capture, bool).copy()
    for i in range(len(P)):
        if not keep[i]:
            continue
        if out_idx and i >= start and np.linalg.norm(P[i] - P[out_idx[-1]]) < min_spacing_m \
                and segments[i] == segments[out_idx[-1]]:
            cap[out_idx[-1]] |= cap[i]
            continue
        out_idx.append(i)
    idx = np.asarray(out_idx, int)
    return TrimmedPath(P[idx], np.asarray(yaw_rad)[idx], np.asarray(pitch_rad)[idx], [segments[i] for i in idx],
                       cap[idx], len(P) - len(idx))


def path_length_m(positions: np.ndarray) -> float:
    P = np.asarray(positions, float)
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()) if len(P) > 1 else 0.0
