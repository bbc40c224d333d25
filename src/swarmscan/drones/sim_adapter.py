"""The simulator's drones behind the common :class:`~swarmscan.drones.interface.Drone` interface.

A :class:`SimDrone` is a thin handle on one drone of a :class:`swarmscan.sim.fleet.SimFleet`; all the
physics, timing and ground truth stay in the fleet. Create drones through the fleet
(``SimFleet(...).drones[drone_id]``), never directly. What comes out — frames and telemetry — is exactly
what a real adapter delivers: no true pose.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarmscan.drones.interface import Drone, DroneCapabilities
from swarmscan.drones.messages import CameraFrame, Telemetry

if TYPE_CHECKING:
    from swarmscan.sim.fleet import SimFleet


class SimDrone(Drone):
    """One simulated drone; see :mod:`swarmscan.sim.fleet` for how simulated time flows."""

    def __init__(self, fleet: SimFleet, drone_id: str):
        self._fleet = fleet
        self.drone_id = drone_id
        dyn = fleet.scenario.drone.dynamics
        self.capabilities = DroneCapabilities(gimbal_pitch=True, position_setpoints=False,
                                              max_speed_mps=dyn.max_speed_mps)

    async def connect(self) -> None:
        await self._fleet._connect(self.drone_id)

    async def takeoff(self) -> None:
        await self._fleet._takeoff(self.drone_id)

    async def send_velocity_flu(self, v_flu_mps: np.ndarray, yaw_rate_radps: float) -> None:
        self._fleet._command(self.drone_id, v_flu_mps, yaw_rate_radps)

    async def set_gimbal_pitch(self, pitch_rad: float) -> None:
        self._fleet._gimbal(self.drone_id, pitch_rad)

    async def next_frame(self) -> CameraFrame | None:
        return await self._fleet._next_frame(self.drone_id)

    def drain_telemetry(self) -> list[Telemetry]:
        return self._fleet._drain(self.drone_id)

    async def land(self) -> None:
        await self._fleet._land(self.drone_id)

    async def close(self) -> None:
        await self._fleet._close_drone(self.drone_id)

    @property
    def sim_time_s(self) -> float:
        """Current simulated mission time, seconds (the same clock the frames' ``t_s`` use)."""
        return self._fleet.clock.t_s
