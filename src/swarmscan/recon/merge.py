"""Merging SfM models that share images (COLMAP's model-merger idea, built from pycolmap's primitives).

Why: when mapping splits a flight into several models, placing each model on its own by a similarity to
its images' pose priors misplaces the parts relative to each other by the priors' drift (15-25 cm on a
simulated flight), although each part is accurate to about a centimetre. Images registered in two models
tie the models together far more precisely than the priors do: the similarity between the two models is
estimated from what they share (the tracks seen in the shared images, and the shared cameras themselves),
the models are merged into one, the merged model is bundle-adjusted (with the pose priors), and only then
is it placed in the mission frame, by one similarity for all of it.

pycolmap 4.2 exposes no model merger (``Reconstruction.merge`` / ``model_merger`` are C++/CLI only), but it
exposes the pieces: ``estimate_sim3d_robust`` (LO-RANSAC), ``estimate_sim3d``, ``Reconstruction.transform``,
``add_image_with_trivial_frame``, ``add_point3D`` / ``merge_points3D`` and the pose-prior bundle adjuster.
Models of one mapping run come from one database, so an image has the same id and keypoints in every model.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from swarmscan.errors import ReconstructionError
from swarmscan.recon.bundle import bundle_adjust
from swarmscan.recon.config import MergeConfig

log = logging.getLogger(__name__)


@dataclass
class MergeReport:
    """What one merge of a model into another did, and how well the two agreed."""

    target_images: int
    """Registered images of the model merged into (before the merge)."""
    source_images: int
    """Registered images of the model merged in."""
    shared_images: list[str]
    """Names of the images registered in both models."""
    common_points: int
    """3D points of the source model observed (through a shared image) by a 3D point of the target."""
    inliers: int
    """Correspondences (common points and shared camera centres) consistent with the similarity."""
    method: str
    """``tracks`` (robust similarity of common points and shared camera centres) or ``cameras`` (the shared
    cameras' full poses alone, when too few common points)."""
    scale: float
    """Scale of the similarity target-from-source."""
    camera_residuals_m: list[float]
    """Distance of each shared camera centre of the source, mapped by the similarity, to the target's, in the
    target's units (metres with priors)."""
    camera_residuals_deg: list[float]
    """Rotation angle between each shared camera's orientation in the two models after the similarity."""
    bridged_images: list[str] = field(default_factory=list)
    """Images of either model registered into the other by their verified matches to its 3D points (PnP), when
    the models shared too few registered images: they are among the shared images above."""
    merged_points: int = 0
    """Source points fused with an existing target point (the rest were added as new points)."""
    ba_reprojection_px: float = float("nan")
    """Mean reprojection error of the merged model after its bundle adjustment."""
    ba_prior_residual_m: float = float("nan")
    """Median distance of the merged model's camera centres to their priors after the bundle adjustment
    (before the final similarity placing the model in the mission frame), nan without priors."""

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class _Correspondences:
    src: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(N, 3) source-model points."""
    tgt: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(N, 3) target-model points."""


def shared_image_ids(tgt, src) -> list[int]:
    """Ids of images registered in both models (same database, so same id and same name)."""
    ids = []
    for tid, sid in tgt.find_common_reg_image_ids(src):
        if tid != sid:  # pragma: no cover - models of one database always agree
            raise ReconstructionError(f"merge: image {tgt.images[tid].name} has ids {tid} and {sid} in two models "
                                      f"of one database")
        ids.append(int(tid))
    return ids


def _common_points(tgt, src, shared: list[int]) -> _Correspondences:
    """3D points of both models observed by the same keypoint of a shared image."""
    pairs: dict[int, int] = {}
    for iid in shared:
        ti, si = tgt.images[iid], src.images[iid]
        for idx, p2 in enumerate(si.points2D):
            if not p2.has_point3D():
                continue
            q2 = ti.points2D[idx]
            if q2.has_point3D():
                pairs.setdefault(int(p2.point3D_id), int(q2.point3D_id))
    if not pairs:
        return _Correspondences()
    s = np.array([src.points3D[k].xyz for k in pairs])
    t = np.array([tgt.points3D[v].xyz for v in pairs.values()])
    return _Correspondences(s, t)


def _median_depth(rec) -> float:
    """Median camera-to-point distance: the model's own length unit for tolerances."""
    d = []
    for im in rec.images.values():
        if not im.has_pose:
            continue
        c = im.projection_center()
        ids = [p.point3D_id for p in im.points2D if p.has_point3D()]
        if ids:
            xyz = np.array([rec.points3D[i].xyz for i in ids[::10]])
            d.append(np.median(np.linalg.norm(xyz - c, axis=1)))
    return float(np.median(d)) if d else 1.0


def _camera_axes_correspondences(tgt, src, shared: list[int], depth: float) -> _Correspondences | None:
    """Each shared camera's centre and three points along its axes, in both models.

    Two cameras with full poses determine a similarity: the scale from the distance between their centres,
    the rotation from their orientations. Points one scene depth along each camera axis (that depth scaled
    into the source model by the centres' scale) encode the orientation for ``estimate_sim3d``.
    """
    cs = np.array([src.images[i].projection_center() for i in shared])
    ct = np.array([tgt.images[i].projection_center() for i in shared])
    ds, dt = np.linalg.norm(cs - cs.mean(0), axis=1).sum(), np.linalg.norm(ct - ct.mean(0), axis=1).sum()
    if len(shared) < 2 or ds < 1e-9 or dt < 1e-9:
        return None
    scale = dt / ds
    s_pts, t_pts = [], []
    for k, i in enumerate(shared):
        Rs = src.images[i].cam_from_world().rotation.matrix()
        Rt = tgt.images[i].cam_from_world().rotation.matrix()
        s_pts.append(cs[k])
        t_pts.append(ct[k])
        for axis in range(3):
            s_pts.append(cs[k] + depth / scale * Rs[axis])
            t_pts.append(ct[k] + depth * Rt[axis])
    return _Correspondences(np.array(s_pts), np.array(t_pts))


def _camera_residuals(tgt, src, shared: list[int], sim) -> tuple[list[float], list[float]]:
    """Shared cameras after the similarity: centre distances (target units) and rotation angles (degrees)."""
    R_sim = sim.rotation.matrix()
    pos, ang = [], []
    for i in shared:
        c = sim.matrix() @ np.append(src.images[i].projection_center(), 1.0)
        pos.append(float(np.linalg.norm(c - tgt.images[i].projection_center())))
        # cam_from_tgt = cam_from_src * src_from_tgt: rotation R_src R_sim^T
        Rs = src.images[i].cam_from_world().rotation.matrix() @ R_sim.T
        Rt = tgt.images[i].cam_from_world().rotation.matrix()
        ang.append(float(np.degrees(Rotation.from_matrix(Rs @ Rt.T).magnitude())))
    return pos, ang


def _disputed(rep: MergeReport, depth: float, cfg: MergeConfig) -> list[bool]:
    """Per shared image of ``rep``: do the two models disagree about it (its camera farther from its twin after
    the similarity than ``max_camera_residual_depth_ratio`` of the scene depth, or turned more than
    ``max_camera_residual_deg``)?"""
    return [p > cfg.max_camera_residual_depth_ratio * depth or a > cfg.max_camera_residual_deg
            for p, a in zip(rep.camera_residuals_m, rep.camera_residuals_deg, strict=True)]


def estimate_similarity(tgt, src, cfg: MergeConfig):
    """Similarity target-from-source from what the models share, with its report; None when they share too
    little or do not agree (then they stay apart)."""
    import pycolmap

    shared = shared_image_ids(tgt, src)
    if len(shared) < cfg.min_shared_images:
        return None, None
    depth = _median_depth(tgt)
    common = _common_points(tgt, src, shared)
    tol = cfg.max_error_depth_ratio * depth
    sim, inliers, method = None, 0, ""
    if len(common.src) >= cfg.min_common_points:
        cs = np.array([src.images[i].projection_center() for i in shared])
        ct = np.array([tgt.images[i].projection_center() for i in shared])
        ransac = pycolmap.RANSACOptions()
        ransac.max_error = tol
        ransac.random_seed = 0
        res = pycolmap.estimate_sim3d_robust(np.vstack([common.src, cs]), np.vstack([common.tgt, ct]), ransac)
        if res is not None:
            sim, inliers, method = res["tgt_from_src"], int(res["num_inliers"]), "tracks"
    if sim is None:
        axes = _camera_axes_correspondences(tgt, src, shared, depth)
        if axes is not None:
            sim = pycolmap.estimate_sim3d(axes.src, axes.tgt)
            inliers, method = len(shared), "cameras"
    if sim is None:
        log.info("merge: models of %d and %d images share %d image(s) but no similarity could be estimated; "
                 "kept apart", tgt.num_reg_images(), src.num_reg_images(), len(shared))
        return None, None
    pos, ang = _camera_residuals(tgt, src, shared, sim)
    report = MergeReport(tgt.num_reg_images(), src.num_reg_images(), [tgt.images[i].name for i in shared],
                         len(common.src), inliers, method, float(sim.scale), pos, ang)
    if method == "tracks" and inliers < cfg.min_common_points:
        log.warning("merge: only %d of %d correspondences agree on a similarity; models kept apart", inliers,
                    len(common.src) + len(shared))
        return None, report
    if any(_disputed(report, depth, cfg)):
        log.warning("merge: the shared cameras disagree after the similarity (worst %.3f m, %.2f deg; limits "
                    "%.3f m, %.2f deg); models kept apart", max(pos), max(ang),
                    cfg.max_camera_residual_depth_ratio * depth, cfg.max_camera_residual_deg)
        return None, report
    return sim, report


def load_verified_matches(db_path, min_inliers: int = 15) -> dict[tuple[int, int], np.ndarray]:
    """The database's geometrically verified matches: {(image_id1, image_id2): (M, 2) keypoint indices}."""
    import pycolmap

    with pycolmap.Database.open(db_path) as db:
        ids, geoms = db.read_two_view_geometries()
    out = {}
    for pid, g in zip(ids, geoms, strict=True):
        m = np.asarray(g.inlier_matches, np.int64).reshape(-1, 2)
        if len(m) >= min_inliers:
            out[tuple(int(v) for v in pycolmap.pair_id_to_image_pair(pid))] = m
    return out


def _pnp_links(tgt, src, iid: int, tgt_reg: set[int], matches: dict[tuple[int, int], np.ndarray]) -> dict[int, int]:
    """Keypoints of image ``iid`` (registered in ``src``) whose verified matches to a registered image of ``tgt``
    observe one of ``tgt``'s 3D points: {keypoint: 3D point of tgt}, one keypoint per 3D point."""
    corr: dict[int, int] = {}
    used: set[int] = set()
    for (a, b), m in matches.items():
        if a == iid and b in tgt_reg:
            ks, kt, j = m[:, 0], m[:, 1], b
        elif b == iid and a in tgt_reg:
            ks, kt, j = m[:, 1], m[:, 0], a
        else:
            continue
        pts2 = tgt.images[j].points2D
        for k_s, k_t in zip(ks, kt, strict=True):
            q = pts2[int(k_t)]
            if q.has_point3D() and int(k_s) not in corr and int(q.point3D_id) not in used:
                corr[int(k_s)] = int(q.point3D_id)
                used.add(int(q.point3D_id))
    return corr


def bridge_images(tgt, src, matches: dict[tuple[int, int], np.ndarray], cfg: MergeConfig,
                  min_images: int | None = None):
    """``tgt`` extended by the images of ``src`` whose verified matches reach enough of ``tgt``'s 3D points,
    each registered by robust PnP (``estimate_and_refine_absolute_pose``) and linked to those points; None when
    fewer than ``min_images`` (default ``min_shared_images``) such images. Why: models of one flight that share
    no registered image may still see the same wall; these images become the shared images the similarity is
    estimated from."""
    import pycolmap

    need = cfg.min_shared_images if min_images is None else min_images
    tgt_reg = set(int(i) for i in tgt.reg_image_ids())
    found = []
    for iid in src.reg_image_ids():
        iid = int(iid)
        if iid in tgt_reg or tgt.exists_image(iid):  # unregistered there: dropped as disputed, not to come back
            continue
        corr = _pnp_links(tgt, src, iid, tgt_reg, matches)
        if len(corr) < cfg.min_bridge_matches:
            continue
        im = src.images[iid]
        keys = np.array(list(corr))
        xy = np.array([im.points2D[int(k)].xy for k in keys], float)
        xyz = np.array([tgt.points3D[corr[int(k)]].xyz for k in keys], float)
        cam = tgt.cameras[im.camera_id] if tgt.exists_camera(im.camera_id) else src.cameras[im.camera_id]
        res = pycolmap.estimate_and_refine_absolute_pose(xy, xyz, cam)
        if res is None or int(res["num_inliers"]) < cfg.min_bridge_matches:
            continue
        log.debug("merge: %s registers into the other model with %d of %d PnP inliers", im.name,
                  int(res["num_inliers"]), len(corr))
        found.append((iid, res["cam_from_world"], [(int(k), corr[int(k)]) for k, ok in
                                                   zip(keys, res["inlier_mask"], strict=True) if ok]))
    if not found or len(found) < need:
        return None, []
    ext = pycolmap.Reconstruction(tgt)
    for iid, pose, links in found:
        im = src.images[iid]
        if not ext.exists_camera(im.camera_id):
            ext.add_camera_with_trivial_rig(src.cameras[im.camera_id])
        kp = np.array([p.xy for p in im.points2D], float).reshape(-1, 2)
        ext.add_image_with_trivial_frame(pycolmap.Image(name=im.name, keypoints=kp, camera_id=im.camera_id,
                                                        image_id=iid), pose)
        for k, pid in links:
            ext.add_observation(pid, pycolmap.TrackElement(iid, k))
    return ext, [src.images[i].name for i, _, _ in found]


def merge_into(tgt, src, sim, point_merge_dist: float):
    """A new model: ``tgt`` with ``src`` (mapped by ``sim``) added; points seen by the same keypoint of a shared
    image are fused when they lie within ``point_merge_dist`` (else the source track keeps only the new
    observations). Returns (model, number of fused points)."""
    import pycolmap

    merged = pycolmap.Reconstruction(tgt)
    moved = pycolmap.Reconstruction(src)
    moved.transform(sim)
    for cid, cam in moved.cameras.items():
        if not merged.exists_camera(cid):
            merged.add_camera_with_trivial_rig(cam)
    for iid, im in moved.images.items():
        if not im.has_pose or (merged.exists_image(iid) and merged.images[iid].has_pose):
            continue
        if merged.exists_image(iid):  # dropped from the target as disputed: the source's registration stands
            fid = merged.images[iid].frame_id
            merged.frame(fid).rig_from_world = im.cam_from_world()
            merged.register_frame(fid)
            continue
        if im.frame_id != iid:  # pragma: no cover - single-camera rigs: frame id = image id
            raise ReconstructionError(f"merge: image {im.name} is not in a trivial frame; rigs are not merged")
        kp = np.array([p.xy for p in im.points2D], float).reshape(-1, 2)
        new = pycolmap.Image(name=im.name, keypoints=kp, camera_id=im.camera_id, image_id=iid)
        merged.add_image_with_trivial_frame(new, im.cam_from_world())
    n_fused = 0
    for p in moved.points3D.values():
        fresh, existing = [], []
        for el in p.track.elements:
            q = merged.images[el.image_id].points2D[el.point2D_idx]
            if q.has_point3D():
                existing.append(int(q.point3D_id))
            else:
                fresh.append(pycolmap.TrackElement(el.image_id, el.point2D_idx))
        close = [e for e in dict.fromkeys(existing)
                 if np.linalg.norm(merged.points3D[e].xyz - p.xyz) <= point_merge_dist]
        if not fresh or (len(fresh) < 2 and not close):
            continue  # nothing new, or a single observation that cannot stand as a track of its own
        pid = merged.add_point3D(p.xyz, pycolmap.Track(fresh), p.color)
        for e in close:
            if merged.exists_point3D(e) and e != pid:
                pid = merged.merge_points3D(pid, e)
                n_fused += 1
    return merged, n_fused


def loosened_priors(pose_priors: list, std_factor: float) -> list:
    """Copies of the position priors with their standard deviations multiplied by ``std_factor``."""
    import pycolmap

    if std_factor == 1.0:
        return list(pose_priors)
    out = []
    for p in pose_priors:
        q = pycolmap.PosePrior(position=np.asarray(p.position, float),
                               position_covariance=np.asarray(p.position_covariance, float) * std_factor ** 2,
                               coordinate_system=p.coordinate_system)
        q.corr_data_id = p.corr_data_id
        out.append(q)
    return out


def _prior_residual(rec, pose_priors: list) -> float:
    by_data = {}
    for p in pose_priors:
        by_data[p.corr_data_id] = np.asarray(p.position, float)
    d = [np.linalg.norm(im.projection_center() - by_data[im.data_id]) for im in rec.images.values()
         if im.has_pose and im.data_id in by_data]
    return float(np.median(d)) if d else float("nan")


def _bridged_pair(tgt, src, matches: dict[tuple[int, int], np.ndarray], cfg: MergeConfig):
    """Both models extended by the other's images that register into them by PnP (see ``bridge_images``):
    (tgt extended, src extended, names of the bridged images), or the models unchanged and no names when the
    images registered in both, old and bridged, are fewer than ``min_shared_images``.

    Why both ways: round a building corner the two models' 3D points are each triangulated by their own side's
    images; a corner view of the larger model may see the smaller one's points well where no image of the
    smaller one sees enough of the larger one's (on the small scenario one image bridged each way)."""
    shared = len(shared_image_ids(tgt, src))
    ext_t, into_t = bridge_images(tgt, src, matches, cfg, min_images=1)
    ext_s, into_s = bridge_images(src, tgt, matches, cfg, min_images=1)
    if shared + len(into_t) + len(into_s) < cfg.min_shared_images:
        return tgt, src, []
    return ext_t if ext_t is not None else tgt, ext_s if ext_s is not None else src, into_t + into_s


def _without_disputed(tgt, src, rep: MergeReport, cfg: MergeConfig):
    """Copies of both models, each shared image the two disagree about (``rep``'s camera residuals beyond the
    merge limits) deregistered from the model where it observes fewer 3D points (a wrong registration rests
    on few); None when the models agree about every shared image.

    Why: one wrong registration among the shared images (a side facade's corner view placed 2.3 m and 33 deg
    off in the larger model, its twin agreeing to 6 mm) kept the whole part apart, and left unplaced by the
    others it stayed where its drifted priors put it."""
    import pycolmap

    depth = _median_depth(tgt)
    bad = [name for name, off in zip(rep.shared_images, _disputed(rep, depth, cfg), strict=True) if off]
    if not bad:
        return None
    tgt2, src2 = pycolmap.Reconstruction(tgt), pycolmap.Reconstruction(src)
    t_ids = {im.name: iid for iid, im in tgt2.images.items()}
    s_ids = {im.name: iid for iid, im in src2.images.items()}
    for name in bad:
        it, js = t_ids[name], s_ids[name]
        n_t, n_s = tgt2.images[it].num_points3D, src2.images[js].num_points3D
        loser, iid = (tgt2, it) if n_t < n_s else (src2, js)
        loser.deregister_frame(loser.images[iid].frame_id)
        log.info("merge: the models disagree about %s (it sees %d and %d points in them); dropped from the %s",
                 name, n_t, n_s, "larger" if loser is tgt2 else "smaller")
    return tgt2, src2


def merge_models(models: list, cfg: MergeConfig, pose_priors: list, refine_intrinsics: bool = False,
                 num_threads: int = 1, matches: dict | None = None) -> tuple[list, list[MergeReport]]:
    """Greedily merge models that share images, largest first; returns the models (merged ones replaced by
    their union, the rest unchanged, largest first) and one report per merge.

    Models that share too few registered images are bridged through ``matches`` (the database's verified
    matches, see ``_bridged_pair``) when given. Each merge is bundle-adjusted at once, so the next merge starts from a
    consistent model.
    """
    remaining = sorted(models, key=lambda r: r.num_reg_images(), reverse=True)
    reports: list[MergeReport] = []
    if not cfg.enabled or len(remaining) < 2:
        return remaining, reports
    ba_priors = loosened_priors(pose_priors, cfg.ba_prior_std_factor)
    out = []
    while remaining:
        tgt = remaining.pop(0)
        changed = True
        while changed:
            changed = False
            for k, src in enumerate(remaining):
                base, other, bridged = tgt, src, []
                sim, rep = estimate_similarity(tgt, src, cfg)
                if sim is None and rep is not None and cfg.drop_disputed_images:
                    cleaned = _without_disputed(tgt, src, rep, cfg)
                    if cleaned is not None:
                        base, other = cleaned
                        sim, rep = estimate_similarity(base, other, cfg)
                if sim is None and rep is None and matches and cfg.min_bridge_matches > 0:
                    base, other, bridged = _bridged_pair(base, other, matches, cfg)
                    if bridged:
                        sim, rep = estimate_similarity(base, other, cfg)
                if sim is None:
                    continue
                rep.bridged_images = bridged
                tol = cfg.point_merge_depth_ratio * _median_depth(base)
                merged, rep.merged_points = merge_into(base, other, sim, tol)
                bundle_adjust(merged, ba_priors, refine_intrinsics, num_threads, cfg.ba_loss_scale_px)
                rep.ba_reprojection_px = float(merged.compute_mean_reprojection_error())
                rep.ba_prior_residual_m = _prior_residual(merged, pose_priors)
                if bridged:
                    log.info("merge: the models shared too few images; %d image(s) registered into the other model "
                             "by their matches to its points: %s", len(bridged), ", ".join(bridged))
                log.info("merge: model of %d images merged into one of %d via %d shared image(s) (%s, %d inliers "
                         "of %d common points): shared cameras %s m, %s deg after the similarity (scale %.4f); "
                         "%d points fused; after bundle adjustment %d images, reprojection %.2f px, median "
                         "distance to priors %.3f m", rep.source_images, rep.target_images, len(rep.shared_images),
                         rep.method, rep.inliers, rep.common_points,
                         ", ".join(f"{v:.3f}" for v in rep.camera_residuals_m),
                         ", ".join(f"{v:.2f}" for v in rep.camera_residuals_deg), rep.scale, rep.merged_points,
                         merged.num_reg_images(), rep.ba_reprojection_px, rep.ba_prior_residual_m)
                reports.append(rep)
                tgt = merged
                remaining.pop(k)
                changed = True
                break
        out.append(tgt)
    return sorted(out, key=lambda r: r.num_reg_images(), reverse=True), reports
