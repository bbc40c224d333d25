"""Minimal binary PLY I/O for point clouds with normals and colours (what pycolmap's Poisson meshing reads)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmscan.run_folder import atomic_write_bytes


def write_points_ply(path: Path, xyz: np.ndarray, rgb: np.ndarray | None = None,
                     normals: np.ndarray | None = None) -> None:
    """Write points (N, 3), optional colours (N, 3) uint8 and normals (N, 3), atomically."""
    n = len(xyz)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    arr = np.empty(n, dtype=fields)
    arr["x"], arr["y"], arr["z"] = np.asarray(xyz, np.float32).T
    if normals is not None:
        arr["nx"], arr["ny"], arr["nz"] = np.asarray(normals, np.float32).T
    if rgb is not None:
        arr["red"], arr["green"], arr["blue"] = np.asarray(rgb, np.uint8).T
    names = {"<f4": "float", "u1": "uchar"}
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n"
    header += "".join(f"property {names[t]} {k}\n" for k, t in fields) + "end_header\n"
    atomic_write_bytes(Path(path), header.encode("ascii") + arr.tobytes())


def read_points_ply(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (N, 3) and colours (N, 3) uint8 or None of any PLY trimesh can read (cloud or mesh vertices)."""
    import trimesh

    geom = trimesh.load(Path(path), process=False)
    xyz = np.asarray(geom.vertices, float)
    rgb = None
    colors = getattr(geom, "colors", None)
    if colors is None or len(colors) == 0:
        visual = getattr(geom, "visual", None)
        colors = getattr(visual, "vertex_colors", None) if visual is not None else None
    if colors is not None and len(colors) == len(xyz):
        rgb = np.asarray(colors)[:, :3].astype(np.uint8)
    return xyz, rgb
