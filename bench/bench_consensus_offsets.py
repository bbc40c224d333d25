"""How well a drone finds where it is in a neighbour's map: the consensus's offsets against the truth's.

    .venv/bin/python bench/bench_localizer_replay.py record --scenario paper --windows 0-195 --out /tmp/seg
    .venv/bin/python bench/bench_consensus_offsets.py /tmp/seg

Replays every drone's recorded segment of one window (``bench_localizer_replay.py record``, all drones) in time
order, each with its own recorded inputs. At each keyframe, every other drone's landmarks as the consensus would
offer them (``center.consensus``: older than ``min_age_s``, not from its first ``skip_first_s``, created in the
last ``snapshot_window_s``) are searched in the image and the camera solved on them (``DroneLocalizer.locate_in``,
with the consensus's support rules); the offset to the drone's own estimate is compared with the truth's relative
error — the other drone's pose error when it made those landmarks (median creation time) minus this drone's error
now. Prints each offset and the median and 90th percentile of the difference per axis. The truth is read only for
the comparison; nothing is fed back (open loop: no shift is applied).
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_localizer_replay import _Truth, _upgraded  # noqa: E402
from swarmscan.center.consensus import ConsensusConfig, _copy_recent  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="recorded segments of one window, all drones, with their run")
    args = ap.parse_args()
    folder = Path(args.folder)
    paths = sorted(folder.glob("*.segment"))
    if len({p.stem.split("_", 1)[1] for p in paths}) != 1 or len(paths) < 2:
        print(f"error: {folder} must hold one window recorded for two or more drones", file=sys.stderr)
        raise SystemExit(2)
    c = ConsensusConfig()
    truth = _Truth(folder / "run")
    segs = {s["drone_id"]: s for s in (pickle.load(open(p, "rb")) for p in paths)}
    locs = {d: _upgraded(pickle.loads(s["snapshot"])) for d, s in segs.items()}
    history: dict[str, dict[float, np.ndarray]] = {d: {} for d in segs}  # error of the estimate, per frame time
    last_obs: dict[tuple[str, str], float] = {}
    first_t = {d: s["inputs"][0][0].t_s for d, s in segs.items()}
    events = sorted((item[0].t_s, d, k) for d, s in segs.items() for k, item in enumerate(s["inputs"]))
    diffs = []
    for t, d, k in events:
        frame, telemetry, *_ = segs[d]["inputs"][k]
        est = locs[d].update(frame, telemetry)
        T = truth.pose(d, t)
        if T is None:
            continue
        history[d][round(t, 2)] = est.T_world_cam.t - T.t
        if not est.is_keyframe or est.keyframe_gray is None:
            continue
        for j, other in locs.items():
            if j == d or t - last_obs.get((d, j), -np.inf) < c.min_interval_s:
                continue
            t0 = max(t - c.snapshot_window_s, first_t[j] + c.skip_first_s)
            store = _copy_recent(other.landmarks, t0, t - c.min_age_s)
            found = locs[d].locate_in(store, est.keyframe_gray, est.T_world_cam, c.search_radius_px,
                                      np.radians(c.max_view_change_deg)) if store.n >= c.min_inliers else None
            if found is None or found[1] < max(c.min_inliers, c.min_inlier_ratio * found[2]):
                continue
            last_obs[(d, j)] = t
            centre, n_inl, _ = found
            offset = centre - est.T_world_cam.t
            t_made = float(np.median(store.created_s[:store.n]))
            times = np.array(list(history[j]))
            e_j = history[j][float(times[np.argmin(np.abs(times - t_made))])]
            rel = e_j - history[d][round(t, 2)]
            diffs.append(offset - rel)
            print(f"t {t:6.1f} {d} in {j}'s map, {n_inl:3d} landmarks: offset {np.round(offset, 3)} m, "
                  f"truth's {np.round(rel, 3)} m, difference {np.round(offset - rel, 3)} m", flush=True)
    if not diffs:
        print("no offset found (do the drones' maps meet in this window?)")
        return
    a = np.abs(np.array(diffs))
    print(f"{len(diffs)} offsets; |difference| median x/y/z {np.round(np.median(a, axis=0), 3)} m, "
          f"p90 {np.round(np.percentile(a, 90, axis=0), 3)} m")


if __name__ == "__main__":
    main()
