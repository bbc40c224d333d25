"""Update a drone's remaining trajectory when the building turns out smaller than its rough bounds.

The paper (section 3): when a drone sees the building's vertical border (a corner) or its horizontal
border (the roof line), the center compares it with the pre-set bounds and updates the trajectory so
the drone does not fly far past the building. Here the update is a pure function on waypoints, so it
is easy to test and the same for every drone adapter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WALL_SEGMENTS = ("front", "back", "left", "right")
"""Segments whose rows run up a wall (their rows above the detected roof line are dropped)."""
SIDE_SEGMENTS = ("left", "right")
"""Side facade segments: D beyond the building's x ends."""


@dataclass(frozen=True)
class TrimmedPath:
    positions: np.ndarray
    yaw_rad: np.ndarray
    pitch_rad: np.ndarray
    segments: list[str]
    capture: np.ndarray
    removed: int
    plan_t_s: np.ndarray | None = None
    """The kept waypoints' planned arrival times, seconds (None when none were given)."""


def trim_path(positions: np.ndarray, yaw_rad: np.ndarray, pitch_rad: np.ndarray, segments: list[str],
              capture: np.ndarray, start: int, x_min: float | None = None, x_max: float | None = None,
              roof_z: float | None = None, row_step_m: float = 1.0, distance_m: float = 5.0,
              min_spacing_m: float = 0.05, wall_view: np.ndarray | None = None,
              rough_x_min: float | None = None, rough_x_max: float | None = None,
              plan_t_s: np.ndarray | None = None) -> TrimmedPath:
    """Clip the waypoints from index ``start`` on to the detected building extent.

    * ``x_min`` / ``x_max``: detected vertical borders; front, back and roof waypoints are clipped to them;
      side facade waypoints (``left``/``right``, which lie D beyond the rough x ends) beyond a detected border
      move in with the wall, by the border's distance from the rough bound ``rough_x_min`` / ``rough_x_max``
      (corner views keep aiming at the edge); without the rough bound, to D outside the detected border.
    * ``roof_z``: detected roof height; facade rows (front, back and sides) more than half a row above it are
      dropped, the roof snake is lowered to ``roof_z + distance_m``. On the side facades only captures that
      look straight at the wall (``wall_view`` (N,) bool; None: none known) are row points that may be dropped;
      their legs round the building's corners and the corner views are lowered to ``roof_z`` instead.
    Consecutive waypoints that end up closer than ``min_spacing_m`` merge (keeping any capture flag).
    ``plan_t_s``: the waypoints' planned times; the kept ones keep theirs, so a drone that skips part of its
    plan is ahead of the timetable by the time it skipped.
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
        elif seg in SIDE_SEGMENTS:  # by position, not label: a leg into one side may pass the other's corner
            if x_max is not None and P[i, 0] > x_max:
                P[i, 0] = P[i, 0] + (x_max - rough_x_max) if rough_x_max is not None \
                    else min(P[i, 0], x_max + distance_m)
            if x_min is not None and P[i, 0] < x_min:
                P[i, 0] = P[i, 0] + (x_min - rough_x_min) if rough_x_min is not None \
                    else max(P[i, 0], x_min - distance_m)
        if roof_z is not None:
            side_row = seg in SIDE_SEGMENTS and wall_view is not None and bool(capture[i]) and bool(wall_view[i])
            if seg in SIDE_SEGMENTS and not side_row:
                # a leg round the building's corner or a corner view: lowered, never dropped (without a corner
                # point the leg would cut straight past the building's edge, closer than D)
                P[i, 2] = min(P[i, 2], roof_z)
            elif seg in WALL_SEGMENTS and P[i, 2] > roof_z + 0.5 * row_step_m:
                keep[i] = False
            elif seg == "roof":
                P[i, 2] = min(P[i, 2], roof_z + distance_m)
    out_idx: list[int] = []
    cap = np.asarray(capture, bool).copy()
    t = None if plan_t_s is None else np.asarray(plan_t_s, float).copy()
    for i in range(len(P)):
        if not keep[i]:
            continue
        if out_idx and i >= start and np.linalg.norm(P[i] - P[out_idx[-1]]) < min_spacing_m \
                and segments[i] == segments[out_idx[-1]]:
            cap[out_idx[-1]] |= cap[i]
            if t is not None:  # reaching the merged point is reaching both: the later planned time
                t[out_idx[-1]] = t[i]
            continue
        out_idx.append(i)
    idx = np.asarray(out_idx, int)
    return TrimmedPath(P[idx], np.asarray(yaw_rad)[idx], np.asarray(pitch_rad)[idx], [segments[i] for i in idx],
                       cap[idx], len(P) - len(idx), None if t is None else t[idx])


def path_length_m(positions: np.ndarray) -> float:
    P = np.asarray(positions, float)
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()) if len(P) > 1 else 0.0
