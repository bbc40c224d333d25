"""``swarmscan reconstruct RUN_FOLDER|IMAGE_FOLDER``: offline photogrammetry (pycolmap on the CPU)."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger(__name__)

STAGE_NAMES = ("import", "features", "matching", "mapping", "export", "dense", "mesh")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reconstruct", help="3D model from the stored images (SfM with pose priors, dense, mesh)",
        description="Structure from motion with the flight's poses as priors, CPU densification and a trimmed, "
                    "coloured mesh (model.ply, model.glb); also exports the COLMAP model (sparse/). Resumes an "
                    "interrupted run.")
    p.add_argument("source", help="a run folder (frames.sqlite + images/) or a plain folder of photos")
    p.add_argument("--out", help="output folder (default: the run folder itself; <folder>_recon for photos)")
    p.add_argument("--matcher", choices=("auto", "pose", "sequential", "exhaustive"), default="auto",
                   help="pair selection: pose-guided when poses are known (auto), else sequential/exhaustive")
    p.add_argument("--mapper", choices=("auto", "incremental", "global"), default="auto",
                   help="SfM mapper (auto: incremental with priors, global fallback / for large sets)")
    p.add_argument("--max-features", type=int, default=None, help="SIFT features per image (default 4000)")
    p.add_argument("--max-image-size", type=int, default=None, help="longer image side for SIFT, pixels")
    p.add_argument("--vocab-tree", help="COLMAP vocabulary-tree file: loop detection for sequential matching")
    p.add_argument("--rerun-from", choices=STAGE_NAMES, help="redo this stage and every later one")
    p.add_argument("--no-dense", action="store_true", help="stop after the sparse model and its export")
    p.add_argument("--no-mesh", action="store_true", help="dense cloud but no mesh")
    p.add_argument("--threads", type=int, default=1, help="worker threads (default 1; the machine is shared)")
    p.add_argument("--skip-bad-images", action="store_true", help="skip unreadable images instead of failing")
    p.add_argument("--hfov-deg", type=float, default=None,
                   help="field of view assumed for photos without EXIF focal length (default 65)")
    p.set_defaults(func=run)


def run(args) -> int:
    from swarmscan.errors import ConfigError
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.pipeline import reconstruct

    cfg = ReconConfig()
    cfg.matching.matcher = args.matcher
    cfg.mapping.mapper = args.mapper
    if args.vocab_tree:
        if not Path(args.vocab_tree).is_file():
            raise ConfigError(f"--vocab-tree {args.vocab_tree}: no such file")
        cfg.matching.vocab_tree_path = str(Path(args.vocab_tree).resolve())
    if args.max_features is not None:
        if args.max_features < 100:
            raise ConfigError(f"--max-features {args.max_features}: use at least 100")
        cfg.features.max_features = args.max_features
    if args.max_image_size is not None:
        cfg.features.max_image_size_px = args.max_image_size
    if args.threads < 1:
        raise ConfigError("--threads must be at least 1")
    cfg.num_threads = args.threads
    cfg.dense.enabled = not args.no_dense
    cfg.mesh.enabled = not args.no_mesh
    cfg.skip_bad_images = args.skip_bad_images
    if args.hfov_deg is not None:
        if not 5.0 < args.hfov_deg < 175.0:
            raise ConfigError(f"--hfov-deg {args.hfov_deg} must be in (5, 175)")
        cfg.default_hfov_deg = args.hfov_deg
    summary = reconstruct(Path(args.source), Path(args.out) if args.out else None, cfg, rerun_from=args.rerun_from)
    _print_summary(summary)
    return 0


def _print_summary(summary: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"reconstruct -> {summary['out']}")
    t.add_column("stage")
    t.add_column("status")
    t.add_column("seconds", justify="right")
    t.add_column("result")
    for name, info in summary["stages"].items():
        s = info.get("summary", {})
        brief = ", ".join(f"{k}={v}" for k, v in list(s.items())[:4] if not isinstance(v, (dict, list)))
        t.add_row(name, "skipped (up to date)" if info["skipped"] else "done", f"{info['seconds']:.1f}", brief)
    Console().print(t)
    if summary.get("images"):
        Console().print(f"registered {summary['registered']}/{summary['images']} images")
