"""Simulated seconds per wall second of a SimFleet, for 1, 3 and 10 drones, and memory.

Each drone flies a slow square (velocity commands from a trivial pilot) in lock-step mode while every
frame is rendered at 640x480, 10 frames/s, with the camera model's effects. Also measured: the same
without rendering (dynamics, sensors and truth only) to show where the time goes.

    .venv/bin/python bench/bench_fleet.py                 # 1, 3, 10 drones, 10 simulated seconds each
    .venv/bin/python bench/bench_fleet.py --drones 3 --seconds 20 --backend raycast
"""

from __future__ import annotations

import argparse
import asyncio
import resource
import time

import numpy as np

from swarmscan.geometry import look_at
from swarmscan.sim.fleet import SimFleet
from swarmscan.sim.render.base import RenderResult
from swarmscan.sim.scenario import Scenario, load_scenario


class _NoRender:
    name = "none"

    def __init__(self, K):
        self._rgb = np.zeros((K.height, K.width, 3), np.uint8)
        self._depth = np.ones((K.height, K.width), np.float32)

    def render(self, T_world_cam, K):
        return RenderResult(self._rgb, self._depth)

    def close(self):
        pass


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


async def _pilot(drone, sim_seconds: float) -> int:
    await drone.connect()
    await drone.takeoff()
    t_end = drone.sim_time_s + sim_seconds
    n = 0
    while True:
        frame = await drone.next_frame()
        if frame is None:
            break
        n += 1
        drone.drain_telemetry()
        leg = int(frame.t_s // 4) % 4
        v = [(1.0, 0, 0), (0, 1.0, 0), (-1.0, 0, 0), (0, -1.0, 0)][leg]
        await drone.send_velocity_flu(np.array(v, float), 0.0)
        if frame.t_s >= t_end:
            await drone.land()
    await drone.close()
    return n


def run(sc: Scenario, world, renderer, n_drones: int, sim_seconds: float, effects: bool) -> dict:
    starts = {f"d{i}": (np.array([-10.0 + 6.0 * i, -12.0, 0.0]), np.pi / 2) for i in range(n_drones)}
    fleet = SimFleet(sc, world, renderer, starts, camera_effects=effects)

    async def main():
        t0 = time.perf_counter()
        s0 = fleet.clock.t_s
        frames = await asyncio.gather(*(_pilot(d, sim_seconds) for d in fleet.drones.values()))
        await fleet.close()
        return time.perf_counter() - t0, fleet.clock.t_s - s0, sum(frames)

    wall, sim, frames = asyncio.run(main())
    return {"wall_s": wall, "sim_s": sim, "frames": frames, "rt_factor": sim / wall, "fps": frames / wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="small")
    ap.add_argument("--drones", default="1,3,10", help="comma-separated fleet sizes")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated flight seconds per drone")
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--backend", default="auto", help="auto | gl | raycast")
    ap.add_argument("--no-effects", action="store_true", help="skip the camera model's exposure/vignetting/noise")
    args = ap.parse_args()

    from swarmscan.sim.render import make_renderer
    from swarmscan.sim.world import build_world

    d = load_scenario(args.scenario).to_dict()
    w, h = (int(v) for v in args.size.lower().split("x"))
    d["camera"].update(width=w, height=h)
    d["frame_rate_hz"] = args.fps
    sc = Scenario.from_dict(d)
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    world = build_world(sc.world_config())
    renderer = make_renderer(world, backend=args.backend)
    renderer.render(look_at(np.array([6.0, -10.0, 3.0]), world.building_box.center), sc.camera)  # warm-up
    print(f"world + renderer ({renderer.name}) ready in {time.perf_counter() - t0:.1f} s, "
          f"RSS {_rss_mb():.0f} MB (from {rss0:.0f} MB)")
    print(f"{args.size} at {args.fps:g} fps, {args.seconds:g} simulated s per drone, "
          f"effects {'off' if args.no_effects else 'on'}")
    print(f"{'drones':>6} {'mode':>10} {'sim s':>7} {'wall s':>7} {'sim s/wall s':>13} {'frames/s':>9} "
          f"{'peak RSS MB':>12}")
    for n in (int(v) for v in args.drones.split(",")):
        for label, r in (("render", renderer), ("no-render", _NoRender(sc.camera))):
            res = run(sc, world, r, n, args.seconds, effects=not args.no_effects and label == "render")
            print(f"{n:>6} {label:>10} {res['sim_s']:7.1f} {res['wall_s']:7.2f} {res['rt_factor']:13.2f} "
                  f"{res['fps']:9.1f} {_rss_mb():12.0f}")
    renderer.close()


if __name__ == "__main__":
    main()
