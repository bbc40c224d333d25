"""The SfM model put on the surveyed targets (ground control points) instead of only on the flight's poses.

Why: aligned to the drones' pose priors, the model sits where the flight's estimates put it — on paper-targets their
error is ~0.2-0.4 m and structured (a scale and heading error per drone between sightings), and the similarity to them
inherits what does not average out. The model itself is far better than that (its cameras 1.5 cm from the truth after
one similarity, docs/reconstruction.md). Where the run folder has a survey (``targets.json``), the markers' corners are
found in the registered images, triangulated with the model's own cameras, and a similarity from those points to their
surveyed positions puts the whole model in the world frame to about the survey's accuracy — what photogrammetry does
with ground control points.

The similarity is applied only when enough markers not on one line are triangulated and their corners fit
within ``max_residual_m``; otherwise the model stays as the priors put it, and the summary says why.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.geometry import umeyama
from swarmscan.recon.config import GeorefConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GeorefResult:
    """What one model's georeferencing found and did."""

    applied: bool
    """The similarity was applied to the model."""
    reason: str
    """Why not, if not ('' when applied)."""
    markers: int
    """Markers triangulated."""
    corners: int
    """Corners in the fit."""
    scale: float
    """Scale of the similarity (1.01: the model was 1 % small)."""
    shift_m: float
    """How far it moved the model's cameras (median), metres."""
    residual_median_m: float
    """Corners' distance to their surveyed positions after it (median), metres."""
    residual_max_m: float
    """... and the largest, metres."""


def triangulate(views: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """A point from ``views``: (normalized image point (2,), cam_from_world (3, 4)) each; linear least squares."""
    rows = []
    for xy, P in views:
        rows.append(xy[0] * P[2] - P[0])
        rows.append(xy[1] * P[2] - P[1])
    X = np.linalg.svd(np.asarray(rows))[2][-1]
    return X[:3] / X[3]


def fit_to_survey(points_model: dict[tuple[int, int], np.ndarray], corners_world: dict[int, np.ndarray],
                  cfg: GeorefConfig) -> tuple[tuple[float, np.ndarray, np.ndarray] | None, str, dict]:
    """The similarity world-from-model from triangulated corners ``(marker, corner) -> xyz``; returns it (or None),
    why not, and its figures. The corner farthest from its surveyed position, if farther than 3 times
    ``max_residual_m``, is left out and the fit repeated, until none is."""
    keys = sorted(k for k in points_model if k[0] in corners_world)
    markers = sorted({k[0] for k in keys})
    info = {"markers": len(markers), "corners": len(keys), "scale": float("nan"),
            "residual_median_m": float("nan"), "residual_max_m": float("nan")}
    if len(markers) < cfg.min_markers:
        return None, f"{len(markers)} markers triangulated (needs {cfg.min_markers})", info
    src = np.array([points_model[k] for k in keys])
    dst = np.array([corners_world[k[0]][k[1]] for k in keys])
    centres = np.array([dst[[j for j, k in enumerate(keys) if k[0] == m]].mean(axis=0) for m in markers])
    spread = np.linalg.svd(centres - centres.mean(axis=0), compute_uv=False)
    if len(spread) < 2 or spread[1] < 0.05 * max(spread[0], 1e-9):
        return None, "the triangulated markers lie on one line", info
    keep = np.ones(len(keys), bool)
    while True:  # the worst corner beyond 3 x max_residual_m left out, one at a time (a plate moved, a mismatch)
        s, R, t = umeyama(src[keep], dst[keep])
        res = np.linalg.norm(s * src @ R.T + t - dst, axis=1)
        worst = int(np.argmax(np.where(keep, res, -1.0)))
        if res[worst] <= 3.0 * cfg.max_residual_m or keep.sum() <= 3 * cfg.min_markers:
            break
        keep[worst] = False
    info.update({"corners": int(keep.sum()), "scale": float(s), "residual_median_m": float(np.median(res[keep]))
                 if keep.any() else float("nan"), "residual_max_m": float(res[keep].max()) if keep.any() else
                 float("nan")})
    if not keep.any() or info["residual_median_m"] > cfg.max_residual_m:
        return None, f"corners {info['residual_median_m']:.3f} m (median) from the survey after the fit", info
    return (s, R, t), "", info


def georeference_model(model_dir: Path, image_root: Path, survey, cfg: GeorefConfig) -> GeorefResult:
    """Find the survey's markers in a COLMAP model's registered images, triangulate them, and apply the similarity
    to the model (written back in place) when it is trustworthy."""
    import cv2

    from swarmscan.perception.targets import TargetConfig, detect_markers
    from swarmscan.recon.sfm import import_pycolmap

    pycolmap = import_pycolmap()
    rec = pycolmap.Reconstruction(str(model_dir))
    min_side_px = TargetConfig().min_side_px
    seen: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray, np.ndarray, str]]] = {}  # (xy, P, px, image)
    for im in rec.images.values():
        if not im.has_pose:
            continue
        gray = cv2.imread(str(Path(image_root) / im.name), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            continue
        found = detect_markers(gray, survey, min_side_px)
        if not found:
            continue
        cam = rec.cameras[im.camera_id]
        P = im.cam_from_world().matrix()
        for i, px in found.items():
            xy = np.asarray(cam.cam_from_img(px.astype(np.float64)), float).reshape(4, 2)
            for c in range(4):
                seen.setdefault((i, c), []).append((xy[c], P, px[c], im.name))
    by_name = {im.name: im for im in rec.images.values()}
    points: dict[tuple[int, int], np.ndarray] = {}
    for key, views in seen.items():
        if len({v[3] for v in views}) < cfg.min_views:
            continue
        X = triangulate([(xy, P) for xy, P, _, _ in views])
        ok = True
        for _, P, px_seen, name in views:
            pc = P[:, :3] @ X + P[:, 3]
            if pc[2] <= 0:
                ok = False
                break
            px = np.asarray(rec.cameras[by_name[name].camera_id].img_from_cam(pc[None] / pc[2]), float).reshape(-1)
            if np.linalg.norm(px[:2] - px_seen) > cfg.max_reprojection_px:
                ok = False
                break
        if ok:
            points[key] = X
    corners = {int(i): np.asarray(c, float) for i, c in survey.corners_m.items()}
    sim, reason, info = fit_to_survey(points, corners, cfg)
    if sim is None:
        log.warning("georeference %s: not applied: %s", Path(model_dir).name, reason)
        return GeorefResult(False, reason, info["markers"], info["corners"], info["scale"], 0.0,
                            info["residual_median_m"], info["residual_max_m"])
    s, R, t = sim
    before = np.array([im.projection_center() for im in rec.images.values() if im.has_pose])
    rec.transform(pycolmap.Sim3d(s, pycolmap.Rotation3d(R), t))
    after = np.array([im.projection_center() for im in rec.images.values() if im.has_pose])
    _write_in_place(rec, Path(model_dir))
    shift = float(np.median(np.linalg.norm(after - before, axis=1)))
    log.info("georeference %s: on %d markers (%d corners): scale %.4f, cameras moved %.3f m (median), corners "
             "%.3f m from the survey (median; max %.3f)", Path(model_dir).name, info["markers"], info["corners"],
             s, shift, info["residual_median_m"], info["residual_max_m"])
    return GeorefResult(True, "", info["markers"], info["corners"], float(s), shift, info["residual_median_m"],
                        info["residual_max_m"])


def _write_in_place(rec, model_dir: Path) -> None:
    """Replace the model folder's files so that it holds either the old model or the new one, never half."""
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix=".georef.", dir=model_dir.parent))
    try:
        rec.write_binary(str(tmp))
        old = model_dir.with_name(model_dir.name + ".old")
        shutil.rmtree(old, ignore_errors=True)
        model_dir.rename(old)
        tmp.rename(model_dir)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
