"""Stages 2-4 and 7: SIFT extraction, matching, mapping with pose priors, and the COLMAP model export.

All pycolmap calls live here (imported lazily: it is the ``recon`` extra). The database is created by
the extraction stage only; a rerun of extraction starts a fresh database (and removes any stale
``-wal``/``-shm`` next to it, which would corrupt a new file of the same name).
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmscan.errors import DependencyMissingError, ReconstructionError
from swarmscan.geometry import Box3, Pose, umeyama
from swarmscan.recon.bundle import bundle_adjust
from swarmscan.recon.config import ReconConfig
from swarmscan.recon.inputs import ImageSet

log = logging.getLogger(__name__)


def import_pycolmap():
    try:
        import pycolmap
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DependencyMissingError("photogrammetry needs pycolmap: pip install 'swarmscan[recon]'") from exc
    # COLMAP's own (glog) INFO lines only when our logging is at DEBUG; warnings always.
    debug = logging.getLogger("swarmscan").getEffectiveLevel() <= logging.DEBUG
    pycolmap.logging.minloglevel = 0 if debug else 1
    return pycolmap


def remove_database(db_path: Path) -> None:
    """Delete a database with its WAL companions (a stale -wal/-shm would corrupt a new file)."""
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(str(db_path) + suffix).unlink(missing_ok=True)


def _camera_for(pycolmap, rec, refine: bool):
    K = rec.intrinsics
    if rec.intrinsics_known and K.has_distortion:
        k1, k2, p1, p2 = (list(K.dist) + [0.0] * 4)[:4]
        cam = pycolmap.Camera(model="OPENCV", width=K.width, height=K.height,
                              params=[K.fx, K.fy, K.cx, K.cy, k1, k2, p1, p2])
    elif rec.intrinsics_known and not refine:
        cam = pycolmap.Camera(model="PINHOLE", width=K.width, height=K.height, params=[K.fx, K.fy, K.cx, K.cy])
    else:
        cam = pycolmap.Camera(model="SIMPLE_RADIAL", width=K.width, height=K.height,
                              params=[0.5 * (K.fx + K.fy), K.cx, K.cy, 0.0])
    # Known calibration (drone camera) or EXIF focal length: tell the mappers they can trust it.
    cam.has_prior_focal_length = bool(rec.intrinsics_known or rec.camera_key.startswith("exif:"))
    return cam


def refine_intrinsics(images: ImageSet, cfg: ReconConfig) -> bool:
    if cfg.mapping.refine_intrinsics is not None:
        return bool(cfg.mapping.refine_intrinsics)
    return not all(r.intrinsics_known for r in images.records)


def prior_std_m(pos_std_m: float, cfg: ReconConfig) -> float:
    """Standard deviation given to one image's position prior: the flight's own, floored."""
    std = pos_std_m if np.isfinite(pos_std_m) and pos_std_m > 0 else cfg.mapping.default_prior_std_m
    return max(float(std), cfg.mapping.min_prior_std_m)


def extract_features(images: ImageSet, db_path: Path, cfg: ReconConfig) -> None:
    """Create the database: one camera per camera key, SIFT features of every image, pose priors."""
    pycolmap = import_pycolmap()
    remove_database(db_path)
    db_path.parent.mkdir(parents=True, exist_ok=True)
    refine = refine_intrinsics(images, cfg)
    by_key: dict[str, list] = {}
    for r in images.records:
        by_key.setdefault(r.camera_key, []).append(r)
    opts = pycolmap.FeatureExtractionOptions()
    opts.num_threads = cfg.num_threads
    opts.max_image_size = cfg.features.max_image_size_px
    opts.sift.max_num_features = cfg.features.max_features
    with pycolmap.Database.open(db_path) as db:
        cam_ids = {key: db.write_camera(_camera_for(pycolmap, recs[0], refine)) for key, recs in by_key.items()}
    for key, recs in by_key.items():
        reader = pycolmap.ImageReaderOptions()
        reader.existing_camera_id = cam_ids[key]
        log.info("extracting SIFT (max %d features) from %d images of camera %s", cfg.features.max_features,
                 len(recs), key)
        pycolmap.extract_features(db_path, images.image_root, image_names=[r.name for r in recs],
                                  camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=opts, device=pycolmap.Device.cpu)
    with pycolmap.Database.open(db_path) as db:
        db_images = {im.name: im for im in db.read_all_images()}
        missing = [r.name for r in images.records if r.name not in db_images]
        if missing:
            raise ReconstructionError(f"feature extraction: {len(missing)} images were not imported "
                                      f"(e.g. {missing[:3]})")
        few = [n for n, im in db_images.items() if db.num_keypoints_for_image(im.image_id) < 50]
        if few:
            log.warning("%d images have fewer than 50 SIFT features (textureless or blurred?): %s", len(few),
                        ", ".join(few[:5]))
        n_priors = 0
        if cfg.mapping.use_pose_priors:
            for r in images.records:
                if r.T_world_cam_prior is None:
                    continue
                std = prior_std_m(r.pos_std_m, cfg)
                im = db_images[r.name]
                prior = pycolmap.PosePrior(position=np.asarray(r.T_world_cam_prior.t, float),
                                           position_covariance=np.eye(3) * std ** 2,
                                           coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN)
                prior.corr_data_id = im.data_id
                db.write_pose_prior(prior)
                n_priors += 1
        log.info("database %s: %d images, %d cameras, %d pose priors", db_path.name, len(db_images), len(cam_ids),
                 n_priors)


def choose_matcher(images: ImageSet, cfg: ReconConfig) -> str:
    m = cfg.matching.matcher
    if m not in ("auto", "pose", "sequential", "exhaustive"):
        raise ReconstructionError(f"matching: unknown matcher '{m}' (auto, pose, sequential, exhaustive)")
    if m == "pose" and not images.has_poses:
        raise ReconstructionError("matching: --matcher pose needs estimated poses (a run folder); these images "
                                  "have none")
    if m != "auto":
        return m
    if images.has_poses:
        return "pose"
    return "exhaustive" if len(images.records) <= cfg.matching.exhaustive_max_images else "sequential"


def _mission_hints(mission: Path | None) -> tuple[Box3 | None, float | None]:
    """The planner's rough building box and distance D from ``mission.json`` (no ground truth)."""
    if mission is None or not Path(mission).exists():
        return None, None
    try:
        d = json.loads(Path(mission).read_text())
    except (OSError, ValueError):
        return None, None
    box = None
    b = d.get("building")
    if isinstance(b, dict) and "min" in b and "max" in b:
        box = Box3.from_dict(b)
    params = d.get("parameters") if isinstance(d.get("parameters"), dict) else {}
    dist = params.get("D_m", d.get("distance_m"))
    return box, (float(dist) if isinstance(dist, (int, float)) and dist > 0 else None)


def _scene_depths(images: ImageSet, cfg: ReconConfig, online_map: Path | None,
                  mission: Path | None = None) -> np.ndarray:
    """Distance from each camera to the surface it looks at, from what the flight knew.

    In order: a configured value; the online map's nearest surface in view (what the flight measured); where
    the map has too few points in view, the optical axis cast onto the planner's rough building box (rough:
    on the paper scenario it put the walls 2-3 m nearer than they are, and footprints that small left
    images without a partner); the mission's distance D; 10 m.
    """
    from swarmscan.recon.pairs import depth_to_box, estimate_depths_from_points

    poses = [r.T_world_cam_prior for r in images.records]
    intr = [r.intrinsics for r in images.records]
    if cfg.matching.scene_depth_m:
        return np.full(len(poses), float(cfg.matching.scene_depth_m))
    box, dist = _mission_hints(mission)
    default = dist or 10.0
    depth = np.full(len(poses), np.nan)
    if online_map is not None and online_map.exists():
        try:
            import trimesh

            pts = np.asarray(trimesh.load(online_map, process=False).vertices, float)
            depth = estimate_depths_from_points(poses, intr, pts, np.nan)
        except Exception as exc:  # noqa: BLE001 - the online map only refines a default
            log.warning("online map %s unusable for scene depth (%s)", online_map, exc)
    n_map = int(np.count_nonzero(np.isfinite(depth)))
    if box is not None:
        from_box = depth_to_box(poses, box)
        fill = ~np.isfinite(depth) & np.isfinite(from_box) & (from_box > 0.3)
        depth[fill] = from_box[fill]
    n_box = int(np.count_nonzero(np.isfinite(depth))) - n_map
    if np.isfinite(depth).any():
        log.info("scene depth: median %.1f m (%d views from the online map, %d from the rough building box, %d "
                 "default %.1f m)", float(np.nanmedian(depth)), n_map, n_box,
                 int(np.count_nonzero(~np.isfinite(depth))), default)
    return np.where(np.isfinite(depth), depth, default)


def select_pairs(images: ImageSet, cfg: ReconConfig, online_map: Path | None = None,
                 mission: Path | None = None) -> list[tuple[str, str]]:
    """Pose-guided pairs as image names."""
    from swarmscan.recon.pairs import pose_guided_pairs

    recs = images.records
    depths = _scene_depths(images, cfg, online_map, mission)
    idx = pose_guided_pairs([r.T_world_cam_prior for r in recs], [r.intrinsics for r in recs], depths,
                            streams=[(r.drone_id, r.seq) for r in recs], max_neighbors=cfg.matching.max_neighbors,
                            min_overlap=cfg.matching.min_overlap, max_view_angle_deg=cfg.matching.max_view_angle_deg)
    return [(recs[i].name, recs[j].name) for i, j in idx]


def match_features(images: ImageSet, db_path: Path, pairs_path: Path, cfg: ReconConfig,
                   online_map: Path | None = None, mission: Path | None = None) -> dict:
    """Match with the chosen strategy; returns a summary (matcher, pairs tried, verified pairs)."""
    pycolmap = import_pycolmap()
    matcher = choose_matcher(images, cfg)
    mopts = pycolmap.FeatureMatchingOptions()
    mopts.num_threads = cfg.num_threads
    with pycolmap.Database.open(db_path) as db:
        db.clear_matches()
        db.clear_two_view_geometries()
    n = len(images.records)
    if matcher == "pose":
        pairs = select_pairs(images, cfg, online_map, mission)
        pairs_path.parent.mkdir(parents=True, exist_ok=True)
        pairs_path.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        log.info("matching %d pose-guided pairs", len(pairs))
        pycolmap.match_image_pairs(db_path, matching_options=mopts,
                                   pairing_options=pycolmap.ImportedPairingOptions(match_list_path=str(pairs_path)),
                                   device=pycolmap.Device.cpu)
        tried = len(pairs)
    elif matcher == "sequential":
        popts = pycolmap.SequentialPairingOptions(overlap=cfg.matching.sequential_overlap)
        popts.num_threads = cfg.num_threads
        if cfg.matching.vocab_tree_path:
            popts.loop_detection = True
            popts.vocab_tree_path = cfg.matching.vocab_tree_path
        log.info("sequential matching of %d images (overlap %d)", n, cfg.matching.sequential_overlap)
        pycolmap.match_sequential(db_path, matching_options=mopts, pairing_options=popts, device=pycolmap.Device.cpu)
        tried = -1
    else:
        log.info("exhaustive matching of %d images (%d pairs)", n, n * (n - 1) // 2)
        pycolmap.match_exhaustive(db_path, matching_options=mopts, device=pycolmap.Device.cpu)
        tried = n * (n - 1) // 2
    with pycolmap.Database.open(db_path) as db:
        _, geoms = db.read_two_view_geometries()
        verified = sum(1 for g in geoms if len(g.inlier_matches) >= 15)
        matched = int(db.num_matched_image_pairs())
    if tried < 0:
        tried = matched
    if verified == 0:
        raise ReconstructionError(f"matching ({matcher}): no image pair has enough verified matches; the images "
                                  f"do not overlap or lack texture")
    return {"matcher": matcher, "pairs_tried": tried, "pairs_verified": verified}


@dataclass
class MappingResult:
    """Outcome of the mapping stage."""

    num_images: int
    """Input images."""
    num_registered: int
    """Distinct images registered in the kept models."""
    num_points: int
    """Sparse 3D points."""
    num_models: int
    """Models the mapper produced (before merging those that share images)."""
    aligned_to_priors: bool
    """Whether the models were put into the mission frame with the pose priors."""
    mean_reproj_error_px: float
    """Mean reprojection error, pixels."""
    mapper: str = ""
    """Mapper whose model was kept (incremental or global)."""
    num_kept_models: int = 1
    """Models written (``sparse/0``, ``sparse/1``, ...), all in the mission frame when priors exist."""
    num_registered_largest: int = 0
    """Images in the largest model."""
    num_registered_consistent: int = 0
    """Of ``num_registered``, the images in models that agree with the priors (all, without priors): a model
    kept only because it is the largest, though broken, shows here."""
    merges: list = field(default_factory=list)
    """One report per merge of two models that shared images (``merge.MergeReport.to_dict``): shared images,
    the similarity's scale and inliers, the shared cameras' residuals after it, the bundle adjustment."""
    final_ba: list = field(default_factory=list)
    """Per kept model, the final adjustment's report (``bundle.BundleReport.to_dict``: steps, seconds, cost
    before and after, converged, reprojection)."""


def _map_once(pycolmap, mapper: str, images: ImageSet, db_path: Path, out: Path, cfg: ReconConfig) -> dict:
    refine = refine_intrinsics(images, cfg)
    use_priors = cfg.mapping.use_pose_priors and images.has_poses
    out.mkdir(parents=True, exist_ok=True)
    if mapper == "global":
        gopts = pycolmap.GlobalPipelineOptions()
        gopts.num_threads = cfg.num_threads
        gopts.mapper.bundle_adjustment.refine_focal_length = refine
        gopts.mapper.bundle_adjustment.refine_extra_params = refine
        return pycolmap.global_mapping(db_path, images.image_root, out, gopts)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = cfg.num_threads
    opts.ba_refine_focal_length = refine
    opts.ba_refine_extra_params = refine
    opts.use_prior_position = use_priors
    opts.use_robust_loss_on_prior_position = use_priors
    return pycolmap.incremental_mapping(db_path, images.image_root, out, opts)


def model_dirs(sparse_dir: Path) -> list[Path]:
    """The models of a sparse folder, COLMAP style: ``0`` (largest), ``1``, ... ."""
    d = Path(sparse_dir)
    return sorted((p for p in d.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name)) \
        if d.is_dir() else []


def _merge_shared(pycolmap, models: dict, images: ImageSet, db_path: Path, cfg: ReconConfig,
                  use_priors: bool) -> tuple[dict, list]:
    """Models that share registered images merged into one (see ``recon/merge.py``), before any alignment
    to the priors: the shared images place the parts relative to each other far better than the priors'
    drift allows. Returns the models (by new index) and the merge reports."""
    from swarmscan.recon.merge import load_verified_matches, merge_models

    if len(models) < 2 or not cfg.mapping.merge.enabled:
        return models, []
    priors = []
    if use_priors:
        with pycolmap.Database.open(db_path) as db:
            priors = list(db.read_all_pose_priors())
    merged, reports = merge_models(list(models.values()), cfg.mapping.merge, priors,
                                   refine_intrinsics(images, cfg), cfg.num_threads, load_verified_matches(db_path))
    return dict(enumerate(merged)), reports


def _kept_models(models: dict, images: ImageSet, cfg: ReconConfig, use_priors: bool) -> tuple[list, int, int]:
    """Models to keep, the number of distinct images they register, and how many of those are in models that
    agree with the priors (all of them without priors).

    Without priors only the largest model is kept (the others live in frames of their own). With priors
    every model of at least ``min_model_images`` images that aligns to the priors is kept: they all sit in
    the mission frame, so a flight split into parts (front, roof, back) still yields all its parts.
    """
    ordered = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
    if not use_priors:
        n = ordered[0].num_reg_images() if ordered else 0
        return ordered[:1], n, n
    kept, names, sound = [], set(), set()
    for rec in ordered:
        if rec.num_reg_images() < cfg.mapping.min_model_images:
            continue
        reg = {im.name for im in rec.images.values() if im.has_pose}
        if align_to_priors(rec, images, cfg):
            kept.append(rec)
            names |= reg
            sound |= reg
        elif not kept:  # the largest model is kept even if it cannot be aligned
            kept.append(rec)
            names |= reg
    return kept, len(names), len(sound)


def run_mapping(images: ImageSet, db_path: Path, model_dir: Path, cfg: ReconConfig) -> MappingResult:
    """SfM into ``model_dir`` (binary COLMAP model, the largest) and its siblings ``1``, ``2``, ... .

    The models are metric in the mission frame when priors exist. ``auto``: incremental mapping (it uses
    the position priors inside bundle adjustment); when it leaves images out (it splits where few points
    are shared, e.g. round a building corner) the global mapper, which sees all pairs at once, is tried
    too and the result registering more images is kept. From ``global_min_images`` images on ``auto``
    goes straight to the global mapper (much faster on large sets).
    """
    pycolmap = import_pycolmap()
    mapper = cfg.mapping.mapper
    if mapper not in ("auto", "incremental", "global"):
        raise ReconstructionError(f"mapping: unknown mapper '{mapper}' (auto, incremental, global)")
    n = len(images.records)
    tries = [mapper] if mapper != "auto" else (["global"] if n >= cfg.mapping.global_min_images
                                                else ["incremental", "global"])
    use_priors = cfg.mapping.use_pose_priors and images.has_poses
    sparse = model_dir.parent
    tmp = Path(tempfile.mkdtemp(prefix=".mapping.", dir=sparse))
    try:
        best, best_key, used, n_models, best_merges = None, (0, 0), "", 0, []
        for k, m in enumerate(tries):
            models = _map_once(pycolmap, m, images, db_path, tmp / f"{k}_{m}", cfg)
            if not models:
                log.warning("mapping (%s): no model could be initialised", m)
                continue
            n_mapped = len(models)
            models, merges = _merge_shared(pycolmap, models, images, db_path, cfg, use_priors)
            kept, n_reg, n_sound = _kept_models(models, images, cfg, use_priors)
            log.info("mapping (%s): %d model(s), %d after merging, %d kept, %d/%d images registered, %d in models "
                     "that agree with the priors", m, n_mapped, len(models), len(kept), n_reg, n, n_sound)
            # a model that disagrees with the flight is worth less than a smaller one that agrees
            if best is None or (n_sound, n_reg) > best_key:
                best, best_key, used, n_models, best_merges = kept, (n_sound, n_reg), m, n_mapped, merges
            if best_key[0] >= cfg.mapping.fallback_below_fraction * n:
                break
        if not best:
            raise ReconstructionError("mapping: no model could be initialised (too few matches between images; "
                                      "they may not overlap)")
        best_n = best_key[1]
        frac = best_n / max(1, n)
        if frac < cfg.mapping.min_registered_fraction:
            raise ReconstructionError(f"mapping: only {best_n} of {n} images registered ({frac:.0%}); the images do "
                                      f"not overlap enough")
        final_ba = _final_bundle_adjustment(best, images, cfg, use_priors) if cfg.mapping.final_ba else []
        staged = []
        for k, rec in enumerate(best):
            d = tmp / f"kept_{k}"
            d.mkdir()
            rec.write_binary(str(d))
            staged.append(d)
        for old in model_dirs(sparse):
            shutil.rmtree(old)
        for k, d in enumerate(staged):
            d.rename(sparse / str(k))
        res = MappingResult(n, best_n, int(sum(r.num_points3D() for r in best)), n_models, use_priors,
                            float(best[0].compute_mean_reprojection_error()), used, len(best),
                            best[0].num_reg_images(), best_key[0], [r.to_dict() for r in best_merges], final_ba)
        log.info("mapping: %d/%d images registered in %d model(s) (%s), %d points, reprojection %.2f px", best_n, n,
                 len(best), used, res.num_points, res.mean_reproj_error_px)
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _final_bundle_adjustment(models: list, images: ImageSet, cfg: ReconConfig, use_priors: bool) -> list[dict]:
    """Each kept model adjusted to convergence (``recon/bundle.py`` says why), then placed again by its
    similarity to the priors: the adjustment holds three points' gauge, not the mission frame. A model that
    does not fit its priors after the adjustment is put back as it was: the adjustment must not leave a model
    worse than the mapper did (exhaustive matching on the small scenario gives a model resting on false matches
    across the repetitive facades, 39 % out of scale, which the adjustment pulled a little further). Returns
    the adjustments' reports (``reverted`` set for those put back)."""
    pycolmap = import_pycolmap()
    m = cfg.mapping
    reports = []
    for k, rec in enumerate(models):
        before = pycolmap.Reconstruction(rec) if use_priors else None
        report = bundle_adjust(rec, [], refine_intrinsics(images, cfg), cfg.num_threads,
                               m.final_ba_loss_scale_px, m.final_ba_max_iterations,
                               m.final_ba_function_tolerance).to_dict()
        report["reverted"] = False
        if use_priors and not align_to_priors(rec, images, cfg):
            log.warning("mapping: after the final adjustment a model of %d images no longer fits its priors: "
                        "kept as it was before it", rec.num_reg_images())
            models[k] = before
            report["reverted"] = True
        reports.append(report)
    return reports


def align_to_priors(rec, images: ImageSet, cfg: ReconConfig) -> bool:
    """Similarity-align the model to the prior camera positions; True if applied.

    A robust start (LO-RANSAC on the positions), then the similarity refined with each prior weighted by its
    own uncertainty (1/sigma^2, priors farther than 3 sigma left out): a flight's poses are good near its start
    and drift later, so the start's images place and scale the model and the drifted ones only take part.
    The model is rejected as broken when its cameras stay, in the median, more than
    ``max_alignment_residual_sigmas`` of their own priors' sigmas away.
    """
    pycolmap = import_pycolmap()
    by_name = images.by_name()
    names, locs, stds = [], [], []
    for im in rec.images.values():
        r = by_name.get(im.name)
        if r is not None and r.T_world_cam_prior is not None and im.has_pose:
            names.append(im.name)
            locs.append(r.T_world_cam_prior.t)
            stds.append(prior_std_m(r.pos_std_m, cfg))
    if len(names) < 3:
        log.warning("mapping: only %d registered images have priors; model left in its own frame", len(names))
        return False
    locs_a, std_a = np.asarray(locs, float), np.asarray(stds, float)
    ransac = pycolmap.RANSACOptions()
    ransac.max_error = max(3.0 * float(np.median(std_a)), 0.05)
    sim = pycolmap.align_reconstruction_to_locations(rec, names, locs_a, 3, ransac)
    if sim is None:
        log.warning("mapping: alignment to the pose priors failed; model left as mapped")
        return False
    rec.transform(sim)
    by_im = {im.name: im for im in rec.images.values()}
    centres = np.array([by_im[n].projection_center() for n in names])
    scale = float(sim.scale)
    for _ in range(3):
        inl = np.linalg.norm(centres - locs_a, axis=1) <= 3.0 * std_a
        if np.count_nonzero(inl) < 3:
            break
        s, R, t = umeyama(centres[inl], locs_a[inl], weights=1.0 / std_a[inl] ** 2)
        rec.transform(pycolmap.Sim3d(s, pycolmap.Rotation3d(R), t))
        centres = s * centres @ R.T + t
        scale *= s
    z = np.linalg.norm(centres - locs_a, axis=1) / std_a
    z_med, far = float(np.median(z)), float(np.mean(z > 3.0))
    limit = cfg.mapping.max_alignment_residual_sigmas
    if z_med > limit or far > cfg.mapping.max_far_from_prior_fraction:
        log.warning("mapping: a model of %d images stays %.1f sigma (median; %.2f m) from its priors after "
                    "alignment, %.0f %% of them beyond 3 sigma (limits %.1f, %.0f %%): rejected as broken",
                    len(names), z_med, float(np.median(z * std_a)), 100 * far, limit,
                    100 * cfg.mapping.max_far_from_prior_fraction)
        return False
    log.info("mapping: aligned to %d prior positions (scale change %.4f, median residual %.2f m = %.2f sigma)",
             len(names), scale, float(np.median(z * std_a)), z_med)
    return True


def export_model(sparse_dir: Path, text_dir: Path, ply_path: Path) -> None:
    """COLMAP text models (``text``, ``text_1``, ...: what Meshroom/OpenMVS converters read) and all sparse
    points as one PLY."""
    from swarmscan.recon.ply import write_points_ply

    pycolmap = import_pycolmap()
    xyz, rgb = [], []
    mdirs = model_dirs(sparse_dir)
    # A rerun with fewer models (e.g. two merged into one) must not leave the old ``text_k`` behind.
    for stale in text_dir.parent.glob(f"{text_dir.name}_*"):
        suffix = stale.name[len(text_dir.name) + 1:]
        if stale.is_dir() and suffix.isdigit() and int(suffix) >= len(mdirs):
            shutil.rmtree(stale)
    for k, mdir in enumerate(mdirs):
        rec = pycolmap.Reconstruction(str(mdir))
        out = text_dir if k == 0 else text_dir.with_name(f"{text_dir.name}_{k}")
        tmp = Path(tempfile.mkdtemp(prefix=".text.", dir=out.parent))
        try:
            rec.write_text(str(tmp))
            if out.exists():
                shutil.rmtree(out)
            tmp.rename(out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        for p in rec.points3D.values():
            xyz.append(p.xyz)
            rgb.append(p.color)
    if not xyz:
        raise ReconstructionError("export: the sparse models have no 3D points")
    write_points_ply(ply_path, np.asarray(xyz), np.asarray(rgb, np.uint8))


def load_model_poses(sparse_dir: Path) -> dict[str, Pose]:
    """Registered images' T_world_cam over all models of a sparse folder (or one model folder), by name."""
    pycolmap = import_pycolmap()
    sparse_dir = Path(sparse_dir)
    dirs = [sparse_dir] if (sparse_dir / "images.bin").exists() else model_dirs(sparse_dir)
    out: dict[str, Pose] = {}
    for mdir in dirs:
        rec = pycolmap.Reconstruction(str(mdir))
        for im in rec.images.values():
            if im.has_pose and im.name not in out:
                m = im.cam_from_world().matrix()
                out[im.name] = Pose(m[:, :3], m[:, 3]).inverse()
    return out
