"""Even division of the building into N non-touching sub-areas along x (paper Figure 1).

Sub-areas are slabs of equal width ``(x - (N - 1) G) / N`` separated by the gap G: a drone never
needs to leave its slab to scan its part of front, roof and back, so trajectories cannot cross.
"""

from __future__ import annotations

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3


def divide_building(building: Box3, n_drones: int, gap_m: float) -> list[Box3]:
    """``n_drones`` slabs of ``building`` along x, left to right, ``gap_m`` apart (full y and z extent)."""
    if int(n_drones) != n_drones or n_drones < 1:
        raise ConfigError(f"the number of drones must be a whole number >= 1, got {n_drones}")
    if not (gap_m >= 0.0) or not np.isfinite(gap_m):
        raise ConfigError(f"gap G must be a finite number >= 0 metres, got {gap_m}")
    x0, x1 = float(building.min[0]), float(building.max[0])
    width = (x1 - x0 - (n_drones - 1) * gap_m) / n_drones
    if width <= 0.0:
        raise ConfigError(f"gap {gap_m:g} m leaves no room for {n_drones} sub-areas along x = {x1 - x0:g} m; "
                          f"use a gap below {(x1 - x0) / max(n_drones - 1, 1):g} m or fewer drones")
    out = []
    for i in range(n_drones):
        lo = x0 + i * (width + gap_m)
        hi = x1 if i == n_drones - 1 else lo + width
        out.append(Box3(np.array([lo, building.min[1], building.min[2]]),
                        np.array([hi, building.max[1], building.max[2]])))
    return out


def airspace_of(subarea: Box3, building: Box3, distance_m: float, margin_m: float,
                sides: tuple[str, ...] = ()) -> Box3:
    """The air a drone scanning ``subarea`` at distance D uses: the slab grown by D + margin in y and up, and
    outwards in x past each side facade it scans (``sides``: ``left`` and/or ``right``).

    Only the first sub-area reaches the building's -x end and only the last its +x end, so growing them
    outwards keeps every airspace disjoint from the others (and the gap G between neighbours unchanged).
    """
    grow = distance_m + margin_m
    x_lo = float(subarea.min[0]) - (grow if "left" in sides else 0.0)
    x_hi = float(subarea.max[0]) + (grow if "right" in sides else 0.0)
    return Box3(np.array([x_lo, building.min[1] - grow, building.min[2]]),
                np.array([x_hi, building.max[1] + grow, building.max[2] + grow]))
