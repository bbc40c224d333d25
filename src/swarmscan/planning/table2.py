"""The paper's Table 2 as data, and its reproduction.

The paper does not state how Table 2 was computed. Every one of its 18 rows follows (DESIGN.md §5) from

* ``turns = (R - y - 2z) N_drones / x`` — formula (5) with H_r = z and R the trajectory resource v*t;
* ``H = (x + y + z) / turns``;
* ``overlap = max(0, 1 - H / b)`` with ``b = 2D`` (the paper assumes an FOV factor of about 1);
* quality from the overlap (high >= 0.5, average >= 0.4, low > 0, fail otherwise).

That is the *paper's* convention; the planner checks real trajectories instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarmscan.planning.formulas import max_turns_multi, overlap_for_step, quality_for_overlap


@dataclass(frozen=True)
class Table2Row:
    """One row of the paper's Table 2 with the figures it prints."""

    x_m: float
    """Building length X, metres."""
    y_m: float
    """Building width Y, metres."""
    z_m: float
    """Building height Z, metres."""
    n_drones: int
    """Number of drones."""
    resource_m: float
    """Trajectory resource (speed times battery time), metres."""
    distance_m: float
    """Distance to the building D, metres."""
    overlap: float
    """Overlap of images as printed (two decimals)."""
    quality: str
    """Expected quality of photogrammetry as printed."""


_ROWS = """
100 50 30 1 1200 15 0.45 average
100 50 30 2 1200 5 0.17 low
100 50 30 2 1200 10 0.59 high
100 50 30 2 2400 5 0.61 high
100 50 30 2 2400 10 0.80 high
100 50 30 3 1200 5 0.45 average
100 50 30 3 1200 10 0.72 high
100 50 30 3 2400 5 0.74 high
100 50 30 3 2400 10 0.87 high
200 100 50 2 2400 10 0.20 low
200 100 50 3 1200 5 0 fail
200 100 50 3 1200 10 0 fail
200 100 50 3 2400 5 0 fail
200 100 50 3 2400 10 0.47 average
200 100 50 4 1200 5 0 fail
200 100 50 4 1200 10 0.13 low
200 100 50 4 2400 5 0.20 low
200 100 50 4 2400 10 0.60 high
"""

PAPER_TABLE2: tuple[Table2Row, ...] = tuple(
    Table2Row(float(p[0]), float(p[1]), float(p[2]), int(p[3]), float(p[4]), float(p[5]), float(p[6]), p[7])
    for p in (line.split() for line in _ROWS.strip().splitlines())
)
"""The 18 rows of the paper's Table 2, in its order."""


@dataclass(frozen=True)
class Table2Estimate:
    """Figures computed with the paper's Table 2 convention."""

    turns: float
    """Global number of spiral turns 2N + M allowed by the resource (formula 5)."""
    H_m: float
    """Row step, metres (inf when no turn is possible)."""
    overlap: float
    """Overlap of vertically adjacent images, 0..1."""
    quality: str
    """Expected photogrammetry quality."""


def table2_estimate(x_m: float, y_m: float, z_m: float, n_drones: int, resource_m: float,
                    distance_m: float) -> Table2Estimate:
    """Compute one configuration with the paper's convention (see the module docstring)."""
    turns = max_turns_multi(resource_m, x_m, y_m, z_m, n_drones)
    if turns <= 0:
        return Table2Estimate(turns, math.inf, 0.0, "fail")
    H = (x_m + y_m + z_m) / turns
    overlap = overlap_for_step(H, 2.0 * distance_m)
    return Table2Estimate(turns, H, overlap, quality_for_overlap(overlap))


def reproduce_table2() -> list[tuple[Table2Row, Table2Estimate]]:
    """Every row of the paper's table beside the computed figures."""
    return [(r, table2_estimate(r.x_m, r.y_m, r.z_m, r.n_drones, r.resource_m, r.distance_m)) for r in PAPER_TABLE2]


def round_half_up(value: float, decimals: int = 2) -> float:
    """Round as the paper prints (0.125 -> 0.13), not banker's rounding; robust to float noise."""
    scale = 10.0 ** decimals
    return math.floor(value * scale + 0.5 + 1e-9) / scale


def row_matches(row: Table2Row, est: Table2Estimate) -> bool:
    """The computed overlap rounds (half up) to the printed two decimals and the quality is the same."""
    return abs(round_half_up(est.overlap) - row.overlap) < 1e-9 and est.quality == row.quality
