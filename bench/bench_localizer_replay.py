"""The localizer re-run open loop on recorded stretches of a flight: its variants compared in seconds, not flights.

    .venv/bin/python bench/bench_localizer_replay.py record --scenario paper \
        --windows 50-100,170-215,280-330,570-625 --out /tmp/segments          # one lock-step flight to 625 s
    .venv/bin/python bench/bench_localizer_replay.py replay /tmp/segments \
        --variant "" --variant "flow_scale.map_drift_per_sqrt_m=0.004 pnp_position_std_m=0.05"

Why: a closed-loop flight of the paper scenario takes ~27 min here, and two versions' flights diverge after the
first difference (a drone flies where its estimate says), so a change is judged on several whole flights, each
against its own ground truth. ``record`` flies the scenario once (lock-step, the default localizer unless
``--localizer`` says otherwise) and, for every drone and window, pickles the localizer's whole state at the
window's start and every frame and telemetry batch it received in the window; the run folder beside them keeps
the truth. ``replay`` restores each snapshot, gives it a variant of its configuration (``[section.]field=value``
as for ``bench_error_budget.py --localizer``), feeds it the recorded inputs and scores it against the truth:
MAE and maximum of the position error, the drift (the mean error over the last 3 s minus the first second's),
the heading error over the last 3 s (camera yaw, estimate minus truth), the flow scale learnt by the end, the
longest run of PnP positions the filter refused (seconds, flown on the flow alone), and the depth of the
landmarks it triangulates against the true surface (median of estimated over true depth,
the true depth ray-cast through the landmark's pixel from the true camera: below 1, the map is too small). The
empty variant (``""``, printed "(defaults)") is the recorded flight itself, to the digit, as long as the code has not
changed since recording: a check that the replay is faithful (a warning says when it is not).

Open loop: the drone moves as it did in the recorded flight whatever the variant estimates, so a variant's
effect on where the drone flies (and on what it sees next) is not measured; closed-loop flights stay the final
judge (``bench_error_budget.py``). The truth is read only for the scores. Without a command (``make bench``):
two short windows of the ``small`` scenario recorded in a temporary folder and replayed as recorded. A window
of 50 s of one drone of the paper scenario is ~230 MB on disk (raw frames); a replay of it 10-25 s here.
"""

from __future__ import annotations

import argparse
import logging
import pickle
import sys
import tempfile
import time
from collections import deque
from dataclasses import MISSING, dataclass, fields, is_dataclass, replace
from pathlib import Path

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.evaluation.trajectory import read_tum
from swarmscan.geometry import Pose, camera_yaw_rad, wrap_angle
from swarmscan.perception.localizer import DroneLocalizer, LocalizerConfig
from swarmscan.run_folder import RunFolder

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_error_budget import localizer_with_overrides, with_overrides  # noqa: E402

FORMAT = "swarmscan-localizer-segment"


@dataclass
class _Window:
    """One drone's recording over one window: its localizer pickled at the first frame, then every input."""

    drone_id: str
    t0_s: float
    t1_s: float
    snapshot: bytes | None = None
    inputs: list | None = None


def _parse_windows(text: str) -> list[tuple[float, float]]:
    out = []
    for part in text.split(","):
        a, sep, b = part.partition("-")
        try:
            t0, t1 = float(a), float(b)
        except ValueError:
            raise ValueError(f"--windows {text!r}: expected START-END[,START-END...] in seconds, e.g. 50-100") from None
        if not sep or t1 <= t0 or t0 < 0:
            raise ValueError(f"--windows {text!r}: each window needs 0 <= START < END, got {part!r}")
        out.append((t0, t1))
    return out


def record(args) -> None:
    from swarmscan.center.runner import CenterConfig
    from swarmscan.pipeline.simulate import SimulationOptions, run_simulation
    from swarmscan.sim.scenario import load_scenario

    windows = _parse_windows(args.windows)
    scenario = with_overrides(load_scenario(args.scenario), args.set)
    localizer = localizer_with_overrides(args.localizer)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recorded: dict[tuple[str, float], _Window] = {}
    drones = set(args.drones.split(",")) if args.drones else None

    shifts: dict[int, list] = {}  # per localizer: the consensus's shifts since its last frame

    class RecordingLocalizer(DroneLocalizer):
        """The plain localizer, which also keeps its state at each window's start and its inputs in it (the
        center's frame shifts among them, see ``center.consensus``)."""

        def shift_frame(self, delta_m):
            shifts.setdefault(id(self), []).append(np.array(delta_m, float))
            super().shift_frame(delta_m)

        def update(self, frame, telemetry):
            shifted = shifts.pop(id(self), [])
            for t0, t1 in windows:
                if t0 <= frame.t_s <= t1 and (drones is None or frame.drone_id in drones):
                    w = recorded.setdefault((frame.drone_id, t0), _Window(frame.drone_id, t0, t1))
                    first = w.snapshot is None
                    if first:
                        plain = DroneLocalizer.__new__(DroneLocalizer)
                        plain.__dict__.update(self.__dict__)
                        w.snapshot, w.inputs = pickle.dumps(plain, protocol=5), []
                    # the snapshot already holds this frame's shifts
                    w.inputs.append((frame, list(telemetry), [] if first else shifted))
            return super().update(frame, telemetry)

    t_wall = time.perf_counter()
    end_s = max(t1 for _, t1 in windows) + 1.0
    print(f"flying {args.scenario} to t = {end_s:.0f} s in lock-step -> {out}/run ...", flush=True)
    center = CenterConfig(max_mission_s=end_s)
    if args.consensus:
        center = replace(center, consensus=replace(center.consensus, enabled=args.consensus == "on"))
    run_simulation(scenario, out / "run", SimulationOptions(mode="lockstep", center=center, localizer=localizer),
                   localizer_type=RecordingLocalizer)
    for (drone_id, t0), w in sorted(recorded.items()):
        path = out / f"{drone_id}_{t0:.0f}.segment"
        tmp = path.with_suffix(".part")
        with open(tmp, "wb") as f:
            pickle.dump({"format": FORMAT, "drone_id": drone_id, "t0_s": t0, "t1_s": w.t1_s,
                         "snapshot": w.snapshot, "inputs": w.inputs}, f, protocol=5)
        tmp.replace(path)
        print(f"  {path.name}: {len(w.inputs)} frames, t {w.inputs[0][0].t_s:.1f}-{w.inputs[-1][0].t_s:.1f} s")
    print(f"recorded in {time.perf_counter() - t_wall:.0f} s wall")


def _reconfigured(loc: DroneLocalizer, config: LocalizerConfig) -> DroneLocalizer:
    """``loc`` going on with ``config``: its parts that keep a section of the old config get the new one."""
    old = loc.config
    loc.config = config
    for f in fields(old):
        before, after = getattr(old, f.name), getattr(config, f.name)
        if before is after or not is_dataclass(before):
            continue
        for part in vars(loc).values():
            if getattr(part, "config", None) is before:
                part.config = after
    if loc.vo.config.features is not old.vo.features:  # the detector and tracker are built from their config
        from swarmscan.perception.features import FastDetector, KltTracker
        loc.vo.detector, loc.vo.tracker = FastDetector(loc.vo.config.features), KltTracker(loc.vo.config.features)
    return loc


class _Truth:
    """The run's true camera poses and surface (evaluation only), and the recorded flight's estimates."""

    def __init__(self, run: Path) -> None:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        self.run = RunFolder(run)
        self.mesh = RayMeshIntersector(trimesh.load(self.run.true_mesh, force="mesh"))
        self._by_time: dict[tuple[str, str], dict[float, Pose]] = {}

    def _poses(self, drone_id: str, kind: str) -> dict[float, Pose]:
        if (drone_id, kind) not in self._by_time:
            traj = read_tum(self.run.trajectory(drone_id, kind))
            self._by_time[(drone_id, kind)] = {round(float(t), 2): p for t, p in zip(traj.t_s, traj.poses, strict=True)}
        return self._by_time[(drone_id, kind)]

    def flown(self, drone_id: str) -> dict[float, Pose]:
        """The recorded flight's estimated camera poses (what the localizer said then, not truth), by time."""
        return self._poses(drone_id, "est")

    def pose(self, drone_id: str, t_s: float) -> Pose | None:
        """The true camera pose at ``t_s``, or None."""
        return self._poses(drone_id, "gt").get(round(t_s, 2))

    def depth_ratio(self, est, T_true: Pose, K) -> float:
        """Median over this frame's new landmarks of estimated / true depth (NaN without landmarks)."""
        X = est.new_points_world
        if not len(X):
            return float("nan")
        p_cam = est.T_world_cam.inverse().apply(X)
        uv, _ = K.project(p_cam)
        rays = np.stack([(uv[:, 0] - K.cx) / K.fx, (uv[:, 1] - K.cy) / K.fy, np.ones(len(uv))], axis=1) @ T_true.R.T
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        hit, idx, _ = self.mesh.intersects_location(np.repeat(T_true.t[None], len(rays), 0), rays,
                                                    multiple_hits=False)
        z_true = np.full(len(X), np.nan)
        z_true[idx] = T_true.inverse().apply(hit)[:, 2]
        ratio = p_cam[:, 2] / z_true
        return float(np.nanmedian(ratio)) if np.isfinite(ratio).any() else float("nan")


def _config_upgraded(config, prefix: str, missing: list[str]) -> None:
    """Give a configuration unpickled from an older version (and its sections) the fields it did not have yet, at
    their defaults (a pickled dataclass keeps only the fields it had)."""
    for f in fields(config):
        if f.name not in vars(config):
            value = f.default if f.default_factory is MISSING else f.default_factory()
            object.__setattr__(config, f.name, value)  # the configurations are frozen
            missing.append(f"{prefix}{f.name}")
        elif is_dataclass(getattr(config, f.name)):
            _config_upgraded(getattr(config, f.name), f"{prefix}{f.name}.", missing)


def _upgraded(loc: DroneLocalizer) -> DroneLocalizer:
    """``loc`` (unpickled from a segment an older version recorded) with the attributes that version did not have
    yet, at a new localizer's initial values, so that a change can be replayed on segments recorded before it."""
    config_missing: list[str] = []
    _config_upgraded(loc.config, "config.", config_missing)
    fresh = DroneLocalizer(loc.intrinsics, Pose(loc.R_world_cam, loc.kf.position), loc.config)
    missing = [k for k in vars(fresh) if k not in vars(loc)]
    for k in missing:
        setattr(loc, k, getattr(fresh, k))
    for name, part in vars(fresh).items():  # the parts' own new attributes (e.g. a new counter of an observer)
        old = getattr(loc, name, None)
        if type(old) is type(part) and hasattr(part, "__dict__") and name != "landmarks":
            for k in vars(part):
                if k not in vars(old):
                    setattr(old, k, getattr(part, k))
                    missing.append(f"{name}.{k}")
    tracks = loc.vo.tracks  # tracks recorded before they knew the image they were born in: never refined
    if "birth_key" not in vars(tracks):
        tracks.birth_key, tracks.birth_px, tracks.current_key = np.full(len(tracks), -1, np.int64), tracks.px.copy(), -1
        missing.append("vo.tracks.birth_key")
    buf = loc.scale_observer._buf  # climbs' samples recorded before the vertical speed had a place in them
    if buf and len(buf[0]) == 3:
        loc.scale_observer._buf = deque((*b, np.nan) for b in buf)
    store, cap = loc.landmarks, loc.landmarks.xyz.shape[0]
    for k, a in vars(fresh.landmarks).items():  # arrays the store lacked: zeros (no such landmark qualifies)
        if k not in vars(store):
            setattr(store, k, np.zeros((cap,) + a.shape[1:], a.dtype))
            missing.append(f"landmarks.{k}")
    missing += config_missing
    if missing:
        print(f"  warning: segment recorded by an older version: {', '.join(missing)} set to their initial values")
    return loc


def replay_segment(segment: dict, truth: _Truth, overrides: list[str]) -> dict:
    """One segment with one variant: the scores (see the module docstring)."""
    loc = _upgraded(pickle.loads(segment["snapshot"]))
    loc = _reconfigured(loc, localizer_with_overrides(overrides, loc.config))
    t, err, yaw_err, ratio, p_est = [], [], [], [], []
    for frame, telemetry, *shifted in segment["inputs"]:
        for d in (shifted[0] if shifted else []):  # the center's consensus moved the frame before this one
            loc.shift_frame(d)
        est = loc.update(frame, telemetry)
        p_est.append((frame.t_s, est.T_world_cam.t))
        T_true = truth.pose(segment["drone_id"], frame.t_s)
        if T_true is None:
            continue
        t.append(frame.t_s)
        err.append(est.T_world_cam.t - T_true.t)
        yaw_err.append(wrap_angle(camera_yaw_rad(est.T_world_cam.R) - camera_yaw_rad(T_true.R)))
        ratio.append(truth.depth_ratio(est, T_true, loc.intrinsics))
    t, err, ratio = np.array(t), np.array(err), np.array(ratio)
    flown = truth.flown(segment["drone_id"])
    gaps = [np.linalg.norm(p - flown[round(ts, 2)].t) for ts, p in p_est if round(ts, 2) in flown]
    if len(t) == 0:
        raise ConfigError(f"segment {segment['drone_id']} {segment['t0_s']:.0f} s has no frame with a true pose")
    norm = np.linalg.norm(err, axis=1)
    end = t >= t[-1] - 3.0
    drift = np.linalg.norm(err[end].mean(axis=0) - err[t <= t[0] + 1.0].mean(axis=0))
    finite = ratio[np.isfinite(ratio)]
    return {"mae_m": float(norm.mean()), "max_m": float(norm.max()), "drift_m": float(drift),
            "yaw_end_deg": float(np.degrees(np.mean(np.asarray(yaw_err)[end]))),
            "depth_ratio_median": float(np.median(finite)) if finite.size else float("nan"),
            "from_flown_m": float(np.max(gaps)) if gaps else float("nan"),
            "flow_scale_end": float(loc.flow_scale),
            "longest_pnp_refusal_s": float(loc.longest_pnp_refusal_s),
            "depth_ratio_spread": float(np.percentile(finite, 90) - np.percentile(finite, 10)) if finite.size
            else float("nan")}


def replay(args) -> None:
    folder = Path(args.folder)
    paths = sorted(folder.glob("*.segment"))
    if not paths or not (folder / "run" / "trajectories").is_dir():
        raise ConfigError(f"{folder} holds no recorded segments with their run: record them first "
                          f"(bench_localizer_replay.py record --out {folder})")
    variants = [v.split() for v in (args.variant or [""])]
    for v in variants:  # a bad field fails here, before any replay
        localizer_with_overrides(v)
    truth = _Truth(folder / "run")
    scores: dict[tuple[int, str], dict] = {}
    print(f"{'segment':10s} {'variant':44s} {'MAE m':>6s} {'max m':>6s} {'drift m':>7s} "
          f"{'yaw end deg':>11s} {'depth est/true (p90-p10)':>24s} {'flow scale':>10s} {'PnP refused s':>13s}")
    for path in paths:
        with open(path, "rb") as f:
            segment = pickle.load(f)
        if segment.get("format") != FORMAT:
            raise ConfigError(f"{path} is not a recorded localizer segment")
        for i, v in enumerate(variants):
            t_wall = time.perf_counter()
            s = replay_segment(segment, truth, v)
            scores[(i, path.stem)] = s
            print(f"{path.stem:10s} {' '.join(v) or '(defaults)':44s} {s['mae_m']:6.3f} {s['max_m']:6.3f} "
                  f"{s['drift_m']:7.3f} {s['yaw_end_deg']:+11.2f} {s['depth_ratio_median']:12.3f} "
                  f"({s['depth_ratio_spread']:.3f}) {s['flow_scale_end']:10.4f} {s['longest_pnp_refusal_s']:13.1f}"
                  f"   {time.perf_counter() - t_wall:.0f} s", flush=True)
            if not v and s["from_flown_m"] > 1e-5:
                print(f"  warning: replayed with the defaults, {path.stem} is up to {s['from_flown_m']:.2g} m from the "
                      "recorded flight's estimate: the code's defaults or behaviour changed since recording")
    print(f"mean over {len(paths)} segments:")
    for i, v in enumerate(variants):
        s = [scores[(i, p.stem)] for p in paths]
        print(f"  {' '.join(v) or '(defaults)':52s} MAE {np.mean([x['mae_m'] for x in s]):.3f}  "
              f"max {np.mean([x['max_m'] for x in s]):.3f}  drift {np.mean([x['drift_m'] for x in s]):.3f}  "
              f"|yaw end| {np.mean([abs(x['yaw_end_deg']) for x in s]):.2f} deg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command")
    rec = sub.add_parser("record", help="fly once and record each drone's localizer over the windows")
    rec.add_argument("--scenario", default="paper")
    rec.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    rec.add_argument("--localizer", action="append", default=[], metavar="[SECTION.]FIELD=VALUE")
    rec.add_argument("--windows", required=True, help="mission-time windows, e.g. 50-100,170-215 (seconds)")
    rec.add_argument("--drones", help="only these drones, e.g. d0,d2 (default: all)")
    rec.add_argument("--consensus", choices=("on", "off"), help="the center's consensus (center.consensus; default: "
                     "its default); its frame shifts are recorded with the inputs and replayed")
    rec.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "swarmscan-segments"))
    rep = sub.add_parser("replay", help="re-run the recorded segments with configuration variants")
    rep.add_argument("folder")
    rep.add_argument("--variant", action="append", metavar='"[SECTION.]FIELD=VALUE ..."',
                     help='one variant (space-separated assignments; "" = the defaults, i.e. as recorded if the code '
                          'is unchanged); repeatable')
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    try:
        if args.command is None:  # `make bench`: a short recording of `small`, replayed as recorded
            folder = Path(tempfile.mkdtemp(prefix="swarmscan-segments-"))
            record(rec.parse_args(["--scenario", "small", "--windows", "4-9,10-14", "--out", str(folder)]))
            replay(rep.parse_args([str(folder), "--variant", ""]))
        else:
            (record if args.command == "record" else replay)(args)
    except (ConfigError, TypeError, ValueError) as exc:  # a bad option or folder: one line, exit 2
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
