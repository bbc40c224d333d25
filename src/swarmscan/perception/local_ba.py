"""Windowed bundle adjustment over a drone's last keyframes: their poses and the landmarks they see, refined together.

Why: a landmark is triangulated from two keyframes ~0.6 m apart, and PnP places the next keyframe on those
landmarks; a centimetre's error of one keyframe's pose against the previous one puts that pair's landmarks a few
per cent off in depth the same way, and the next pose carries it on, so the map's scale wanders along a row.
Refining the last several keyframes (their centres; the orientations stay the localizer's, see
``LocalBAConfig.optimize_rotation``) and every landmark they share at once, with the oldest keyframes held where
they are (the gauge: their position, orientation and the distance between them fix the map's frame and scale),
ties each new keyframe to points seen over metres of baseline rather than to the last pair's triangulation — what
every keyframe-based visual SLAM does after each new keyframe (a local bundle adjustment). It cannot remove a
scale error the whole map shares (the oldest keyframes keep it); on the paper scenario that is what remains
(README, "Where the drift between sightings comes from").

The solver is SciPy's sparse trust-region least squares on the reprojection errors in pixels (plain squares, the
observations still off after a first solve dropped, by default). The window keeps the keyframes' poses as they
were estimated, and the localizer moves them with every correction it makes to the map (anchors, heading fixes,
rescaling, frame shifts) so that they stay in the map's frame.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LocalBAConfig:
    """The windowed bundle adjustment of :class:`swarmscan.perception.localizer.DroneLocalizer`."""

    enabled: bool = False
    """Run it after every keyframe. Off: flown on the six paper-targets seeds the mean MAE went 0.313 -> 0.315 m
    (eight drones better, eight worse), at 1.8-4 times the localizer's time."""
    window_keyframes: int = 8
    """Keyframes in the window (the newest ones), the fixed ones included."""
    fixed_keyframes: int = 2
    """The oldest keyframes of the window held where they are: two fix the map's frame and its scale."""
    min_keyframes: int = 4
    """Adjust only once the window holds this many keyframes."""
    loss: str = "linear"
    """SciPy's loss on the reprojection errors: "linear" (plain squares; the observations have passed PnP's and the
    essential matrix's outlier tests, and those still off by ``outlier_px`` after a first solve are dropped and it
    is solved again) or a robust one ("soft_l1", "huber", "cauchy") with scale ``robust_px``. On a window of
    eight keyframes drifted 4 % (tests/perception/test_local_ba.py) the plain squares converged in 5 evaluations
    (0.09 s here), the soft-L1 in 36 (0.4 s), the Huber not within 50."""
    robust_px: float = 1.0
    """The robust loss's scale: errors beyond this many pixels count about linearly."""
    max_evaluations: int = 30
    """Most residual evaluations of the solver per adjustment (one new keyframe: a few iterations)."""
    max_pose_change_m: float = 0.3
    """An adjustment moving a keyframe further than this is not applied (something went wrong), metres; nor one
    leaving the median observation off by more than ``outlier_px``."""
    outlier_px: float = 3.0
    """After an adjustment, observations reprojecting further than this are dropped from the window, pixels."""
    optimize_rotation: bool = False
    """Adjust the keyframes' orientations too. False: their centres only, the orientations kept as the localizer
    estimated them (PnP blended with the IMU's prediction, ``rotation_lowpass_s``): every next frame's PnP solves
    for its position under that blended orientation, so landmarks adjusted under other orientations put it off.
    Replayed on seed 42's d0, first 200 s (``bench/bench_localizer_replay.py replay DIR --variant
    "local_ba.enabled=true local_ba.optimize_rotation=true"``): MAE 0.501 m, drift 0.86 m, against 0.349 and 0.41 m
    with the centres only (0.373 and 0.37 m without the adjustment); with ``loss=huber`` too 0.372 and 0.31 m at
    2.5 times the time. (A first version, Huber and no refusal on the median error, drifted 2.8 m.)"""
    move_filter: bool = True
    """Move the filter's position with the newest keyframe's correction (as an anchor does), so the pose follows
    the refined map at once rather than over the next frames' PnP."""

    def __post_init__(self) -> None:
        if self.fixed_keyframes < 1:
            raise ConfigError(f"local_ba.fixed_keyframes must be >= 1, got {self.fixed_keyframes}")
        if not self.fixed_keyframes < self.min_keyframes <= self.window_keyframes:
            raise ConfigError("local_ba needs fixed_keyframes < min_keyframes <= window_keyframes, got "
                              f"{self.fixed_keyframes}, {self.min_keyframes}, {self.window_keyframes}")
        if self.loss not in ("linear", "soft_l1", "huber", "cauchy"):
            raise ConfigError(f"local_ba.loss must be linear, soft_l1, huber or cauchy, got {self.loss!r}")
        for name in ("robust_px", "max_pose_change_m", "outlier_px"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"local_ba.{name} must be > 0, got {getattr(self, name)}")
        if self.max_evaluations < 2:
            raise ConfigError(f"local_ba.max_evaluations must be >= 2, got {self.max_evaluations}")


@dataclass
class KeyframeObservations:
    """One keyframe of the window: its pose in the drone's map and the landmarks it saw."""

    t_s: float
    """Capture time, seconds."""
    T_world_cam: Pose
    """Its pose in the drone's map."""
    landmark_ids: np.ndarray
    """(M,) ids in the drone's :class:`~swarmscan.perception.landmarks.LandmarkStore`."""
    px: np.ndarray
    """(M, 2) where it saw them, pixels (undistorted image)."""


@dataclass
class AdjustmentResult:
    """What one adjustment found."""

    poses: list[Pose]
    """The window's keyframe poses afterwards, oldest first (the fixed ones unchanged)."""
    landmark_ids: np.ndarray
    """(L,) the landmarks adjusted."""
    xyz: np.ndarray
    """(L, 3) their positions afterwards."""
    rms_before_px: float
    """Root-mean-square reprojection error over the window's observations before, pixels."""
    rms_after_px: float
    """... and after."""
    n_observations: int
    """Observations used."""


class KeyframeWindow:
    """The last keyframes and what they saw, for :func:`adjust_window`."""

    def __init__(self, config: LocalBAConfig) -> None:
        self.config = config
        self.frames: deque[KeyframeObservations] = deque(maxlen=config.window_keyframes)
        self.n_adjustments = 0
        """Adjustments applied."""
        self.n_refused = 0
        """Adjustments not applied (the solver failed or moved a keyframe too far)."""

    def __len__(self) -> int:
        return len(self.frames)

    def add(self, t_s: float, T_world_cam: Pose, landmark_ids: np.ndarray, px: np.ndarray) -> None:
        """Append the newest keyframe (the oldest leaves the window when it is full)."""
        self.frames.append(KeyframeObservations(t_s, T_world_cam, np.asarray(landmark_ids, np.int64).copy(),
                                                np.asarray(px, float).reshape(-1, 2).copy()))

    def add_to_newest(self, landmark_ids: np.ndarray, px: np.ndarray) -> None:
        """More observations by the newest keyframe (landmarks triangulated from it and the next one)."""
        if not self.frames or len(landmark_ids) == 0:
            return
        f = self.frames[-1]
        f.landmark_ids = np.concatenate([f.landmark_ids, np.asarray(landmark_ids, np.int64)])
        f.px = np.vstack([f.px, np.asarray(px, float).reshape(-1, 2)])

    def transform(self, fn: Callable[[Pose], Pose]) -> None:
        """Move every keyframe's pose by ``fn`` (the localizer corrected its map)."""
        for f in self.frames:
            f.T_world_cam = fn(f.T_world_cam)

    def clear(self) -> None:
        self.frames.clear()


def _poses_from(params: np.ndarray, R0: np.ndarray, c0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3, 3) R_world_cam and (K, 3) centres of the free keyframes from their parameters: a centre's change, and
    a rotation vector applied on the world side if there are six per keyframe."""
    p = params.reshape(len(c0), -1)
    if p.shape[1] == 3:
        return R0, c0 + p
    return Rotation.from_rotvec(p[:, 3:]).as_matrix() @ R0, c0 + p[:, :3]


def adjust_window(window: KeyframeWindow, landmarks_xyz: np.ndarray, constant: np.ndarray,
                  intrinsics: CameraIntrinsics) -> AdjustmentResult | None:
    """Bundle-adjust the window: the keyframes after the fixed ones and the landmarks seen at least twice in it
    (unless ``constant``), against the reprojection errors of every observation; landmarks ``constant`` (a mask
    over ``landmarks_xyz``: the older map, re-found for an anchor) constrain the poses and are not moved.
    Returns None if there is nothing to adjust."""
    c = window.config
    frames = list(window.frames)
    if len(frames) < c.min_keyframes:
        return None
    n_fixed = c.fixed_keyframes
    kf_idx = np.concatenate([np.full(len(f.landmark_ids), j) for j, f in enumerate(frames)])
    lm = np.concatenate([f.landmark_ids for f in frames])
    px = np.vstack([f.px for f in frames])
    valid = (lm >= 0) & (lm < len(landmarks_xyz))
    kf_idx, lm, px = kf_idx[valid], lm[valid], px[valid]
    fixed_lm = constant[lm]
    ids, counts = np.unique(lm[~fixed_lm], return_counts=True)
    free_ids = ids[counts >= 2]
    is_free = np.isin(lm, free_ids)
    # observations of a landmark neither free nor held constant (seen once here) would only pull on the pose
    use = is_free | fixed_lm
    kf_idx, lm, px, is_free = kf_idx[use], lm[use], px[use], is_free[use]
    moving = kf_idx >= n_fixed
    if free_ids.size == 0 or not np.any(moving):
        return None
    n_free_kf = len(frames) - n_fixed
    R0 = np.stack([f.T_world_cam.R for f in frames])
    c0 = np.stack([f.T_world_cam.t for f in frames])
    col_of = np.full(len(landmarks_xyz), -1)
    col_of[free_ids] = np.arange(free_ids.size)
    lm_col = col_of[lm]
    X_const = landmarks_xyz[lm]
    K = intrinsics
    per_kf = 6 if c.optimize_rotation else 3
    n_pose = per_kf * n_free_kf

    def camera_points(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every observation's landmark in its keyframe's camera frame (N, 3), and that keyframe's R_world_cam."""
        R_free, c_free = _poses_from(x[:n_pose], R0[n_fixed:], c0[n_fixed:])
        R = np.concatenate([R0[:n_fixed], R_free])[kf_idx]
        cc = np.concatenate([c0[:n_fixed], c_free])
        X = X_const.copy()
        X[is_free] = x[n_pose:].reshape(-1, 3)[lm_col[is_free]]
        return np.einsum("nji,nj->ni", R, X - cc[kf_idx]), R  # R^T (X - c)

    def residuals(x: np.ndarray) -> np.ndarray:
        p_cam, _ = camera_points(x)
        z = np.maximum(p_cam[:, 2], 0.05)
        u = K.fx * p_cam[:, 0] / z + K.cx
        v = K.fy * p_cam[:, 1] / z + K.cy
        return np.column_stack([u - px[:, 0], v - px[:, 1]]).ravel()

    n_obs = len(lm)
    # each observation's two residuals depend on its keyframe's pose (if free) and its landmark (if free)
    obs_rows = np.arange(2 * n_obs)
    r_pose = np.repeat(obs_rows.reshape(-1, 2)[moving].ravel(), per_kf)
    c_pose = (np.repeat(per_kf * (kf_idx[moving] - n_fixed), 2)[:, None] + np.arange(per_kf)).ravel()
    r_lm = np.repeat(obs_rows.reshape(-1, 2)[is_free].ravel(), 3)
    c_lm = (n_pose + np.repeat(3 * lm_col[is_free], 2)[:, None] + np.arange(3)).ravel()
    rows = np.concatenate([r_pose, r_lm])
    cols = np.concatenate([c_pose, c_lm])
    shape = (2 * n_obs, n_pose + 3 * free_ids.size)
    x0 = np.concatenate([np.zeros(n_pose), landmarks_xyz[free_ids].ravel()])
    r0 = residuals(x0)
    weight = np.ones(2 * n_obs)  # 0: an observation dropped after the first solve

    def weighted(x: np.ndarray) -> np.ndarray:
        return weight * residuals(x)

    def jacobian(x: np.ndarray):
        """The centres' and landmarks' derivatives in closed form: a pixel moves with the landmark by
        d(u, v)/d(p_cam) R^T and with the keyframe's centre by minus that (finite differences cost ~20 evaluations
        of the residuals per iteration)."""
        p_cam, R = camera_points(x)
        z = np.maximum(p_cam[:, 2], 0.05)
        A = np.zeros((n_obs, 2, 3))
        A[:, 0, 0] = K.fx / z
        A[:, 0, 2] = -K.fx * p_cam[:, 0] / z ** 2
        A[:, 1, 1] = K.fy / z
        A[:, 1, 2] = -K.fy * p_cam[:, 1] / z ** 2
        J = np.einsum("nki,nmi->nkm", A, R) * weight.reshape(-1, 2)[:, :, None]  # d(u, v)/dX = A R^T
        values = np.concatenate([-J[moving].ravel(), J[is_free].ravel()])
        return coo_matrix((values, (rows, cols)), shape=shape).tocsr()

    if c.optimize_rotation:  # finite differences over the same pattern (the rotations' derivatives are not written)
        jac = dict(jac="2-point", jac_sparsity=coo_matrix((np.ones(rows.size, np.uint8), (rows, cols)),
                                                          shape=shape).tocsr())
    else:
        jac = dict(jac=jacobian)
    try:
        sol = least_squares(weighted, x0, **jac, loss=c.loss, f_scale=c.robust_px, method="trf", x_scale="jac",
                            max_nfev=c.max_evaluations, tr_solver="lsmr")
        err0 = np.linalg.norm(sol.fun.reshape(-1, 2), axis=1)
        # plain squares share a mistrack's error among all of its landmark's sightings: drop only the worst one
        # of each landmark (dropping every sighting beyond the limit lost the landmark and kept its bad position)
        order = np.argsort(-err0, kind="stable")
        _, first = np.unique(lm[order], return_index=True)
        worst = order[first]
        drop = worst[err0[worst] > c.outlier_px]
        if c.loss == "linear" and drop.size:
            weight[np.concatenate([2 * drop, 2 * drop + 1])] = 0.0
            sol = least_squares(weighted, sol.x, **jac, method="trf", x_scale="jac", max_nfev=c.max_evaluations,
                                tr_solver="lsmr")
    except (ValueError, np.linalg.LinAlgError) as exc:  # degenerate window
        logger.debug("window adjustment failed: %s", exc)
        window.n_refused += 1
        return None
    sol.fun = residuals(sol.x)  # every observation's error, the dropped ones too
    R_free, c_free = _poses_from(sol.x[:n_pose], R0[n_fixed:], c0[n_fixed:])
    moved_m = np.linalg.norm(c_free - c0[n_fixed:], axis=1)
    err = np.linalg.norm(sol.fun.reshape(-1, 2), axis=1)
    if not np.all(np.isfinite(sol.x)) or float(moved_m.max()) > c.max_pose_change_m \
            or float(np.median(err)) > c.outlier_px:
        logger.debug("window adjustment refused: a keyframe moved %.2f m, median error %.1f px",
                     float(np.nanmax(moved_m)), float(np.median(err)))
        window.n_refused += 1
        return None
    poses = [f.T_world_cam for f in frames[:n_fixed]] + [Pose(R_free[j], c_free[j]) for j in range(n_free_kf)]
    # a landmark left with fewer than two sightings in the solve is not told by it: its position stays
    used = weight[::2] > 0
    told = np.bincount(lm_col[is_free & used], minlength=free_ids.size) >= 2
    result = AdjustmentResult(poses, free_ids[told], sol.x[n_pose:].reshape(-1, 3)[told],
                              float(np.sqrt(np.mean(r0 ** 2))), float(np.sqrt(np.mean(sol.fun ** 2))), n_obs)
    # the window takes the adjusted poses and forgets the observations that still do not fit (mistracks)
    bad = err > c.outlier_px
    for j, f in enumerate(frames):
        f.T_world_cam = poses[j]
        gone = lm[bad & (kf_idx == j)]
        if gone.size:
            keep = ~np.isin(f.landmark_ids, gone)
            f.landmark_ids, f.px = f.landmark_ids[keep], f.px[keep]
    window.n_adjustments += 1
    return result
