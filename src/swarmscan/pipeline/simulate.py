"""A simulated mission end to end: world, plan, fleet, control center, run folder, flight metrics.

The control center gets only the fleet's :class:`~swarmscan.drones.interface.Drone` handles and the plan;
the truth goes from the fleet's recorder into ``truth.sqlite`` and ``trajectories/*.gt.tum``, which only
the evaluation reads.
"""

from __future__ import annotations

import asyncio
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from swarmscan.center.events import EventLog
from swarmscan.center.runner import CenterConfig, MissionResult, MissionRunner
from swarmscan.center.store import FrameStore
from swarmscan.geometry import Pose
from swarmscan.perception.corrections import save_corrections
from swarmscan.perception.localizer import LocalizerConfig
from swarmscan.run_folder import RunFolder, atomic_write_bytes, atomic_write_text, merge_metrics

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimulationOptions:
    """How to run a simulated mission."""

    backend: str = "auto"
    """Renderer: ``auto``, ``gl`` or ``raycast``."""
    mode: str = "lockstep"
    """Simulated clock: ``lockstep`` (deterministic, as fast as the CPU allows) or ``realtime``."""
    speed_factor: float = 1.0
    """Real-time mode only: simulated seconds per wall second."""
    center: CenterConfig = field(default_factory=CenterConfig)
    """Control-center configuration."""
    map_voxel_m: float = 0.05
    """Voxel size of the online map, metres."""
    localizer: LocalizerConfig = field(default_factory=LocalizerConfig)
    """Every drone's localizer (visual odometry, filters, the map's scale and heading fixes)."""
    use_targets: bool = True
    """Hand the center the survey of the world's targets, when it has any (False: the same world, the markers
    in the images, but no survey: what the drones do without it)."""


@dataclass
class FlightSummary:
    """Per-drone figures of a simulated flight (the paper's Table 1 and more)."""

    drone_id: str
    mae_m: float
    std_m: float
    max_m: float
    rmse_m: float
    true_path_m: float
    planned_path_m: float
    flight_time_s: float
    frames: int
    images_stored: int
    captures_taken: int
    captures_planned: int
    finished: bool
    localizer_fps_per_core: float
    """Frames the localizer processes per CPU-second (one core)."""
    mae_from_start_m: float = float("nan")
    """MAE after shifting the estimate so it starts at the true start (the placement error removed: drift)."""
    max_from_start_m: float = float("nan")
    """Max error, likewise."""
    held_s: float = 0.0
    """Time hovering because another drone was too close by the estimates (with the uncertainty margin), s."""
    waited_s: float = 0.0
    """Time hovering for a neighbour to catch up with the plan's timetable, s."""


def plan_for_scenario(scenario, building_box):
    """The planner's request for a scenario: rough bounds (real box + margin) and the mission goals."""
    from swarmscan.planning.planner import PlanRequest, plan_mission

    m = scenario.mission
    req = PlanRequest(building=scenario.rough_bounds(building_box), n_drones=m.n_drones, speed_mps=m.speed_mps,
                      distance_m=m.distance_m, overlap=m.overlap, battery_s=m.battery_s, gap_m=m.gap_m,
                      camera=scenario.camera, footprint_model=m.footprint_model,
                      takeoff_height_m=m.takeoff_height_m, min_separation_m=m.min_separation_m,
                      side_facades=m.side_facades, scale_climb_m=m.scale_climb_m)
    return plan_mission(req)


def start_pose_of(plan) -> tuple[np.ndarray, float, float]:
    """Planned start of a drone: base position, heading and gimbal pitch of its first waypoint (radians)."""
    w0 = plan.waypoints[0]
    return np.asarray(plan.base, float), float(np.radians(w0.yaw_deg)), float(np.radians(w0.pitch_deg))


def run_simulation(scenario, out_dir: Path, options: SimulationOptions | None = None, mission=None,
                   localizer_type=None) -> dict:
    """Fly ``scenario`` and write the run folder; returns the ``flight`` metrics section.

    ``localizer_type``: a subclass of :class:`DroneLocalizer` to localize the drones with (a bench records what
    its localizers receive that way); the plain one by default."""
    from swarmscan.perception.localizer import DroneLocalizer
    from swarmscan.perception.online_map import OnlineMap, OnlineMapConfig
    from swarmscan.perception.targets import load_survey
    from swarmscan.planning.mission import save_mission
    from swarmscan.planning.plot import render_plan_png
    from swarmscan.sim.fleet import SimFleet
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.truth_store import TruthStore
    from swarmscan.sim.world import build_world

    opts = options or SimulationOptions()
    run = RunFolder(Path(out_dir)).ensure()
    world = build_world(scenario.world_config())
    if mission is None:
        mission = plan_for_scenario(scenario, world.building_box)
    atomic_write_text(run.config, scenario.to_yaml() + "\n# control center\n" +
                      "\n".join(f"# {k}: {v}" for k, v in asdict(opts).items()) + "\n")
    save_mission(mission, run.mission)
    atomic_write_bytes(run.root / "plan.png", render_plan_png(mission))
    world.export_true_mesh(run.true_mesh)

    renderer = make_renderer(world, opts.backend)
    starts = {p.id: start_pose_of(p) for p in mission.drones}
    fleet = SimFleet(scenario, world, renderer, {d: (s[0], s[1]) for d, s in starts.items()}, mode=opts.mode,
                     speed_factor=opts.speed_factor)
    cam = scenario.camera
    localizers = {d: (localizer_type or DroneLocalizer)(cam, Pose.from_yaw_pitch(s[0], s[1], s[2]), opts.localizer)
                  for d, s in starts.items()}
    online_map = OnlineMap(OnlineMapConfig(voxel_size_m=opts.map_voxel_m))
    for stale in (run.frames_db, run.truth_db, run.events_log):
        for suffix in ("", "-wal", "-shm"):
            Path(str(stale) + suffix).unlink(missing_ok=True)
    store = FrameStore(run.frames_db)
    truth_store = TruthStore(run.truth_db)

    def on_stored(frame) -> None:  # the simulator side writes the truth of each stored frame, apart
        truth_store.add(frame.drone_id, frame.seq, frame.t_s, fleet.truth.frame_pose(frame.drone_id, frame.seq))

    survey = None
    run.targets.unlink(missing_ok=True)
    run.corrections.unlink(missing_ok=True)
    for stale in (*run.trajectories.glob("*.smoothed.tum"), *run.trajectories.glob("*.photogrammetry.tum")):
        stale.unlink()  # a previous flight's: the photogrammetry would take its priors from them
    if world.targets and opts.use_targets:  # what the surveyor hands over, read back as a user's file would be
        atomic_write_text(run.targets, json.dumps(world.target_survey().to_dict(), indent=1) + "\n")
        survey = load_survey(run.targets)
    events = EventLog(run.events_log)
    runner = MissionRunner(mission, fleet.drones, localizers, cam, store, events, opts.center, online_map,
                           on_stored=on_stored, targets=survey)
    try:
        result = asyncio.run(_fly(runner, fleet))
    finally:
        store.close()
        truth_store.close()
        events.close()
    online_map.save_ply(run.online_map)
    flight = _write_flight_outputs(run, mission, result, fleet)
    merge_metrics(run.metrics, "localization",
                  {d: loc.health() for d, loc in localizers.items() if callable(getattr(loc, "health", None))})
    if runner.consensus is not None:
        merge_metrics(run.metrics, "consensus", runner.consensus.health())
        corrections = runner.consensus.corrections()
        save_corrections(run.corrections, corrections)
        if any(c.target_sightings for c in corrections.values()):
            from swarmscan.pipeline.smooth import smooth_run

            flight["smoothing"] = smooth_run(run.root)
    return flight


async def _fly(runner: MissionRunner, fleet) -> MissionResult:
    result = await runner.run()
    await fleet.wait_all_landed()
    return result


def _write_flight_outputs(run: RunFolder, mission, result: MissionResult, fleet) -> dict:
    from swarmscan.evaluation.trajectory import trajectory_errors, write_tum

    truth = fleet.truth
    summaries: list[FlightSummary] = []
    traj_plot = {}
    for plan in mission.drones:
        lg = result.drones[plan.id]
        gt_poses = truth.frame_poses(plan.id)
        seqs = [s for (_d, s) in gt_poses]
        t_gt = np.array([truth.frame_time(plan.id, s) for s in seqs])
        write_tum(run.trajectory(plan.id, "est"), lg.t_s, lg.T_world_cam_est)
        write_tum(run.trajectory(plan.id, "gt"), t_gt, list(gt_poses.values()))
        est, gt = (np.asarray(lg.t_s), lg.T_world_cam_est), (t_gt, list(gt_poses.values()))
        err, err_origin = trajectory_errors(est, gt), trajectory_errors(est, gt, align="origin")
        traj_plot[plan.id] = (lg.positions_est, np.array([p.t for p in gt_poses.values()]), plan.positions)
        summaries.append(FlightSummary(
            plan.id, err["mae_m"], err["std_m"], err["max_m"], err["ate_rmse_m"], truth.path_length_m(plan.id),
            plan.path_length_m, lg.t_s[-1] - lg.t_s[0] if lg.t_s else 0.0, lg.frames_seen, lg.frames_stored,
            lg.captures_taken, lg.captures_planned, lg.finished, lg.frames_seen / max(lg.vo_time_s, 1e-9),
            err_origin["mae_m"], err_origin["max_m"], lg.held_s, lg.waited_s))
    flight = {
        "drones": {s.drone_id: asdict(s) for s in summaries},
        "min_true_separation_m": float(truth.min_separation_m()),
        "separation_limit_m": float(result.separation_limit_m),
        "min_true_building_distance_m": float(truth.min_building_distance_m()),
        "collisions": [str(e) for e in truth.collisions()],
        "mission_time_s": result.mission_time_s,
        "wall_time_s": result.wall_time_s,
        "real_time_factor": result.mission_time_s / max(result.wall_time_s, 1e-9),
        "events": {k: len(result.events.of_kind(k)) for k in sorted({e.kind for e in result.events.events})},
    }
    merge_metrics(run.metrics, "flight", flight)
    from swarmscan.evaluation.flight_plots import trajectories_png

    atomic_write_bytes(run.root / "trajectories.png", trajectories_png(traj_plot, mission.building))
    log.info("flight metrics: %s", json.dumps({k: v for k, v in flight.items() if k != "drones"}))
    return flight


def table1(flight: dict) -> str:
    """The paper's Table 1 for our run, plus what else a person wants to know about the flight."""
    ds = flight["drones"]
    ids = list(ds)
    rows = [
        ("MAE of trajectory, m", [f"{ds[d]['mae_m']:.3f} ± {ds[d]['std_m']:.3f}" for d in ids]),
        ("Max error of trajectory, m", [f"{ds[d]['max_m']:.3f}" for d in ids]),
        ("... from the true start: MAE / max, m",
         [f"{ds[d].get('mae_from_start_m', float('nan')):.3f} / {ds[d].get('max_from_start_m', float('nan')):.3f}"
          for d in ids]),
        ("True path length, m", [f"{ds[d]['true_path_m']:.1f}" for d in ids]),
        ("Flight time, s", [f"{ds[d]['flight_time_s']:.1f}" for d in ids]),
        ("Images stored", [str(ds[d]["images_stored"]) for d in ids]),
        ("Captures taken / planned", [f"{ds[d]['captures_taken']}/{ds[d]['captures_planned']}" for d in ids]),
        ("Finished the plan", ["yes" if ds[d]["finished"] else "NO" for d in ids]),
        ("Hovered for separation / timetable, s",
         [f"{ds[d].get('held_s', 0.0):.1f} / {ds[d].get('waited_s', 0.0):.1f}" for d in ids]),
    ]
    sm = flight.get("smoothing") or {}
    if all("mae_m" in sm.get(d, {}) for d in ids) and sm:
        rows.append(("Smoothed after the flight: MAE / max, m", [f"{sm[d]['mae_m']:.3f} / {sm[d]['max_m']:.3f}"
                                                                for d in ids]))
    w0 = max(len(r[0]) for r in rows)
    w = max(14, *(len(c) for r in rows for c in r[1]))
    lines = [" " * w0 + "  " + "  ".join(f"{d:>{w}}" for d in ids)]
    lines += [f"{name:<{w0}}  " + "  ".join(f"{c:>{w}}" for c in cells) for name, cells in rows]
    limit = flight.get("separation_limit_m")
    lines.append(f"Minimum true separation between drones: {flight['min_true_separation_m']:.2f} m"
                 + (f" (limit {limit:.2f} m)" if limit is not None else "") + "; "
                 f"collisions: {len(flight['collisions'])}; real-time factor {flight['real_time_factor']:.2f}")
    return "\n".join(lines)
