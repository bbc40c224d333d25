"""What ``swarmscan evaluate`` does: every metric a run folder allows, saved to ``metrics.json``.

Sections written: ``reconstruction`` (registration, cameras, dense/sparse model against the true mesh,
coverage) and ``trajectory_errors`` (per drone, paper Table 1 style), each only when its inputs exist.
"""

from __future__ import annotations

import logging
from pathlib import Path

from swarmscan.errors import InputDataError
from swarmscan.run_folder import RunFolder, merge_metrics

log = logging.getLogger(__name__)


def evaluate_run(run_root: Path, recon_root: Path | None = None, align: bool = True, coverage: bool = True) -> dict:
    """Evaluate a run folder; returns {"reconstruction": ..., "trajectory_errors": ...}."""
    from swarmscan.evaluation.recon_metrics import ReconEvalConfig, evaluate_reconstruction
    from swarmscan.evaluation.trajectory import run_trajectory_errors

    rf = RunFolder(Path(run_root))
    if not rf.root.is_dir():
        raise InputDataError(f"{rf.root} is not a run folder")
    out: dict = {}
    recon_dir = Path(recon_root) if recon_root else rf.root
    if (recon_dir / "sparse" / "0").exists():
        out["reconstruction"] = evaluate_reconstruction(rf.root, recon_dir, ReconEvalConfig(align=align))
    else:
        log.warning("no reconstruction in %s (run 'swarmscan reconstruct' first); skipping model metrics", recon_dir)
    if coverage and rf.true_mesh.exists() and rf.frames_db.exists():
        from swarmscan.evaluation.coverage import run_coverage

        out.setdefault("reconstruction", {})["coverage"] = run_coverage(rf.root)
    traj = run_trajectory_errors(rf.root)
    if traj:
        out["trajectory_errors"] = {d: {k: v for k, v in e.items() if k not in ("errors_m", "t_s")}
                                    for d, e in traj.items()}
    if not out:
        raise InputDataError(f"nothing to evaluate in {rf.root}: no reconstruction, true mesh or trajectories")
    for section, values in out.items():
        merge_metrics(rf.metrics, section, values)
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def print_tables(result: dict) -> None:
    """Human-readable tables of an :func:`evaluate_run` result (rich)."""
    from rich.console import Console
    from rich.table import Table

    con = Console()
    rec = result.get("reconstruction", {})
    if "registered" in rec:
        t = Table(title="Reconstruction")
        t.add_column("metric")
        t.add_column("value", justify="right")
        t.add_row("registered images", f"{rec['registered']}/{rec['images']} ({rec['registered_fraction']:.1%})")
        cams = rec.get("cameras", {})
        if "position_aligned" in cams:
            t.add_row("camera position error, mission frame (median)",
                      f"{cams['position_mission_frame']['median_m'] * 100:.1f} cm")
            t.add_row("camera position error, aligned (median)", f"{cams['position_aligned']['median_m'] * 100:.1f} cm")
            t.add_row("metric scale error", f"{cams['scale_error']:.2%}")
            for pm in cams.get("per_model", []) if len(cams.get("per_model", [])) > 1 else []:
                t.add_row(f"  model {pm['model']} ({pm['images']} images): mission frame / aligned / scale",
                          f"{pm['mission_frame_median_m'] * 100:.1f} / {pm['aligned_median_m'] * 100:.1f} cm / "
                          f"{pm['scale_error']:.2%}")
        for label in ("dense", "dense_aligned", "dense_refined", "dense_aligned_per_model", "mesh", "mesh_aligned",
                      "mesh_refined", "sparse"):
            m = rec.get(label)
            if not m or not m.get("num_points"):
                continue
            t.add_row(f"{label}: points judged", str(m["num_points"]))
            t.add_row(f"{label}: accuracy median / p90",
                      f"{m['accuracy_median_m'] * 100:.1f} / {m['accuracy_p90_m'] * 100:.1f} cm")
            for cm in ("2cm", "5cm", "10cm"):
                if f"fscore_{cm}" in m:
                    t.add_row(f"{label}: precision / completeness / F @ {cm}",
                              f"{m[f'precision_{cm}']:.1%} / {m[f'completeness_{cm}']:.1%} / {m[f'fscore_{cm}']:.1%}")
            if "seen_fraction" in m and label != "sparse":
                t.add_row(f"{label}: completeness @ 2/5/10 cm of the surface seen by 2+ cameras "
                          f"({m['seen_fraction']:.0%} of it)",
                          " / ".join(f"{m.get(f'completeness_seen_{cm}', float('nan')):.1%}"
                                     for cm in ("2cm", "5cm", "10cm")))
        con.print(t)
    cov = rec.get("coverage")
    if cov:
        t = Table(title="Facade coverage")
        for col in ("face", "seen by 1+", "seen by 3+", "median images"):
            t.add_column(col)
        for face, s in cov.items():
            if isinstance(s, dict):
                t.add_row(face, f"{s['seen_1']:.0%}", f"{s['seen_3']:.0%}", _fmt(s["median_images"]))
        con.print(t)
    traj = result.get("trajectory_errors")
    if traj:
        t = Table(title="Trajectory errors (position, mission frame)")
        for col in ("drone", "n", "MAE ± std", "ATE RMSE", "max"):
            t.add_column(col)
        for d, e in traj.items():
            t.add_row(d, str(e["n"]), f"{e['mae_m']:.3f} ± {e['std_m']:.3f} m", f"{e['ate_rmse_m']:.3f} m",
                      f"{e['max_m']:.3f} m")
        con.print(t)
