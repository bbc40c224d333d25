"""``swarmscan params``: the paper's parameter calculator, its inverse questions, and ``params table2``."""

from __future__ import annotations

import argparse
import json
import math
import sys

from swarmscan.cli.common import parse_triple
from swarmscan.errors import ConfigError


def _camera_fovs(args: argparse.Namespace) -> tuple[float, float, float | None]:
    """HFOV, VFOV (radians) and fx (pixels, if known) from --intrinsics or --hfov-deg/--vfov-deg."""
    if args.intrinsics:
        from swarmscan.cli.common import parse_vector
        from swarmscan.geometry import CameraIntrinsics

        fx, fy, w, h = parse_vector(args.intrinsics, "--intrinsics", 4)
        if w != int(w) or h != int(h):
            raise ConfigError(f"--intrinsics width and height must be whole pixels, got {w:g}x{h:g}")
        cam = CameraIntrinsics(int(w), int(h), fx, fy, (w - 1) / 2, (h - 1) / 2)
        return cam.hfov_rad, cam.vfov_rad, fx
    for name, v in (("--hfov-deg", args.hfov_deg), ("--vfov-deg", args.vfov_deg)):
        if not (0.0 < v < 180.0):
            raise ConfigError(f"{name} {v:g} must be inside (0, 180) degrees")
    hfov = math.radians(args.hfov_deg)
    if args.image_width is not None:
        if not (args.image_width > 0):
            raise ConfigError(f"--image-width {args.image_width} must be a positive number of pixels")
        return hfov, math.radians(args.vfov_deg), args.image_width / 2.0 / math.tan(hfov / 2.0)
    return hfov, math.radians(args.vfov_deg), None


def resource_from_args(args: argparse.Namespace) -> float:
    """The trajectory resource in metres from --resource or from --speed-mps with --battery-s."""
    from swarmscan.planning.formulas import trajectory_resource_m

    if args.resource is not None:
        if args.speed_mps is not None and args.battery_s is not None:
            raise ConfigError("give either --resource or --speed-mps with --battery-s, not both")
        if not (args.resource > 0) or math.isinf(args.resource):
            raise ConfigError(f"--resource {args.resource:g} must be a positive number of metres")
        return float(args.resource)
    if args.speed_mps is None or args.battery_s is None:
        raise ConfigError("give the trajectory resource: --resource METRES, or --speed-mps with --battery-s")
    return trajectory_resource_m(args.speed_mps, args.battery_s)


def _table2(args: argparse.Namespace) -> int:
    from swarmscan.planning.table2 import reproduce_table2, round_half_up, row_matches

    rows = reproduce_table2()
    if args.json:
        out = [{"x_m": r.x_m, "y_m": r.y_m, "z_m": r.z_m, "n_drones": r.n_drones, "resource_m": r.resource_m,
                "distance_m": r.distance_m, "paper_overlap": r.overlap, "paper_quality": r.quality,
                "turns": e.turns, "H_m": e.H_m if math.isfinite(e.H_m) else None, "overlap": e.overlap,
                "quality": e.quality, "match": row_matches(r, e)} for r, e in rows]
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
        return 0
    head = (f"{'X':>5} {'Y':>5} {'Z':>4} {'N':>2} {'R, m':>6} {'D, m':>5} | {'paper':>6} {'quality':>8} | "
            f"{'turns':>6} {'H, m':>6} {'ours':>6} {'quality':>8} | match\n")
    lines = ["Paper's Table 2 (convention of DESIGN.md §5: turns = (R-y-2z)N/x, H = (x+y+z)/turns, b = 2D)\n", head]
    for r, e in rows:
        H = f"{e.H_m:6.2f}" if math.isfinite(e.H_m) else f"{'-':>6}"
        lines.append(f"{r.x_m:5.0f} {r.y_m:5.0f} {r.z_m:4.0f} {r.n_drones:2d} {r.resource_m:6.0f} "
                     f"{r.distance_m:5.0f} | {r.overlap:6.2f} {r.quality:>8} | {e.turns:6.2f} {H} "
                     f"{round_half_up(e.overlap):6.2f} {e.quality:>8} | {'yes' if row_matches(r, e) else 'NO'}\n")
    n_ok = sum(row_matches(r, e) for r, e in rows)
    lines.append(f"{n_ok}/{len(rows)} rows reproduced\n")
    sys.stdout.write("".join(lines))
    return 0 if n_ok == len(rows) else 1


def run(args: argparse.Namespace) -> int:
    from swarmscan.planning import formulas as fm

    if args.what == "table2":
        return _table2(args)
    if args.building is None or args.drones is None or args.distance is None:
        raise ConfigError("give --building XxYxZ, --drones N and --distance D (or use 'swarmscan params table2')")
    size = parse_triple(args.building, "--building")
    hfov, vfov, fx = _camera_fovs(args)
    req = fm.ParamsRequest(size_m=size, n_drones=args.drones, resource_m=resource_from_args(args),
                          distance_m=args.distance, hfov_rad=hfov, vfov_rad=vfov,
                          footprint_model=args.footprint, convention=args.convention, gap_m=args.gap)
    out = fm.estimate(req)
    b = out["footprint_m"][1]
    if args.target_overlap is not None or args.target_quality is not None:
        target = (fm.check_overlap(args.target_overlap, "--target-overlap") if args.target_overlap is not None
                  else fm.min_overlap_for_quality(args.target_quality))
        inv: dict = {"target_overlap": target}
        try:
            inv["fewest_drones"] = fm.fewest_drones_for_overlap(size, req.resource_m, b, target, req.convention)
        except Exception as exc:  # InfeasiblePlanError: report the reason in the answer
            inv["fewest_drones"] = None
            inv["fewest_drones_reason"] = str(exc)
        inv["resource_needed_m"] = fm.resource_needed_m(size, req.n_drones, b, target, req.convention)
        if args.speed_mps:
            inv["battery_needed_s"] = inv["resource_needed_m"] / args.speed_mps
        inv["min_distance_m"] = fm.min_distance_for_overlap(req, target)
        inv["feasible"] = out["overlap"] >= target
        inv["advice"] = fm.feasibility_advice(req, target, args.speed_mps)
        out["inverse"] = inv
    if fx is not None:
        out["gsd_mm_per_px"] = 1000.0 * args.distance / fx
    if args.gsd_mm is not None:
        if fx is None:
            raise ConfigError("--gsd-mm needs the resolution: --image-width PIXELS or --intrinsics fx,fy,width,height")
        out["max_distance_for_gsd_m"] = fm.max_distance_for_resolution(args.gsd_mm / 1000.0, fx)
    if args.json:
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
        return 0
    sys.stdout.write(_human(out))
    return 0


def _human(out: dict) -> str:
    a, b = out["footprint_m"]
    other = "paper" if out["footprint_model"] == "pinhole" else "pinhole"
    lines = [
        f"building {out['building_m'][0]:g} x {out['building_m'][1]:g} x {out['building_m'][2]:g} m, "
        f"{out['n_drones']} drone(s), resource {out['resource_m']:.0f} m, D = {out['distance_m']:g} m",
        f"spiral turns: one drone alone (2): {out['spiral_turns_single_drone']:.2f}; "
        f"each of {out['n_drones']} (5): {out['spiral_turns']:.2f}",
        f"sub-area width (4): {out['subarea_width_m']:.2f} m",
        f"footprint ({out['footprint_model']}): {a:.2f} m x {b:.2f} m",
    ]
    ofp = out.get(f"footprint_{other}_m")
    if ofp and (abs(ofp[0] - a) > 1e-6 or abs(ofp[1] - b) > 1e-6):
        lines.append(f"footprint ({other}):  {ofp[0]:.2f} m x {ofp[1]:.2f} m  <- the two models differ")
    H = out["H_m"]
    lines.append(f"row step H ({out['convention']} convention): " + (f"{H:.2f} m" if H else "no turn possible"))
    lines.append(f"overlap: {out['overlap']:.2f}  expected quality: {out['quality']}")
    if f"overlap_{other}" in out:
        lines.append(f"  (with the {other} footprint the overlap would be {out[f'overlap_{other}']:.2f})")
    inv = out.get("inverse")
    if inv:
        lines.append(f"target overlap {inv['target_overlap']:.2f}: " + ("met" if inv["feasible"] else "NOT met"))
        if inv.get("fewest_drones") is not None:
            lines.append(f"  fewest drones: {inv['fewest_drones']}")
        lines.append(f"  resource needed with {out['n_drones']} drone(s): {inv['resource_needed_m']:.0f} m"
                     + (f" ({inv['battery_needed_s']:.0f} s)" if "battery_needed_s" in inv else ""))
        if inv.get("min_distance_m") is not None:
            lines.append(f"  smallest D reaching it: {inv['min_distance_m']:.2f} m")
        for tip in inv["advice"]:
            lines.append(f"  - {tip}")
    if "gsd_mm_per_px" in out:
        lines.append(f"resolution on the wall at D: {out['gsd_mm_per_px']:.1f} mm per pixel")
    if "max_distance_for_gsd_m" in out:
        lines.append(f"largest D for the wanted resolution: {out['max_distance_for_gsd_m']:.1f} m")
    return "\n".join(lines) + "\n"


def add_camera_args(p: argparse.ArgumentParser) -> None:
    """Camera options shared with ``swarmscan plan``."""
    p.add_argument("--hfov-deg", type=float, default=90.0, help="horizontal field of view, degrees (default 90)")
    p.add_argument("--vfov-deg", type=float, default=60.0, help="vertical field of view, degrees (default 60)")
    p.add_argument("--intrinsics", metavar="FX,FY,W,H", help="camera intrinsics in pixels instead of the FOVs")
    p.add_argument("--footprint", choices=("pinhole", "paper"), default="pinhole",
                   help="footprint model: pinhole (a real camera, default) or paper (formulas 6-8 as printed)")


def add_resource_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--resource", type=float, help="trajectory resource v*t_battery of one drone, metres")
    p.add_argument("--speed-mps", type=float, help="average drone speed, m/s (with --battery-s)")
    p.add_argument("--battery-s", type=float, help="usable battery time, seconds (with --speed-mps)")


def register(subparsers) -> None:
    p = subparsers.add_parser("params", help="the paper's parameter calculator (formulas 1-9) and Table 2",
                              description="Compute spiral turns, footprint, row step H, overlap and quality; "
                                          "answer inverse questions; 'params table2' reproduces the paper's table.")
    p.add_argument("what", nargs="?", choices=("table2",), help="'table2': reproduce the paper's Table 2")
    p.add_argument("--building", metavar="XxYxZ", help="building box size in metres, e.g. 100x50x30")
    p.add_argument("--drones", type=int, help="number of drones")
    p.add_argument("--distance", type=float, help="distance D to the building, metres")
    p.add_argument("--gap", type=float, default=0.0, help="gap G between sub-areas, metres (default 0)")
    add_resource_args(p)
    add_camera_args(p)
    p.add_argument("--convention", choices=("paper", "rows"), default="paper",
                   help="turns -> H: paper (Table 2: H=(x+y+z)/turns, default) or rows (H=(2z+y)/turns)")
    p.add_argument("--target-overlap", type=float, help="inverse questions for this overlap (0..1)")
    p.add_argument("--target-quality", choices=("high", "average", "low"), help="inverse questions for a quality")
    p.add_argument("--image-width", type=int, help="image width in pixels (with the FOVs: gives the resolution)")
    p.add_argument("--gsd-mm", type=float, help="wanted resolution on the wall, mm per pixel (gives the largest D)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
