"""Many simulated drones in one world, on one clock.

:class:`SimFleet` owns the clock, each drone's true state, dynamics, wind, battery, sensors and camera,
and the truth recorder; the control center talks to its :class:`~swarmscan.drones.sim_adapter.SimDrone`
objects only through the :class:`~swarmscan.drones.interface.Drone` interface.

Time flows in one of two modes:

``lockstep`` (default; tests, evaluation)
    The clock advances only when every *active* drone (connected, not closed, frame stream not ended) is
    waiting for simulated time — in ``next_frame()``, ``takeoff()`` or ``land()``. A drone that has received
    a frame therefore holds the clock until it answers by asking for the next one. The stepping runs in
    an event-loop callback, after every ready task has had its turn, and stops as soon as some waiter is
    served, so the served drones run before time moves on. Commands sent while holding frame *k* act from
    frame *k*'s time (plus the configured command latency). A run is therefore identical for a seed
    whatever the CPU speed and the order in which asyncio schedules the drones' tasks. Consequence: fly
    each drone from its own task (``asyncio.gather``); a connected drone whose task awaits something else
    stalls everyone (a warning names it).

``realtime``
    A background task steps physics to follow the wall clock (times ``speed_factor``); frames come due
    whether or not anyone is ready, late readers simply get the next one.

Frames during take-off: the camera runs from connection on. ``takeoff()`` returns once the autopilot has
climbed to the take-off height (commands are ignored meanwhile); frames keep being delivered to whoever
awaits ``next_frame()`` concurrently, and frames nobody waits for are not rendered (skipped). ``land()``
ends the frame stream at once (``next_frame()`` returns None from then on) and the autopilot descends;
it waits for touch-down unless, in lock-step, another drone holds the clock (then the descent continues
as the clock advances; :meth:`SimFleet.wait_all_landed` finishes it).
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.errors import ConfigError, DroneError
from swarmscan.geometry import wrap_angle
from swarmscan.sim.battery import Battery
from swarmscan.sim.clock import SimClock, Ticker, WallPacer
from swarmscan.sim.dynamics import DroneState, MultirotorModel, Rz
from swarmscan.sim.rangefinder import DownwardRangefinder, SceneRays
from swarmscan.sim.scenario import Scenario
from swarmscan.sim.sensors import FrameCamera, TelemetrySensor
from swarmscan.sim.truth import SimTruth
from swarmscan.sim.wind import Wind

log = logging.getLogger(__name__)

MODES = ("lockstep", "realtime")
_TAKEOFF_TIMEOUT_S = 60.0
_LAND_TIMEOUT_S = 300.0
_TELEMETRY_BUFFER = 100_000
_STALL_WARN_S = 20.0


@dataclass
class _DroneSim:
    """Everything the fleet keeps about one drone (true state included)."""

    drone_id: str
    index: int
    state: DroneState
    model: MultirotorModel
    wind: Wind
    battery: Battery
    sensor: TelemetrySensor
    camera: FrameCamera
    planned_start: tuple[np.ndarray, float]
    mode: str = "idle"  # idle | takeoff | flying | landing | landed
    connected: bool = False
    closed: bool = False
    stream_ended: bool = False
    seq: int = 0
    last_frame_step: int = -1
    cmd_v_flu: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cmd_yaw_rate: float = 0.0
    last_cmd_step: int = -(10**9)
    pending: deque = field(default_factory=deque)
    gimbal_cmd_rad: float = 0.0
    takeoff_target_z: float = 0.0
    frame_waiter: asyncio.Future | None = None
    event_waiter: tuple[str, asyncio.Future, int] | None = None
    telemetry: deque = field(default_factory=lambda: deque(maxlen=_TELEMETRY_BUFFER))

    @property
    def airborne(self) -> bool:
        return self.state.armed

    @property
    def active(self) -> bool:
        """Takes part in the lock-step: the clock waits for it."""
        return self.connected and not self.closed and not self.stream_ended

    @property
    def waiting(self) -> bool:
        return self.frame_waiter is not None or self.event_waiter is not None


class SimFleet:
    """N simulated drones in one world. ``fleet.drones[id]`` implements the Drone interface."""

    def __init__(self, scenario: Scenario, world, renderer, start_poses: dict[str, tuple[np.ndarray, float]],
                 mode: str = "lockstep", speed_factor: float = 1.0, camera_effects: bool = True):
        """``start_poses``: the *planned* start of each drone: (position (3,) m on the ground, yaw rad).

        ``world`` (a :class:`swarmscan.sim.world.World`, or None for an empty world) gives the ground height
        and the solids for the collision checks; ``renderer`` renders frames (``render(T_world_cam, K)``);
        ``camera_effects``: apply the camera model's exposure drift, vignetting and noise (lens distortion
        always applies); ``speed_factor`` scales real time in ``realtime`` mode.
        """
        if mode not in MODES:
            raise ConfigError(f"fleet mode {mode!r} must be one of {', '.join(MODES)}")
        if not start_poses:
            raise ConfigError("a fleet needs at least one drone start pose")
        self.scenario = scenario
        self.world = world
        self.renderer = renderer
        self.mode = mode
        self.clock = SimClock(scenario.physics_rate_hz)
        self._pacer = WallPacer(speed_factor)
        self._frame_ticker = Ticker(scenario.frame_rate_hz, scenario.physics_rate_hz)
        self._telemetry_ticker = Ticker(scenario.sensors.telemetry_rate_hz, scenario.physics_rate_hz)
        self._latency_steps = self.clock.steps_for(scenario.drone.command_latency_s)
        self._timeout_steps = self.clock.steps_for(scenario.drone.command_timeout_s)
        self.ground_z_m = float(world.building_box.min[2]) if world is not None else 0.0
        self.truth = SimTruth.from_world(world, scenario.truth) if world is not None else SimTruth([], scenario.truth)
        self._advance_scheduled = False
        self._stall_warned_step = -1
        self._realtime_task: asyncio.Task | None = None
        self._closed = False
        self._cores: dict[str, _DroneSim] = {}
        effects = dict(scenario.camera_model) if camera_effects else None
        intrinsics = scenario.camera
        p = scenario.placement
        rays = SceneRays(world) if world is not None and scenario.sensors.range_max_m > 0 else None
        for idx, did in enumerate(sorted(start_poses)):
            pos, yaw = start_poses[did]
            pos = np.asarray(pos, dtype=float).reshape(3)
            rngs = [np.random.default_rng([scenario.seed, idx, k]) for k in range(5)]
            err_xy = p.position_std_m * rngs[0].standard_normal(2)
            err_yaw = np.radians(p.yaw_std_deg) * rngs[0].standard_normal()
            true_pos = pos + np.array([err_xy[0], err_xy[1], 0.0])
            true_pos[2] = max(true_pos[2], self.ground_z_m)
            true_yaw = wrap_angle(float(yaw) + err_yaw)
            state = DroneState(true_pos, true_yaw)
            core = _DroneSim(
                drone_id=did, index=idx, state=state,
                model=MultirotorModel(scenario.drone.dynamics, rngs[1], self.ground_z_m),
                wind=Wind(scenario.wind, rngs[2]),
                battery=Battery(scenario.drone.battery),
                sensor=TelemetrySensor(did, scenario.sensors, rngs[3], yaw_offset_rad=wrap_angle(yaw - true_yaw),
                                       rangefinder=DownwardRangefinder(rays, self.ground_z_m, scenario.sensors,
                                                                       np.random.default_rng([scenario.seed, idx, 5]))),
                camera=FrameCamera(did, renderer, intrinsics, rngs[4], effects, scenario.sensors.gimbal_noise_deg),
                planned_start=(pos.copy(), float(yaw)),
            )
            self._cores[did] = core
            self.truth.add_event(0.0, "placement", (did,), float(np.hypot(*err_xy)),
                                 f"yaw error {np.degrees(err_yaw):+.2f} deg")
        self._record_truth()
        from swarmscan.drones.sim_adapter import SimDrone

        self.drones: dict[str, SimDrone] = {did: SimDrone(self, did) for did in self._cores}
        log.info("sim fleet: %d drone(s), %s mode, physics %.0f Hz, frames %.1f Hz", len(self._cores), mode,
                 scenario.physics_rate_hz, scenario.frame_rate_hz)

    # -- what the adapters call ---------------------------------------------------------------------------
    def _core(self, drone_id: str, need_connected: bool = True) -> _DroneSim:
        core = self._cores[drone_id]
        if core.closed:
            raise DroneError(f"drone {drone_id}: link closed")
        if need_connected and not core.connected:
            raise DroneError(f"drone {drone_id}: not connected (call connect() first)")
        return core

    async def _connect(self, drone_id: str) -> None:
        core = self._core(drone_id, need_connected=False)
        core.connected = True
        if self.mode == "realtime":
            self._ensure_realtime_task()
        else:
            self._schedule_advance()

    async def _takeoff(self, drone_id: str) -> None:
        core = self._core(drone_id)
        if core.mode in ("landing", "landed"):
            raise DroneError(f"drone {drone_id}: has landed; a simulated drone flies once")
        if core.battery.empty:
            raise DroneError(f"drone {drone_id}: battery empty")
        if core.mode == "flying":
            return
        target = self.ground_z_m + self.scenario.mission.takeoff_height_m
        core.takeoff_target_z = max(target, core.state.position_m[2])
        core.state.armed = True
        core.mode = "takeoff"
        log.info("drone %s: taking off to %.2f m", drone_id, core.takeoff_target_z)
        await self._wait_event(core, "takeoff", _TAKEOFF_TIMEOUT_S)

    def _command(self, drone_id: str, v_flu_mps, yaw_rate_radps: float) -> None:
        core = self._core(drone_id)
        v = np.asarray(v_flu_mps, dtype=float).reshape(-1)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.isfinite(yaw_rate_radps):
            raise DroneError(f"drone {drone_id}: bad velocity command {v_flu_mps!r}, {yaw_rate_radps!r}")
        core.pending.append((self.clock.step_index + self._latency_steps, v.copy(), float(yaw_rate_radps)))

    def _gimbal(self, drone_id: str, pitch_rad: float) -> None:
        core = self._core(drone_id)
        if not np.isfinite(pitch_rad):
            raise DroneError(f"drone {drone_id}: bad gimbal pitch {pitch_rad!r}")
        core.gimbal_cmd_rad = float(pitch_rad)

    async def _next_frame(self, drone_id: str) -> CameraFrame | None:
        core = self._cores[drone_id]
        if core.closed or core.stream_ended:
            return None
        if not core.connected:
            raise DroneError(f"drone {drone_id}: not connected (call connect() first)")
        if core.frame_waiter is not None:
            raise DroneError(f"drone {drone_id}: next_frame() is already being awaited")
        fut = asyncio.get_running_loop().create_future()
        core.frame_waiter = fut
        step = self.clock.step_index
        if self._frame_ticker.is_tick(step) and core.last_frame_step < step:
            self._deliver_frame(core)
        elif self.mode == "lockstep":
            self._schedule_advance()
        else:
            self._ensure_realtime_task()
        try:
            return await fut
        except asyncio.CancelledError:  # the caller gave up waiting: it no longer waits
            if core.frame_waiter is fut:
                core.frame_waiter = None
            raise

    def _drain(self, drone_id: str) -> list[Telemetry]:
        core = self._cores[drone_id]
        out = list(core.telemetry)
        core.telemetry.clear()
        return out

    async def _land(self, drone_id: str) -> None:
        core = self._cores[drone_id]
        self._end_stream(core)
        if core.mode in ("idle", "landed"):
            core.mode = "landed"
            self._schedule_advance()
            return
        if core.mode != "landing":
            log.info("drone %s: landing at t=%.2f s", drone_id, self.clock.t_s)
            core.mode = "landing"
        if self.mode == "lockstep" and any(c.active for c in self._cores.values()):
            # others still fly: do not make the center wait for the descent (it continues as time passes)
            self._schedule_advance()
            return
        await self._wait_event(core, "land", _LAND_TIMEOUT_S)

    async def _close_drone(self, drone_id: str) -> None:
        core = self._cores[drone_id]
        if core.closed:
            return
        if core.mode in ("takeoff", "flying"):
            log.warning("drone %s: link closed while airborne; the autopilot lands", drone_id)
            core.mode = "landing"
        self._end_stream(core)
        core.closed = True
        if self.mode == "lockstep":
            self._schedule_advance()

    # -- public helpers ----------------------------------------------------------------------------------
    @property
    def drone_ids(self) -> list[str]:
        return list(self._cores)

    def is_airborne(self, drone_id: str) -> bool:
        return self._cores[drone_id].airborne

    def planned_start(self, drone_id: str) -> tuple[np.ndarray, float]:
        """The start pose the fleet was given (what the control center knows)."""
        p, y = self._cores[drone_id].planned_start
        return p.copy(), y

    def true_state(self, drone_id: str) -> DroneState:
        """A copy of the true state (simulator, evaluation and tests only)."""
        return self._cores[drone_id].state.copy()

    def battery_frac(self, drone_id: str) -> float:
        """True battery charge (tests and evaluation)."""
        return self._cores[drone_id].battery.frac

    def step_for(self, seconds: float) -> None:
        """Advance the clock by ``seconds`` now, regardless of holds (tests, and finishing a run)."""
        for _ in range(self.clock.steps_for(seconds)):
            self._step()

    async def wait_all_landed(self, timeout_s: float = _LAND_TIMEOUT_S) -> None:
        """Land every airborne drone that is not landing yet and advance until all are on the ground."""
        for core in self._cores.values():
            if core.mode in ("takeoff", "flying"):
                core.mode = "landing"
            self._end_stream(core)
        n = self.clock.steps_for(timeout_s)
        for _ in range(n):
            if not any(c.airborne for c in self._cores.values()):
                return
            if self.mode == "realtime":
                await asyncio.sleep(self.clock.dt_s / self._pacer.speed_factor)
            else:
                self._step()
        raise DroneError(f"drones still airborne after {timeout_s:.0f} s of landing")

    async def close(self) -> None:
        """Land everything (simulated), stop the real-time task, close every drone."""
        if self._closed:
            return
        if any(c.airborne for c in self._cores.values()):
            await self.wait_all_landed()
        for did in self._cores:
            await self._close_drone(did)
        self._closed = True
        if self._realtime_task is not None:
            self._realtime_task.cancel()
            try:
                await self._realtime_task
            except asyncio.CancelledError:
                pass
            self._realtime_task = None

    # -- the engine --------------------------------------------------------------------------------------
    async def _wait_event(self, core: _DroneSim, kind: str, timeout_s: float) -> None:
        if core.event_waiter is not None:
            raise DroneError(f"drone {core.drone_id}: {core.event_waiter[0]} already in progress")
        fut = asyncio.get_running_loop().create_future()
        core.event_waiter = (kind, fut, self.clock.step_index + self.clock.steps_for(timeout_s))
        if self.mode == "lockstep":
            self._schedule_advance()
        else:
            self._ensure_realtime_task()
        try:
            await fut
        except asyncio.CancelledError:  # the caller gave up waiting (the autopilot carries on)
            if core.event_waiter is not None and core.event_waiter[1] is fut:
                core.event_waiter = None
            raise

    def _end_stream(self, core: _DroneSim) -> None:
        core.stream_ended = True
        if core.frame_waiter is not None and not core.frame_waiter.done():
            core.frame_waiter.set_result(None)
        core.frame_waiter = None

    def _has_waiters(self) -> bool:
        return any(c.waiting for c in self._cores.values())

    def _can_advance(self) -> bool:
        """Lock-step rule: somebody waits for time and every active drone is waiting."""
        cores = self._cores.values()
        return any(c.waiting for c in cores) and all(c.waiting for c in cores if c.active)

    def _schedule_advance(self) -> None:
        if self.mode != "lockstep" or self._advance_scheduled or self._closed:
            return
        self._advance_scheduled = True
        asyncio.get_running_loop().call_soon(self._advance_callback)

    def _advance_callback(self) -> None:
        """Step until some waiter is served, then let the served tasks run before stepping on."""
        self._advance_scheduled = False
        if not self._can_advance():
            if self._has_waiters():
                self._warn_stall()
            return
        n_waiting = sum(c.waiting for c in self._cores.values())
        while self._can_advance() and sum(c.waiting for c in self._cores.values()) == n_waiting:
            self._step()
        if self._can_advance():
            self._schedule_advance()

    def _busy(self) -> list[str]:
        return [c.drone_id for c in self._cores.values() if c.active and not c.waiting]

    def _warn_stall(self) -> None:
        """The clock waits for busy drones; that is normal for a moment, suspicious if it lasts (a deadlock)."""
        step = self.clock.step_index
        if self._stall_warned_step == step:
            return
        self._stall_warned_step = step
        log.debug("lock-step clock waits at t=%.2f s for drone(s) %s", self.clock.t_s, ", ".join(self._busy()))
        asyncio.get_running_loop().call_later(_STALL_WARN_S, self._check_stall, step)

    def _check_stall(self, step: int) -> None:
        if self._closed or self.clock.step_index != step or not self._has_waiters() or self._can_advance():
            return
        log.warning("lock-step clock stuck at t=%.2f s for %.0f s: drone(s) %s hold it (connected, not waiting in "
                    "next_frame/takeoff/land); fly each drone from its own task, or land()/close() it",
                    self.clock.t_s, _STALL_WARN_S, ", ".join(self._busy()))
        asyncio.get_running_loop().call_later(_STALL_WARN_S, self._check_stall, step)

    def _ensure_realtime_task(self) -> None:
        if self._realtime_task is None and not self._closed:
            self._realtime_task = asyncio.get_running_loop().create_task(self._realtime_loop())

    async def _realtime_loop(self) -> None:
        self._pacer.start(self.clock.t_s)
        dt = self.clock.dt_s
        while not self._closed:
            target = self._pacer.target_t_s()
            n = 0
            while self.clock.t_s + dt <= target + 1e-9 and n < 500:
                self._step()
                n += 1
            if n == 500:
                log.warning("real-time simulation is falling behind the wall clock")
                self._pacer.start(self.clock.t_s)
            await asyncio.sleep(max(0.001, self._pacer.wall_delay_s(self.clock.t_s + dt)))

    def _autopilot(self, core: _DroneSim, step: int) -> tuple[np.ndarray, float]:
        """World-frame velocity command and yaw rate the autopilot flies this step."""
        s = core.state
        d = self.scenario.drone
        while core.pending and core.pending[0][0] <= step:
            _, v, w = core.pending.popleft()
            core.cmd_v_flu, core.cmd_yaw_rate, core.last_cmd_step = v, w, step
        if core.mode == "takeoff":
            vz = min(max(1.5 * float(core.takeoff_target_z - s.position_m[2]), 0.05), d.takeoff_speed_mps)
            return np.array([0.0, 0.0, vz]), 0.0
        if core.mode == "landing":
            h = s.position_m[2] - self.ground_z_m
            return np.array([0.0, 0.0, -min(max(float(h), 0.2), d.land_speed_mps)]), 0.0
        if core.mode == "flying" and step - core.last_cmd_step <= self._timeout_steps:
            return Rz(s.yaw_rad) @ core.cmd_v_flu, core.cmd_yaw_rate
        return np.zeros(3), 0.0

    def _step(self) -> None:
        """Advance every drone by one physics step, then record truth and fire sensors and waiters."""
        dt = self.clock.dt_s
        step = self.clock.step_index
        for core in self._cores.values():
            v, w = self._autopilot(core, step)
            wind = core.wind.step(dt)
            core.model.step(core.state, v, w, core.gimbal_cmd_rad, wind, dt)
            core.battery.drain(dt, core.state.horizontal_speed_mps, core.state.velocity_mps[2], core.airborne)
            core.sensor.step(dt, core.airborne)
        self.clock.advance()
        step = self.clock.step_index
        t = self.clock.t_s
        self._record_truth()
        frame_tick = self._frame_ticker.is_tick(step)
        tel_tick = self._telemetry_ticker.is_tick(step)
        for core in self._cores.values():
            self._transitions(core, step, t)
            if tel_tick and core.connected and not core.closed:
                core.telemetry.append(core.sensor.sample(t, core.state, core.battery.frac))
            if frame_tick and core.frame_waiter is not None:
                self._deliver_frame(core)

    def _transitions(self, core: _DroneSim, step: int, t: float) -> None:
        s = core.state
        if core.mode == "takeoff" and s.position_m[2] >= core.takeoff_target_z - 0.05:
            core.mode = "flying"
            core.last_cmd_step = -(10**9)  # hover until the first command after take-off
            core.pending.clear()
            self._resolve_event(core, "takeoff")
        if core.mode in ("flying", "takeoff") and core.battery.empty:
            self.truth.add_event(t, "battery_empty", (core.drone_id,), 0.0, "forced landing")
            core.mode = "landing"
            if core.event_waiter is not None and core.event_waiter[0] == "takeoff":
                self._fail_event(core, DroneError(f"drone {core.drone_id}: battery empty during take-off"))
        if core.mode == "landing" and s.position_m[2] <= self.ground_z_m + 1e-6:
            s.armed = False
            core.mode = "landed"
            self._end_stream(core)
            self.truth.add_event(t, "landed", (core.drone_id,), float(core.battery.frac))
            log.info("drone %s: landed at t=%.2f s, battery %.0f %%", core.drone_id, t, 100 * core.battery.frac)
            self._resolve_event(core, "land")
        ev = core.event_waiter
        if ev is not None and step > ev[2]:
            self._fail_event(core, DroneError(f"drone {core.drone_id}: {ev[0]} did not complete in time"))

    def _resolve_event(self, core: _DroneSim, kind: str) -> None:
        ev = core.event_waiter
        if ev is not None and ev[0] == kind:
            if not ev[1].done():
                ev[1].set_result(None)
            core.event_waiter = None

    def _fail_event(self, core: _DroneSim, exc: Exception) -> None:
        ev = core.event_waiter
        if ev is not None:
            if not ev[1].done():
                ev[1].set_exception(exc)
            core.event_waiter = None

    def _deliver_frame(self, core: _DroneSim) -> None:
        fut = core.frame_waiter
        core.frame_waiter = None
        if fut is None or fut.done():
            return
        step, t = self.clock.step_index, self.clock.t_s
        T_world_cam = core.model.camera_pose(core.state)
        try:
            frame = core.camera.capture(core.seq, t, T_world_cam, core.state.gimbal_pitch_rad)
        except Exception as exc:  # a render failure must reach the awaiting drone, not a stranger's task
            fut.set_exception(exc)
            return
        self.truth.record_frame(core.drone_id, core.seq, t, T_world_cam)
        core.seq += 1
        core.last_frame_step = step
        fut.set_result(frame)

    def _record_truth(self) -> None:
        cores = self._cores.values()
        self.truth.record_step(self.clock.t_s, {c.drone_id: c.state.position_m for c in cores},
                               {c.drone_id: c.state.yaw_rad for c in cores},
                               {c.drone_id: c.airborne for c in cores})

