"""The asynchronous drone interface every adapter implements (sim, MAVLink, Tello).

The control center flies by *velocity set-points in the yaw-aligned body frame* because that is what
every target supports: Tello's ``rc`` command, MAVLink's SET_POSITION_TARGET_LOCAL_NED with a velocity
mask in BODY_OFFSET_NED, and the simulator. Position set-points are optional (``capabilities``).

Timing: an adapter delivers camera frames at its own rate through :meth:`Drone.next_frame`; the
center answers each frame with a command. A simulated fleet in lock-step mode advances its clock only
once every active drone has answered, which makes a run deterministic and independent of CPU speed.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from swarmscan.drones.messages import CameraFrame, Telemetry


@dataclass(frozen=True)
class DroneCapabilities:
    """What an adapter can do beyond the mandatory velocity control."""

    gimbal_pitch: bool = True
    """The camera pitch can be commanded (otherwise it is fixed)."""
    position_setpoints: bool = False
    """The autopilot accepts local position set-points."""
    max_speed_mps: float = 8.0
    """Largest horizontal speed the drone accepts, m/s."""


class Drone(ABC):
    """One drone as the control center sees it."""

    drone_id: str
    capabilities: DroneCapabilities = DroneCapabilities()

    @abstractmethod
    async def connect(self) -> None:
        """Open the link; raise :class:`swarmscan.errors.DroneError` if the drone does not answer."""

    @abstractmethod
    async def takeoff(self) -> None:
        """Arm and take off to the adapter's default hover height; returns once airborne."""

    @abstractmethod
    async def send_velocity_flu(self, v_flu_mps: np.ndarray, yaw_rate_radps: float) -> None:
        """Command a velocity (3,) in the yaw-aligned body frame (forward, left, up) and a yaw rate."""

    @abstractmethod
    async def set_gimbal_pitch(self, pitch_rad: float) -> None:
        """Point the camera: 0 horizontal, negative down."""

    @abstractmethod
    async def next_frame(self) -> CameraFrame | None:
        """Wait for the next camera frame; None once the drone has landed or the link is closed."""

    @abstractmethod
    def drain_telemetry(self) -> list[Telemetry]:
        """All telemetry samples received since the last call, oldest first (never blocks)."""

    @abstractmethod
    async def land(self) -> None:
        """Land where the drone is and disarm."""

    async def close(self) -> None:
        """Release the link. Default: nothing to release."""
        return None
