"""Stage 6, meshing: Poisson surface from the fused cloud, trimmed to the observed surface, coloured.

pycolmap's ``poisson_meshing`` runs on the CPU. Poisson closes the surface everywhere (it invents a hull
far beyond what was seen), so faces farther than a few fusion voxels from any fused point are cut away;
vertex colours come from the nearest fused point. Exported as ``model.ply`` and ``model.glb`` (trimesh).
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np

from swarmscan.errors import ReconstructionError
from swarmscan.recon.config import MeshConfig
from swarmscan.recon.ply import read_points_ply
from swarmscan.run_folder import atomic_write_bytes

log = logging.getLogger(__name__)


def mesh_from_cloud(fused_ply: Path, out_ply: Path, out_glb: Path, cfg: MeshConfig, voxel_m: float,
                    num_threads: int = 1) -> dict:
    """Poisson mesh of ``fused_ply`` (needs normals) -> trimmed, coloured ``out_ply`` and ``out_glb``."""
    import trimesh
    from scipy.spatial import cKDTree

    from swarmscan.recon.sfm import import_pycolmap

    pycolmap = import_pycolmap()
    pts, cols = read_points_ply(fused_ply)
    if len(pts) < 100:
        raise ReconstructionError(f"meshing: the fused cloud has only {len(pts)} points")
    with tempfile.TemporaryDirectory(prefix=".mesh.", dir=out_ply.parent) as tmp:
        raw = Path(tmp) / "poisson.ply"
        opts = pycolmap.PoissonMeshingOptions()
        opts.depth = cfg.poisson_depth
        opts.num_threads = num_threads
        opts.trim = 0.0
        opts.color = False
        pycolmap.poisson_meshing(str(fused_ply), str(raw), opts)
        if not raw.exists():
            raise ReconstructionError("meshing: Poisson reconstruction produced no mesh")
        mesh = trimesh.load(raw, process=False, force="mesh")
    if len(mesh.faces) == 0:
        raise ReconstructionError("meshing: Poisson reconstruction produced an empty mesh")
    tree = cKDTree(pts)
    d_face, _ = tree.query(mesh.triangles_center, k=1)
    keep = d_face <= cfg.trim_distance_voxels * voxel_m
    mesh.update_faces(keep)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise ReconstructionError("meshing: nothing left after trimming to the observed surface")
    _, nn = tree.query(mesh.vertices, k=1)
    if cols is not None:
        rgba = np.concatenate([cols[nn], np.full((len(nn), 1), 255, np.uint8)], axis=1)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=rgba)
    atomic_write_bytes(out_ply, mesh.export(file_type="ply"))
    atomic_write_bytes(out_glb, trimesh.Scene(mesh).export(file_type="glb"))
    log.info("meshing: %d vertices, %d faces kept (%.0f%% of the Poisson surface)", len(mesh.vertices),
             len(mesh.faces), 100.0 * keep.mean())
    return {"vertices": int(len(mesh.vertices)), "faces": int(len(mesh.faces)), "kept_fraction": float(keep.mean())}
