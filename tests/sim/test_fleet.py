"""SimFleet: lock-step determinism under shuffled scheduling, take-off/land, placement, truth, real time."""

import asyncio
import random
import time

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.sim.fleet import SimFleet
from swarmscan.sim.render.base import RenderResult
from swarmscan.sim.scenario import Scenario, load_scenario


class FakeRenderer:
    """Tiny stand-in renderer: an image whose brightness encodes the camera height (checks the true pose)."""

    name = "fake"

    def __init__(self):
        self.calls = []

    def render(self, T_world_cam, intrinsics):
        self.calls.append(T_world_cam)
        v = int(np.clip(T_world_cam.t[2] * 20, 0, 255))
        img = np.full((intrinsics.height, intrinsics.width, 3), v, np.uint8)
        return RenderResult(img, np.ones((intrinsics.height, intrinsics.width), np.float32))

    def close(self):
        pass


def _scenario(**over) -> Scenario:
    d = load_scenario("small").to_dict()
    d["camera"].update(width=64, height=48)
    d.update(over)
    return Scenario.from_dict(d)


STARTS = {"a": (np.array([0.0, -5.0, 0.0]), np.pi / 2), "b": (np.array([6.0, -5.0, 0.0]), np.pi / 2),
          "c": (np.array([12.0, -5.0, 0.0]), np.pi / 2)}


async def _pilot(drone, shuffle: random.Random, until_s: float, log: list):
    """A center-like loop: commands from telemetry and time only; random yields model arbitrary scheduling."""
    await drone.connect()
    await drone.set_gimbal_pitch(-0.2)
    await drone.takeoff()
    while True:
        for _ in range(shuffle.randrange(4)):
            await asyncio.sleep(0)
        frame = await drone.next_frame()
        if frame is None:
            break
        tel = drone.drain_telemetry()
        if shuffle.random() < 0.3:
            await asyncio.to_thread(time.sleep, 0.0005 * shuffle.random())  # "VO" in a worker thread
        log.append((frame.drone_id, frame.seq, frame.t_s, int(frame.image_rgb[0, 0, 0]), len(tel),
                    tel[-1].height_m if tel else None))
        phase = int(frame.t_s // 3) % 4
        v = [np.array([0.6, 0, 0]), np.array([0, 0.5, 0.3]), np.array([-0.6, 0, 0]), np.array([0, -0.5, -0.3])][phase]
        await drone.send_velocity_flu(v, 0.1 if phase == 1 else 0.0)
        if frame.t_s >= until_s:
            await drone.land()
    await drone.close()


def _run(shuffle_seed: int, until_s: float = 8.0):
    sc = _scenario()
    fleet = SimFleet(sc, None, FakeRenderer(), STARTS)
    rnd = random.Random(shuffle_seed)
    log: list = []
    ids = list(fleet.drones)
    rnd.shuffle(ids)

    async def main():
        await asyncio.gather(*(_pilot(fleet.drones[i], random.Random(rnd.random()), until_s, log) for i in ids))
        await fleet.close()

    asyncio.run(main())
    traj = {d: fleet.truth.trajectory(d) for d in STARTS}
    return fleet, sorted(log, key=lambda r: (r[0], r[1])), traj


def test_lockstep_is_deterministic_whatever_the_scheduling():
    f1, log1, tr1 = _run(1)
    f2, log2, tr2 = _run(2)
    assert len(log1) > 3 * 25
    assert log1 == log2
    for d in STARTS:
        assert np.array_equal(tr1[d][0], tr2[d][0]) and np.array_equal(tr1[d][1], tr2[d][1])
    assert f1.truth.min_separation_m() == f2.truth.min_separation_m()
    # 25 Hz telemetry, 5 Hz frames: five samples between frames once flying
    assert all(r[4] == 5 for r in log1 if r[1] > 0)
    # every drone got every frame tick from take-off to landing: consecutive seq, frame period apart
    for d in STARTS:
        times = [r[2] for r in log1 if r[0] == d]
        assert np.allclose(np.diff(times), 1.0 / f1.scenario.frame_rate_hz)
        assert [r[1] for r in log1 if r[0] == d] == list(range(len(times)))
    # all landed, streams ended
    assert all(not f1.is_airborne(d) for d in STARTS)
    assert sum(e.kind == "landed" for e in f1.truth.events) == 3


def test_another_seed_gives_another_run():
    def first_track(seed):
        sc = _scenario(seed=seed)
        fleet = SimFleet(sc, None, FakeRenderer(), {"a": STARTS["a"]})

        async def main():
            await _pilot(fleet.drones["a"], random.Random(0), 4.0, [])
            await fleet.close()

        asyncio.run(main())
        return fleet.truth.trajectory("a")[1]

    a, b, c = first_track(5), first_track(5), first_track(6)
    assert np.array_equal(a, b)
    n = min(len(a), len(c))
    assert np.abs(a[:n] - c[:n]).max() > 0.01


def test_takeoff_height_frames_and_truth_poses():
    sc = _scenario()
    r = FakeRenderer()
    fleet = SimFleet(sc, None, r, {"a": STARTS["a"]}, camera_effects=False)
    d = fleet.drones["a"]
    out = {}

    async def main():
        await d.connect()
        tel0 = d.drain_telemetry()
        await d.takeoff()
        out["z_after_takeoff"] = fleet.true_state("a").position_m[2]
        out["tel_takeoff"] = d.drain_telemetry()
        out["t_takeoff"] = fleet.clock.t_s
        frames = []
        for _ in range(10):
            frames.append(await d.next_frame())
            await d.send_velocity_flu(np.array([0.0, 0.0, 0.0]), 0.0)
        await d.land()
        out["after_land"] = await d.next_frame()
        out["frames"] = frames
        out["tel0"] = tel0
        await fleet.close()

    asyncio.run(main())
    assert out["z_after_takeoff"] == pytest.approx(sc.mission.takeoff_height_m, abs=0.08)
    hs = [t.height_m for t in out["tel_takeoff"]]
    assert len(hs) > 10 and hs[-1] > hs[0] + 1.0  # the climb shows in the telemetry
    assert out["after_land"] is None
    fr = out["frames"]
    assert [f.seq for f in fr] == list(range(10)) and all(f.t_s >= out["t_takeoff"] for f in fr)
    for f in fr:  # the truth interface knows the pose each frame was rendered from
        T = fleet.truth.frame_pose("a", f.seq)
        assert f.image_rgb[0, 0, 0] == int(np.clip(T.t[2] * 20, 0, 255))
        assert fleet.truth.frame_time("a", f.seq) == f.t_s
    assert not fleet.is_airborne("a")
    assert fleet.truth.trajectory("a")[1][-1, 2] == 0.0


def test_placement_error_is_seeded_and_hidden_from_the_controller():
    sc = _scenario(placement={"position_std_m": 0.3, "yaw_std_deg": 3.0})
    starts = {f"d{i:02d}": (np.array([3.0 * i, -5.0, 0.0]), np.pi / 2) for i in range(40)}
    fleet = SimFleet(sc, None, FakeRenderer(), starts)
    err = np.array([fleet.true_state(d).position_m[:2] - starts[d][0][:2] for d in starts])
    yaw_err = np.array([fleet.true_state(d).yaw_rad - np.pi / 2 for d in starts])
    assert err.std() == pytest.approx(0.3, rel=0.25)
    assert np.degrees(yaw_err).std() == pytest.approx(3.0, rel=0.3)
    p, y = fleet.planned_start("d00")
    assert np.array_equal(p, starts["d00"][0]) and y == np.pi / 2
    again = SimFleet(sc, None, FakeRenderer(), starts)
    assert np.array_equal(again.true_state("d07").position_m, fleet.true_state("d07").position_m)


def test_battery_drains_in_flight_as_configured():
    sc = _scenario(wind={"steady_mps": 0.0, "gust_std_mps": 0.0})
    fleet = SimFleet(sc, None, FakeRenderer(), {"a": STARTS["a"]})
    d = fleet.drones["a"]
    res = {}

    async def main():
        await d.connect()
        await d.takeoff()
        b0, t0 = fleet.battery_frac("a"), fleet.clock.t_s
        while fleet.clock.t_s < t0 + 20.0:
            await d.next_frame()  # hover: no commands
        res["hover"] = (b0 - fleet.battery_frac("a")) / (fleet.clock.t_s - t0)
        b1, t1 = fleet.battery_frac("a"), fleet.clock.t_s
        while fleet.clock.t_s < t1 + 20.0:
            await d.next_frame()
            await d.send_velocity_flu(np.array([1.0, 0.0, 0.0]), 0.0)
        res["cruise"] = (b1 - fleet.battery_frac("a")) / (fleet.clock.t_s - t1)
        res["reported"] = d.drain_telemetry()[-1].battery_frac
        await fleet.close()

    asyncio.run(main())
    bat = sc.drone.battery
    assert res["hover"] == pytest.approx(bat.hover_share / bat.battery_s, rel=0.02)
    assert res["cruise"] == pytest.approx(bat.drain_rate_per_s(1.0), rel=0.03)  # includes the acceleration phase
    assert res["cruise"] > res["hover"] * 1.03
    assert abs(res["reported"] - fleet.battery_frac("a")) <= 0.011


def test_collision_with_the_building_is_recorded():
    from swarmscan.sim.world import build_world

    sc = _scenario()
    world = build_world(sc.world_config())
    fleet = SimFleet(sc, world, FakeRenderer(), {"a": (np.array([6.0, -4.0, 0.0]), np.pi / 2)})
    d = fleet.drones["a"]

    async def main():
        await d.connect()
        await d.takeoff()
        for _ in range(60):  # fly north into the front facade at 1 m/s
            await d.next_frame()
            await d.send_velocity_flu(np.array([1.0, 0.0, 0.5]), 0.0)
        await fleet.close()

    asyncio.run(main())
    kinds = [e.kind for e in fleet.truth.events]
    assert "building_proximity" in kinds and "building_collision" in kinds
    assert fleet.truth.min_building_distance_m("a") == 0.0


def test_min_separation_between_drones():
    sc = _scenario()
    fleet = SimFleet(sc, None, FakeRenderer(), {"a": (np.zeros(3), 0.0), "b": (np.array([10.0, 0, 0]), np.pi)})

    async def fly(d):
        await d.connect()
        await d.takeoff()
        for _ in range(40):  # head-on at 1 m/s each for 8 s: they close from ~10 m to ~-6 m, crossing
            await d.next_frame()
            await d.send_velocity_flu(np.array([1.0, 0.0, 0.0]), 0.0)
        await d.land()

    async def main():
        await asyncio.gather(*(fly(d) for d in fleet.drones.values()))
        await fleet.close()

    asyncio.run(main())
    sep = fleet.truth.min_separation_m()
    assert sep < 1.0
    (_, pa), (_, pb) = fleet.truth.trajectory("a"), fleet.truth.trajectory("b")
    assert sep == pytest.approx(np.linalg.norm(pa - pb, axis=1).min(), abs=1e-9)
    assert any(e.kind == "drone_proximity" for e in fleet.truth.events)


def test_realtime_mode_follows_the_wall_clock():
    sc = _scenario()
    fleet = SimFleet(sc, None, FakeRenderer(), {"a": STARTS["a"]}, mode="realtime", speed_factor=5.0)
    d = fleet.drones["a"]
    res = {}

    async def main():
        await d.connect()
        w0, s0 = time.monotonic(), fleet.clock.t_s
        await d.takeoff()
        frames = []
        while time.monotonic() - w0 < 0.8:
            frames.append(await d.next_frame())
        res["rate"] = (fleet.clock.t_s - s0) / (time.monotonic() - w0)
        res["frames"] = frames
        await fleet.close()

    asyncio.run(main())
    # never ahead of the (scaled) wall clock; behind it only by what a loaded CPU costs
    assert 0.5 * 5.0 < res["rate"] < 1.1 * 5.0
    ts = [f.t_s for f in res["frames"]]
    assert len(ts) >= 5 and all(b > a for a, b in zip(ts, ts[1:], strict=False))


def test_bad_fleet_arguments():
    sc = _scenario()
    with pytest.raises(ConfigError):
        SimFleet(sc, None, FakeRenderer(), STARTS, mode="fast")
    with pytest.raises(ConfigError):
        SimFleet(sc, None, FakeRenderer(), {})


def test_empty_battery_forces_a_landing_and_ends_the_stream():
    sc = _scenario(drone={**load_scenario("small").to_dict()["drone"], "battery_s": 12.0})
    fleet = SimFleet(sc, None, FakeRenderer(), {"a": STARTS["a"]})
    d = fleet.drones["a"]

    async def main():
        await d.connect()
        await d.takeoff()
        n = 0
        while await d.next_frame() is not None:
            n += 1
            await d.send_velocity_flu(np.array([0.5, 0.0, 0.0]), 0.0)
        return n

    n = asyncio.run(main())
    kinds = [e.kind for e in fleet.truth.events]
    assert "battery_empty" in kinds and kinds.index("battery_empty") < kinds.index("landed")
    assert fleet.battery_frac("a") == 0.0 and not fleet.is_airborne("a")
    assert 20 < n < 120  # flew until the charge ran out (~12-15 s at 5 fps), then descended


def test_lockstep_stall_is_reported(caplog):
    """A connected drone whose task never asks for frames holds the clock; the fleet says which."""
    import swarmscan.sim.fleet as fleet_mod

    sc = _scenario()
    fleet = SimFleet(sc, None, FakeRenderer(), {"a": STARTS["a"], "b": STARTS["b"]})
    old = fleet_mod._STALL_WARN_S
    fleet_mod._STALL_WARN_S = 0.05

    async def main():
        await fleet.drones["b"].connect()  # b is connected but nobody flies it
        a = fleet.drones["a"]
        await a.connect()
        try:
            await asyncio.wait_for(a.takeoff(), 0.3)
        except TimeoutError:
            return "stalled"
        return "flew"

    try:
        with caplog.at_level("WARNING", logger="swarmscan.sim.fleet"):
            assert asyncio.run(main()) == "stalled"
    finally:
        fleet_mod._STALL_WARN_S = old
    assert any("stuck" in r.message and "b" in r.message for r in caplog.records)
