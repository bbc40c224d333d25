"""Registering a reconstruction to the truth for evaluation, the Tanks and Temples way.

Tanks and Temples first aligns a reconstruction to the ground truth by its camera trajectory (a similarity), then
refines that alignment by ICP of the reconstructed surface against the true one with shrinking inlier distances.
The cameras alone are the wrong thing to fit for a surface metric: they fly 5 m in front of the walls, so a model
whose SfM chain bent slightly (front -> roof -> back) is fitted where its cameras are, not where its surface is,
and completeness at a few centimetres then measures the compromise of the cameras. The refinement stays one
similarity for the whole model: it cannot take a bend out, only place the model as well as one transform can.

Used by the evaluation only: the true mesh never reaches the reconstruction.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from swarmscan.geometry import Sim3, umeyama

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class IcpConfig:
    """The refinement's schedule."""

    thresholds_m: tuple[float, ...] = (0.20, 0.10, 0.05)
    """Inlier distances of the successive rounds, metres: coarse first so a model off by the cameras' fit is
    pulled in, then tight so stray points (ground, neighbours, noise) do not take part."""
    iterations: int = 15
    """At most this many iterations per round."""
    max_points: int = 20000
    """The reconstructed points are subsampled to this many."""
    with_scale: bool = True
    """Refine the scale too (the camera fit's scale is also a compromise of the bend)."""
    min_inliers: int = 200
    """A round with fewer inliers than this stops the refinement (the alignment stays as it was)."""
    converged_m: float = 1e-4
    """An iteration that moves no inlier point by more than this (median) ends its round, metres."""
    seed: int = 0
    """Random seed of the subsampling."""


def icp_to_mesh(points: np.ndarray, mesh, config: IcpConfig | None = None) -> tuple[Sim3, dict]:
    """Similarity that best lays ``points`` (N, 3) (already roughly aligned) onto the surface of ``mesh``.

    Point-to-point ICP against each point's closest point on the mesh (exact foot points, so a plane pulls
    along its normal only), inliers within the round's threshold, Umeyama for the update
    (``trimesh.registration.icp`` has no inlier distance: the ground and the neighbours' points left in the
    crop would pull it). Returns the refinement (to apply after the rough alignment) and what it did."""
    import trimesh

    c = config or IcpConfig()
    pts = np.asarray(points, float)
    if len(pts) > c.max_points:
        pts = pts[np.random.default_rng(c.seed).choice(len(pts), c.max_points, replace=False)]
    T = Sim3.identity()
    info: dict = {"rounds": []}
    for thr in c.thresholds_m:
        n_it, n_in = 0, 0
        for n_it in range(1, c.iterations + 1):
            cur = T.apply(pts)
            foot, dist, _ = trimesh.proximity.closest_point(mesh, cur)
            inl = dist <= thr
            n_in = int(inl.sum())
            if n_in < c.min_inliers:
                log.warning("ICP refinement: %d points within %.2f m of the truth, fewer than %d; stopped",
                            n_in, thr, c.min_inliers)
                info["stopped"] = f"{n_in} inliers at {thr} m"
                info["rounds"].append({"threshold_m": thr, "iterations": n_it, "inliers": n_in})
                return T, _summary(T, pts, info)
            step = Sim3(*umeyama(cur[inl], foot[inl], with_scale=c.with_scale))
            T = step.after(T)
            moved = np.linalg.norm(step.apply(cur[inl]) - cur[inl], axis=1)
            if float(np.median(moved)) < c.converged_m:
                break
        info["rounds"].append({"threshold_m": thr, "iterations": n_it, "inliers": n_in,
                               "inlier_fraction": n_in / max(1, len(pts))})
    return T, _summary(T, pts, info)


def _summary(T: Sim3, pts: np.ndarray, info: dict) -> dict:
    moved = np.linalg.norm(T.apply(pts) - pts, axis=1) if len(pts) else np.zeros(1)
    info.update({"rotation_deg": T.rotation_deg(), "scale_change": float(T.scale - 1.0),
                 "moved_median_m": float(np.median(moved)), "moved_max_m": float(np.max(moved))})
    return info
