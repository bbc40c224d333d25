"""Offline photogrammetry benchmark.

1. Pose-guided vs exhaustive matching on the same images, side by side in one run: matching time and
   ratio, registered fraction, camera error and sparse accuracy of both (target: >= 5x faster at equal
   registration).
2. ``--full``: the whole offline chain (import .. mesh) on the run folder, stage by stage, with the model's
   metrics against the truth when the run is simulated.

Usage:
    .venv/bin/python bench/bench_recon.py                      # renders the small test fixture (~40 images)
    .venv/bin/python bench/bench_recon.py --run runs/NAME      # a simulated run folder
    .venv/bin/python bench/bench_recon.py --run runs/NAME --full --skip-compare
"""

from __future__ import annotations

import argparse
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "recon"))


def _config(args, matcher: str, dense: bool):
    from swarmscan.recon.config import ReconConfig

    cfg = ReconConfig()
    cfg.features.max_features = args.max_features
    cfg.matching.matcher = matcher
    cfg.num_threads = args.threads
    cfg.dense.enabled = dense
    return cfg


def _sparse_quality(run: Path, out: Path) -> dict:
    from swarmscan.evaluation.recon_metrics import evaluate_reconstruction

    if not (run / "truth.sqlite").exists():
        return {}
    return evaluate_reconstruction(run, out)


def compare_matchers(run: Path, work: Path, args) -> None:
    from swarmscan.recon.pipeline import reconstruct

    rows = {}
    for matcher in ("pose", "exhaustive"):
        out = work / f"match_{matcher}"
        t0 = time.perf_counter()
        s = reconstruct(run, out, _config(args, matcher, dense=False), until="export")
        wall = time.perf_counter() - t0
        st = s["stages"]
        m = _sparse_quality(run, out)
        rows[matcher] = {"pairs": st["matching"]["summary"]["pairs_tried"],
                         "verified": st["matching"]["summary"]["pairs_verified"],
                         "match_s": st["matching"]["seconds"], "map_s": st["mapping"]["seconds"], "wall_s": wall,
                         "registered": s["registered"], "images": s["images"],
                         "cam_med_cm": m.get("cameras", {}).get("position_mission_frame", {}).get("median_m",
                                                                                                 float("nan")) * 100,
                         "scale_err": m.get("cameras", {}).get("scale_error", float("nan")),
                         "acc_med_cm": m.get("sparse", {}).get("accuracy_median_m", float("nan")) * 100}
    print(f"\nPose-guided vs exhaustive matching (same images, same SIFT features, {args.threads} threads)")
    hdr = f"{'matcher':<11}{'pairs':>7}{'verified':>9}{'match s':>9}{'map s':>8}{'registered':>12}" \
          f"{'cam err cm':>11}{'scale err':>10}{'sparse acc cm':>14}"
    print(hdr)
    for k, r in rows.items():
        print(f"{k:<11}{r['pairs']:>7}{r['verified']:>9}{r['match_s']:>9.1f}{r['map_s']:>8.1f}"
              f"{r['registered']:>6}/{r['images']:<5}{r['cam_med_cm']:>11.2f}{r['scale_err']:>10.4f}"
              f"{r['acc_med_cm']:>14.2f}")
    ratio = rows["exhaustive"]["match_s"] / max(rows["pose"]["match_s"], 1e-9)
    print(f"matching time ratio exhaustive/pose: {ratio:.1f}x; pairs ratio "
          f"{rows['exhaustive']['pairs'] / max(1, rows['pose']['pairs']):.1f}x")


def full_chain(run: Path, work: Path, args) -> None:
    from swarmscan.evaluation.recon_metrics import evaluate_reconstruction
    from swarmscan.recon.pipeline import reconstruct

    out = work / "full"
    t0 = time.perf_counter()
    s = reconstruct(run, out, _config(args, "auto", dense=True))
    wall = time.perf_counter() - t0
    print(f"\nWhole offline chain on {run} ({s['images']} images, {args.threads} threads)")
    for name, info in s["stages"].items():
        print(f"  {name:<10}{info['seconds']:>8.1f} s")
    print(f"  {'total':<10}{wall:>8.1f} s  (registered {s['registered']}/{s['images']})")
    if (run / "truth.sqlite").exists() and (run / "true_mesh.ply").exists():
        m = evaluate_reconstruction(run, out)
        d = m.get("dense", {})
        c = m.get("cameras", {})
        print(f"  cameras: median error in mission frame {c['position_mission_frame']['median_m'] * 100:.1f} cm, "
              f"scale error {c['scale_error']:.2%}")
        print(f"  dense: accuracy median {d['accuracy_median_m'] * 100:.2f} cm, "
              f"p90 {d['accuracy_p90_m'] * 100:.2f} cm; "
              f"completeness 2/5/10 cm {d['completeness_2cm']:.1%} / {d['completeness_5cm']:.1%} / "
              f"{d['completeness_10cm']:.1%}; F 5 cm {d['fscore_5cm']:.1%}; "
              f"completeness 5 cm of the surface seen by 2+ cameras {d.get('completeness_seen_5cm', float('nan')):.1%}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", help="run folder (default: render the small test fixture into a temp folder)")
    ap.add_argument("--full", action="store_true", help="also time the whole offline chain")
    ap.add_argument("--orbit-rows", type=int, default=0,
                    help="fixture: circle all four facades with this many rows (e.g. 3: ~150 images) instead of the "
                         "small front+right set")
    ap.add_argument("--skip-compare", action="store_true", help="skip the matcher comparison")
    ap.add_argument("--max-features", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work", help="keep the outputs here (default: a temp folder, removed)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(name)s: %(message)s")
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_recon."))
    work.mkdir(parents=True, exist_ok=True)
    try:
        if args.run:
            run = Path(args.run)
        else:
            from fixture_data import build_run_folder

            t0 = time.perf_counter()
            info = build_run_folder(work / "fixture", all_facades=args.orbit_rows > 0,
                                    n_rows=max(2, args.orbit_rows))
            run = info["root"]
            print(f"fixture: {info['n']} images rendered ({info['renderer']}) in {time.perf_counter() - t0:.1f} s")
        if not args.skip_compare:
            compare_matchers(run, work, args)
        if args.full:
            full_chain(run, work, args)
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
