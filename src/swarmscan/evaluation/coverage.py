"""Coverage of each facade: how many stored images see each cell of the true surface.

Cells of ``cell_m`` are laid on the four facades and the roof of the building box; each cell centre is
moved onto the true mesh (a ray from just outside the box face, inwards), so recesses and balconies
are where they really are. A cell is seen by an image when it projects inside the image, within range,
faces the camera, and the ray from the camera reaches it unoccluded (embree ray casting on the true
mesh). Poses may be the estimated ones (what the flight believed) or the true ones.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.geometry import Box3, CameraIntrinsics, Pose

log = logging.getLogger(__name__)

# face name -> (outward normal, u axis, v axis) with u to the right and v up as seen from outside
FACES = {
    "front (-y)": (np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "right (+x)": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "back (+y)": (np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "left (-x)": (np.array([-1.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "roof (+z)": (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
}


@dataclass
class FacadeCoverage:
    """Coverage grid of one face."""

    name: str
    """Face name, e.g. ``front (-y)``."""
    counts: np.ndarray
    """(rows, cols) number of images seeing each cell; -1 where the cell hits no building surface."""
    extent_m: tuple[float, float, float, float]
    """(u_min, u_max, v_min, v_max) of the grid in the face's own axes, metres."""

    def fraction_seen(self, min_images: int = 1) -> float:
        valid = self.counts >= 0
        return float(np.mean(self.counts[valid] >= min_images)) if valid.any() else float("nan")


def _face_grid(box: Box3, normal, u, v, cell_m: float):
    lo, hi = box.min, box.max
    centre = box.center
    size = box.size
    half_n = 0.5 * abs(normal @ size)
    plane_c = centre + normal * half_n
    su, sv = abs(u @ size), abs(v @ size)
    nu, nv = max(1, int(np.ceil(su / cell_m))), max(1, int(np.ceil(sv / cell_m)))
    us = (np.arange(nu) + 0.5) / nu * su - su / 2
    vs = (np.arange(nv) + 0.5) / nv * sv - sv / 2
    uu, vv = np.meshgrid(us, vs[::-1])  # row 0 at the top
    pts = plane_c + uu[..., None] * u + vv[..., None] * v
    del lo, hi
    return pts.reshape(-1, 3), (nv, nu), (-su / 2, su / 2, -sv / 2, sv / 2)


def view_counts(mesh, points: np.ndarray, normals: np.ndarray, poses: list[Pose],
                intrinsics: list[CameraIntrinsics] | CameraIntrinsics, max_range_m: float = 60.0) -> np.ndarray:
    """How many of the views ``poses`` (T_world_cam) see each surface point (N, 3) with normal (N, 3).

    Seen: projects inside the image, within range, faces the camera (incidence under ~75 deg) and the ray
    from the camera reaches it unoccluded (ray cast on ``mesh``, 5 cm tolerance).
    """
    if isinstance(intrinsics, CameraIntrinsics):
        intrinsics = [intrinsics] * len(poses)
    P = np.asarray(points, float)
    N = np.asarray(normals, float)
    counts = np.zeros(len(P), int)
    if len(P) == 0:
        return counts
    ray = mesh.ray
    for T, K in zip(poses, intrinsics, strict=True):
        c = T.t
        p_cam = (P - c) @ T.R
        uv, z = K.project(p_cam)
        to_cam = c - P
        dist = np.linalg.norm(to_cam, axis=1)
        ok = (z > 0.1) & (dist < max_range_m) & (uv[:, 0] >= 0) & (uv[:, 0] <= K.width - 1)
        ok &= (uv[:, 1] >= 0) & (uv[:, 1] <= K.height - 1)
        ok &= np.einsum("ij,ij->i", N, to_cam) > 0.25 * dist  # incidence under ~75 deg
        if not ok.any():
            continue
        k = np.flatnonzero(ok)
        d = (P[k] - c) / dist[k, None]
        locs, ir, _ = ray.intersects_location(np.broadcast_to(c, d.shape), d, multiple_hits=False)
        first = np.full(len(k), np.inf)
        first[ir] = np.linalg.norm(locs - c, axis=1)
        counts[k[first >= dist[k] - 0.05]] += 1
    return counts


def facade_coverage(mesh, box: Box3, poses: list[Pose], intrinsics: list[CameraIntrinsics] | CameraIntrinsics,
                    cell_m: float = 0.25, max_range_m: float = 60.0) -> list[FacadeCoverage]:
    """Coverage grids of the five faces of ``box`` by views ``poses`` (T_world_cam) against ``mesh``."""
    if isinstance(intrinsics, CameraIntrinsics):
        intrinsics = [intrinsics] * len(poses)
    ray = mesh.ray
    out = []
    for name, (normal, u, v) in FACES.items():
        grid, shape, extent = _face_grid(box, normal, u, v, cell_m)
        origins = grid + normal * 1.0
        dirs = np.broadcast_to(-normal, grid.shape)
        hit, idx_ray, idx_tri = ray.intersects_location(origins, dirs, multiple_hits=False)
        surf = np.full(grid.shape, np.nan)
        surf_n = np.zeros(grid.shape)
        surf[idx_ray] = hit
        surf_n[idx_ray] = mesh.face_normals[idx_tri]
        # only cells whose surface is within the box slab (a hit deep inside means a hole, e.g. a courtyard)
        valid = np.isfinite(surf[:, 0])
        valid[valid] &= np.abs((origins[valid] - surf[valid]) @ normal) < 1.0 + abs(normal @ box.size) * 0.5
        counts = np.where(valid, 0, -1).astype(int)
        vidx = np.flatnonzero(valid)
        counts[vidx] = view_counts(mesh, surf[vidx], surf_n[vidx], poses, intrinsics, max_range_m)
        out.append(FacadeCoverage(name, counts.reshape(shape), extent))
    return out


def coverage_summary(cov: list[FacadeCoverage]) -> dict:
    return {c.name: {"seen_1": c.fraction_seen(1), "seen_3": c.fraction_seen(3),
                     "median_images": float(np.median(c.counts[c.counts >= 0])) if (c.counts >= 0).any() else 0.0}
            for c in cov}


def plot_coverage(cov: list[FacadeCoverage], path: Path, title: str = "Facade coverage") -> Path:
    """One panel per face: images seeing each cell (grey: no surface there). PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarmscan.run_folder import atomic_write_bytes

    vmax = max(1, max(int(c.counts.max()) for c in cov))
    fig, axes = plt.subplots(1, len(cov), figsize=(3.6 * len(cov), 3.4), constrained_layout=True)
    axes = np.atleast_1d(axes)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="#bbbbbb")
    im = None
    for ax, c in zip(axes, cov, strict=True):
        data = np.where(c.counts < 0, np.nan, c.counts.astype(float))
        im = ax.imshow(data, extent=c.extent_m, origin="upper", cmap=cmap, vmin=0, vmax=vmax, interpolation="nearest")
        ax.set_title(f"{c.name}\n{c.fraction_seen(1):.0%} seen, {c.fraction_seen(3):.0%} by 3+")
        ax.set_xlabel("m")
    if im is not None:
        fig.colorbar(im, ax=list(axes), label="images seeing the cell", shrink=0.8)
    fig.suptitle(title)
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def run_coverage(run_root: Path, use: str = "est", cell_m: float = 0.25, png: Path | None = None) -> dict:
    """Coverage of a run folder's stored images with their ``est`` or ``true`` poses; writes coverage.png."""
    from swarmscan.center.store import FrameStore
    from swarmscan.evaluation.recon_metrics import building_box_of, load_true_mesh
    from swarmscan.run_folder import RunFolder

    rf = RunFolder(Path(run_root))
    mesh = load_true_mesh(rf.true_mesh)
    box = building_box_of(rf, mesh)
    store = FrameStore(rf.frames_db, readonly=True)
    try:
        frames = list(store.frames())
    finally:
        store.close()
    if use == "true":
        from swarmscan.sim.truth_store import TruthStore

        ts = TruthStore(rf.truth_db, readonly=True)
        truth = ts.frame_poses()
        ts.close()
        poses = [truth[(f.drone_id, f.seq)] for f in frames if (f.drone_id, f.seq) in truth]
        intr = [f.intrinsics for f in frames if (f.drone_id, f.seq) in truth]
    else:
        poses = [f.T_world_cam for f in frames]
        intr = [f.intrinsics for f in frames]
    cov = facade_coverage(mesh, box, poses, intr, cell_m=cell_m)
    out_png = png or rf.root / "coverage.png"
    plot_coverage(cov, out_png, f"Facade coverage: {len(poses)} images, {use} poses")
    summary = coverage_summary(cov)
    summary["png"] = str(out_png)
    return summary
