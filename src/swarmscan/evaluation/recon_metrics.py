"""Reconstruction quality against the simulator's ground truth (Tanks and Temples style).

* registration: fraction of stored images in the SfM model;
* camera positions: error of the SfM camera centres against the true ones, in the mission frame as
  reconstructed and after a similarity alignment (whose scale tells the metric scale error);
* accuracy: distances from reconstructed points to the true mesh (median, 90th percentile);
* completeness at tau: fraction of the true facade and roof surface (sampled; bottom faces, ground and the
  faces buried in other parts excluded) that has a reconstructed point within tau; precision at tau and the
  F-score;
* the same for the trimmed mesh (``model.ply``, what a user gets), judged by area-uniform samples of its
  surface: stereo leaves holes where a facade has no texture (glass), the mesh closes the small ones;
* completeness_seen at tau: the same, restricted to the true surface that at least ``min_seen_views``
  registered cameras saw (true poses, occlusion by the true mesh): what stereo could have reconstructed at
  all. It tells the dense algorithm's losses apart from a flight plan that never looked at a facade; the
  all-surface figures above stay the honest headline.

With ``align``, the dense cloud is also judged after one similarity of all cameras to the truth
(``dense_aligned``) and, when the flight was reconstructed as several SfM models, after aligning each model
on its own by its cameras (``dense_aligned_per_model``): a diagnostic of the dense stereo alone, free of how
the models were placed relative to each other; not a figure of what the system delivers. ``dense_refined`` and
``mesh_refined`` are judged after that one similarity is refined by ICP of the dense cloud onto the true surface,
as Tanks and Temples do (``evaluation/registration.py``): still one transform for the whole model.

Only points inside the building's box (grown by ``crop_margin_m``, higher than ``ground_clearance_m``) are
judged: the true mesh is the building alone, so ground and neighbours have nothing to be compared with.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError
from swarmscan.evaluation.registration import IcpConfig, icp_to_mesh
from swarmscan.evaluation.trajectory import position_error_stats
from swarmscan.geometry import Box3, CameraIntrinsics, Pose, Sim3, umeyama
from swarmscan.run_folder import RunFolder

log = logging.getLogger(__name__)


@dataclass
class ReconEvalConfig:
    """Settings of the model-against-truth comparison."""

    taus_m: tuple[float, ...] = (0.02, 0.05, 0.10)
    """Distance thresholds for precision, completeness and F-score, metres."""
    max_points: int = 30000
    """Reconstructed points are subsampled to this many for point-to-mesh distances."""
    max_samples: int = 100000
    """Points sampled on the true surface for completeness."""
    crop_margin_m: float = 0.25
    """Reconstructed points farther than this outside the building box are ignored (neighbours, far ground)."""
    ground_clearance_m: float = 0.08
    """Points lower than this above the building's base are ignored (ground next to the walls)."""
    min_seen_views: int = 2
    """A true-surface sample counts as seen (for ``completeness_seen``) when this many registered cameras see it:
    stereo needs two."""
    align: bool = False
    """Also align the model to the truth (similarity from camera centres) before measuring the points."""
    icp: IcpConfig = field(default_factory=IcpConfig)
    """The refinement's schedule."""
    refine_alignment: bool = True
    """With ``align``, also judge the model after that similarity is refined by ICP of the dense cloud onto the
    true surface (``dense_refined``, ``mesh_refined``): Tanks and Temples' protocol, one similarity still."""
    seed: int = 0
    """Random seed of the subsampling."""
    mesh_sample_spacing_m: float = 0.01
    """The reconstructed mesh is judged by samples of its surface about this far apart, metres."""
    max_mesh_samples: int = 3_000_000
    """At most this many samples of the reconstructed mesh (a coarser spacing beyond)."""
    extra: dict = field(default_factory=dict)
    """Free-form notes copied into the result."""


def load_true_mesh(path: Path):
    import trimesh

    path = Path(path)
    if not path.exists():
        raise InputDataError(f"no true mesh {path}: only simulated runs can be evaluated against truth")
    return trimesh.load(path, process=False, force="mesh")


def facade_roof_faces(mesh) -> np.ndarray:
    """Boolean mask of faces that are facade or roof: not facing down, not lying on the ground."""
    n = np.asarray(mesh.face_normals)
    zmin = float(mesh.bounds[0, 2])
    tri_z = np.asarray(mesh.triangles)[:, :, 2]
    on_ground = (np.abs(n[:, 2]) > 0.9) & (tri_z.max(axis=1) <= zmin + 0.05)
    return (n[:, 2] > -0.5) & ~on_ground


def sample_surface(mesh, mask: np.ndarray, n: int, seed: int = 0, return_faces: bool = False):
    """Area-uniform samples (n, 3) on the faces in ``mask`` (and, with ``return_faces``, their face indices)."""
    tris = np.asarray(mesh.triangles)[mask]
    if len(tris) == 0:
        return (np.zeros((0, 3)), np.zeros(0, int)) if return_faces else np.zeros((0, 3))
    a = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1) / 2
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(tris), size=n, p=a / a.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    t = tris[idx]
    pts = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    return (pts, np.flatnonzero(mask)[idx]) if return_faces else pts


def buried(mesh, points: np.ndarray, normals: np.ndarray, offset_m: float = 0.01) -> np.ndarray:
    """Mask (N,) of surface points (N, 3) with outward normals (N, 3) that lie inside another solid part of the
    mesh or against it: stepping ``offset_m`` out along the normal, the first face hit faces away, i.e. is the
    inside of a closed part. The world is built of overlapping boxes (a pilaster stands
    on the facade's wall, a parapet on the roof), so the wall behind a pilaster and the roof under the parapet
    are faces of the mesh that no camera can see and no reconstruction can hold: they are not the building's
    surface (2.7 % of the small scenario's facades and roof)."""
    P = np.asarray(points, float)
    N = np.asarray(normals, float)
    out = np.zeros(len(P), bool)
    if len(P) == 0:
        return out
    locs, ir, tri = mesh.ray.intersects_location(P + offset_m * N, N, multiple_hits=False)
    if len(ir) == 0:
        return out
    facing_away = np.einsum("ij,ij->i", np.asarray(mesh.face_normals)[tri], N[ir]) > 0.0
    out[ir[facing_away]] = True
    return out


@dataclass
class TruthSamples:
    """Area-uniform samples of the building's true exterior surface (facades and roof, without the faces buried
    in other parts): what completeness is measured on."""

    points: np.ndarray
    """(N, 3) sample positions, world."""
    faces: np.ndarray
    """(N,) the true mesh's face each sample lies on."""
    normals: np.ndarray
    """(N, 3) outward unit normals."""
    area_m2: float
    """Area of that surface (the facade and roof faces' area times the share of samples not buried)."""


def truth_samples(mesh, cfg: ReconEvalConfig) -> TruthSamples:
    """The completeness samples of ``mesh``: ``cfg.max_samples`` drawn on the facade and roof faces with
    ``cfg.seed``, those buried in another part (:func:`buried`) dropped."""
    mask = facade_roof_faces(mesh)
    pts, faces = sample_surface(mesh, mask, cfg.max_samples, cfg.seed, return_faces=True)
    normals = np.asarray(mesh.face_normals)[faces]
    hidden = buried(mesh, pts, normals)
    area = float(np.asarray(mesh.area_faces)[mask].sum()) * (1.0 - float(hidden.mean()) if len(pts) else 1.0)
    return TruthSamples(pts[~hidden], faces[~hidden], normals[~hidden], area)


def seen_samples(mesh, cfg: ReconEvalConfig, poses: list[Pose], intrinsics,
                 truth: TruthSamples | None = None) -> np.ndarray:
    """Mask over the completeness samples (``truth``, default :func:`truth_samples`) of those seen by at least
    ``cfg.min_seen_views`` of the cameras ``poses`` (T_world_cam), see coverage.view_counts."""
    from swarmscan.evaluation.coverage import view_counts

    truth = truth or truth_samples(mesh, cfg)
    counts = view_counts(mesh, truth.points, truth.normals, poses, intrinsics)
    return counts >= cfg.min_seen_views


def mesh_surface_samples(path: Path, box: Box3, cfg: ReconEvalConfig, margin_m: float = 4.0) -> np.ndarray:
    """Area-uniform samples (N, 3) of a reconstructed mesh's faces near the building (``box`` grown by
    ``margin_m``, as the mesh may be misplaced by the flight's drift; the metrics crop again once placed)."""
    import trimesh

    m = trimesh.load(Path(path), process=False, force="mesh")
    if not len(m.faces):
        return np.zeros((0, 3))
    centres = np.asarray(m.triangles_center)
    near = box.contains(centres, margin_m)
    area = float(np.asarray(m.area_faces)[near].sum())
    n = int(min(cfg.max_mesh_samples, max(1.0, area / cfg.mesh_sample_spacing_m ** 2)))
    return sample_surface(m, near, n, cfg.seed) if near.any() else np.zeros((0, 3))


def building_box_of(rf: RunFolder, mesh) -> Box3:
    """The building box from mission.json when it has one, else the true mesh's bounds."""
    if rf.mission.exists():
        try:
            d = json.loads(rf.mission.read_text())
            for key in ("building_box", "true_building_box"):
                if isinstance(d.get(key), dict):
                    return Box3.from_dict(d[key])
        except (ValueError, KeyError, TypeError):
            pass
    b = mesh.bounds
    return Box3(b[0], b[1])


def crop_to_building(points: np.ndarray, box: Box3, margin_m: float, ground_clearance_m: float) -> np.ndarray:
    """Mask (N,) of points near the building: inside the grown box and above the ground layer."""
    return box.contains(points, margin_m) & (points[:, 2] >= box.min[2] + ground_clearance_m)


def point_cloud_metrics(points: np.ndarray, mesh, cfg: ReconEvalConfig, box: Box3 | None = None,
                        seen: np.ndarray | None = None, truth: TruthSamples | None = None) -> dict:
    """Accuracy, completeness, precision and F-score of a cloud (N, 3) against the true mesh.

    ``seen``: optional mask over the completeness samples (``truth``, default :func:`truth_samples`; see
    :func:`seen_samples`); adds ``completeness_seen_*`` and ``seen_fraction`` (share of the facade and roof
    surface that the cameras saw).
    """
    import trimesh
    from scipy.spatial import cKDTree

    pts = np.asarray(points, float)
    if box is not None:
        n_all = len(pts)
        pts = pts[crop_to_building(pts, box, cfg.crop_margin_m, cfg.ground_clearance_m)]
        log.info("evaluation: %d of %d points inside the building box", len(pts), n_all)
    if len(pts) == 0:
        return {"num_points": 0, "accuracy_median_m": float("nan"), "accuracy_p90_m": float("nan")}
    rng = np.random.default_rng(cfg.seed)
    sub = pts if len(pts) <= cfg.max_points else pts[rng.choice(len(pts), cfg.max_points, replace=False)]
    _, dist, _ = trimesh.proximity.closest_point(mesh, sub)
    truth = truth or truth_samples(mesh, cfg)
    samples = truth.points
    # Bounded search: samples far from every point (unseen facades) would otherwise make the query crawl.
    d_s, _ = cKDTree(pts).query(samples, k=1, distance_upper_bound=1.01 * max(cfg.taus_m))
    out = {"num_points": int(len(pts)), "accuracy_median_m": float(np.median(dist)),
           "accuracy_p90_m": float(np.percentile(dist, 90)), "accuracy_mean_m": float(np.mean(dist)),
           "surface_area_m2": truth.area_m2}
    for tau in cfg.taus_m:
        p = float(np.mean(dist <= tau))
        r = float(np.mean(d_s <= tau))
        f = 2 * p * r / (p + r) if p + r > 0 else 0.0
        cm = f"{round(tau * 100):d}cm"
        out[f"precision_{cm}"] = p
        out[f"completeness_{cm}"] = r
        out[f"fscore_{cm}"] = f
        if seen is not None:
            out[f"completeness_seen_{cm}"] = float(np.mean(d_s[seen] <= tau)) if seen.any() else float("nan")
    if seen is not None:
        out["seen_fraction"] = float(np.mean(seen))
    out["completeness_by_face"] = _completeness_by_face(d_s, truth.normals, cfg.taus_m)
    return out


def _completeness_by_face(d_s: np.ndarray, normals: np.ndarray, taus_m) -> dict:
    """Completeness per building face (``coverage.FACES``, by the sample's normal; balcony sides and window
    reveals count with the face they point like; 'other' for slanted surfaces), where the misses are."""
    from swarmscan.evaluation.coverage import FACES

    names = list(FACES)
    dots = normals @ np.array([FACES[n][0] for n in names]).T
    label = np.where(dots.max(axis=1) > 0.7, np.argmax(dots, axis=1), -1)
    out = {}
    for k, name in [(k, n) for k, n in enumerate(names)] + [(-1, "other")]:
        m = label == k
        if m.any():
            out[name] = {"samples": int(m.sum()),
                         **{f"{round(t * 100):d}cm": float(np.mean(d_s[m] <= t)) for t in taus_m}}
    return out


def camera_metrics(sfm_poses: dict[str, Pose], true_poses: dict[str, Pose]) -> dict:
    """Camera centre errors as reconstructed (mission frame) and after similarity alignment to truth."""
    names = sorted(set(sfm_poses) & set(true_poses))
    if len(names) < 3:
        return {"num_compared": len(names)}
    pe = np.array([sfm_poses[n].t for n in names])
    pg = np.array([true_poses[n].t for n in names])
    raw = position_error_stats(np.linalg.norm(pe - pg, axis=1))
    T = Sim3(*umeyama(pe, pg, with_scale=True))
    al = position_error_stats(np.linalg.norm(T.apply(pe) - pg, axis=1))
    return {"num_compared": len(names), "position_mission_frame": raw, "position_aligned": al,
            "sim3_scale": float(T.scale), "scale_error": float(abs(T.scale - 1.0)), "sim3": T.to_dict()}


def _true_poses_by_name(rf: RunFolder, manifest: dict) -> dict[str, Pose]:
    from swarmscan.sim.truth_store import TruthStore

    truth = TruthStore(rf.truth_db, readonly=True)
    try:
        by_key = truth.frame_poses()
    finally:
        truth.close()
    out = {}
    for r in manifest["images"]:
        key = (r["drone_id"], int(r["seq"]))
        if key in by_key:
            out[r["name"]] = by_key[key]
    return out


def _apply_sim3(T: dict, pts: np.ndarray) -> np.ndarray:
    return Sim3.from_dict(T).apply(pts)


def _align_per_model(pts: np.ndarray, dense_summary: Path, model_sim3: dict[str, dict], T_all: dict):
    """The dense cloud with each SfM model's points moved by that model's own similarity to truth (the dense
    summary says how many points of each model fused.ply holds, in order); None for a single model or an
    older cloud without that record. A model too small for its own alignment takes the common one."""
    if len(model_sim3) < 2 or not Path(dense_summary).exists():
        return None
    info = json.loads(Path(dense_summary).read_text())
    names, counts = info.get("models"), info.get("model_points")
    if not names or not counts or len(names) != len(counts) or sum(counts) != len(pts):
        return None
    out = np.empty((len(pts), 3))
    start = 0
    for name, n in zip(names, counts, strict=True):
        out[start:start + n] = _apply_sim3(model_sim3.get(name, T_all), pts[start:start + n])
        start += n
    return out


def evaluate_reconstruction(run_root: Path, recon_root: Path | None = None,
                            cfg: ReconEvalConfig | None = None) -> dict:
    """All reconstruction metrics of a run folder (reconstructed into ``recon_root``, default the run)."""
    from swarmscan.recon.pipeline import ReconPaths
    from swarmscan.recon.ply import read_points_ply
    from swarmscan.recon.sfm import load_model_poses

    cfg = cfg or ReconEvalConfig()
    rf = RunFolder(Path(run_root))
    paths = ReconPaths(RunFolder(Path(recon_root) if recon_root else rf.root))
    if not paths.model.exists() or not paths.manifest.exists():
        raise InputDataError(f"no reconstruction in {paths.out.root}: run 'swarmscan reconstruct {rf.root}' first")
    manifest = json.loads(paths.manifest.read_text())
    sfm_poses = load_model_poses(paths.out.sparse)
    n_images = len(manifest["images"])
    result: dict = {"images": n_images, "registered": len(sfm_poses),
                    "registered_fraction": len(sfm_poses) / max(1, n_images)}
    have_truth = rf.truth_db.exists()
    T_align = None
    model_sim3: dict[str, dict] = {}
    if have_truth:
        from swarmscan.recon.sfm import model_dirs

        true_by_name = _true_poses_by_name(rf, manifest)
        cams = camera_metrics(sfm_poses, true_by_name)
        # Each model on its own: a flight split into parts (front, roof, back) has parts that are each
        # internally accurate but offset from one another by the flight's localisation error.
        per_model = []
        for mdir in model_dirs(paths.out.sparse):
            c = camera_metrics(load_model_poses(mdir), true_by_name)
            if "sim3" in c:
                model_sim3[mdir.name] = c["sim3"]
            if "position_aligned" in c:
                per_model.append({"model": mdir.name, "images": c["num_compared"],
                                  "mission_frame_median_m": c["position_mission_frame"]["median_m"],
                                  "aligned_median_m": c["position_aligned"]["median_m"],
                                  "scale_error": c["scale_error"]})
        cams["per_model"] = per_model
        result["cameras"] = cams
        if "sim3" in cams:
            T_align = cams["sim3"]
    if not rf.true_mesh.exists():
        log.warning("no true mesh in %s: only registration and camera metrics", rf.root)
        return result
    mesh = load_true_mesh(rf.true_mesh)
    box = building_box_of(rf, mesh)
    seen = None
    truth = truth_samples(mesh, cfg)
    if have_truth:
        intr = {r["name"]: CameraIntrinsics.from_dict(r["intrinsics"]) for r in manifest["images"]}
        names = [n for n in sorted(sfm_poses) if n in true_by_name and n in intr]
        if names:
            seen = seen_samples(mesh, cfg, [true_by_name[n] for n in names], [intr[n] for n in names], truth)
    clouds = {"dense": paths.fused, "sparse": paths.sparse_ply}
    T_refined = None
    for label, ply in clouds.items():
        if not ply.exists():
            continue
        pts, _ = read_points_ply(ply)
        result[label] = point_cloud_metrics(pts, mesh, cfg, box, seen, truth)
        if cfg.align and T_align is not None and label == "dense":
            aligned = _apply_sim3(T_align, pts)
            result[f"{label}_aligned"] = point_cloud_metrics(aligned, mesh, cfg, box, seen, truth)
            per_model = _align_per_model(pts, paths.out.dense / "summary.json", model_sim3, T_align)
            if per_model is not None:
                result[f"{label}_aligned_per_model"] = point_cloud_metrics(per_model, mesh, cfg, box, seen, truth)
            if cfg.refine_alignment:
                T_refined = _refined_alignment(aligned, mesh, box, cfg, T_align, result)
                if T_refined is not None:
                    result[f"{label}_refined"] = point_cloud_metrics(T_refined.apply(pts), mesh, cfg, box, seen,
                                                                     truth)
    if paths.out.model_ply.exists():
        pts = mesh_surface_samples(paths.out.model_ply, box, cfg)
        if len(pts):
            result["mesh"] = point_cloud_metrics(pts, mesh, cfg, box, seen, truth)
            if cfg.align and T_align is not None:
                result["mesh_aligned"] = point_cloud_metrics(_apply_sim3(T_align, pts), mesh, cfg, box, seen, truth)
            if T_refined is not None:
                result["mesh_refined"] = point_cloud_metrics(T_refined.apply(pts), mesh, cfg, box, seen, truth)
    return result


def _refined_alignment(aligned: np.ndarray, mesh, box: Box3, cfg: ReconEvalConfig, T_align: dict, result: dict):
    """The cameras' similarity refined by ICP of the dense cloud (already moved by it) onto the true surface
    (Tanks and Temples' protocol, see ``evaluation/registration.py``); the composed transform, or None when the
    refinement had too little to hold on to. What it did goes to ``result["alignment_refinement"]``."""
    near = aligned[crop_to_building(aligned, box, cfg.crop_margin_m, cfg.ground_clearance_m)]
    if len(near) < cfg.icp.min_inliers:
        return None
    step, info = icp_to_mesh(near, mesh, cfg.icp)
    if "stopped" in info:
        result["alignment_refinement"] = info
        return None
    T = step.after(Sim3.from_dict(T_align))
    result["alignment_refinement"] = {**info, "sim3": T.to_dict()}
    log.info("evaluation: the cameras' alignment refined on the surface by %.3f deg, scale %+.4f, points moved "
             "%.1f cm (median)", info["rotation_deg"], info["scale_change"], info["moved_median_m"] * 100)
    return T
