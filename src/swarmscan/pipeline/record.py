"""Recording what simulated drones send, for the replay bench (:mod:`swarmscan.drones.replay_adapter`).

Here rather than beside the replay adapter because it builds the simulator: the drone adapters never import
the simulator's internals (the import-graph test holds them to it).
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import replace
from pathlib import Path

from swarmscan.drones.replay_adapter import FORMAT, VERSION, RecordingConfig, RecordingDrone, StreamWriter
from swarmscan.errors import ConfigError

log = logging.getLogger(__name__)


def record(scenario, out_dir: str | Path, duration_s: float, *, backend: str = "auto", center=None,
           config: RecordingConfig | None = None, mission=None) -> Path:
    """Fly ``scenario``'s mission in the simulator with the normal center for ``duration_s`` of mission time
    and save what every drone sent; returns the recording folder.

    Built like :func:`swarmscan.pipeline.simulate.run_simulation` (same plan, localizers, online map), in
    lock-step so that rendering speed does not matter; the center's mission time limit is set to
    ``duration_s``, after which it lands everything. ``center``: a
    :class:`swarmscan.center.runner.CenterConfig` (default one otherwise); ``mission``: fly this plan
    instead of planning one for the scenario.
    """
    from swarmscan.center.events import EventLog
    from swarmscan.center.runner import CenterConfig, MissionRunner
    from swarmscan.geometry import Pose
    from swarmscan.perception.localizer import DroneLocalizer
    from swarmscan.perception.online_map import OnlineMap, OnlineMapConfig
    from swarmscan.pipeline.simulate import plan_for_scenario, start_pose_of
    from swarmscan.planning.mission import save_mission
    from swarmscan.run_folder import atomic_write_json
    from swarmscan.sim.fleet import SimFleet
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.world import build_world

    if not duration_s > 0:
        raise ConfigError(f"recording duration {duration_s} s must be positive")
    cfg = config or RecordingConfig()
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    (root / "manifest.json").unlink(missing_ok=True)  # an interrupted re-recording must not look complete
    world = build_world(scenario.world_config())
    if mission is None:
        mission = plan_for_scenario(scenario, world.building_box)
    save_mission(mission, root / "mission.json")
    renderer = make_renderer(world, backend)
    starts = {p.id: start_pose_of(p) for p in mission.drones}
    fleet = SimFleet(scenario, world, renderer, {d: (s[0], s[1]) for d, s in starts.items()}, mode="lockstep")
    cam = scenario.camera
    writers = {d: StreamWriter(root / d, d, cfg) for d in starts}
    drones = {d: RecordingDrone(fleet.drones[d], writers[d]) for d in starts}
    localizers = {d: DroneLocalizer(cam, Pose.from_yaw_pitch(s[0], s[1], s[2])) for d, s in starts.items()}
    center_cfg = replace(center or CenterConfig(), max_mission_s=float(duration_s))
    runner = MissionRunner(mission, drones, localizers, cam, None, EventLog(None), center_cfg,
                           OnlineMap(OnlineMapConfig()))

    async def fly() -> None:
        await runner.run()
        await fleet.wait_all_landed()

    t0 = time.perf_counter()
    try:
        asyncio.run(fly())
    finally:
        entries = {d: w.close() for d, w in writers.items()}
        close = getattr(renderer, "close", None)
        if close:
            close()
    manifest = {"format": FORMAT, "version": VERSION, "scenario": scenario.name,
                "frame_rate_hz": float(scenario.frame_rate_hz), "duration_s": float(duration_s),
                "max_speed_mps": float(scenario.drone.dynamics.max_speed_mps),
                "mission": "mission.json", "drones": entries}
    atomic_write_json(root / "manifest.json", manifest)
    log.info("recorded %d drone(s), %.0f s of mission, %d frames in %.0f s wall: %s", len(entries), duration_s,
             sum(e["frames"] for e in entries.values()), time.perf_counter() - t0, root)
    return root
