"""A synthetic scene for SfM tests whose truth is known: a wall with relief seen by a row of cameras, and
pycolmap models built from it with exact tracks and noisy keypoints."""

from __future__ import annotations

import numpy as np
import pycolmap

W, H, F = 640, 480, 320.0


def _scene(n_cams: int = 12, seed: int = 0):
    """A textured wall (points on y = 0, with relief) seen by a row of cameras 4 m in front of it."""
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-3, 3 + 0.8 * n_cams, 3000), rng.normal(0, 0.15, 3000),
                           rng.uniform(0, 4, 3000)])
    R_cam_from_world = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # looks along +y, z up
    centres = np.column_stack([0.8 * np.arange(n_cams), np.full(n_cams, -4.0), 2.0 + 0.2 * np.sin(np.arange(n_cams))])
    return pts, [(R_cam_from_world, c) for c in centres], rng


def _visible(pts, cams, i):
    """Indices of the points camera ``i`` sees (its keypoints, in order) and their pixels."""
    R, c = cams[i]
    xc = (pts - c) @ R.T
    uv = F * xc[:, :2] / xc[:, 2:3] + [W / 2, H / 2]
    vis = np.flatnonzero((xc[:, 2] > 0.5) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H))
    return vis, uv


def _model(pts, cams, ids, rng, noise_px: float = 0.2):
    """A pycolmap model of the cameras ``ids`` (image id = index + 1) and every point two of them see."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(camera_id=1, model="PINHOLE", width=W, height=H,
                                                    params=[F, F, W / 2, H / 2]))
    obs: dict[int, list] = {}
    for i in ids:
        R, c = cams[i]
        vis, uv = _visible(pts, cams, i)
        # every image keeps the same keypoints (the database's), whichever model it is in
        kp = uv[vis] + np.random.default_rng(100 + i).normal(0, noise_px, (len(vis), 2))
        im = pycolmap.Image(name=f"im{i:03d}.jpg", keypoints=kp, camera_id=1, image_id=i + 1)
        rec.add_image_with_trivial_frame(im, pycolmap.Rigid3d(pycolmap.Rotation3d(R), -R @ c))
        for k, p in enumerate(vis):
            obs.setdefault(int(p), []).append(pycolmap.TrackElement(i + 1, k))
    for p, els in obs.items():
        if len(els) >= 2:
            rec.add_point3D(pts[p], pycolmap.Track(els))
    return rec


def _centres(rec) -> dict[str, np.ndarray]:
    return {im.name: im.projection_center() for im in rec.images.values() if im.has_pose}
