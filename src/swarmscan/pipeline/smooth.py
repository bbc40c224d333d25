"""The stage after a flight that smooths each drone's trajectory on all its target sightings (``swarmscan smooth``).

Reads ``trajectories/<drone>.est.tum`` and ``trajectories/corrections.json``, writes
``trajectories/<drone>.smoothed.tum`` (same times and orientations, smoothed centres) and the metrics section
``smoothing``; in a simulated run folder (with ``<drone>.gt.tum``) also the errors of both against the truth,
which only this evaluation reads.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from swarmscan.evaluation.trajectory import trajectory_errors
from swarmscan.geometry import Pose
from swarmscan.perception.corrections import load_corrections
from swarmscan.perception.smoother import SmootherConfig, smooth_trajectory
from swarmscan.run_folder import RunFolder, merge_metrics
from swarmscan.trajectory_file import read_tum, write_tum

log = logging.getLogger(__name__)


def smooth_run(run_root: Path, config: SmootherConfig | None = None) -> dict[str, dict]:
    """Smooth every drone of a run folder; returns (and saves in metrics.json) per drone what it rests on and, with
    the truth there, the MAE / max before and after."""
    run = RunFolder(Path(run_root))
    corrections = load_corrections(run.corrections)
    out: dict[str, dict] = {}
    for drone, corr in sorted(corrections.items()):
        est = read_tum(run.trajectory(drone, "est"))
        sm = smooth_trajectory(est.t_s, est.positions, corr, config)
        write_tum(run.trajectory(drone, "smoothed"), est.t_s,
                  [Pose(p.R, x) for p, x in zip(est.poses, sm.positions_m, strict=True)])
        row = {"sightings_used": sm.sightings_used, "sightings_dropped": sm.sightings_dropped,
               "frame_shifts": len(corr.frame_shifts),
               "scale_error_median": float(np.median(sm.scale_error)),
               "heading_error_median_deg": float(np.median(sm.heading_error_deg)),
               "max_correction_m": float(np.max(np.linalg.norm(sm.positions_m - est.positions, axis=1)))}
        gt = run.trajectory(drone, "gt")
        if gt.exists():
            before, after = trajectory_errors(est, gt), trajectory_errors(run.trajectory(drone, "smoothed"), gt)
            row.update({"est_mae_m": before["mae_m"], "est_max_m": before["max_m"],
                        "mae_m": after["mae_m"], "std_m": after["std_m"], "max_m": after["max_m"]})
        out[drone] = row
        log.info("%s smoothed on %d target sightings (%d dropped): map scale error %+.2f %%, heading %+.2f deg%s",
                 drone, sm.sightings_used, sm.sightings_dropped, 100 * row["scale_error_median"],
                 row["heading_error_median_deg"],
                 f"; MAE {row['est_mae_m']:.3f} -> {row['mae_m']:.3f} m" if "mae_m" in row else "")
    merge_metrics(run.metrics, "smoothing", out)
    return out


def smoothing_table(rows: dict[str, dict]) -> str:
    """Lines for a person: per drone, the sightings used and, with the truth, the error before and after."""
    lines = []
    for d, r in rows.items():
        err = (f"MAE {r['est_mae_m']:.3f} -> {r['mae_m']:.3f} m, max {r['est_max_m']:.3f} -> {r['max_m']:.3f} m"
               if "mae_m" in r else "no truth to compare with")
        lines.append(f"{d}: {r['sightings_used']} target sightings ({r['sightings_dropped']} dropped), map scale "
                     f"error {100 * r['scale_error_median']:+.2f} %, heading {r['heading_error_median_deg']:+.2f} "
                     f"deg; {err}")
    return "\n".join(lines)
