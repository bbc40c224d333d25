"""The stage after a flight that smooths each drone's trajectory on all its target sightings (``swarmscan smooth``).

Reads ``trajectories/<drone>.est.tum`` and ``trajectories/corrections.json``, writes
``trajectories/<drone>.smoothed.tum`` (same times and orientations, smoothed centres) and the metrics section
``smoothing``; with the georeferenced photogrammetry model's cameras too, ``<drone>.photogrammetry.tum`` and
``smoothing_with_model`` (kept apart: the reconstruction's priors come from the first); in a simulated run
folder (with ``<drone>.gt.tum``) also the errors of both against the truth, which only this evaluation reads.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError
from swarmscan.evaluation.trajectory import trajectory_errors
from swarmscan.geometry import Pose
from swarmscan.perception.corrections import load_corrections
from swarmscan.perception.smoother import SmootherConfig, smooth_trajectory
from swarmscan.run_folder import RunFolder, merge_metrics
from swarmscan.trajectory_file import read_tum, write_tum

log = logging.getLogger(__name__)


def camera_fixes_from_model(run_root: Path,
                            recon_root: Path | None = None) -> dict[str, list[tuple[float, np.ndarray]]]:
    """Per drone, (frame time, camera centre) of every stored image registered in the run's photogrammetry models
    that were put on the surveyed targets (``swarmscan reconstruct``'s georeference stage); an InputDataError when
    there is none."""
    from swarmscan.center.store import FrameStore
    from swarmscan.recon.inputs import image_name
    from swarmscan.recon.pipeline import ReconPaths
    from swarmscan.recon.sfm import load_model_poses

    run = RunFolder(Path(run_root))
    paths = ReconPaths(RunFolder(Path(recon_root) if recon_root is not None else run.root))
    marker = paths.state_dir / "georeference.json"
    if not marker.exists():
        raise InputDataError(f"no georeferenced model in {paths.out.root} ({marker.name} missing): run swarmscan "
                             f"reconstruct on a flight with surveyed targets first")
    summary = json.loads(marker.read_text(encoding="utf-8")).get("summary", {})
    applied = sorted(m for m, v in summary.items() if v.get("applied"))
    if not applied:
        why = "; ".join(f"{m}: {v.get('reason', '?')}" for m, v in summary.items()) or "no model"
        raise InputDataError(f"the photogrammetry model could not be put on the targets ({why})")
    poses: dict = {}
    for m in applied:
        poses.update(load_model_poses(paths.out.sparse / m))
    out: dict[str, list[tuple[float, np.ndarray]]] = {}
    with FrameStore(run.frames_db, readonly=True) as store:
        for f in store.frames():
            name = image_name(f, run.images)
            if name in poses:
                out.setdefault(f.drone_id, []).append((float(f.t_s), poses[name].t.copy()))
    return out


def smooth_run(run_root: Path, config: SmootherConfig | None = None, with_model: bool = False,
               recon_root: Path | None = None) -> dict[str, dict]:
    """Smooth every drone of a run folder; returns (and saves in metrics.json) per drone what it rests on and, with
    the truth there, the MAE / max before and after. ``with_model``: also on the camera centres of the
    georeferenced photogrammetry model (in ``recon_root``, by default the run folder)."""
    run = RunFolder(Path(run_root))
    corrections = load_corrections(run.corrections)
    if with_model:
        for drone, fixes in camera_fixes_from_model(run.root, recon_root).items():
            if drone in corrections:
                corrections[drone].camera_fixes = sorted(fixes, key=lambda f: f[0])
    out: dict[str, dict] = {}
    for drone, corr in sorted(corrections.items()):
        est = read_tum(run.trajectory(drone, "est"))
        sm = smooth_trajectory(est.t_s, est.positions, corr, config)
        kind = "photogrammetry" if with_model else "smoothed"
        smoothed = [Pose(p.R, x) for p, x in zip(est.poses, sm.positions_m, strict=True)]
        write_tum(run.trajectory(drone, kind), est.t_s, smoothed)
        row = {"sightings_used": sm.sightings_used, "sightings_dropped": sm.sightings_dropped,
               "camera_fixes": len(corr.camera_fixes),
               "frame_shifts": len(corr.frame_shifts),
               "scale_error_median": float(np.median(sm.scale_error)),
               "heading_error_median_deg": float(np.median(sm.heading_error_deg)),
               "max_correction_m": float(np.max(np.linalg.norm(sm.positions_m - est.positions, axis=1)))}
        gt = run.trajectory(drone, "gt")
        if gt.exists():
            before, after = trajectory_errors(est, gt), trajectory_errors((est.t_s, smoothed), gt)
            row.update({"est_mae_m": before["mae_m"], "est_max_m": before["max_m"],
                        "mae_m": after["mae_m"], "std_m": after["std_m"], "max_m": after["max_m"]})
        out[drone] = row
        log.info("%s smoothed on %d target sightings (%d dropped): map scale error %+.2f %%, heading %+.2f deg%s",
                 drone, sm.sightings_used, sm.sightings_dropped, 100 * row["scale_error_median"],
                 row["heading_error_median_deg"],
                 f"; MAE {row['est_mae_m']:.3f} -> {row['mae_m']:.3f} m" if "mae_m" in row else "")
    merge_metrics(run.metrics, "smoothing_with_model" if with_model else "smoothing", out)
    return out


def smoothing_table(rows: dict[str, dict]) -> str:
    """Lines for a person: per drone, the sightings used and, with the truth, the error before and after."""
    lines = []
    for d, r in rows.items():
        err = (f"MAE {r['est_mae_m']:.3f} -> {r['mae_m']:.3f} m, max {r['est_max_m']:.3f} -> {r['max_m']:.3f} m"
               if "mae_m" in r else "no truth to compare with")
        model = f" and {r['camera_fixes']} model cameras" if r.get("camera_fixes") else ""
        lines.append(f"{d}: {r['sightings_used']} fixes (target sightings{model}; {r['sightings_dropped']} dropped), "
                     f"map scale error {100 * r['scale_error_median']:+.2f} %, heading "
                     f"{r['heading_error_median_deg']:+.2f} deg; {err}")
    return "\n".join(lines)
