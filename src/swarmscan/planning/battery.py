"""Battery-limited mode (paper §3.4, Figure 4): sub-sub-areas and several sorties per drone.

Each sub-area is split into front bands and back bands (division lines parallel to x, heights W_f and
W_b) and roof strips (division lines parallel to y, width W_r). A sortie flies from the base to the
bottom-left corner of one piece (front-left for a roof strip), snakes over it left to right and bottom to
top (front to back on the roof), and returns to the base. The widths are the largest even splits for
which every sortie — deploy leg, scan and return leg — fits ``(1 - reserve)`` of one battery; they are
found by building the sorties and measuring them, not from a formula, because the deploy and return
legs grow with the height and depth of the piece.

Side facades (when the drone scans one) get sorties of their own, in bands of rows like the front's (W_s),
each snaked from the front end, nearest to the base; battery sorties fly no linking (bridge/corner) captures.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import InfeasiblePlanError
from swarmscan.planning.trajectory import (
    RawPoint,
    ScanGrid,
    facade_rows,
    join,
    path_length_m,
    roof_rows,
    side_rows,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SortiePlan:
    """The sorties of one drone and the sub-sub-area widths that produced them."""

    sorties: list[list[RawPoint]]
    """Each sortie's points, base to base."""
    lengths_m: list[float]
    """Path length of every sortie."""
    W_f_m: float
    """Height of a front band (rows per band x row step)."""
    W_r_m: float
    """Width of a roof strip along x."""
    W_b_m: float
    """Height of a back band."""
    W_s_m: float | None = None
    """Height of a side facade band (None: the drone scans no side facade)."""


def _even_chunks(n: int, k: int) -> list[tuple[int, int]]:
    """Split indices 0..n-1 into k contiguous chunks of sizes differing by at most one: (first, last)."""
    bounds = np.round(np.linspace(0, n, k + 1)).astype(int)
    return [(int(bounds[i]), int(bounds[i + 1]) - 1) for i in range(k) if bounds[i + 1] > bounds[i]]


def _strips(n_cols: int, k: int) -> list[tuple[int, int]]:
    """Split columns 0..n_cols-1 into k strips sharing their boundary column: (first, last) inclusive."""
    if n_cols == 1:
        return [(0, 0)]
    bounds = np.round(np.linspace(0, n_cols - 1, k + 1)).astype(int)
    out = [(int(bounds[i]), int(bounds[i + 1])) for i in range(k) if bounds[i + 1] > bounds[i]]
    return out or [(0, n_cols - 1)]


def _sortie(piece: list[RawPoint], base: np.ndarray, grid: ScanGrid, x_range: tuple[float, float],
            z_transit_m: float) -> list[RawPoint]:
    first = piece[0]
    start = [RawPoint(np.asarray(base, float), first.yaw_deg, first.pitch_deg, "takeoff", False)]
    end = [RawPoint(np.asarray(base, float), piece[-1].yaw_deg, 0.0, "return", False)]
    return join([start, piece, end], grid, x_range, z_transit_m, ["takeoff", "deploy", "return"])


def _pieces_facade(grid: ScanGrid, side: str, k: int) -> list[list[RawPoint]]:
    return [facade_rows(grid, side, list(range(a, b + 1)), left_first=True) for a, b in _even_chunks(len(grid.zs), k)]


def _pieces_side(grid: ScanGrid, side: str, k: int) -> list[list[RawPoint]]:
    return [side_rows(grid, side, list(range(a, b + 1)), from_back=False) for a, b in _even_chunks(len(grid.zs), k)]


def _pieces_roof(grid: ScanGrid, k: int) -> list[list[RawPoint]]:
    rows = list(range(len(grid.ys_roof)))
    return [roof_rows(grid, rows, (a, b), left_first=True) for a, b in _strips(len(grid.xs_roof), k)]


def _smallest_split(make, n_max: int, base, grid, x_range, z_transit_m, budget_m: float, what: str):
    """Fewest pieces k (1..n_max) whose every sortie fits ``budget_m``; the sorties and their lengths."""
    best_len = math.inf
    for k in range(1, n_max + 1):
        sorties = [_sortie(p, base, grid, x_range, z_transit_m) for p in make(k)]
        lengths = [path_length_m(s) for s in sorties]
        best_len = min(best_len, max(lengths))
        if max(lengths) <= budget_m:
            return k, sorties, lengths
    raise InfeasiblePlanError(
        f"even the smallest {what} piece needs a {best_len:.0f} m sortie but one battery allows {budget_m:.0f} m "
        "after the reserve; use more drones (narrower sub-areas), a bigger battery, a smaller distance to the "
        "base, or a lower overlap")


def plan_sorties(grid: ScanGrid, base: np.ndarray, x_range: tuple[float, float], z_transit_m: float,
                 budget_m: float) -> SortiePlan:
    """Split one sub-area into the fewest sub-sub-areas whose sorties fit ``budget_m`` metres each."""
    n_rows, n_cols = len(grid.zs), len(grid.xs_roof)
    kf, front, lf = _smallest_split(lambda k: _pieces_facade(grid, "front", k), n_rows, base, grid, x_range,
                                    z_transit_m, budget_m, "front")
    kr, roof, lr = _smallest_split(lambda k: _pieces_roof(grid, k), max(1, n_cols - 1), base, grid, x_range,
                                   z_transit_m, budget_m, "roof")
    kb, back, lb = _smallest_split(lambda k: _pieces_facade(grid, "back", k), n_rows, base, grid, x_range,
                                   z_transit_m, budget_m, "back")
    sides: list[RawPoint] = []
    ls: list[float] = []
    ks = 0
    for side in grid.sides:
        k, sorties, lengths = _smallest_split(lambda k, side=side: _pieces_side(grid, side, k), n_rows, base, grid,
                                              x_range, z_transit_m, budget_m, f"{side} side facade")
        ks = max(ks, k)
        sides.extend(sorties)
        ls.extend(lengths)
    H = grid.H_m if n_rows > 1 else grid.geometry.H_max_m
    width = float(grid.xs_roof[-1] - grid.xs_roof[0])
    log.debug("sub-sub-areas: %d front bands, %d roof strips, %d back bands, side bands %d", kf, kr, kb, ks)
    return SortiePlan(front + roof + back + sides, lf + lr + lb + ls, W_f_m=math.ceil(n_rows / kf) * H,
                      W_r_m=width / kr, W_b_m=math.ceil(n_rows / kb) * H,
                      W_s_m=math.ceil(n_rows / ks) * H if ks else None)
