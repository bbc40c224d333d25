"""Dense-stage and mesh settings compared on one reconstructed run: what each value buys, side by side.

The run's sparse model stays as it is: for every variant the run folder is copied (file times kept, so the
stages up to the export stay up to date), the chain is re-run from the dense stage (or the mesh stage)
with that variant, and the copy is judged against the truth after the cameras' similarity refined on the
surface (the ``dense_refined`` / ``mesh_refined`` figures of ``swarmscan evaluate``).

Usage (the run must be simulated and reconstructed already):
    .venv/bin/python bench/bench_dense_settings.py                 # runs/demo, after `make demo`
    .venv/bin/python bench/bench_dense_settings.py --run runs/paper \
        --dense max_pair_angle_deg=25 max_pair_angle_deg=35 pairs_per_image=3,max_baseline_ratio=1.1 \
        --poisson-depths 10,11

Each ``--dense`` variant is a comma-separated list of ``DenseConfig`` fields (``name=value``; ``None`` for an
optional one) set on top of the defaults.

Measured 2026-12-15 (sixth session) on the paper scenario's first flight of that session, with the one-off
equivalent of this script (same model, dense stage re-run; completeness at 5 cm of the seen surface,
precision at 5 cm): the former defaults 85.4 / 97.9 %; + slant rule 86.8 / 97.3; + baselines to 1.4 87.4 /
97.4; + four partners 89.1 / 97.0; + pairs to 35 deg 90.1 / 95.8 % (the defaults now). Earlier (paper10, before
the dense stage kept single-pair points): baseline ratio 0.9 / 1.1 / 1.4: 77.2 / 82.2 / 82.2 %; Poisson depth
10 / 11 / 12: the mesh 72.2 / 77.7 / 79.6 %.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import tempfile
import time
from pathlib import Path


def _parse_variant(text: str) -> dict:
    from swarmscan.recon.config import DenseConfig

    defaults = DenseConfig()
    out = {}
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        if not hasattr(defaults, name):
            raise SystemExit(f"unknown DenseConfig field {name!r} in --dense {text!r}")
        current = getattr(defaults, name)
        kind = type(current) if current is not None else float
        out[name] = None if value == "None" else (value.lower() == "true" if kind is bool else kind(value))
    return out


def _one(run: Path, tmp: Path, label: str, dense: dict | None, depth: int | None) -> dict:
    from swarmscan.evaluation.recon_metrics import ReconEvalConfig, evaluate_reconstruction
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.pipeline import reconstruct

    copy = tmp / label.replace("/", "_")
    shutil.copytree(run, copy)
    cfg = ReconConfig()
    for name, value in (dense or {}).items():
        setattr(cfg.dense, name, value)
    if depth is not None:
        cfg.mesh.poisson_depth = depth
    t0 = time.perf_counter()
    s = reconstruct(copy, cfg=cfg, rerun_from="dense" if dense is not None else "mesh")
    wall = time.perf_counter() - t0
    m = evaluate_reconstruction(copy, cfg=ReconEvalConfig(align=True))
    out = {"label": label, "wall_s": wall, "stages": {k: v["seconds"] for k, v in s["stages"].items()
                                                       if not v["skipped"]},
           "pairs": s["stages"]["dense"]["summary"].get("stereo_pairs")}
    for key in ("dense_refined", "mesh_refined"):
        r = m.get(key, {})
        out[key] = (r.get("completeness_seen_5cm", float("nan")), r.get("completeness_5cm", float("nan")),
                    r.get("precision_5cm", float("nan")))
    shutil.rmtree(copy)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=Path("runs/demo"),
                    help="a simulated, reconstructed run folder (default runs/demo, what 'make demo' writes)")
    ap.add_argument("--dense", nargs="*", default=["max_pair_angle_deg=25", "max_pair_angle_deg=35"],
                    help="dense variants, each 'field=value[,field=value...]' of DenseConfig")
    ap.add_argument("--poisson-depths", default="", help="mesh.poisson_depth values (dense at its default)")
    ap.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()), help="where the copies go")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if not (args.run / "sparse" / "0").is_dir():
        print(f"skipped: {args.run} holds no reconstruction (run 'make demo', or 'swarmscan reconstruct' on a run)")
        return
    variants = [(v, _parse_variant(v)) for v in args.dense]
    tmp = Path(tempfile.mkdtemp(prefix="dense-settings.", dir=args.tmp))
    rows = [_one(args.run, tmp, label, dense, None) for label, dense in variants]
    rows += [_one(args.run, tmp, f"depth-{d}", None, int(d)) for d in args.poisson_depths.split(",") if d]
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"\n{args.run}: after the refined similarity, at 5 cm: completeness of the seen surface / of all, "
          "precision")
    width = max(12, *(len(r["label"]) + 2 for r in rows))
    print(f"{'setting':<{width}}{'pairs':>7}{'dense seen/all/precision':>27}{'mesh seen/all/precision':>27}"
          "  stages re-run, s")
    for r in rows:
        d, m = r["dense_refined"], r["mesh_refined"]
        stages = ", ".join(f"{k} {v:.0f}" for k, v in r["stages"].items())
        print(f"{r['label']:<{width}}{r['pairs'] or 0:>7}{d[0]:>11.1%}{d[1]:>8.1%}{d[2]:>8.1%}"
              f"{m[0]:>11.1%}{m[1]:>8.1%}{m[2]:>8.1%}  {stages}")


if __name__ == "__main__":
    main()
