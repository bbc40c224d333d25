"""``swarmscan plan``: plan the fleet's mission and write mission.json, per-drone .plan files and plan.png.

Bad input is one line on stderr, exit 2, and nothing is written. A plan the battery cannot cover is still
written (marked ``"feasible": false``) so it can be inspected, and the command exits 2 with what would make
it feasible, unless ``--allow-infeasible``. Unsafe plans (separation, airspace) are refused outright.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from swarmscan.cli.common import parse_triple, parse_vector
from swarmscan.cli.params_cmd import add_camera_args, add_resource_args
from swarmscan.errors import ConfigError


def request_from_args(args: argparse.Namespace):
    """Build and validate a :class:`PlanRequest` from the parsed command line."""
    from swarmscan.geometry import Box3, CameraIntrinsics
    from swarmscan.planning.planner import PlanRequest, validate

    size = parse_triple(args.building, "--building")
    camera = None
    if args.intrinsics:
        fx, fy, w, h = parse_vector(args.intrinsics, "--intrinsics", 4)
        if w != int(w) or h != int(h):
            raise ConfigError(f"--intrinsics width and height must be whole pixels, got {w:g}x{h:g}")
        camera = CameraIntrinsics(int(w), int(h), fx, fy, (w - 1) / 2, (h - 1) / 2)
    if args.speed_mps is None:
        raise ConfigError("give the cruise speed --speed-mps (and --battery-s or --resource)")
    if args.resource is not None and args.battery_s is not None:
        raise ConfigError("give either --battery-s or --resource, not both")
    if args.resource is None and args.battery_s is None:
        raise ConfigError("give the battery: --battery-s SECONDS or --resource METRES")
    base = parse_vector(args.base, "--base", 3) if args.base else None
    req = PlanRequest(
        building=Box3.from_size(size), n_drones=args.drones, speed_mps=args.speed_mps, distance_m=args.distance,
        overlap=args.overlap, battery_s=args.battery_s, resource_m=args.resource,
        overlap_horizontal=args.overlap_horizontal, gap_m=args.gap, camera=camera, hfov_deg=args.hfov_deg,
        vfov_deg=args.vfov_deg, footprint_model=args.footprint, reserve_fraction=args.reserve,
        takeoff_height_m=args.takeoff_height, split_by_battery=args.split_by_battery, base_m=base,
        min_separation_m=args.min_separation, yaw_offset_deg=args.yaw_angle_deg, roof_pitch_deg=args.roof_pitch_deg,
        battery_swap_s=args.battery_swap_s, side_facades=not args.no_side_facades, scale_climb_m=args.scale_climb)
    validate(req)
    return req


def _geo_origin(args: argparse.Namespace):
    from swarmscan.planning.qgc_export import GeoOrigin

    if args.geo_origin:
        lat, lon, alt = parse_vector(args.geo_origin, "--geo-origin", 3)
        return GeoOrigin(lat, lon, alt, args.heading_deg)
    return GeoOrigin(heading_deg=args.heading_deg)


def summary_lines(mission) -> list[str]:
    """A per-drone table: path, time, images, battery, feasibility."""
    p = mission.parameters
    budget = (1.0 - p.reserve_fraction) * p.resource_m
    lines = [f"{'drone':<6} {'sub-area x, m':>17} {'sorties':>7} {'path, m':>9} {'time, s':>9} {'images':>7} "
             f"{'battery':>8} {'feasible':>8}"]
    for d in mission.drones:
        worst = max(d.sortie_lengths_m) if d.sortie_lengths_m else d.path_length_m
        lines.append(f"{d.id:<6} {d.subarea.min[0]:8.1f}-{d.subarea.max[0]:<8.1f} {d.n_sorties:7d} "
                     f"{d.path_length_m:9.0f} {d.flight_time_s:9.0f} {d.n_images:7d} "
                     f"{worst / p.resource_m:8.0%} {'yes' if worst <= budget + 1e-9 else 'NO':>8}")
    dc = mission.deconfliction
    sep = dc.get("min_separation_m")
    lines.append(f"H = {p.H_m:.2f} m (max {p.H_max_m:.2f}), capture every {p.capture_spacing_m:.2f} m, footprint "
                 f"{p.footprint_m[0]:.2f} x {p.footprint_m[1]:.2f} m ({p.footprint_model}); min separation "
                 + (f"{sep:.2f} m" if sep is not None and math.isfinite(sep) else "n/a (one drone)")
                 + f", min distance to building {dc.get('min_distance_to_building_m', math.nan):.2f} m")
    if p.split_by_battery and p.W_f_m is not None:
        lines.append(f"sub-sub-areas: W_f = {p.W_f_m:.2f} m, W_r = {p.W_r_m:.2f} m, W_b = {p.W_b_m:.2f} m"
                     + (f", W_s = {p.W_s_m:.2f} m (side facades)" if p.W_s_m is not None else ""))
    if p.side_facades:
        lines.append(f"side facades: left by {mission.drones[0].id}, right by {mission.drones[-1].id}")
    lines.extend(mission.messages)
    return lines


def run(args: argparse.Namespace) -> int:
    from swarmscan.planning.mission import mission_to_json
    from swarmscan.planning.planner import plan_mission
    from swarmscan.planning.plot import render_plan_png
    from swarmscan.planning.qgc_export import mission_plans
    from swarmscan.run_folder import RunFolder, atomic_write_bytes, atomic_write_text

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder")
    req = request_from_args(args)
    origin = _geo_origin(args)
    mission = plan_mission(req)
    # Everything is computed in memory first; only then written, each file atomically.
    files: dict[Path, bytes] = {}
    rf = RunFolder(out)
    files[rf.mission] = mission_to_json(mission).encode()
    for name, text in mission_plans(mission, origin).items():
        files[out / name] = text.encode()
    if not args.no_plot:
        files[out / "plan.png"] = render_plan_png(mission)
    rf.ensure()
    for path, data in files.items():
        if path.suffix == ".png":
            atomic_write_bytes(path, data)
        else:
            atomic_write_text(path, data.decode())
    if args.json:
        sys.stdout.write(json.dumps({"out": str(out), "feasible": mission.feasible, "messages": mission.messages,
                                     "drones": [{"id": d.id, "path_length_m": d.path_length_m,
                                                 "flight_time_s": d.flight_time_s, "n_images": d.n_images,
                                                 "sorties": d.n_sorties} for d in mission.drones],
                                     "deconfliction": mission.to_dict()["deconfliction"]}) + "\n")
    else:
        sys.stdout.write("\n".join(summary_lines(mission)) + f"\nwrote {rf.mission}, {out}/*.plan"
                         + ("" if args.no_plot else f", {out / 'plan.png'}") + "\n")
    if not mission.feasible and not args.allow_infeasible:
        sys.stderr.write("swarmscan plan: error: the battery cannot cover this plan (written for inspection, marked "
                         "infeasible); " + (mission.messages[-1] if mission.messages else "") + "\n")
        return 2
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("plan", help="plan sub-areas and snake trajectories for every drone",
                              description="Divide the building among the drones, build and check every trajectory, "
                                          "write mission.json, QGroundControl .plan files and plan.png.")
    p.add_argument("--building", required=True, metavar="XxYxZ", help="building box size, metres, e.g. 60x40x30")
    p.add_argument("--drones", type=int, required=True, help="number of drones")
    p.add_argument("--distance", type=float, required=True, help="distance D to facades and roof, metres")
    p.add_argument("--overlap", type=float, default=0.4, help="target vertical overlap 0..1 (default 0.4)")
    p.add_argument("--overlap-horizontal", type=float, help="target overlap along rows (default: --overlap)")
    p.add_argument("--gap", type=float, default=2.0, help="gap G between sub-areas, metres (default 2)")
    add_resource_args(p)
    add_camera_args(p)
    p.add_argument("--reserve", type=float, default=0.1, help="battery share kept in reserve (default 0.1)")
    p.add_argument("--takeoff-height", type=float, default=2.0, help="height of the lowest row, metres (default 2)")
    p.add_argument("--split-by-battery", action="store_true", help="sub-sub-areas and several sorties per drone")
    p.add_argument("--battery-swap-s", type=float, default=60.0, help="ground time between sorties (default 60 s)")
    p.add_argument("--no-side-facades", action="store_true",
                   help="the paper's plan: do not scan the two side facades (x ends) with the outer drones")
    p.add_argument("--scale-climb", type=float, default=0.0, metavar="METRES",
                   help="climb this far and back before the first row so the barometer fixes the map's scale "
                        "(default 0: none, as in the paper)")
    p.add_argument("--base", metavar="X,Y,Z", help="common base outside the scan airspace (default: own corners)")
    p.add_argument("--min-separation", type=float, help="smallest allowed distance between drones (default: G)")
    p.add_argument("--yaw-angle-deg", type=float, default=0.0, help="A: camera yaw to the facade normal (default 0)")
    p.add_argument("--roof-pitch-deg", type=float, default=-90.0, help="R: camera pitch over the roof (default -90)")
    p.add_argument("--geo-origin", metavar="LAT,LON,ALT", help="WGS84 position of the world origin for .plan files")
    p.add_argument("--heading-deg", type=float, default=90.0, help="compass bearing of world +x (default 90: east)")
    p.add_argument("--allow-infeasible", action="store_true", help="exit 0 even if the battery cannot cover the plan")
    p.add_argument("--no-plot", action="store_true", help="skip plan.png")
    p.add_argument("--json", action="store_true", help="print a JSON summary instead of the table")
    p.add_argument("--out", required=True, help="run folder to write into")
    p.set_defaults(func=run)
