"""The paper's method parameters, formulas (1)-(9), and the inverse questions a user asks.

Everything here is closed-form and instantaneous; the planner (``planner.py``) builds real trajectories
and checks the battery against their actual length. Two footprint models are offered (DESIGN.md §5):

* ``pinhole`` (default): what a real camera sees on a plane facing it at distance D,
  ``a = 2 D tan(HFOV/2)``, ``b = 2 D tan(VFOV/2)`` (or from intrinsics ``a = D w / fx``).
* ``paper``: formulas (6)-(8) as printed, which treat the FOVs as apex angles of the view pyramid's faces;
  they give larger footprints (28.3 m x 20 m instead of 20 m x 11.5 m for 90°x60° at 10 m).

The paper's Table 2 uses yet another convention (see :func:`table2_estimate`), kept for reproduction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarmscan.errors import ConfigError

FOOTPRINT_MODELS = ("pinhole", "paper")
QUALITY_LEVELS = ("high", "average", "low", "fail")
"""Expected photogrammetry quality, best first (paper §4.2: > 50 % overlap lets a point be seen three times)."""

QUALITY_MIN_OVERLAP = {"high": 0.5, "average": 0.4, "low": 0.0}
"""Lowest overlap of each level; ``low`` needs overlap strictly above 0, anything else is ``fail``."""


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (v > 0.0) or math.isinf(v):
        raise ConfigError(f"{name} must be a positive finite number, got {value}")
    return v


def _fov(name: str, value_rad: float) -> float:
    v = float(value_rad)
    if not (0.0 < v < math.pi):
        raise ConfigError(f"{name} {math.degrees(v):.4g} deg must be inside (0, 180) degrees")
    return v


def check_overlap(value: float, name: str = "overlap") -> float:
    """Overlap is a fraction in [0, 1); 1 would need an infinite number of images."""
    v = float(value)
    if not (0.0 <= v < 1.0):
        raise ConfigError(f"{name} {value} must be in [0, 1) (a fraction, e.g. 0.4 for 40 %)")
    return v


# --- formulas (1)-(5): battery and spiral turns -------------------------------------------------------------


def trajectory_resource_m(speed_mps: float, battery_s: float) -> float:
    """Formula (1)'s right side: the distance ``v * t_battery`` a drone can fly on one battery, metres."""
    return _positive("speed", speed_mps) * _positive("battery time", battery_s)


def fits_battery(path_length_m: float, resource_m: float, reserve_fraction: float = 0.0) -> bool:
    """Formula (1), ``S < v t``, with a share of the battery kept in reserve."""
    return path_length_m <= (1.0 - reserve_fraction) * resource_m


def max_turns_single(resource_m: float, x_m: float, y_m: float, roof_height_m: float) -> float:
    """Formula (2): the most spiral turns one drone circling the whole building can fly (may be < 0)."""
    return (float(resource_m) - float(roof_height_m)) / (2.0 * float(x_m) + 2.0 * float(y_m))


def subarea_width_m(x_m: float, n_drones: int, gap_m: float = 0.0) -> float:
    """Formula (4), ``X_sub = x / N_drones``; with a gap G between sub-areas ``(x - (N-1) G) / N``."""
    if int(n_drones) < 1:
        raise ConfigError(f"the number of drones must be at least 1, got {n_drones}")
    return (float(x_m) - (int(n_drones) - 1) * float(gap_m)) / int(n_drones)


def trajectory_length_formula_m(n_vertical_turns: float, n_roof_turns: float, x_sub_m: float,
                                roof_height_m: float, y_m: float) -> float:
    """Formula (3): ``(N X_sub + H_r) + (M X_sub + y) + (N X_sub + H_r)``, metres (front, roof, back)."""
    return ((n_vertical_turns * x_sub_m + roof_height_m) + (n_roof_turns * x_sub_m + y_m)
            + (n_vertical_turns * x_sub_m + roof_height_m))


def max_turns_multi(resource_m: float, x_m: float, y_m: float, roof_height_m: float, n_drones: int) -> float:
    """Formula (5): the global number of turns ``2N + M`` one of ``n_drones`` drones can fly (may be < 0)."""
    if int(n_drones) < 1:
        raise ConfigError(f"the number of drones must be at least 1, got {n_drones}")
    return (float(resource_m) - float(y_m) - 2.0 * float(roof_height_m)) * int(n_drones) / float(x_m)


# --- formulas (6)-(9): footprint and row step -------------------------------------------------------------


def footprint_pinhole_m(distance_m: float, hfov_rad: float, vfov_rad: float) -> tuple[float, float]:
    """(a, b): width and height, metres, a pinhole camera sees on a plane facing it at ``distance_m``."""
    d = _positive("distance D", distance_m)
    return (2.0 * d * math.tan(_fov("HFOV", hfov_rad) / 2.0), 2.0 * d * math.tan(_fov("VFOV", vfov_rad) / 2.0))


def footprint_paper_m(distance_m: float, hfov_rad: float, vfov_rad: float) -> tuple[float, float]:
    """(a, b) from the paper's formulas (6)-(8) as printed (FOVs read as apex angles of the pyramid faces).

    Only defined while ``tan(HFOV/2) tan(VFOV/2) < 1``; beyond that the printed formula has no solution.
    """
    d = _positive("distance D", distance_m)
    th2 = math.tan(_fov("HFOV", hfov_rad) / 2.0) ** 2
    tv2 = math.tan(_fov("VFOV", vfov_rad) / 2.0) ** 2
    den = 1.0 - th2 * tv2
    if den <= 0.0:
        raise ConfigError(
            f"the paper's footprint formula has no solution for HFOV {math.degrees(hfov_rad):.4g} deg and "
            f"VFOV {math.degrees(vfov_rad):.4g} deg (needs tan(HFOV/2) tan(VFOV/2) < 1); use --footprint pinhole")
    return (math.sqrt(4.0 * d * d * th2 * (1.0 + tv2) / den), math.sqrt(4.0 * d * d * tv2 * (1.0 + th2) / den))


def footprint_m(distance_m: float, hfov_rad: float, vfov_rad: float, model: str = "pinhole") -> tuple[float, float]:
    """(a, b) in metres for ``model`` ``pinhole`` or ``paper``."""
    if model == "pinhole":
        return footprint_pinhole_m(distance_m, hfov_rad, vfov_rad)
    if model == "paper":
        return footprint_paper_m(distance_m, hfov_rad, vfov_rad)
    raise ConfigError(f"footprint model '{model}' unknown; choose one of {', '.join(FOOTPRINT_MODELS)}")


def row_step_m(footprint_height_m: float, overlap: float) -> float:
    """Formula (9) with the factor the print omits: ``H = (1 - overlap) b`` (paper Figure 7)."""
    return (1.0 - check_overlap(overlap)) * float(footprint_height_m)


def overlap_for_step(step_m: float, footprint_height_m: float) -> float:
    """The overlap that a row step ``H`` leaves between images of height ``b``: ``max(0, 1 - H / b)``."""
    if step_m <= 0.0:
        return 0.0
    return max(0.0, 1.0 - float(step_m) / float(footprint_height_m))


def quality_for_overlap(overlap: float) -> str:
    """``high`` for >= 0.5, ``average`` for >= 0.4, ``low`` for > 0, ``fail`` for none (paper §4.2, Table 2)."""
    if overlap >= QUALITY_MIN_OVERLAP["high"]:
        return "high"
    if overlap >= QUALITY_MIN_OVERLAP["average"]:
        return "average"
    if overlap > 0.0:
        return "low"
    return "fail"


def min_overlap_for_quality(quality: str) -> float:
    """The smallest overlap that earns ``quality`` (a small epsilon above 0 for ``low``)."""
    if quality not in QUALITY_MIN_OVERLAP:
        raise ConfigError(f"quality '{quality}' unknown; choose high, average or low")
    return max(QUALITY_MIN_OVERLAP[quality], 1e-6)


# --- the estimate `swarmscan params` prints ---------------------------------------------------------------

CONVENTIONS = ("paper", "rows")
"""How turns become a row step: ``paper`` is Table 2's ``H = (x + y + z) / turns``; ``rows`` follows formulas
(3)-(5) literally, ``2N + M`` rows spread over front height, roof width and back height: ``H = (2z + y) / turns``."""


@dataclass(frozen=True)
class ParamsRequest:
    """Inputs of the parameter calculator."""

    size_m: tuple[float, float, float]
    """Building box x (length), y (width), z (height), metres; z doubles as the roof height H_r."""
    n_drones: int
    """Number of drones sharing the work."""
    resource_m: float
    """Trajectory resource v * t_battery of one drone, metres."""
    distance_m: float
    """Distance D from the camera to the facade (and to the roof), metres."""
    hfov_rad: float = math.radians(90.0)
    """Horizontal field of view, radians."""
    vfov_rad: float = math.radians(60.0)
    """Vertical field of view, radians."""
    footprint_model: str = "pinhole"
    """``pinhole`` (a real camera) or ``paper`` (formulas 6-8 as printed)."""
    convention: str = "paper"
    """How the turn budget becomes a row step, see :data:`CONVENTIONS`."""
    gap_m: float = 0.0
    """Gap G between sub-areas, metres (the paper's formula 4 has none)."""

    def __post_init__(self) -> None:
        if len(self.size_m) != 3:
            raise ConfigError("building size must have three numbers x, y, z")
        for name, v in zip(("building length x", "building width y", "building height z"), self.size_m, strict=True):
            _positive(name, v)
        if int(self.n_drones) != self.n_drones or self.n_drones < 1:
            raise ConfigError(f"the number of drones must be a whole number >= 1, got {self.n_drones}")
        _positive("trajectory resource", self.resource_m)
        _positive("distance D", self.distance_m)
        _fov("HFOV", self.hfov_rad)
        _fov("VFOV", self.vfov_rad)
        if self.footprint_model not in FOOTPRINT_MODELS:
            raise ConfigError(f"footprint model '{self.footprint_model}' unknown; choose pinhole or paper")
        if self.convention not in CONVENTIONS:
            raise ConfigError(f"convention '{self.convention}' unknown; choose paper or rows")
        if not (self.gap_m >= 0.0) or math.isinf(self.gap_m):
            raise ConfigError(f"gap G must be >= 0 metres, got {self.gap_m}")
        if subarea_width_m(self.size_m[0], self.n_drones, self.gap_m) <= 0.0:
            raise ConfigError(f"gap {self.gap_m} m leaves no room for {self.n_drones} sub-areas along "
                              f"x = {self.size_m[0]} m; reduce the gap or the number of drones")


def _span_m(size_m: tuple[float, float, float], convention: str) -> float:
    x, y, z = size_m
    return x + y + z if convention == "paper" else 2.0 * z + y


def estimate(req: ParamsRequest) -> dict:
    """All forward figures for one configuration, as a JSON-ready dict (the ``swarmscan params`` contract)."""
    x, y, z = (float(v) for v in req.size_m)
    a, b = footprint_m(req.distance_m, req.hfov_rad, req.vfov_rad, req.footprint_model)
    turns = max_turns_multi(req.resource_m, x, y, z, req.n_drones)
    H = _span_m(req.size_m, req.convention) / turns if turns > 0 else math.inf
    overlap = overlap_for_step(H, b) if turns > 0 else 0.0
    other = "paper" if req.footprint_model == "pinhole" else "pinhole"
    try:
        other_fp: list[float] | None = list(footprint_m(req.distance_m, req.hfov_rad, req.vfov_rad, other))
    except ConfigError:
        other_fp = None
    out = {
        "building_m": [x, y, z],
        "n_drones": int(req.n_drones),
        "resource_m": float(req.resource_m),
        "distance_m": float(req.distance_m),
        "hfov_deg": math.degrees(req.hfov_rad),
        "vfov_deg": math.degrees(req.vfov_rad),
        "footprint_model": req.footprint_model,
        "footprint_m": [a, b],
        f"footprint_{other}_m": other_fp,
        "convention": req.convention,
        "spiral_turns": turns,
        "spiral_turns_single_drone": max_turns_single(req.resource_m, x, y, z),
        "subarea_width_m": subarea_width_m(x, req.n_drones, req.gap_m),
        "H_m": H if math.isfinite(H) else None,
        "overlap": overlap,
        "quality": quality_for_overlap(overlap),
    }
    if other_fp is not None and turns > 0:
        out[f"overlap_{other}"] = overlap_for_step(H, other_fp[1])
    return out


# --- inverse questions --------------------------------------------------------------------------------------


def fewest_drones_for_overlap(size_m: tuple[float, float, float], resource_m: float, footprint_height_m: float,
                              target_overlap: float, convention: str = "paper", max_drones: int = 10_000) -> int:
    """The smallest fleet whose turn budget gives at least ``target_overlap`` (Table 2's model).

    Raises :class:`InfeasiblePlanError` with what would help when no fleet size can (battery too small for
    even one climb up the front, across the roof and down the back).
    """
    from swarmscan.errors import InfeasiblePlanError

    x, y, z = (float(v) for v in size_m)
    o = check_overlap(target_overlap, "target overlap")
    per_drone = resource_m - y - 2.0 * z
    if per_drone <= 0.0:
        raise InfeasiblePlanError(
            f"no number of drones helps: the resource {resource_m:.0f} m does not exceed y + 2z = {y + 2 * z:.0f} m "
            f"(up the front, over the roof, down the back); use drones with more than {y + 2 * z:.0f} m of resource "
            "or plan sub-sub-areas (--split-by-battery)")
    H_needed = (1.0 - o) * footprint_height_m
    turns_needed = _span_m(size_m, convention) / H_needed
    n = max(1, math.ceil(turns_needed * x / per_drone - 1e-9))
    if n > max_drones:
        raise InfeasiblePlanError(f"{n} drones would be needed (more than {max_drones})")
    return n


def resource_needed_m(size_m: tuple[float, float, float], n_drones: int, footprint_height_m: float,
                      target_overlap: float, convention: str = "paper") -> float:
    """The trajectory resource v*t one drone needs for ``target_overlap`` with ``n_drones`` (formula 5 inverted)."""
    x, y, z = (float(v) for v in size_m)
    o = check_overlap(target_overlap, "target overlap")
    turns_needed = _span_m(size_m, convention) / ((1.0 - o) * footprint_height_m)
    return turns_needed * x / int(n_drones) + y + 2.0 * z


def battery_needed_s(size_m: tuple[float, float, float], n_drones: int, footprint_height_m: float,
                     target_overlap: float, speed_mps: float, convention: str = "paper") -> float:
    """Battery time, seconds, for ``target_overlap`` at ``speed_mps``."""
    return resource_needed_m(size_m, n_drones, footprint_height_m, target_overlap, convention) / _positive(
        "speed", speed_mps)


def min_distance_for_overlap(req: ParamsRequest, target_overlap: float) -> float | None:
    """The smallest D at which the turn budget reaches ``target_overlap`` (overlap grows with D as b does).

    None when the battery allows no turn at all. Footprints scale linearly with D in both models.
    """
    o = check_overlap(target_overlap, "target overlap")
    x, y, z = (float(v) for v in req.size_m)
    turns = max_turns_multi(req.resource_m, x, y, z, req.n_drones)
    if turns <= 0:
        return None
    H = _span_m(req.size_m, req.convention) / turns
    _, b1 = footprint_m(1.0, req.hfov_rad, req.vfov_rad, req.footprint_model)
    return H / ((1.0 - o) * b1)


def max_distance_for_resolution(gsd_m_per_px: float, fx_px: float) -> float:
    """The largest D at which one pixel still covers at most ``gsd_m_per_px`` of the wall: ``D = gsd * fx``.

    Overlap only grows with D, so what bounds D from above is the detail a pixel resolves.
    """
    return _positive("ground sampling distance", gsd_m_per_px) * _positive("fx", fx_px)


def feasibility_advice(req: ParamsRequest, target_overlap: float, speed_mps: float | None = None) -> list[str]:
    """What would reach ``target_overlap``: more drones, more resource (battery), a larger D. Empty if met."""
    est = estimate(req)
    if est["overlap"] >= target_overlap:
        return []
    tips: list[str] = []
    b = est["footprint_m"][1]
    try:
        n = fewest_drones_for_overlap(req.size_m, req.resource_m, b, target_overlap, req.convention)
        tips.append(f"use at least {n} drones")
    except Exception as exc:  # InfeasiblePlanError: say why instead
        tips.append(str(exc))
    need = resource_needed_m(req.size_m, req.n_drones, b, target_overlap, req.convention)
    tip = f"or give each of the {req.n_drones} drones a resource of {need:.0f} m"
    if speed_mps:
        tip += f" ({need / speed_mps:.0f} s of battery at {speed_mps:g} m/s)"
    tips.append(tip)
    d = min_distance_for_overlap(req, target_overlap)
    if d is not None:
        tips.append(f"or fly farther from the building: D >= {d:.1f} m")
    return tips
