"""Dense-stage and mesh settings compared on one reconstructed run: what each value buys, side by side.

The run's sparse model stays as it is: for every value the run folder is copied (file times kept, so the
stages up to the export stay up to date), the chain is re-run from the dense stage (or the mesh stage)
with that value, and the copy is judged against the truth after one similarity of all cameras (the
``dense_aligned`` / ``mesh_aligned`` figures of ``swarmscan evaluate``).

Usage (the run must be simulated and reconstructed already):
    .venv/bin/python bench/bench_dense_settings.py                 # runs/demo, after `make demo`
    .venv/bin/python bench/bench_dense_settings.py --run runs/paper --baseline-ratios 0.9,1.1,1.4 \
        --poisson-depths 10,11,12

Measured 2026-12-15 on the paper scenario (paper10, loaded machine, by the one-off equivalent of this script):
baseline ratio 0.9 / 1.1 / 1.4: completeness at 5 cm of the seen surface 77.2 / 82.2 / 82.2 %; Poisson depth
10 / 11 / 12 (with 1.1): the mesh 72.2 / 77.7 / 79.6 %. On `small` (runs/demo, this script, 5.4 min): baseline 0.9 /
1.1: the cloud 78.9 / 82.2 % of the whole building (81.6 / 85.1 % of the seen surface); depth 10 / 11: the mesh
81.9 / 83.5 %. (Both before the dense stage kept single-pair points and the evaluation dropped buried
faces: with those, `small` is at 91.0 % for the cloud, 92.4 % for the mesh.)
"""

from __future__ import annotations

import argparse
import logging
import shutil
import tempfile
import time
from pathlib import Path


def _one(run: Path, tmp: Path, label: str, ratio: float | None, depth: int | None) -> dict:
    from swarmscan.evaluation.recon_metrics import ReconEvalConfig, evaluate_reconstruction
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.pipeline import reconstruct

    copy = tmp / label
    shutil.copytree(run, copy)
    cfg = ReconConfig()
    if ratio is not None:
        cfg.dense.max_baseline_ratio = ratio
    if depth is not None:
        cfg.mesh.poisson_depth = depth
    t0 = time.perf_counter()
    s = reconstruct(copy, cfg=cfg, rerun_from="dense" if ratio is not None else "mesh")
    wall = time.perf_counter() - t0
    m = evaluate_reconstruction(copy, cfg=ReconEvalConfig(align=True))
    out = {"label": label, "wall_s": wall, "stages": {k: v["seconds"] for k, v in s["stages"].items()
                                                       if not v["skipped"]},
           "pairs": s["stages"]["dense"]["summary"].get("stereo_pairs")}
    for key in ("dense_aligned", "mesh_aligned"):
        r = m.get(key, {})
        out[key] = (r.get("completeness_seen_5cm", float("nan")), r.get("completeness_5cm", float("nan")),
                    r.get("accuracy_p90_m", float("nan")))
    shutil.rmtree(copy)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=Path("runs/demo"),
                    help="a simulated, reconstructed run folder (default runs/demo, what 'make demo' writes)")
    ap.add_argument("--baseline-ratios", default="0.9,1.1", help="dense.max_baseline_ratio values")
    ap.add_argument("--poisson-depths", default="10,11", help="mesh.poisson_depth values (dense at its default)")
    ap.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()), help="where the copies go")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if not (args.run / "sparse" / "0").is_dir():
        print(f"skipped: {args.run} holds no reconstruction (run 'make demo', or 'swarmscan reconstruct' on a run)")
        return
    tmp = Path(tempfile.mkdtemp(prefix="dense-settings.", dir=args.tmp))
    rows = [_one(args.run, tmp, f"ratio-{r}", float(r), None) for r in args.baseline_ratios.split(",") if r]
    rows += [_one(args.run, tmp, f"depth-{d}", None, int(d)) for d in args.poisson_depths.split(",") if d]
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"\n{args.run}: after one similarity, completeness at 5 cm of the seen surface / of all, p90 accuracy")
    print(f"{'setting':<12}{'pairs':>7}{'dense seen/all/p90':>26}{'mesh seen/all/p90':>26}  stages re-run, s")
    for r in rows:
        d, m = r["dense_aligned"], r["mesh_aligned"]
        stages = ", ".join(f"{k} {v:.0f}" for k, v in r["stages"].items())
        print(f"{r['label']:<12}{r['pairs'] or 0:>7}{d[0]:>10.1%}{d[1]:>8.1%}{d[2] * 100:>6.1f} cm"
              f"{m[0]:>10.1%}{m[1]:>8.1%}{m[2] * 100:>6.1f} cm  {stages}")


if __name__ == "__main__":
    main()
