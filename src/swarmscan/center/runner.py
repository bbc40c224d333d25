"""Mission execution: one control center flying every drone of a mission at once.

Per drone, one asyncio task closes the loop on the *estimated* pose (paper section 3): each camera
frame goes through the drone's localizer (visual odometry + Kalman filter), its new landmarks into the
shared online map, the wall distance and the building edges are estimated from the map, the safety
monitor judges the next step, and the waypoint follower answers with a velocity set-point. Frames taken
at the plan's capture points are stored with their estimated pose.

The runner only sees :class:`swarmscan.drones.interface.Drone` objects and the messages they send; it
never imports the simulator, so no ground truth can reach it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from swarmscan.center.bounds_update import path_length_m, trim_path
from swarmscan.center.consensus import ConsensusConfig, MapConsensus
from swarmscan.center.controller import FollowerConfig, WaypointFollower
from swarmscan.center.events import EventLog
from swarmscan.center.safety import SafetyConfig, SafetyMonitor
from swarmscan.center.schedule import ScheduleConfig, ScheduleKeeper
from swarmscan.center.store import FrameStore
from swarmscan.drones.interface import Drone
from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.geometry import Box3, CameraIntrinsics, Pose
from swarmscan.geometry.targets import TargetSurvey
from swarmscan.perception.targets import TargetLocator
from swarmscan.perception.wall_distance import WallDistanceConfig, estimate_wall_distance
from swarmscan.planning.mission import FACADE_YAW_DEG

log = logging.getLogger(__name__)


class Localizer(Protocol):
    """What the runner needs from a drone's localizer (implemented by swarmscan.perception)."""

    def update(self, frame: CameraFrame, telemetry: list[Telemetry]): ...


@dataclass(frozen=True)
class CenterConfig:
    """Configuration of the control center."""

    follower: FollowerConfig = field(default_factory=FollowerConfig)
    """Waypoint following (speed is overridden by the mission's speed)."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """Separation, geofence and battery limits (the separation limit is the mission's when it states one)."""
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    """Neighbouring drones keep to the plan's common timetable (the plan's separation is in time)."""
    consensus: ConsensusConfig = field(default_factory=ConsensusConfig)
    """The drones' frames compared where their maps meet and pulled together (needs the perception's
    localizers: ``shift_frame``, ``locate_in``, ``landmarks``)."""
    keep_distance: bool = True
    """Keep the distance D to the wall from the online map (uneven walls)."""
    detect_edges: bool = True
    """Shorten the trajectory when the building's corner or roof line is seen inside the rough bounds."""
    edge_confirmations: int = 5
    """Number of consistent edge detections before the trajectory is trimmed."""
    edge_margin_m: float = 0.5
    """Rough bounds must exceed the detected edge by more than this before anything is trimmed, metres."""
    store_every_n_frames: int = 0
    """Besides capture points, also store every n-th frame (0: capture points only)."""
    max_mission_s: float = 3600.0
    """Abort (land everything) after this much mission time, seconds."""
    jpeg_quality: int = 92
    """Quality of stored JPEG images."""
    localizer_threads: bool = True
    """Run each drone's localizer in a worker thread so that several drones use several cores (OpenCV
    releases the GIL); the results do not depend on it."""
    opencv_threads: int | None = 1
    """OpenCV's own threads per call while the localizers run in worker threads (process-wide; None: leave
    OpenCV's default). One, because the drones already fill the cores and OpenCV's pool on top of them only
    oversubscribes: 10 drones at 10 frames/s replayed on 2 cores (`bench/bench_center_realtime.py`, quiet
    machine), p95 latency 128 and 274 ms in two runs with 1, 454 and 1432 ms with the default (the last one
    falling behind). The flights do not change (small scenario: the same trajectories to the last digit)."""


@dataclass
class DroneLog:
    """What one drone did, as the center saw it."""

    drone_id: str
    t_s: list[float] = field(default_factory=list)
    T_world_cam_est: list[Pose] = field(default_factory=list)
    frames_seen: int = 0
    frames_stored: int = 0
    captures_planned: int = 0
    captures_taken: int = 0
    planned_length_m: float = 0.0
    flown_length_est_m: float = 0.0
    finished: bool = False
    returned_early: str = ""
    vo_time_s: float = 0.0
    held_s: float = 0.0
    """Mission time spent hovering because another drone was too close (estimated, with the margin), s."""
    waited_s: float = 0.0
    """Mission time spent hovering to let a neighbour catch up with the timetable, s."""

    @property
    def positions_est(self) -> np.ndarray:
        return np.array([T.t for T in self.T_world_cam_est]).reshape(-1, 3)


@dataclass
class MissionResult:
    drones: dict[str, DroneLog]
    events: EventLog
    wall_time_s: float
    mission_time_s: float
    separation_limit_m: float = float("nan")
    """The smallest distance between drones the center was told to keep, metres."""


class DronePilot:
    """The center's closed loop for one drone."""

    def __init__(self, runner: MissionRunner, drone: Drone, plan, localizer: Localizer, intrinsics: CameraIntrinsics):
        self.runner = runner
        self.drone = drone
        self.plan = plan
        self.localizer = localizer
        self.intrinsics = intrinsics
        wps = plan.waypoints
        self.positions = np.array([w.position for w in wps], float)
        self.yaw = np.radians([w.yaw_deg for w in wps])
        self.pitch = np.radians([w.pitch_deg for w in wps])
        self.segments = [w.segment for w in wps]
        self.capture = np.array([bool(w.capture) for w in wps])
        cfg = runner.config
        self.follower = WaypointFollower(self.positions, self.yaw, self.pitch, self.segments, self.capture,
                                         FollowerConfig(**{**cfg.follower.__dict__, "speed_mps": runner.speed_mps}),
                                         yaw_offset_rad=np.radians(runner.yaw_offset_deg),
                                         plan_t_s=np.array([w.t for w in wps], float))
        self.log = DroneLog(plan.id, captures_planned=int(self.capture.sum()),
                            planned_length_m=path_length_m(self.positions))
        self.battery_frac: float | None = None
        self.pending_captures = 0
        self.corner_votes: list[float] = []
        self.roof_votes: list[float] = []
        self.trimmed_x = False
        self.trimmed_roof = False
        self.returning = False
        self.latest = None
        self._pause: str = ""
        """What the drone is hovering for now (``safety_hold``, ``schedule_wait``; empty while it flies)."""
        self._pause_since_s = 0.0
        self._last_t_s: float | None = None
        self.roof_z_m = runner.rough_roof_z_m
        """The roof line as far as this drone knows: the rough bound until the roof line is detected, metres."""

    @property
    def drone_id(self) -> str:
        return self.plan.id

    async def fly(self) -> DroneLog:
        ev = self.runner.events
        await self.drone.connect()
        await self.drone.set_gimbal_pitch(float(self.pitch[0]))
        await self.drone.takeoff()
        # the adapter's take-off flew the plan's take-off leg: follow from the first waypoint after it
        while not self.follower.done and self.follower.segment == "takeoff":
            self.follower.index += 1
        ev.emit(0.0, self.drone_id, "takeoff", "took off")
        try:
            while True:
                frame = await self.drone.next_frame()
                if frame is None:
                    break
                telemetry = self.drone.drain_telemetry()
                if telemetry:
                    self.battery_frac = telemetry[-1].battery_frac
                consensus = self.runner.consensus
                if self.runner.config.localizer_threads:
                    est, dt = await asyncio.to_thread(_timed_update, self.localizer, frame, telemetry, consensus)
                else:
                    est, dt = _timed_update(self.localizer, frame, telemetry, consensus)
                self.log.vo_time_s += dt
                self.log.frames_seen += 1
                T = est.T_world_cam
                if self.log.T_world_cam_est:
                    self.log.flown_length_est_m += float(np.linalg.norm(T.t - self.log.T_world_cam_est[-1].t))
                self.log.t_s.append(frame.t_s)
                self.log.T_world_cam_est.append(T)
                self.runner.absorb_landmarks(self.drone_id, est, frame.t_s)
                self.latest = est
                if frame.t_s > self.runner.config.max_mission_s:
                    ev.emit(frame.t_s, self.drone_id, "timeout", "mission time limit reached; landing")
                    break
                if await self._step(frame, T):
                    break
        finally:
            t_last = self.log.t_s[-1] if self.log.t_s else None
            self.runner.safety.retire(self.drone_id, t_last)
            self.runner.schedule.retire(self.drone_id, t_last)
            await self.drone.land()
            await self.drone.close()
        self.log.finished = self.follower.done
        ev.emit(self.log.t_s[-1] if self.log.t_s else 0.0, self.drone_id, "landed",
                f"landed; {self.log.captures_taken}/{self.log.captures_planned} captures, "
                f"{self.log.frames_stored} frames stored")
        return self.log

    async def _step(self, frame: CameraFrame, T: Pose) -> bool:
        """One control step; returns True when the drone is done."""
        cfg = self.runner.config
        ev = self.runner.events
        p = T.t
        yaw, _pitch, _roll = T.yaw_pitch_roll()
        body_yaw = self.follower.yaw_rad[min(self.follower.index, len(self.follower.yaw_rad) - 1)] \
            if abs(np.cos(_pitch)) < 0.2 else yaw  # nadir view: heading is ill-defined, use the plan's
        safety = self.runner.safety
        progress_s = self.follower.progress_s(p)
        pos_std_m = float(getattr(self.latest, "pos_std_m", np.nan))
        safety.update_position(self.drone_id, p, pos_std_m=pos_std_m, progress_s=progress_s, t_s=frame.t_s)
        self.runner.schedule.update(self.drone_id, progress_s, t_s=frame.t_s)
        if cfg.keep_distance and self.follower.keeps_distance():
            d = self.runner.wall_distance(T, self.intrinsics, self.latest, roof_z_m=self.roof_z_m,
                                          wall_segment=self.follower.segment)
            if d is not None:
                self.follower.observe_wall_distance(d, self.runner.distance_m, p, yaw_est_rad=yaw)
                log.debug("%s t=%.1f wall %.2f m ahead, distance offset %.2f m", self.drone_id, frame.t_s, d,
                             self.follower.distance_offset_m)
        if cfg.detect_edges:
            self._edges(frame, T)
        decision = safety.judge(self.drone_id, self.battery_frac, self.returning, t_s=frame.t_s)
        if decision.action == "return":
            self.returning = True
            # off the timetable: nobody waits for it, it waits for none
            self.runner.schedule.retire(self.drone_id, frame.t_s)
            self.log.returned_early = decision.reason
            ev.emit(frame.t_s, self.drone_id, "battery_return", f"returning to start: {decision.reason}")
            self.follower.jump_to_segment("return")
        if self._over_landing_point(p):
            self.follower.index = len(self.follower.positions)  # the plan is done; land() follows
            await self.drone.send_velocity_flu(np.zeros(3), 0.0)
            return True
        cmd, reached = self.follower.update(p, body_yaw)
        for i in reached:
            if self.follower.capture[i]:
                self.pending_captures += 1
        store = self.pending_captures > 0 or (cfg.store_every_n_frames and frame.seq % cfg.store_every_n_frames == 0)
        if store:
            seg = self.follower.segments[min(max(self.follower.index - 1, 0), len(self.follower.segments) - 1)]
            self.runner.store_frame(frame, T, seg, pos_std_m=pos_std_m)
            self.log.frames_stored += 1
            if self.pending_captures:
                self.log.captures_taken += self.pending_captures
                self.pending_captures = 0
        if cmd.done:
            await self.drone.send_velocity_flu(np.zeros(3), 0.0)
            return True
        pause, reason = "", ""
        if decision.action in ("hold", "geofence"):
            pause, reason = f"safety_{decision.action}", f"holding: {decision.reason}"
        elif not self.returning and (lead := self.runner.schedule.wait_for(self.drone_id, frame.t_s)) is not None:
            pause, reason = "schedule_wait", f"waiting: {lead[1]:.1f} s ahead of {lead[0]} on the timetable"
        self._account_pause(frame.t_s, pause, reason)
        if pause:
            await self.drone.send_velocity_flu(np.zeros(3), 0.0)
            return False
        await self.drone.set_gimbal_pitch(cmd.gimbal_pitch_rad)
        await self.drone.send_velocity_flu(cmd.v_flu_mps, cmd.yaw_rate_radps)
        return False

    def _account_pause(self, t_s: float, pause: str, reason: str) -> None:
        """Count the time spent hovering and log each pause once, when it starts and when it ends."""
        dt = 0.0 if self._last_t_s is None else max(t_s - self._last_t_s, 0.0)
        self._last_t_s = t_s
        if self._pause == "schedule_wait":
            self.log.waited_s += dt
        elif self._pause:
            self.log.held_s += dt
        if pause == self._pause:
            return
        if self._pause:
            log.info("%s: %s over after %.1f s", self.drone_id, self._pause, t_s - self._pause_since_s)
        if pause:
            self.runner.events.emit(t_s, self.drone_id, pause, reason)
        self._pause, self._pause_since_s = pause, t_s

    def _over_landing_point(self, p_world_est: np.ndarray) -> bool:
        """On the final descent, above the landing point on the ground: the autopilot's own landing takes
        over (it senses the ground). A set-point at ground height would press a drone whose height estimate
        is a little high into the ground, waiting to reach it."""
        f = self.follower
        last = len(f.positions) - 1
        if f.index != last or f.segments[last] != "return":
            return False
        target = f.positions[last]
        if target[2] > self.runner.ground_z_m + 0.5:
            return False
        return float(np.linalg.norm(np.asarray(p_world_est)[:2] - target[:2])) < max(f.cfg.reach_tolerance_m, 0.5)

    def _edges(self, frame: CameraFrame, T: Pose) -> None:
        """Vote on the building's corner and roof line; trim the path once enough votes agree."""
        if self.latest is None or not getattr(self.latest, "is_keyframe", False) \
                or self.follower.segment not in ("front", "back") or self.follower.done:
            return
        cfg = self.runner.config
        rough: Box3 = self.runner.rough_bounds
        sub = self.plan.subarea
        heading = self.follower.target() - T.t
        borders = self.runner.detect_edges(self.latest, T, self.intrinsics, heading)
        if borders is None:
            return
        x_border, roof_z = borders
        if x_border is not None and not self.trimmed_x:
            # only a drone whose sub-area reaches an end of the rough bounds can see the building end early
            if heading[0] > 0 and sub.max[0] >= rough.max[0] - 1e-6 and x_border < rough.max[0] - cfg.edge_margin_m:
                self.corner_votes.append(("max", x_border))
            elif heading[0] < 0 and sub.min[0] <= rough.min[0] + 1e-6 \
                    and x_border > rough.min[0] + cfg.edge_margin_m:
                self.corner_votes.append(("min", x_border))
        if roof_z is not None and not self.trimmed_roof and roof_z < rough.max[2] - cfg.edge_margin_m:
            self.roof_votes.append(roof_z)
        n = cfg.edge_confirmations
        for side in ("max", "min"):
            votes = [x for s_, x in self.corner_votes if s_ == side]
            if len(votes) >= n and not self.trimmed_x:
                x = float(np.median(votes[-n:]))
                rough_x = float(rough.max[0] if side == "max" else rough.min[0])
                self._trim(**({"x_max": x} if side == "max" else {"x_min": x}))
                self.trimmed_x = True
                self.runner.events.emit(frame.t_s, self.drone_id, "corner_detected",
                                        f"building corner at x={x:.2f} m (rough bound {rough_x:.2f} m): path trimmed",
                                        x_m=x, rough_x_m=rough_x)
        if len(self.roof_votes) >= n and not self.trimmed_roof:
            z = float(np.median(self.roof_votes[-n:]))
            self._trim(roof_z=z)
            self.trimmed_roof = True
            self.roof_z_m = z
            self.runner.events.emit(frame.t_s, self.drone_id, "roof_detected",
                                    f"roof line at z={z:.2f} m (rough bound {rough.max[2]:.2f} m): path trimmed",
                                    z_m=z, rough_z_m=float(rough.max[2]))

    def _trim(self, x_min: float | None = None, x_max: float | None = None, roof_z: float | None = None) -> None:
        f = self.follower
        before = path_length_m(f.positions[f.index:])
        wall_view = np.array([f.keeps_distance(i) for i in range(len(f.positions))], bool)
        tp = trim_path(f.positions, f.yaw_rad, f.pitch_rad, f.segments, f.capture, start=f.index,
                       x_min=x_min, x_max=x_max, roof_z=roof_z, row_step_m=self.runner.row_step_m,
                       distance_m=self.runner.distance_m, wall_view=wall_view,
                       rough_x_min=float(self.runner.rough_bounds.min[0]),
                       rough_x_max=float(self.runner.rough_bounds.max[0]), plan_t_s=f.plan_t_s)
        kept_before = f.index  # waypoints before the current index are untouched by trim_path
        f.positions, f.yaw_rad, f.pitch_rad, f.segments, f.capture = (tp.positions, tp.yaw_rad, tp.pitch_rad,
                                                                      tp.segments, tp.capture)
        f.plan_t_s = tp.plan_t_s
        f.index = min(kept_before, len(f.positions) - 1)
        after = path_length_m(f.positions[f.index:])
        self.log.captures_planned -= int(self.capture.sum() - f.capture.sum())
        self.capture = f.capture
        log.info("%s: remaining path %.1f m -> %.1f m", self.drone_id, before, after)


class MissionRunner:
    """Flies every drone of ``mission`` at once; see the module docstring."""

    def __init__(self, mission, drones: dict[str, Drone], localizers: dict[str, Localizer],
                 intrinsics: CameraIntrinsics, store: FrameStore | None, events: EventLog,
                 config: CenterConfig | None = None, online_map=None,
                 on_stored: Callable[[CameraFrame], None] | None = None, targets: TargetSurvey | None = None):
        self.mission = mission
        self.config = config or CenterConfig()
        self.events = events
        self.store = store
        self.online_map = online_map
        self._staged_landmarks: list[tuple] = []
        self.on_stored = on_stored
        self.intrinsics = intrinsics
        params = mission.parameters
        self.speed_mps = float(_param(params, "speed_mps", 1.0))
        self.distance_m = float(_param(params, "D_m", 5.0))
        self.row_step_m = float(_param(params, "H_m", 1.0))
        self.yaw_offset_deg = float(_param(params, "A_deg", 0.0))
        """The plan's camera yaw A to the facade normal, degrees (which waypoints look straight at a wall)."""
        self.rough_bounds: Box3 = mission.building
        self.ground_z_m = float(mission.building.min[2])
        self.roof_clearance_m = 0.15
        """Points less than this below the roof line are not taken as the wall (parapet, roof edge), metres."""
        self.rough_roof_z_m = float(mission.building.max[2])
        """The planner's (rough) roof height, metres."""
        self.wall_normal_tol_rad = np.radians(35.0)
        """A wall-distance reading counts for a facade only if the fitted surface faces the camera's side this
        closely (the plan's facades are axis-aligned; an uneven wall's fitted plane stays within it)."""
        reach_m = self.distance_m + self.config.follower.max_distance_correction_m + 1.0
        self.wall_config = WallDistanceConfig(max_depth_m=reach_m)
        """Only points the drone could be asked to approach count as the wall: past the top of the wall or a
        corner the view holds only background, which must not read as a far wall."""
        volumes = {p.id: _flight_volume(p, mission.building, self.distance_m) for p in mission.drones}
        safety_cfg = self.config.safety
        mission_sep = _param(params, "min_separation_m", None)
        if mission_sep is not None:  # the limit the plan was deconflicted for
            safety_cfg = replace(safety_cfg, min_separation_m=float(mission_sep))
        self.safety = SafetyMonitor(volumes, safety_cfg, [p.id for p in mission.drones])
        self.schedule = ScheduleKeeper({p.id: getattr(p, "airspace", p.subarea) for p in mission.drones},
                                       self.config.schedule)
        self.consensus: MapConsensus | None = None
        """Pulls the drones' frames together where their maps meet (None: off, one drone, or localizers that
        cannot take part: they need ``shift_frame``, ``locate_in`` and ``landmarks``)."""
        able = all(all(hasattr(localizers[p.id], a) for a in ("shift_frame", "locate_in", "landmarks"))
                   for p in mission.drones)
        if self.config.consensus.enabled and (len(mission.drones) > 1 or targets is not None):
            if able:
                # the keyframes it searches are the localizer's, undistorted: the ideal pinhole with the same K
                locator = None if targets is None else TargetLocator(targets, replace(intrinsics, dist=(0.0,) * 5),
                                                                     self.config.consensus.targets)
                self.consensus = MapConsensus({p.id: localizers[p.id] for p in mission.drones},
                                              self.config.consensus, locator)
            else:
                log.warning("consensus off: these localizers cannot shift their frames or search another's map")
        self.pilots = [DronePilot(self, drones[p.id], p, localizers[p.id], intrinsics) for p in mission.drones]

    # --- shared perception helpers (the online map is one for all drones) ---
    def absorb_landmarks(self, drone_id: str, estimate, t_s: float | None = None) -> None:
        """Add the landmarks a localizer triangulated in its frame at ``t_s`` to the shared online map.

        They are staged and merged once a drone reaches a later frame time, all of a tick at once in drone
        order: what a pilot reads of the map at tick k is then everything of the ticks before, whichever pilots
        ran first in this one (as :mod:`swarmscan.center.board` does for positions); ``t_s`` None merges at once.
        """
        if self.online_map is None:
            return
        self.merge_staged_landmarks(t_s)
        xyz = getattr(estimate, "new_points_world", None)
        if xyz is None or not len(xyz):
            return
        rgb = getattr(estimate, "new_points_rgb", None)
        if t_s is None:
            self.online_map.add_points(drone_id, xyz, rgb)
        else:
            self._staged_landmarks.append((float(t_s), drone_id, xyz, rgb))

    def merge_staged_landmarks(self, before_t_s: float | None = None) -> None:
        """Merge the staged landmarks older than ``before_t_s`` (None: all) into the online map, in time and
        drone order."""
        due, later = [], []
        for e in self._staged_landmarks:
            (due if before_t_s is None or e[0] < before_t_s else later).append(e)
        self._staged_landmarks = later
        for _t, drone_id, xyz, rgb in sorted(due, key=lambda e: (e[0], e[1])):
            self.online_map.add_points(drone_id, xyz, rgb)

    def wall_distance(self, T_world_cam: Pose, intrinsics: CameraIntrinsics, estimate=None,
                      roof_z_m: float | None = None, wall_segment: str | None = None) -> float | None:
        """Distance to the wall ahead: from the landmarks tracked in this frame, else from the online map.

        Only points between the ground and the roof line (``roof_z_m``: detected, else the rough bound) can
        be the wall: on the top rows the camera sees mostly the roof behind the wall's edge, which would
        otherwise read as a far wall and pull the drone in. With ``wall_segment`` (the wall being scanned:
        front, back, left, right) the reading counts only if the optical axis meets that wall's rectangle in
        the rough bounds, and a surface whose fitted normal is more than ``wall_normal_tol_rad`` off the wall's
        is not that wall: past the building's corner (a side facade's corner views, a row's end) the camera sees
        the neighbouring facade aslant, or its balconies end-on, farther away, and would pull the drone in.
        """
        if wall_segment is not None and not self._axis_meets_wall(T_world_cam, wall_segment):
            return None
        pts = getattr(estimate, "visible_points_world", None)
        if (pts is None or len(pts) < 10) and self.online_map is not None:
            c = T_world_cam.t
            r = 3.0 * self.distance_m
            pts = self.online_map.points_in_box(c - r, c + r)
        if pts is None or not len(pts):
            return None
        pts = np.asarray(pts)
        pts = pts[pts[:, 2] > self.ground_z_m + 0.3]  # the ground in front of the wall is not the wall
        if roof_z_m is not None:
            pts = pts[pts[:, 2] < roof_z_m - self.roof_clearance_m]
        wd = estimate_wall_distance(pts, T_world_cam, intrinsics, self.wall_config)
        if not wd.ok or (np.all(np.isfinite(wd.normal_world)) and abs(wd.normal_world[2]) > 0.7):
            return None  # no estimate, or the surface ahead is horizontal (roof, ground): not a wall
        if wall_segment is not None and np.all(np.isfinite(wd.normal_world)):
            n = wd.normal_world[:2]
            yaw = np.radians(FACADE_YAW_DEG[wall_segment])
            look = np.array([np.cos(yaw), np.sin(yaw)])
            if float(-n @ look) < np.cos(self.wall_normal_tol_rad) * float(np.linalg.norm(n)):
                return None  # another facade seen aslant (past a corner), not the wall being scanned
        # the nearest surface holding a fair share of the view: a balcony ahead shortens it (back off)
        return wd.distance_m

    def _axis_meets_wall(self, T_world_cam: Pose, wall_segment: str) -> bool:
        """Whether the camera's optical axis meets the rough bounds' rectangle of wall ``wall_segment``."""
        b: Box3 = self.rough_bounds
        axis = {"front": (1, b.min[1], 0), "back": (1, b.max[1], 0), "left": (0, b.min[0], 1),
                "right": (0, b.max[0], 1)}
        k, plane, other = axis[wall_segment]
        c, v = T_world_cam.t, T_world_cam.R[:, 2]
        if abs(v[k]) < 1e-6 or (plane - c[k]) / v[k] <= 0.0:
            return False
        hit = c + (plane - c[k]) / v[k] * v
        return bool(b.min[other] - 1e-6 <= hit[other] <= b.max[other] + 1e-6)

    def detect_edges(self, estimate, T_world_cam: Pose, intrinsics: CameraIntrinsics, heading_world: np.ndarray):
        """(corner x or None, roof z or None) from one keyframe's tracks, looking in the direction of flight."""
        from swarmscan.perception.edges import detect_roof_line, detect_vertical_border

        px = getattr(estimate, "track_px", None)
        inv = getattr(estimate, "track_inv_depth", None)
        if px is None or inv is None or len(px) == 0:
            return None
        wall_d = self.wall_distance(T_world_cam, intrinsics, estimate) or self.distance_m
        gray = getattr(estimate, "keyframe_gray", None)  # lets the detectors see sky / plain ground beyond
        x_border = None
        if abs(heading_world[0]) > 0.05:
            right_x = T_world_cam.R[0, 0]  # world x of the image's right direction
            side = "right" if heading_world[0] * right_x > 0 else "left"
            b = detect_vertical_border(px, inv, T_world_cam, intrinsics, wall_d, side=side, gray=gray)
            if b.found and b.confidence >= 0.5:
                x_border = b.coordinate_m
        roof = detect_roof_line(px, inv, T_world_cam, intrinsics, wall_d, gray=gray)
        roof_z = roof.coordinate_m if roof.found and roof.confidence >= 0.5 else None
        return x_border, roof_z

    def store_frame(self, frame: CameraFrame, T_world_cam: Pose, segment: str,
                    pos_std_m: float = float("nan")) -> None:
        if self.store is None:
            return
        self.store.add(frame.drone_id, frame.seq, frame.t_s, frame.image_rgb, T_world_cam, frame.intrinsics,
                       pos_std_m=pos_std_m, segment=segment, jpeg_quality=self.config.jpeg_quality)
        if self.on_stored:
            self.on_stored(frame)

    async def run(self) -> MissionResult:
        if self.config.localizer_threads and self.config.opencv_threads is not None:
            import cv2

            cv2.setNumThreads(int(self.config.opencv_threads))
        t0 = time.perf_counter()
        self.events.emit(0.0, "", "mission_start", f"flying {len(self.pilots)} drones")
        logs = await asyncio.gather(*(p.fly() for p in self.pilots))
        if self.online_map is not None:
            self.merge_staged_landmarks()
        wall = time.perf_counter() - t0
        mission_t = max((lg.t_s[-1] for lg in logs if lg.t_s), default=0.0)
        self.events.emit(mission_t, "", "mission_end", f"all drones landed after {mission_t:.1f} s "
                         f"(wall {wall:.1f} s, real-time factor {mission_t / max(wall, 1e-9):.2f})")
        return MissionResult({lg.drone_id: lg for lg in logs}, self.events, wall, mission_t,
                             self.safety.cfg.min_separation_m)


def _timed_update(localizer: Localizer, frame: CameraFrame, telemetry: list[Telemetry],
                  consensus: MapConsensus | None = None):
    """One localizer update (with the consensus's shifts before it and its search after) and the CPU time it
    took in its thread, seconds.

    OpenCV's RANSAC draws from a per-thread generator: seeding it from the frame makes a run repeatable
    whichever worker thread serves which drone.
    """
    import cv2

    cv2.setRNGSeed(int(frame.seq) * 7919 + sum(map(ord, frame.drone_id)))
    t0 = time.thread_time()
    if consensus is not None:
        consensus.before_update(frame.drone_id, frame.t_s)
    est = localizer.update(frame, telemetry)
    if consensus is not None:
        consensus.after_update(frame.drone_id, est, frame.t_s)
    return est, time.thread_time() - t0


def _param(params, name: str, default):
    if isinstance(params, dict):
        return params.get(name, default)
    return getattr(params, name, default)


def _flight_volume(plan, building: Box3, distance_m: float) -> Box3:
    """Where a drone may be: its sub-area's x-range (grown outwards like its planned airspace where it scans a
    side facade), around the building at up to ~2 D, up to the roof + 2 D."""
    reach = 2.0 * distance_m + 2.0
    sub: Box3 = plan.subarea
    air: Box3 = getattr(plan, "airspace", sub)
    x_lo, x_hi = min(float(sub.min[0]), float(air.min[0])), max(float(sub.max[0]), float(air.max[0]))
    return Box3(np.array([x_lo - 0.5, building.min[1] - reach, 0.0]),
                np.array([x_hi + 0.5, building.max[1] + reach, building.max[2] + reach]))
