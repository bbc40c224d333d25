"""The offline photogrammetry chain: import -> features -> matching -> mapping -> export -> dense -> mesh.

``reconstruct(source, out, cfg)`` is what ``swarmscan reconstruct`` calls. Outputs go to the run folder
registry's places (``sparse/``, ``dense/``, ``model.ply``, ``model.glb``); stage markers live in
``recon_stages/``, so an interrupted run resumes where it stopped and ``rerun_from`` redoes a stage and
everything after it.
"""

from __future__ import annotations

import json
import logging
import os
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.recon.config import ReconConfig
from swarmscan.recon.inputs import ImageRecord, ImageSet, is_run_folder, load_images
from swarmscan.recon.stages import Stage, StageChain
from swarmscan.run_folder import RunFolder, atomic_write_json, merge_metrics

log = logging.getLogger(__name__)

STAGES = ("import", "features", "matching", "mapping", "georeference", "export", "dense", "mesh")


@dataclass(frozen=True)
class ReconPaths:
    """Where each stage writes, inside the output folder."""

    out: RunFolder
    """Output folder (the run folder itself for a run, else a new folder)."""

    @property
    def state_dir(self) -> Path:
        return self.out.root / "recon_stages"

    @property
    def manifest(self) -> Path:
        return self.out.sparse / "images.json"

    @property
    def database(self) -> Path:
        return self.out.sparse / "database.db"

    @property
    def pairs(self) -> Path:
        return self.out.sparse / "pairs.txt"

    @property
    def model(self) -> Path:
        """Largest binary COLMAP model (cameras.bin, images.bin, points3D.bin, ...); others in sparse/1, ..."""
        return self.out.sparse / "0"

    @property
    def model_text(self) -> Path:
        """The same model as text, what Meshroom/OpenMVS converters read."""
        return self.out.sparse / "text"

    @property
    def sparse_ply(self) -> Path:
        return self.out.sparse / "points.ply"

    @property
    def fused(self) -> Path:
        return self.out.dense / "fused.ply"


def default_output(source: Path) -> Path:
    """A run folder reconstructs into itself; a plain photo folder into ``<folder>_recon`` beside it."""
    source = Path(source)
    return source if is_run_folder(source) else source.parent / f"{source.name}_recon"


def _record_to_dict(r: ImageRecord) -> dict:
    d = {"name": r.name, "camera_key": r.camera_key, "intrinsics": r.intrinsics.to_dict(),
         "intrinsics_known": r.intrinsics_known, "pos_std_m": r.pos_std_m, "drone_id": r.drone_id, "seq": r.seq,
         "t_s": r.t_s, "prior": None}
    if r.T_world_cam_prior is not None:
        d["prior"] = {"t": [float(v) for v in r.T_world_cam_prior.t],
                      "q_xyzw": [float(v) for v in r.T_world_cam_prior.quat_xyzw]}
    return d


def _record_from_dict(d: dict, image_root: Path) -> ImageRecord:
    prior = None
    if d.get("prior"):
        prior = Pose.from_quat_xyzw(np.array(d["prior"]["t"]), np.array(d["prior"]["q_xyzw"]))
    return ImageRecord(d["name"], image_root / d["name"], d["camera_key"], CameraIntrinsics.from_dict(d["intrinsics"]),
                       bool(d["intrinsics_known"]), prior, float(d["pos_std_m"]), d["drone_id"], int(d["seq"]),
                       float(d["t_s"]))


def _portable(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (so a moved run folder still resumes), absolute if unrelated."""
    try:
        return Path(os.path.relpath(Path(path).resolve(), Path(base).resolve())).as_posix()
    except ValueError:  # different drives
        return str(Path(path).resolve())


def save_manifest(path: Path, images: ImageSet) -> None:
    """Image list of the import stage; the image root is stored relative to the manifest's folder."""
    atomic_write_json(path, {"image_root": _portable(images.image_root, Path(path).parent), "source": images.source,
                             "images": [_record_to_dict(r) for r in images.records]})


def load_manifest(path: Path) -> ImageSet:
    d = json.loads(Path(path).read_text())
    root = (Path(path).parent / d["image_root"]).resolve()
    return ImageSet(root, tuple(_record_from_dict(r, root) for r in d["images"]), d["source"])


def _source_inputs(source: Path, out_root: Path) -> list[Path]:
    """Files whose change invalidates the import: every image file (a stat each), and a plain folder itself."""
    from swarmscan.recon.inputs import IMAGE_SUFFIXES

    if is_run_folder(source):
        # the frame store is judged by its content (see _store_digest), not its files' times; the smoothed
        # trajectories give the priors (recon.mapping.smoothed_priors)
        base = sorted(RunFolder(source).trajectories.glob("*.smoothed.tum"))
        folder = source / "images"
    else:
        base = [source]  # a folder's mtime changes when files are added or removed
        folder = source
    out_res = out_root.resolve()
    files = [p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES
             and out_res not in p.resolve().parents]
    return base + files


def _store_digest(source: Path) -> str | None:
    """The frame store's content hash for a run folder (None for a plain folder or a store that cannot be read:
    the import stage then reports the problem)."""
    from swarmscan.center.store import FrameStore
    from swarmscan.errors import StoreError

    if not is_run_folder(source):
        return None
    try:
        with FrameStore(source / "frames.sqlite", readonly=True) as store:
            return store.digest()
    except (StoreError, sqlite3.Error):
        return None


def reconstruct(source: Path, out: Path | None = None, cfg: ReconConfig | None = None,
                rerun_from: str | None = None, until: str | None = None) -> dict:
    """Run (or resume) the offline chain on a run folder or a plain photo folder; returns a summary.

    Raises InputDataError for bad images, ReconstructionError naming the failed stage.
    """
    from swarmscan.recon import dense, mesh, sfm
    from swarmscan.recon.progress import progress

    cfg = cfg or ReconConfig()
    source = Path(source)
    out_root = Path(out) if out is not None else default_output(source)
    paths = ReconPaths(RunFolder(out_root).ensure())
    paths.out.sparse.mkdir(parents=True, exist_ok=True)
    state: dict = {}

    def images() -> ImageSet:
        if "images" not in state:
            state["images"] = load_manifest(paths.manifest)
        return state["images"]

    def do_import() -> dict:
        ims = load_images(source, cfg, exclude=out_root)
        save_manifest(paths.manifest, ims)
        state["images"] = ims
        return {"images": len(ims.records), "source": ims.source, "has_poses": ims.has_poses,
                "cameras": len({r.camera_key for r in ims.records})}

    def do_features() -> dict:
        sfm.extract_features(images(), paths.database, cfg)
        return {"images": len(images().records)}

    def do_matching() -> dict:
        run = is_run_folder(source)
        return sfm.match_features(images(), paths.database, paths.pairs, cfg,
                                  online_map=source / "online_map.ply" if run else None,
                                  mission=source / "mission.json" if run else None)

    def do_mapping() -> dict:
        res = sfm.run_mapping(images(), paths.database, paths.model, cfg)
        return dict(res.__dict__)

    def do_georeference() -> dict:
        from swarmscan.perception.targets import load_survey
        from swarmscan.recon.georef import georeference_model

        survey = load_survey(RunFolder(source).targets)
        return {m.name: dict(georeference_model(m, images().image_root, survey, cfg.georef).__dict__)
                for m in sfm.model_dirs(paths.out.sparse)}

    def do_export() -> dict:
        sfm.export_model(paths.out.sparse, paths.model_text, paths.sparse_ply)
        return {"text_model": str(paths.model_text)}

    def do_dense() -> dict:
        mdirs = sfm.model_dirs(paths.out.sparse)
        groups = [dense.views_from_model(m, images().image_root) for m in mdirs]
        paths.out.dense.mkdir(parents=True, exist_ok=True)
        with progress("stereo pairs") as update:
            summary = dense.densify(groups, cfg.dense, paths.fused, progress=update)
        summary["models"] = [m.name for m in mdirs]  # fused.ply holds model_points[k] points of each, in order
        atomic_write_json(paths.out.dense / "summary.json", summary)
        return summary

    def do_mesh() -> dict:
        info = json.loads((paths.out.dense / "summary.json").read_text())
        return mesh.mesh_from_cloud(paths.fused, paths.out.model_ply, paths.out.model_glb, cfg.mesh,
                                    float(info["voxel_m"]), cfg.num_threads)

    def after(name: str):
        return lambda: [paths.state_dir / f"{name}.json"]

    c = cfg.to_dict()
    stages = [
        Stage("import", do_import, lambda: _source_inputs(source, out_root), [paths.manifest],
              {"skip_bad": cfg.skip_bad_images, "hfov": cfg.default_hfov_deg, "min": cfg.min_images,
               "smoothed_priors": cfg.mapping.smoothed_priors,
               "source": _portable(source, out_root), "frames": _store_digest(source)}),
        Stage("features", do_features, after("import"), [paths.database],
              {"features": c["features"], "priors": cfg.mapping.use_pose_priors,
               "std": cfg.mapping.default_prior_std_m, "min_std": cfg.mapping.min_prior_std_m,
               "refine": cfg.mapping.refine_intrinsics}),
        Stage("matching", do_matching, after("features"), [paths.database], c["matching"]),
        Stage("mapping", do_mapping, after("matching"), [paths.model], c["mapping"]),
    ]
    georef = cfg.georef.enabled and is_run_folder(source) and RunFolder(source).targets.exists()
    if georef:
        stages.append(Stage("georeference", do_georeference,
                            lambda: [paths.state_dir / "mapping.json", RunFolder(source).targets], [paths.model],
                            c["georef"]))
    stages.append(Stage("export", do_export, after("georeference" if georef else "mapping"),
                        [paths.model_text, paths.sparse_ply], {}))
    if cfg.dense.enabled:
        stages.append(Stage("dense", do_dense, after("export"), [paths.fused], c["dense"]))
        if cfg.mesh.enabled:
            stages.append(Stage("mesh", do_mesh, after("dense"), [paths.out.model_ply, paths.out.model_glb],
                                c["mesh"]))
    chain = StageChain(stages, paths.state_dir)
    if rerun_from is not None and rerun_from in STAGES and rerun_from not in chain.names:
        from swarmscan.errors import ReconstructionError

        raise ReconstructionError(f"--rerun-from {rerun_from}: that stage is switched off in this run")
    report = chain.run(rerun_from=rerun_from, until=until)
    summary = {"source": str(source), "out": str(out_root), "stages": report,
               "total_seconds": float(sum(v["seconds"] for v in report.values() if not v["skipped"]))}
    mapping = report.get("mapping", {}).get("summary", {})
    if mapping:
        summary["registered"] = mapping.get("num_registered")
        summary["images"] = mapping.get("num_images")
    merge_metrics(paths.out.metrics, "reconstruct", summary)
    return summary
