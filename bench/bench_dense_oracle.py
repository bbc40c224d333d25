"""How much of the dense model's incompleteness the SfM poses cause: the dense stage re-run on the true poses.

A diagnostic, not a reconstruction: the simulator's true camera poses and intrinsics replace the SfM ones
(the stereo pairs are chosen as usual, from the SfM model's covisibility and depth ranges, scaled by the
cameras' similarity to the truth), the cloud comes out in the true frame and is judged against the true mesh
with no alignment. The gap between this and ``swarmscan evaluate``'s ``dense_refined`` is what better poses
could buy; what this misses is the stereo's own doing (texture, slant, occlusion, the pairs chosen).

Usage (the run must be simulated and reconstructed already):
    .venv/bin/python bench/bench_dense_oracle.py --run runs/paper
    .venv/bin/python bench/bench_dense_oracle.py --run runs/paper --dense max_pair_angle_deg=25

Nothing of the run is changed: the cloud goes to a temporary folder (``--keep PATH`` keeps it).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dense_settings import _parse_variant  # noqa: E402


def camera_residuals_by_view(sfm_poses: dict, true_poses: dict, T) -> dict[str, dict]:
    """Mean and median camera-centre residual (truth minus aligned SfM), m, grouped by where the true camera
    looked: a bend of the model shows as groups offset in opposite directions."""
    import numpy as np

    groups: dict[str, list] = {}
    for name in sorted(set(sfm_poses) & set(true_poses)):
        axis = true_poses[name].R[:, 2]
        if axis[2] < -0.7:
            label = "roof (nadir)"
        else:
            k = int(np.argmax(np.abs(axis[:2])))
            label = {(0, 1): "looking +x", (0, -1): "looking -x", (1, 1): "looking +y (front)",
                     (1, -1): "looking -y (back)"}[(k, int(np.sign(axis[k])))]
        r = true_poses[name].t - T.apply(sfm_poses[name].t[None])[0]
        groups.setdefault(label, []).append(r)
    out = {}
    for label, rs in sorted(groups.items()):
        a = np.array(rs)
        out[label] = {"n": len(a), "mean_m": [round(float(v), 4) for v in a.mean(axis=0)],
                      "median_norm_m": round(float(np.median(np.linalg.norm(a, axis=1))), 4)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=Path("runs/demo"), help="a simulated, reconstructed run folder")
    ap.add_argument("--dense", default="", help="DenseConfig overrides, comma-separated name=value")
    ap.add_argument("--keep", type=Path, help="write the oracle cloud here (PLY) instead of a temporary file")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    from swarmscan.evaluation.recon_metrics import (
        ReconEvalConfig,
        _true_poses_by_name,
        building_box_of,
        camera_metrics,
        load_true_mesh,
        point_cloud_metrics,
        seen_samples,
        truth_samples,
    )
    from swarmscan.geometry import CameraIntrinsics
    from swarmscan.recon import dense
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.pipeline import ReconPaths, load_manifest
    from swarmscan.recon.ply import read_points_ply
    from swarmscan.recon.sfm import load_model_poses, model_dirs
    from swarmscan.run_folder import RunFolder

    rf = RunFolder(args.run)
    paths = ReconPaths(rf)
    if not paths.model.exists():
        raise SystemExit(f"no reconstruction in {rf.root}: run 'swarmscan reconstruct {rf.root}' first")
    manifest = json.loads(paths.manifest.read_text())
    true_by_name = _true_poses_by_name(rf, manifest)
    intr = {r["name"]: CameraIntrinsics.from_dict(r["intrinsics"]) for r in manifest["images"]}
    images = load_manifest(paths.manifest)
    cfg = ReconConfig().dense
    for name, value in _parse_variant(args.dense).items():
        setattr(cfg, name, value)

    metrics_path = rf.root / "metrics.json"
    refined = json.loads(metrics_path.read_text()).get("reconstruction", {}).get("alignment_refinement", {}) \
        if metrics_path.exists() else {}
    if "sim3" in refined:
        from swarmscan.geometry import Sim3

        res = camera_residuals_by_view(load_model_poses(paths.out.sparse), true_by_name,
                                       Sim3.from_dict(refined["sim3"]))
        print("camera residuals after the refined similarity (truth - model):")
        for label, r in res.items():
            print(f"  {label:20s} n={r['n']:4d} mean {r['mean_m']} m, median |r| {r['median_norm_m']} m")

    groups = []
    for mdir in model_dirs(paths.out.sparse):
        scale = camera_metrics(load_model_poses(mdir), true_by_name).get("sim3_scale", 1.0)
        views = [replace(v, T_world_cam=true_by_name[v.name], K=intr[v.name],
                         depth_range_m=tuple(d * scale for d in v.depth_range_m))
                 for v in dense.views_from_model(mdir, images.image_root) if v.name in true_by_name]
        groups.append(views)
    out = args.keep or Path(tempfile.mkdtemp(prefix="dense_oracle_")) / "oracle.ply"
    t0 = time.perf_counter()
    summary = dense.densify(groups, cfg, out)
    wall = time.perf_counter() - t0

    ecfg = ReconEvalConfig()
    mesh = load_true_mesh(rf.true_mesh)
    box = building_box_of(rf, mesh)
    truth = truth_samples(mesh, ecfg)
    names = [v.name for g in groups for v in g]
    seen = seen_samples(mesh, ecfg, [true_by_name[n] for n in names], [intr[n] for n in names], truth)
    pts, _ = read_points_ply(out)
    m = point_cloud_metrics(pts, mesh, ecfg, box, seen, truth)
    print(f"dense on the true poses ({summary['stereo_pairs']} pairs, {summary['fused_points']} points, "
          f"{wall:.0f} s): completeness at 5 cm {100 * m['completeness_seen_5cm']:.1f} % of the seen surface, "
          f"{100 * m['completeness_5cm']:.1f} % of all of it; precision at 5 cm {100 * m['precision_5cm']:.1f} %; "
          f"accuracy median {100 * m['accuracy_median_m']:.2f} cm")
    for face, v in m["completeness_by_face"].items():
        print(f"  {face:12s} {v['samples']:6d} samples: at 5 cm {100 * v['5cm']:.1f} %, "
              f"at 10 cm {100 * v['10cm']:.1f} %")


if __name__ == "__main__":
    main()
