"""The main job end to end: plan and fly a scenario, reconstruct the building, evaluate, write the report."""

from __future__ import annotations

import logging
from pathlib import Path

from swarmscan.pipeline.simulate import SimulationOptions, run_simulation, table1

log = logging.getLogger(__name__)


def run_demo(scenario, out_dir: Path, options: SimulationOptions | None = None, dense: bool = True) -> str:
    """Run every stage into ``out_dir``; returns a short human-readable summary."""
    from dataclasses import replace

    from swarmscan.evaluation.evaluate import evaluate_run
    from swarmscan.evaluation.report import write_report
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.pipeline import reconstruct

    out_dir = Path(out_dir)
    log.info("stage 1/4: plan and fly scenario '%s'", scenario.name)
    flight = run_simulation(scenario, out_dir, options)
    log.info("stage 2/4: offline photogrammetry")
    cfg = ReconConfig()
    if not dense:
        cfg = replace(cfg, dense=replace(cfg.dense, enabled=False))
    recon = reconstruct(out_dir, cfg=cfg)
    with_model = _smooth_on_the_model(out_dir)
    log.info("stage 3/4: evaluation against ground truth")
    result = evaluate_run(out_dir)
    log.info("stage 4/4: report")
    report = write_report(out_dir)
    lines = [f"Scenario '{scenario.name}' -> {out_dir}", "", table1(flight), ""]
    rec = result.get("reconstruction", result) if isinstance(result, dict) else {}
    if "registered_fraction" in rec:
        lines.append(f"registered images: {rec['registered']}/{rec['images']}")
    frames = {"dense": "mission frame", "dense_aligned": "after the cameras' similarity to the truth",
              "dense_refined": "that similarity refined on the surface (Tanks and Temples)"}
    for label, frame in frames.items():
        m = rec.get(label)
        if isinstance(m, dict) and "accuracy_median_m" in m:
            lines.append(f"model ({frame}): accuracy median {m['accuracy_median_m'] * 100:.1f} cm, "
                         f"completeness {m['completeness_5cm']:.0%} and F-score {m['fscore_5cm']:.2f} at 5 cm")
    lines.append(f"reconstruction: {recon.get('status', 'done') if isinstance(recon, dict) else 'done'}")
    if with_model:
        from swarmscan.pipeline.smooth import smoothing_table

        lines += ["trajectories smoothed on the target sightings and the model put on the targets:",
                  smoothing_table(with_model)]
    lines.append(f"report: {report}")
    return "\n".join(lines)


def _smooth_on_the_model(run_root: Path) -> dict:
    """With surveyed targets and a model put on them, the drones' trajectories smoothed on its cameras too
    (``swarmscan smooth --with-model``); {} when the flight had no sightings or the model could not be put on the
    targets (said in the log: the demo goes on)."""
    from swarmscan.errors import InputDataError
    from swarmscan.pipeline.smooth import smooth_run
    from swarmscan.run_folder import RunFolder

    if not RunFolder(run_root).corrections.exists():
        return {}
    try:
        return smooth_run(run_root, with_model=True)
    except InputDataError as exc:
        log.info("trajectories not smoothed on the model: %s", exc)
        return {}
