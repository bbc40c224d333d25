"""Landmarks of one drone: triangulated 3D points with a colour and an image patch for re-finding them later.

The localizer triangulates FAST tracks between keyframes into landmarks, tracks against them (PnP) while they are
in view, and — the part that keeps drift bounded — re-finds them by patch matching when the drone comes back
over them, e.g. on the next snake row (~40 % overlap) or on the way back to the start.
"""

from __future__ import annotations

import cv2
import numpy as np

from swarmscan.geometry import CameraIntrinsics, Pose


def projection_matrix(intrinsics: CameraIntrinsics, T_world_cam: Pose) -> np.ndarray:
    """3x4 projection ``K [R_cam_world | t_cam_world]``."""
    T_cw = T_world_cam.inverse()
    return intrinsics.K @ np.hstack([T_cw.R, T_cw.t[:, None]])


def triangulate(intrinsics: CameraIntrinsics, T_world_a: Pose, T_world_b: Pose, px_a: np.ndarray,
                px_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate pixel pairs (N, 2) seen from two camera poses.

    Returns world points (N, 3), the inverse depth in view b (N,) (stable for far points: about 0 at infinity),
    the parallax angle (N,) in radians, and the larger of the two reprojection errors (N,) in pixels.
    """
    n = len(px_a)
    if n == 0:
        z = np.zeros(0)
        return np.zeros((0, 3)), z, z, z
    Pa = projection_matrix(intrinsics, T_world_a)
    Pb = projection_matrix(intrinsics, T_world_b)
    Xh = cv2.triangulatePoints(Pa, Pb, np.asarray(px_a, np.float64).T, np.asarray(px_b, np.float64).T)
    Xh = Xh / np.linalg.norm(Xh, axis=0, keepdims=True)
    w = Xh[3]
    T_bw = T_world_b.inverse()
    z_b_h = T_bw.R[2] @ Xh[:3] + T_bw.t[2] * w
    inv_depth_b = np.where(np.abs(z_b_h) > 1e-12, w / np.where(np.abs(z_b_h) > 1e-12, z_b_h, 1.0), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (Xh[:3] / w).T
    ra = X - T_world_a.t
    rb = X - T_world_b.t
    cosang = np.sum(ra * rb, axis=1) / np.maximum(np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1), 1e-12)
    parallax = np.arccos(np.clip(cosang, -1.0, 1.0))
    err = np.zeros(n)
    for P, px in ((Pa, px_a), (Pb, px_b)):
        xh = (P @ np.vstack([X.T, np.ones(n)])).T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = xh[:, :2] / xh[:, 2:3]
            e = np.linalg.norm(uv - px, axis=1)
            e = np.where(xh[:, 2] > 0, e, np.inf)
        err = np.maximum(err, np.nan_to_num(e, nan=np.inf))
    return X, inv_depth_b, parallax, err


def extract_patches(gray: np.ndarray, px: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """Square patches (N, 2h+1, 2h+1) uint8 around pixels (N, 2), and a mask of those fully inside."""
    h, w = gray.shape[:2]
    c = np.round(np.asarray(px)).astype(int).reshape(-1, 2)
    ok = (c[:, 0] >= half) & (c[:, 0] < w - half) & (c[:, 1] >= half) & (c[:, 1] < h - half)
    size = 2 * half + 1
    out = np.zeros((len(c), size, size), np.uint8)
    for i in np.flatnonzero(ok):
        x, y = c[i]
        out[i] = gray[y - half:y + half + 1, x - half:x + half + 1]
    return out, ok


class LandmarkStore:
    """Growable arrays of one drone's landmarks (ids are indices)."""

    def __init__(self, patch_half_px: int = 7) -> None:
        self.patch_half_px = patch_half_px
        s = 2 * patch_half_px + 1
        cap = 4096
        self.xyz = np.zeros((cap, 3))
        self.rgb = np.zeros((cap, 3), np.uint8)
        self.patch = np.zeros((cap, s, s), np.uint8)
        self.view_dir = np.zeros((cap, 3))
        """Unit direction from the creating camera to the point, world frame."""
        self.ray_origin = np.zeros((cap, 3))
        """The creating camera's centre, world frame (with ``view_dir``: the ray it was seen along)."""
        self.parallax_rad = np.zeros(cap)
        """Parallax of the views the position was last triangulated from, radians."""
        self.created_s = np.zeros(cap)
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def _grow(self, need: int) -> None:
        cap = self.xyz.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ("xyz", "rgb", "patch", "view_dir", "ray_origin", "parallax_rad",
                     "created_s"):
            a = getattr(self, name)
            b = np.zeros((new,) + a.shape[1:], a.dtype)
            b[:cap] = a
            setattr(self, name, b)

    def add(self, xyz: np.ndarray, rgb: np.ndarray, patches: np.ndarray, T_world_cam: Pose,
            t_s: float, parallax_rad: np.ndarray | None = None) -> np.ndarray:
        """Append landmarks (M, 3) seen from ``T_world_cam``; returns their ids (M,)."""
        m = len(xyz)
        self._grow(self.n + m)
        ids = np.arange(self.n, self.n + m)
        self.xyz[ids] = xyz
        self.rgb[ids] = rgb
        self.patch[ids] = patches
        d = xyz - T_world_cam.t
        self.view_dir[ids] = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        self.ray_origin[ids] = T_world_cam.t
        self.parallax_rad[ids] = 0.0 if parallax_rad is None else parallax_rad
        self.created_s[ids] = t_s
        self.n += m
        return ids

    def subset(self, ids: np.ndarray) -> LandmarkStore:
        """A new store holding copies of landmarks ``ids`` (renumbered from 0): what another thread may read
        while this one goes on changing."""
        out = LandmarkStore(self.patch_half_px)
        out._grow(len(ids))
        for name in ("xyz", "rgb", "patch", "view_dir", "ray_origin", "parallax_rad", "created_s"):
            getattr(out, name)[:len(ids)] = getattr(self, name)[ids]
        out.n = len(ids)
        return out

    def move(self, ids: np.ndarray, delta: Pose) -> None:
        """Move landmarks ``ids`` by the world-to-world transform ``delta``: positions and the rays they were
        created along together (``retriangulate`` starts from those rays, so they must stay with the map)."""
        self.xyz[ids] = delta.apply(self.xyz[ids])
        self.ray_origin[ids] = delta.apply(self.ray_origin[ids])
        self.view_dir[ids] = self.view_dir[ids] @ delta.R.T

    def scale_about(self, ids: np.ndarray, pivot: np.ndarray, b: float) -> None:
        """Scale landmarks ``ids`` (indices or a mask over the first ``n``) by ``b`` about ``pivot``, with the
        rays they were created along (whose directions a scaling keeps)."""
        n = self.n
        self.xyz[:n][ids] = pivot + b * (self.xyz[:n][ids] - pivot)
        self.ray_origin[:n][ids] = pivot + b * (self.ray_origin[:n][ids] - pivot)


def retriangulate(store: LandmarkStore, ids: np.ndarray, T_world_cam: Pose, px: np.ndarray,
                  intrinsics: CameraIntrinsics, min_gain: float, max_error_px: float) -> int:
    """Re-triangulate landmarks ``ids`` (M,) from the ray they were created along and their pixel ``px`` (M, 2)
    seen now from ``T_world_cam``, where the parallax is at least ``min_gain`` times what it was; returns how many
    moved.

    Why: a landmark is triangulated from two keyframes ~0.6 m apart (a few degrees of parallax), so a centimetre's
    error of their relative pose puts all of that pair's landmarks a few per cent off in depth the same way — the
    map's scale changes within metres, and an anchor on such a piece of the older map is off by as much. Tracked
    on for metres, the same point is seen under several times the parallax."""
    if len(ids) == 0:
        return 0
    o1, d1 = store.ray_origin[ids], store.view_dir[ids]
    K = intrinsics
    d2 = K.unproject(px) @ T_world_cam.R.T
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    o2 = T_world_cam.t
    cos = np.sum(d1 * d2, axis=1)
    parallax = np.arccos(np.clip(cos, -1.0, 1.0))
    cand = parallax >= min_gain * np.maximum(store.parallax_rad[ids], 1e-6)
    # closest points of the two rays o1 + s d1, o2 + u d2
    w = o1 - o2
    b, d, e = cos, np.sum(d1 * w, axis=1), np.sum(d2 * w, axis=1)
    den = np.maximum(1.0 - b * b, 1e-12)
    s_ = (b * e - d) / den
    u_ = (e - b * d) / den
    X = 0.5 * ((o1 + s_[:, None] * d1) + (o2 + u_[:, None] * d2))
    uv, z = K.project(T_world_cam.inverse().apply(X))
    err_now = np.linalg.norm(uv - px, axis=1)
    r1 = X - o1
    err_then = K.fx * np.arccos(np.clip(np.sum(r1 * d1, axis=1) / np.maximum(np.linalg.norm(r1, axis=1), 1e-9),
                                        -1.0, 1.0))
    ok = cand & (s_ > 0.3) & (z > 0.3) & (err_now <= max_error_px) & (err_then <= max_error_px)
    sel = ids[ok]
    store.xyz[sel] = X[ok]
    store.parallax_rad[sel] = parallax[ok]
    return int(ok.sum())


def refind_candidates(store: LandmarkStore, ids: np.ndarray, T_world_cam: Pose, intrinsics: CameraIntrinsics,
                      margin_px: int, max_view_change_rad: float, max_candidates: int,
                      newest_first: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Which of landmarks ``ids`` to search for in a view from ``T_world_cam``: in front, predicted at least
    ``margin_px`` inside the image, seen from within ``max_view_change_rad`` of the ray they were created along
    (the patch must still look alike), at most one per 16-px cell (spread over the image), oldest first (or
    newest); returns their ids (M,) and predicted pixels (M, 2)."""
    if ids.size == 0:
        return ids, np.zeros((0, 2))
    uv, z = intrinsics.project(T_world_cam.inverse().apply(store.xyz[ids]))
    w, h = intrinsics.width, intrinsics.height
    d = store.xyz[ids] - T_world_cam.t
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    similar_view = np.sum(d * store.view_dir[ids], axis=1) > np.cos(max_view_change_rad)
    ok = ((z > 0.3) & (uv[:, 0] >= margin_px) & (uv[:, 0] < w - margin_px) & (uv[:, 1] >= margin_px)
          & (uv[:, 1] < h - margin_px) & similar_view)
    ids, uv = ids[ok], uv[ok]
    if ids.size == 0:
        return ids, np.zeros((0, 2))
    cell = (uv[:, 0] // 16).astype(int) * 1000 + (uv[:, 1] // 16).astype(int)
    created = store.created_s[ids]
    order = np.argsort(-created if newest_first else created, kind="stable")
    _, first = np.unique(cell[order], return_index=True)
    pick = order[first][:max_candidates]
    return ids[pick], uv[pick]


def match_patches(store: LandmarkStore, ids: np.ndarray, uv: np.ndarray, gray: np.ndarray, radius_px: int,
                  min_score: float) -> tuple[np.ndarray, np.ndarray]:
    """Search each landmark's stored patch within ``radius_px`` of its predicted pixel ``uv`` (M, 2) by normalised
    cross-correlation; returns the ids found (K,) and their sub-pixel positions (K, 2). A match must reach
    ``min_score`` and clearly beat any other peak in its window (bricks repeat)."""
    found_ids, found_px = [], []
    r, ph = radius_px, store.patch_half_px
    for i in range(len(ids)):
        u, v = int(round(uv[i, 0])), int(round(uv[i, 1]))
        win = gray[v - r - ph:v + r + ph + 1, u - r - ph:u + r + ph + 1]
        tpl = store.patch[ids[i]]
        if win.shape[0] < tpl.shape[0] or win.shape[1] < tpl.shape[1] or float(tpl.std()) < 4.0:
            continue
        res = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, loc = cv2.minMaxLoc(res)
        if best < min_score:
            continue
        res2 = res.copy()
        x0, y0 = loc
        res2[max(0, y0 - 3):y0 + 4, max(0, x0 - 3):x0 + 4] = -1.0
        if float(res2.max()) > best - 0.08:
            continue
        dx = dy = 0.0
        if 0 < x0 < res.shape[1] - 1:
            a, b0, cc = res[y0, x0 - 1], res[y0, x0], res[y0, x0 + 1]
            den = a - 2 * b0 + cc
            dx = 0.5 * (a - cc) / den if abs(den) > 1e-9 else 0.0
        if 0 < y0 < res.shape[0] - 1:
            a, b0, cc = res[y0 - 1, x0], res[y0, x0], res[y0 + 1, x0]
            den = a - 2 * b0 + cc
            dy = 0.5 * (a - cc) / den if abs(den) > 1e-9 else 0.0
        found_ids.append(ids[i])
        found_px.append((u - r + x0 + dx, v - r + y0 + dy))
    return np.asarray(found_ids, np.int64), np.asarray(found_px, float).reshape(-1, 2)
