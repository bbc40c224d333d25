"""SimDrone honours the Drone interface contract, refuses misuse with DroneError, and leaks no truth."""

import asyncio
import dataclasses

import numpy as np
import pytest

from swarmscan.drones.interface import Drone
from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.drones.sim_adapter import SimDrone
from swarmscan.errors import DroneError
from swarmscan.sim.fleet import SimFleet
from swarmscan.sim.render.base import RenderResult
from swarmscan.sim.scenario import Scenario, load_scenario


class _Flat:
    name = "flat"

    def render(self, T_world_cam, K):
        return RenderResult(np.full((K.height, K.width, 3), 90, np.uint8), np.ones((K.height, K.width), np.float32))

    def close(self):
        pass


def _fleet(**kw) -> SimFleet:
    d = load_scenario("small").to_dict()
    d["camera"].update(width=64, height=48)
    sc = Scenario.from_dict(d)
    return SimFleet(sc, None, _Flat(), {"d0": (np.array([0.0, -5.0, 0.0]), np.pi / 2)}, **kw)


def test_is_a_drone_with_capabilities():
    f = _fleet()
    d = f.drones["d0"]
    assert isinstance(d, SimDrone) and isinstance(d, Drone) and d.drone_id == "d0"
    assert d.capabilities.gimbal_pitch and d.capabilities.max_speed_mps == f.scenario.drone.dynamics.max_speed_mps


def test_calls_before_connect_and_bad_commands_raise_drone_error():
    f = _fleet()
    d = f.drones["d0"]

    async def main():
        with pytest.raises(DroneError, match="connect"):
            await d.takeoff()
        with pytest.raises(DroneError, match="connect"):
            await d.send_velocity_flu(np.zeros(3), 0.0)
        await d.connect()
        with pytest.raises(DroneError, match="bad velocity"):
            await d.send_velocity_flu(np.array([1.0, np.nan, 0.0]), 0.0)
        with pytest.raises(DroneError, match="bad velocity"):
            await d.send_velocity_flu(np.zeros(2), 0.0)
        await d.takeoff()
        await d.land()
        with pytest.raises(DroneError, match="landed"):
            await d.takeoff()
        assert await d.next_frame() is None
        await d.close()
        with pytest.raises(DroneError, match="closed"):
            await d.set_gimbal_pitch(0.0)

    asyncio.run(main())


def test_messages_carry_no_true_pose():
    """The adapter's outputs are the interface's message types only; their fields cannot hold a pose."""
    f = _fleet()
    d = f.drones["d0"]
    got = {}

    async def main():
        await d.connect()
        await d.takeoff()
        got["frame"] = await d.next_frame()
        got["tel"] = d.drain_telemetry()
        await f.close()

    asyncio.run(main())
    frame, tel = got["frame"], got["tel"]
    assert type(frame) is CameraFrame and all(type(t) is Telemetry for t in tel) and tel
    allowed_frame = {"drone_id", "seq", "t_s", "image_rgb", "intrinsics", "gimbal_pitch_rad"}
    allowed_tel = {"drone_id", "t_s", "attitude_rpy_rad", "height_m", "velocity_flu_mps", "battery_frac",
                   "range_down_m"}
    assert {x.name for x in dataclasses.fields(frame)} == allowed_frame
    assert {x.name for x in dataclasses.fields(tel[0])} == allowed_tel
    # the telemetry is noisy: the reported height is not the true height
    true_z = f.truth.trajectory("d0")[1][:, 2]
    assert not np.isin([t.height_m for t in tel], true_z).any()
    assert [t.t_s for t in tel] == sorted(t.t_s for t in tel)


def test_commands_move_the_drone_in_its_body_frame_with_latency():
    f = _fleet()
    d = f.drones["d0"]

    async def main():
        await d.connect()
        await d.takeoff()
        p0 = f.true_state("d0").position_m
        yaw = f.true_state("d0").yaw_rad
        for _ in range(25):  # 5 s forward at 1 m/s
            await d.next_frame()
            await d.send_velocity_flu(np.array([1.0, 0.0, 0.0]), 0.0)
        p1 = f.true_state("d0").position_m
        await f.close()
        return p0, p1, yaw

    p0, p1, yaw = asyncio.run(main())
    move = p1 - p0
    heading = np.array([np.cos(yaw), np.sin(yaw)])
    assert 3.5 < move[:2] @ heading < 5.2  # forward = along the true heading (wind and latency eat a bit)
    assert abs(move[:2] @ np.array([-heading[1], heading[0]])) < 0.6


def test_frames_with_the_real_world_and_renderer():
    """The whole chain once with the real world and the automatic renderer (small images to stay fast)."""
    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.world import build_world

    d = load_scenario("small").to_dict()
    d["camera"].update(width=160, height=120)
    sc = Scenario.from_dict(d)
    world = build_world(sc.world_config())
    renderer = make_renderer(world)
    try:
        fleet = SimFleet(sc, world, renderer, {"d0": (np.array([6.0, -5.0, 0.0]), np.pi / 2)})
        drone = fleet.drones["d0"]

        async def main():
            await drone.connect()
            await drone.takeoff()
            frames = [await drone.next_frame() for _ in range(3)]
            await fleet.close()
            return frames

        frames = asyncio.run(main())
    finally:
        renderer.close()
    img = frames[-1].image_rgb
    assert img.shape == (120, 160, 3)
    assert img.std() > 10  # textured facade, not a blank image
    assert not np.array_equal(frames[0].image_rgb, frames[1].image_rgb)  # noise and motion differ per frame


def test_yaw_rate_and_command_timeout():
    f = _fleet()
    d = f.drones["d0"]

    async def main():
        await d.connect()
        await d.takeoff()
        y0 = f.true_state("d0").yaw_rad
        for _ in range(10):  # 2 s at 0.3 rad/s
            await d.next_frame()
            await d.send_velocity_flu(np.array([1.0, 0.0, 0.0]), 0.3)
        dyaw = f.true_state("d0").yaw_rad - y0
        speed_cmd = f.true_state("d0").horizontal_speed_mps
        for _ in range(15):  # 3 s without commands: the autopilot stops after the timeout and hovers
            await d.next_frame()
        speed_after = f.true_state("d0").horizontal_speed_mps
        await f.close()
        return dyaw, speed_cmd, speed_after

    dyaw, v_cmd, v_after = asyncio.run(main())
    assert dyaw == pytest.approx(0.3 * 2.0, abs=0.12)
    assert v_cmd > 0.7 and v_after < 0.35  # residual: wind gusts the hover loop is still rejecting
