"""Does the control center keep up in real time? Recorded drones replayed to the real center, no renderer.

Why: a real-time simulation renders on the same cores as the center, so it cannot tell whether the
*center* keeps up. Here the paper scenario at 10 frames/s is recorded once in lock-step (slow, not timed),
then replayed at wall-clock pace to a :class:`~swarmscan.center.runner.MissionRunner` built exactly as
``swarmscan.pipeline.simulate`` builds it (mission, real localizers, online map, frame store). Per drone:
frames received / processed, latency from a frame's arrival (when it came due) to its pose estimate
(localizer return), backlog; for the center: CPU time / wall time and the real-time factor.

The replay is open loop: the center's commands do not move the recorded drones (see
``swarmscan.drones.replay_adapter``); its work per frame is the same as when it flew them.

3 drones: a recording of the paper's 3-drone mission. 6 and 10 drones: a recording of the same building
planned for 10 drones (``n_drones`` override); the 6-drone run replays its first 6 drones with the mission
cut to their plans. Recordings are kept in ``--recordings`` and reused.

    PYTHONPATH=src .venv/bin/python bench/bench_center_realtime.py                  # 3, 6, 10 drones, 60 s
    PYTHONPATH=src .venv/bin/python bench/bench_center_realtime.py --drones 3 --seconds 20
    ... --speed 2            # replay twice as fast as real time (20 frames/s per drone)

Measured 2026-12-15 on the shared 2-core machine, load average 6-11 from other jobs (so the center got at
most ~1.1 cores): 3 drones kept up (RTF 0.998-0.999, p95 latency 98 ms synchronised / 24 ms staggered,
0.6 cores); 6 and 10 drones did not (RTF 0.84-0.87 and 0.55-0.58, the center holding ~1.1 cores). The
whole center costs 49-56 frames per CPU-second (localizer 54-77; the event-loop part ~0.1 cores at any N),
i.e. ~0.19 cores per drone at 10 frames/s: about 10 drones would need both cores entirely, 6 about 1.2.
Again on a quiet machine (load ~1), staggered: 3 and 6 drones kept up (p95 21 / 28 ms, 0.6 / 1.2 cores); 10
kept up in throughput with OpenCV at one thread per call (the center's default now; RTF 0.975, 1.65-1.70 cores,
p95 128 / 274 ms in two runs: above a frame period), not always with OpenCV's own pool (p95 454 ms in one run,
lag growing in another).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from swarmscan.center.events import EventLog
from swarmscan.center.runner import MissionRunner
from swarmscan.center.store import FrameStore
from swarmscan.drones.replay_adapter import Recording, ReplayConfig, open_replay
from swarmscan.geometry import Pose
from swarmscan.perception.localizer import DroneLocalizer
from swarmscan.perception.online_map import OnlineMap, OnlineMapConfig
from swarmscan.pipeline.record import record
from swarmscan.pipeline.simulate import start_pose_of
from swarmscan.sim.scenario import Scenario

log = logging.getLogger("bench_center_realtime")


class TimedLocalizer:
    """A localizer wrapper that notes when each frame's pose estimate is ready (``time.perf_counter()``).

    From the outside, so the center's code is measured unchanged.
    """

    def __init__(self, inner):
        self.inner = inner
        self.done_wall_s: dict[int, float] = {}
        self.cpu_s: dict[int, float] = {}
        self._lock = threading.Lock()

    def update(self, frame, telemetry):
        c0 = time.thread_time()
        est = self.inner.update(frame, telemetry)
        done = time.perf_counter()
        with self._lock:
            self.done_wall_s[int(frame.seq)] = done
            self.cpu_s[int(frame.seq)] = time.thread_time() - c0
        return est

    def __getattr__(self, name):
        return getattr(self.inner, name)


def scenario_for(n_drones: int, fps: float) -> Scenario:
    return Scenario.from_dict({"extends": "paper", "frame_rate_hz": fps, "mission": {"n_drones": n_drones}})


def ensure_recording(folder: Path, n_drones: int, fps: float, seconds: float, backend: str, again: bool) -> Path:
    if not again and (folder / "manifest.json").is_file():
        m = Recording(folder).manifest
        if m["frame_rate_hz"] == fps and m["duration_s"] >= seconds and len(m["drones"]) == n_drones:
            return folder
    t0 = time.perf_counter()
    print(f"recording {n_drones} drones, {seconds:.0f} s of mission at {fps:g} frames/s -> {folder} ...", flush=True)
    record(scenario_for(n_drones, fps), folder, seconds, backend=backend)
    print(f"  recorded in {time.perf_counter() - t0:.0f} s wall", flush=True)
    return folder


def replay(folder: Path, n_drones: int, speed: float, policy: str, stagger: bool, warmup_s: float) -> dict:
    rec = Recording(folder)
    mission = rec.mission()
    plans = mission.drones[:n_drones]
    mission = dataclasses.replace(mission, drones=plans)
    ids = [p.id for p in plans]
    t_load = time.perf_counter()
    drones = open_replay(rec, ReplayConfig(speed_factor=speed, late_policy=policy, preload=True,
                                                 stagger=stagger), ids)
    t_load = time.perf_counter() - t_load
    cam = mission.camera
    localizers = {p.id: TimedLocalizer(DroneLocalizer(cam, Pose.from_yaw_pitch(*start_pose_of(p)))) for p in plans}
    with tempfile.TemporaryDirectory(prefix="rt-bench-") as tmp:
        store = FrameStore(Path(tmp) / "frames.sqlite")
        runner = MissionRunner(mission, drones, localizers, cam, store, EventLog(None), None,
                               OnlineMap(OnlineMapConfig(voxel_size_m=0.05)))
        load0 = os.getloadavg()[0]
        cpu0, wall0 = time.process_time(), time.perf_counter()
        result = asyncio.run(runner.run())
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        load1 = os.getloadavg()[0]
        store.close()
    period = 1.0 / rec.frame_rate_hz / speed
    per = {}
    all_lat = []
    trace: dict[str, np.ndarray] = {}
    for d in ids:
        st = drones[d].stats
        done = localizers[d].done_wall_s
        lat = np.array([done[tm.seq] - tm.due_wall_s for tm in st.timings if tm.seq in done])
        t_rel = np.array([tm.due_wall_s - wall0 for tm in st.timings if tm.seq in done])
        cpu_f = np.array([localizers[d].cpu_s[tm.seq] for tm in st.timings if tm.seq in done])
        trace[d] = np.stack([t_rel, lat, cpu_f], axis=1)
        backlog = np.array([tm.backlog for tm in st.timings]) if st.timings else np.zeros(1)
        q = len(backlog) // 4 or 1
        all_lat.append(lat)
        per[d] = {"recorded": st.frames_recorded, "received": st.frames_delivered, "processed": len(done),
                  "skipped": st.frames_skipped, "left_due": st.frames_due_undelivered,
                  "p50_ms": 1e3 * np.percentile(lat, 50), "p95_ms": 1e3 * np.percentile(lat, 95),
                  "max_ms": 1e3 * lat.max(), "max_backlog": int(backlog.max()),
                  "backlog_first_q": float(backlog[:q].mean()), "backlog_last_q": float(backlog[-q:].mean()),
                  # once the center lags past the recording's end every frame is due and the backlog only
                  # shrinks: the lag (latency) is what shows a center falling behind
                  "lag_first_q_ms": 1e3 * float(np.median(lat[:q])), "lag_last_q_ms": 1e3 * float(np.median(lat[-q:])),
                  "vo_cpu_s": result.drones[d].vo_time_s}
    lat = np.concatenate(all_lat)
    t_all = np.concatenate([trace[d][:, 0] for d in ids])
    steady = lat[t_all >= warmup_s]
    cpu_all = np.concatenate([trace[d][:, 2] for d in ids])
    t_end = float(t_all.max())
    cpu_first = 1e3 * float(np.mean(cpu_all[t_all < 10.0]))
    cpu_last = 1e3 * float(np.mean(cpu_all[t_all >= t_end - 10.0]))
    late = t_all[lat >= period]
    settled_s = float(late.max()) if len(late) else 0.0
    frames = sum(v["processed"] for v in per.values())
    vo_cpu = sum(v["vo_cpu_s"] for v in per.values())
    recorded_s = max(rec.frames(d)[-1].t_s for d in ids) - min(rec.frames(d)[0].t_s for d in ids)
    p95 = 1e3 * np.percentile(lat, 95)
    growing = any(v["lag_last_q_ms"] > v["lag_first_q_ms"] + 1e3 * period for v in per.values())
    rtf = recorded_s / wall
    # throughput: the center drains what arrives (no backlog building up, nothing skipped or left over, the
    # replay not stretched); latency: on top of that, 95 % of the poses ready within one frame period
    kept_up = (not growing and rtf >= 0.97 and all(v["skipped"] == 0 and v["left_due"] <= 1 for v in per.values()))
    latency_ok = kept_up and p95 < 1e3 * period
    return {"n": n_drones, "per": per, "wall_s": wall, "cpu_s": cpu, "cpu_per_wall": cpu / wall,
            "rtf": rtf, "latency_ok": latency_ok,
            "other_cpu_s": cpu - vo_cpu, "recorded_s": recorded_s,
            "p50_ms": 1e3 * np.percentile(lat, 50), "p95_ms": p95, "max_ms": 1e3 * lat.max(),
            "fps_total": frames / wall, "vo_fps_per_core": frames / max(vo_cpu, 1e-9),
            "center_fps_per_core": frames / max(cpu, 1e-9), "period_ms": 1e3 * period, "kept_up": kept_up,
            "growing": growing, "steady_p50_ms": 1e3 * np.percentile(steady, 50) if len(steady) else np.nan,
            "steady_p95_ms": 1e3 * np.percentile(steady, 95) if len(steady) else np.nan,
            "steady_max_ms": 1e3 * steady.max() if len(steady) else np.nan, "warmup_s": warmup_s,
            "last_late_s": settled_s, "cpu_first_ms": cpu_first, "cpu_last_ms": cpu_last, "trace": trace,
            "load": (load0, load1), "preload_s": t_load, "stagger": stagger}


def print_run(r: dict) -> None:
    phase = "streams staggered over a period" if r["stagger"] else "all cameras synchronised"
    print(f"\n=== {r['n']} drones, {1e3 / r['period_ms']:.0f} frames/s each (frame period "
          f"{r['period_ms']:.0f} ms), {phase}, "
          f"load average {r['load'][0]:.2f} -> {r['load'][1]:.2f} on {os.cpu_count()} cores ===")
    print(f"{'drone':>6} {'recorded':>8} {'received':>8} {'processed':>9} {'skipped':>7} {'left':>4} "
          f"{'p50 ms':>7} {'p95 ms':>7} {'max ms':>7} {'backlog max':>11} {'1st/last quarter':>16}")
    for d, v in r["per"].items():
        print(f"{d:>6} {v['recorded']:>8} {v['received']:>8} {v['processed']:>9} {v['skipped']:>7} "
              f"{v['left_due']:>4} {v['p50_ms']:>7.1f} {v['p95_ms']:>7.1f} {v['max_ms']:>7.1f} "
              f"{v['max_backlog']:>11} {v['backlog_first_q']:>7.2f}/{v['backlog_last_q']:<8.2f} "
              f"{v['lag_first_q_ms']:>11.0f}/{v['lag_last_q_ms']:<11.0f}")
    print(f"all frames: latency p50 {r['p50_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms, max {r['max_ms']:.1f} ms; "
          f"{r['fps_total']:.1f} frames/s processed")
    print(f"after the first {r['warmup_s']:.0f} s: latency p50 {r['steady_p50_ms']:.1f} ms, p95 "
          f"{r['steady_p95_ms']:.1f} ms, max {r['steady_max_ms']:.1f} ms; last frame later than a period came due "
          f"at {r['last_late_s']:.1f} s")
    print(f"localizer CPU per frame: {r['cpu_first_ms']:.1f} ms in the first 10 s, {r['cpu_last_ms']:.1f} ms in "
          f"the last 10 s")
    print(f"wall {r['wall_s']:.1f} s for {r['recorded_s']:.1f} s recorded: real-time factor {r['rtf']:.3f}; "
          f"center CPU {r['cpu_s']:.1f} s = {r['cpu_per_wall']:.2f} cores")
    print(f"VO frames per CPU-second (localizer threads): {r['vo_fps_per_core']:.1f}; whole center: "
          f"{r['center_fps_per_core']:.1f} frames per CPU-second")
    print(f"  of which localizer threads {r['cpu_s'] - r['other_cpu_s']:.1f} s, the rest (event loop: control, "
          f"wall distance, edges, map, store; GIL-bound) {r['other_cpu_s']:.1f} s = "
          f"{r['other_cpu_s'] / r['wall_s']:.2f} cores")
    print(f"kept up (throughput: no growing lag, nothing skipped or left due, RTF >= 0.97): "
          f"{'YES' if r['kept_up'] else 'NO'}{'  [lag grows]' if r['growing'] else ''}; "
          f"p95 latency within one frame period: {'YES' if r['latency_ok'] else 'NO'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", default="3,6,10", help="comma-separated fleet sizes (each <= 10)")
    ap.add_argument("--seconds", type=float, default=60.0, help="recorded mission time (take-off included), s")
    ap.add_argument("--fps", type=float, default=10.0, help="frame rate per drone, frames/s")
    ap.add_argument("--speed", type=float, default=1.0, help="replay speed factor (1 = real time)")
    ap.add_argument("--late-policy", default="queue", choices=("queue", "latest"))
    ap.add_argument("--recordings", type=Path, default=Path(tempfile.gettempdir()) / "swarmscan-recordings")
    ap.add_argument("--rerecord", action="store_true", help="record again even if a recording exists")
    ap.add_argument("--backend", default="auto", help="renderer for the recording: auto, gl or raycast")
    ap.add_argument("--phases", default="sync,stagger",
                    help="sync (every camera fires at once, as recorded: worst case), stagger (spread over a "
                         "frame period, like unsynchronised real drones), or both")
    ap.add_argument("--warmup", type=float, default=10.0,
                    help="also report latency without the frames that came due in the first this many seconds")
    ap.add_argument("--trace", type=Path,
                    help="write per-frame (arrival s, latency s, localizer CPU s) of every run to this .npz")
    ap.add_argument("--record-only", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    sizes = [int(s) for s in args.drones.split(",")]
    fps_tag = f"{args.fps:g}fps-{args.seconds:g}s"
    folders: dict[int, Path] = {}
    made: set[Path] = set()
    for n in sizes:
        if n > 10:
            ap.error("at most 10 drones (the largest recording)")
        base = 3 if n <= 3 else 10
        folder = args.recordings / f"paper-{base}drones-{fps_tag}"
        folders[n] = ensure_recording(folder, base, args.fps, args.seconds, args.backend,
                                      args.rerecord and folder not in made)
        made.add(folder)
    if args.record_only:
        return
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} before the replays")
    phases = [p.strip() for p in args.phases.split(",")]
    if not set(phases) <= {"sync", "stagger"}:
        ap.error("--phases takes sync, stagger or both")
    results = []
    for n in sizes:
        for phase in phases:
            r = replay(folders[n], n, args.speed, args.late_policy, phase == "stagger", args.warmup)
            print_run(r)
            results.append(r)
    if args.trace:
        np.savez(args.trace, **{f"n{r['n']}_{'stagger' if r['stagger'] else 'sync'}_{d}": a
                                for r in results for d, a in r["trace"].items()})
    print("\nsummary (n drones, phases: kept up, p95 within a period, latency, real-time factor, center cores, "
          "load average):")
    for r in results:
        print(f"  {r['n']:>2} {'stagger' if r['stagger'] else 'sync':>7}: "
              f"kept up {'yes' if r['kept_up'] else 'NO ':>3}, "
              f"latency ok {'yes' if r['latency_ok'] else 'NO ':>3}  "
              f"p50 {r['p50_ms']:6.1f} ms  p95 {r['p95_ms']:6.1f} ms  max {r['max_ms']:6.1f} ms  RTF {r['rtf']:.3f}  "
              f"{r['cpu_per_wall']:.2f} cores  load {r['load'][0]:.1f}-{r['load'][1]:.1f}")
    for phase in phases:
        rs = [r for r in results if r["stagger"] == (phase == "stagger")]
        ok = [r["n"] for r in rs if r["kept_up"]]
        ok_lat = [r["n"] for r in rs if r["latency_ok"]]
        print(f"largest fleet that kept up at {args.fps:g} frames/s ({phase}): {max(ok) if ok else 'none'} drones; "
              f"with p95 latency within a period: {max(ok_lat) if ok_lat else 'none'}")


if __name__ == "__main__":
    main()
