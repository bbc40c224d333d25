"""Check the planned motion of all drones over time: separation, distance to the building, airspaces.

Every drone flies straight legs between its timed waypoints, so between two consecutive breakpoints of
a pair of drones their relative motion is linear and the closest approach has a closed form. The check
is exact (no time sampling), and pairs whose whole paths' bounding boxes are far apart are skipped.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field

import numpy as np

from swarmscan.geometry import Box3

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DeconflictionReport:
    """Outcome of the planned-motion check."""

    min_separation_m: float
    """Smallest distance between two drones at the same time (inf for a single drone)."""
    closest_pair: tuple[str, str] | None
    """The two drones that come closest."""
    closest_time_s: float | None
    """When they do."""
    min_distance_to_building_m: float
    """Smallest distance of any drone to the building box."""
    intrusions: list[str] = field(default_factory=list)
    """Descriptions of legs that enter another drone's airspace."""

    def ok(self, min_separation_m: float, tol_m: float = 1e-6) -> bool:
        return self.min_separation_m >= min_separation_m - tol_m and not self.intrusions

    def to_dict(self) -> dict:
        return {"min_separation_m": self.min_separation_m, "closest_pair": list(self.closest_pair or []),
                "closest_time_s": self.closest_time_s, "min_distance_to_building_m": self.min_distance_to_building_m,
                "intrusions": list(self.intrusions)}


def _pair_min_distance(ta: np.ndarray, pa: np.ndarray, tb: np.ndarray, pb: np.ndarray) -> tuple[float, float]:
    """Closest approach (distance, time) of two piecewise-linear timed paths (positions held outside their time)."""
    t = np.union1d(ta, tb)
    ra = np.stack([np.interp(t, ta, pa[:, k]) for k in range(3)], axis=1)
    rb = np.stack([np.interp(t, tb, pb[:, k]) for k in range(3)], axis=1)
    r = ra - rb
    r0, r1 = r[:-1], r[1:]
    dr = r1 - r0
    denom = np.einsum("ij,ij->i", dr, dr)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denom > 1e-12, -np.einsum("ij,ij->i", r0, dr) / denom, 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = r0 + s[:, None] * dr
    d = np.linalg.norm(closest, axis=1)
    if len(d) == 0:
        return float(np.linalg.norm(r[0])), float(t[0])
    i = int(np.argmin(d))
    return float(d[i]), float(t[i] + s[i] * (t[i + 1] - t[i]))


def _densify(p: np.ndarray, step_m: float) -> np.ndarray:
    """Points along the polyline ``p`` (N, 3) at most ``step_m`` apart (for distance-to-box checks)."""
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        s = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + s * (b - a))
    return np.concatenate(out, axis=0)


def check_plans(ids: list[str], times: list[np.ndarray], positions: list[np.ndarray], building: Box3,
                airspaces: list[Box3], step_m: float = 0.25) -> DeconflictionReport:
    """Simulate the timed paths of all drones and measure what matters for safety.

    ``times[i]`` (N_i,) and ``positions[i]`` (N_i, 3) are drone i's waypoints; ``airspaces[i]`` its own air.
    A leg intrudes when a point of it lies strictly inside another drone's airspace.
    """
    n = len(ids)
    boxes = [Box3(p.min(axis=0), p.max(axis=0)) for p in positions]
    pairs = sorted(((boxes[i].gap(boxes[j]), i, j) for i, j in itertools.combinations(range(n), 2)))
    best, best_pair, best_t = float("inf"), None, None
    for gap, i, j in pairs:
        if gap >= best:
            break
        d, t = _pair_min_distance(times[i], positions[i], times[j], positions[j])
        if d < best:
            best, best_pair, best_t = d, (ids[i], ids[j]), t
    min_bld = float("inf")
    intrusions: list[str] = []
    for i in range(n):
        dense = _densify(positions[i], step_m)
        min_bld = min(min_bld, float(building.distance(dense).min()))
        lo, hi = boxes[i].min, boxes[i].max
        for j in range(n):
            a = airspaces[j]
            if j == i or np.any(lo >= a.max) or np.any(hi <= a.min):
                continue  # the path's bounding box does not reach into that airspace
            inside = np.all((dense > a.min + 1e-6) & (dense < a.max - 1e-6), axis=1)
            if inside.any():
                p = dense[int(np.argmax(inside))]
                intrusions.append(f"{ids[i]} enters the airspace of {ids[j]} at "
                                  f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) m")
    log.debug("deconfliction: min separation %.2f m (%s), min distance to building %.2f m",
              best, best_pair, min_bld)
    return DeconflictionReport(best, best_pair, best_t, min_bld, intrusions)
