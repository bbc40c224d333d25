"""Trajectory errors: the paper's Table 1 statistics (the TUM files themselves: :mod:`swarmscan.trajectory_file`,
re-exported here).

``trajectory_errors(est, gt)`` is the call other parts need;
``run_trajectory_errors(run)`` evaluates every drone of a run folder. Errors are camera/drone position
errors after associating the two trajectories by time stamp and an optional alignment: ``none`` (the
estimate is judged in the mission frame, as the drones used it), ``origin`` (the estimate shifted so that its
first position is the true one: this removes the hand-placement error of the start — the drone is told the
planned start, and nothing on board can observe where it was really put — and leaves the drift), ``se3`` or
``sim3`` (Umeyama).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import InputDataError
from swarmscan.geometry import umeyama
from swarmscan.trajectory_file import Trajectory, read_tum, write_tum

__all__ = ["Trajectory", "associate", "read_tum", "run_trajectory_errors", "trajectory_errors", "write_tum"]

log = logging.getLogger(__name__)


def associate(t_a: np.ndarray, t_b: np.ndarray, max_dt_s: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of nearest time stamps closer than ``max_dt_s`` (each b used at most once)."""
    t_a = np.asarray(t_a, float)
    t_b = np.asarray(t_b, float)
    if len(t_a) == 0 or len(t_b) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    order = np.argsort(t_b)
    tb = t_b[order]
    pos = np.clip(np.searchsorted(tb, t_a), 1, len(tb) - 1) if len(tb) > 1 else np.zeros(len(t_a), int)
    left = np.maximum(pos - 1, 0)
    choose = np.where(np.abs(tb[left] - t_a) <= np.abs(tb[pos] - t_a), left, pos)
    dt = np.abs(tb[choose] - t_a)
    ia = np.flatnonzero(dt <= max_dt_s)
    ib = order[choose[ia]]
    _, first = np.unique(ib, return_index=True)
    first = np.sort(first)  # keep the estimate's time order
    return ia[first], ib[first]


def position_error_stats(err_m: np.ndarray) -> dict:
    """MAE, std, RMSE (ATE), median, max of position errors (N,) metres."""
    e = np.asarray(err_m, float)
    if len(e) == 0:
        return {"n": 0, "mae_m": float("nan"), "std_m": float("nan"), "ate_rmse_m": float("nan"),
                "median_m": float("nan"), "max_m": float("nan")}
    return {"n": int(len(e)), "mae_m": float(e.mean()), "std_m": float(e.std()),
            "ate_rmse_m": float(np.sqrt((e ** 2).mean())), "median_m": float(np.median(e)), "max_m": float(e.max())}


def _as_traj(x) -> Trajectory:
    if isinstance(x, Trajectory):
        return x
    if isinstance(x, (str, Path)):
        return read_tum(Path(x))
    t, poses = x
    return Trajectory(np.asarray(t, float), list(poses))


def trajectory_errors(est, gt, align: str = "none", max_dt_s: float = 0.02) -> dict:
    """Position errors of ``est`` against ``gt`` (paper Table 1: MAE ± std; also ATE RMSE, median, max).

    Args:
        est, gt: a :class:`Trajectory`, a TUM file path, or a tuple ``(t_s (N,), poses)``.
        align: ``none``, ``origin`` (first positions made equal), ``se3`` or ``sim3`` (estimate aligned to
            truth before measuring).
        max_dt_s: time stamps closer than this are associated.

    Returns:
        dict with n, mae_m, std_m, ate_rmse_m, median_m, max_m, rot_mae_deg, align, scale, errors_m (list).
    """
    e, g = _as_traj(est), _as_traj(gt)
    ia, ib = associate(e.t_s, g.t_s, max_dt_s)
    if len(ia) == 0:
        raise InputDataError("trajectory_errors: no time stamps of the estimate match the ground truth")
    pe, pg = e.positions[ia], g.positions[ib]
    s, R, t = 1.0, np.eye(3), np.zeros(3)
    if align in ("se3", "sim3"):
        if len(ia) >= 3:
            s, R, t = umeyama(pe, pg, with_scale=align == "sim3")
    elif align == "origin":
        t = pg[0] - pe[0]
    elif align != "none":
        raise ValueError(f"align must be none, origin, se3 or sim3, not {align!r}")
    pe_al = s * pe @ R.T + t
    err = np.linalg.norm(pe_al - pg, axis=1)
    rot = []
    for k_e, k_g in zip(ia, ib, strict=True):
        dR = (R @ e.poses[k_e].R).T @ g.poses[k_g].R
        rot.append(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    out = position_error_stats(err)
    out.update({"rot_mae_deg": float(np.mean(rot)), "align": align, "scale": float(s),
                "t_s": [float(v) for v in g.t_s[ib]], "errors_m": [float(v) for v in err]})
    return out


def run_trajectory_errors(run_root: Path, align: str = "none", kind: str = "est") -> dict[str, dict]:
    """Errors of every drone with both ``trajectories/<drone>.<kind>.tum`` (``est`` or ``smoothed``) and ``.gt.tum``
    in a run folder."""
    from swarmscan.run_folder import RunFolder

    rf = RunFolder(Path(run_root))
    out: dict[str, dict] = {}
    if not rf.trajectories.is_dir():
        return out
    for est_path in sorted(rf.trajectories.glob(f"*.{kind}.tum")):
        drone = est_path.name[: -len(f".{kind}.tum")]
        gt_path = rf.trajectory(drone, "gt")
        if gt_path.exists():
            try:
                out[drone] = trajectory_errors(est_path, gt_path, align=align)
            except InputDataError as exc:
                log.warning("trajectory of %s not evaluated: %s", drone, exc)
    return out


def run_segment_errors(run_root: Path) -> dict[str, dict[str, dict]]:
    """Per drone and flight segment (front, roof, back, ...): position error statistics of the stored frames.

    Joins the center's frame store (estimated pose and segment of every stored frame) with the simulator's
    truth store by (drone, sequence). Empty when the run folder has no truth (a real flight).
    """
    from swarmscan.center.store import FrameStore
    from swarmscan.run_folder import RunFolder
    from swarmscan.sim.truth_store import TruthStore

    rf = RunFolder(Path(run_root))
    if not rf.frames_db.exists() or not rf.truth_db.exists():
        return {}
    with FrameStore(rf.frames_db, readonly=True) as store:
        frames = list(store.frames())
    ts = TruthStore(rf.truth_db, readonly=True)
    try:
        truth = ts.frame_poses()
    finally:
        ts.close()
    errs: dict[str, dict[str, list[float]]] = {}
    for f in frames:
        true = truth.get((f.drone_id, f.seq))
        if true is not None:
            errs.setdefault(f.drone_id, {}).setdefault(f.segment or "?", []).append(
                float(np.linalg.norm(f.T_world_cam.t - true.t)))
    return {d: {seg: position_error_stats(np.array(v)) for seg, v in sorted(by_seg.items())}
            for d, by_seg in sorted(errs.items())}


@dataclass(frozen=True)
class LegScale:
    """One straight leg of a flight (a level row or a climb) and how far the estimate says it went."""

    t0_s: float
    """Start of the leg, seconds."""
    t1_s: float
    """End of the leg, seconds."""
    kind: str
    """``level`` (a row: horizontal motion) or ``climb`` (vertical motion, up or down)."""
    axis: int
    """The world axis the leg runs along (0 x, 1 y, 2 z)."""
    true_m: float
    """True displacement along that axis, metres."""
    scale_error: float
    """Estimated over true displacement along the axis, minus 1 (0.01: the estimate ran 1 % too far): the map's
    scale where the drone flew, with the jumps of the estimate (corrections) left out."""
    n_jumps: int
    """Steps of the estimate's error larger than the jump threshold within the leg (left out)."""


def leg_scale_errors(t_s: np.ndarray, p_est: np.ndarray, p_true: np.ndarray, min_speed_mps: float = 0.3,
                     min_duration_s: float = 3.0, jump_m: float = 0.03) -> list[LegScale]:
    """Cut a flight into straight legs by its true velocity (vertical faster than ``min_speed_mps``: a climb; else
    horizontal faster than it: a level row) and give each leg's scale error (:class:`LegScale`).

    Why: a trajectory error that grows along every row, with the same sign for both directions of the snake, is
    the map's scale, not its heading or offset; the climbs compare it with the barometer's view. Steps of the error
    larger than ``jump_m`` between consecutive poses (an anchor, a frame shift, a rescale) are left out, so what is
    left is the displacement the estimate integrated. ``t_s`` (N,), ``p_est`` and ``p_true`` (N, 3), associated."""
    t = np.asarray(t_s, float)
    pe, pg = np.asarray(p_est, float), np.asarray(p_true, float)
    if not (pe.shape == pg.shape == (len(t), 3)):
        raise InputDataError(f"leg_scale_errors needs (N,) times and two (N, 3) position arrays, got {t.shape}, "
                             f"{pe.shape}, {pg.shape}")
    if len(t) < 2:
        return []
    dt = np.maximum(np.diff(t), 1e-9)
    v = np.diff(pg, axis=0) / dt[:, None]
    d_err = np.diff(pe - pg, axis=0)
    jump = np.linalg.norm(d_err, axis=1) > jump_m
    mode = np.where(np.abs(v[:, 2]) > min_speed_mps, 2, np.where(np.linalg.norm(v[:, :2], axis=1) > min_speed_mps,
                                                                  1, 0))
    legs: list[LegScale] = []
    i = 0
    while i < len(mode):
        j = i
        while j + 1 < len(mode) and mode[j + 1] == mode[i]:
            j += 1
        if mode[i] and t[j + 1] - t[i] >= min_duration_s:
            steps = slice(i, j + 1)
            moved = pg[j + 1] - pg[i]
            axis = 2 if mode[i] == 2 else int(np.argmax(np.abs(moved[:2])))
            true_m = float(np.sum(np.diff(pg[i:j + 2, axis])))
            est_m = float(np.sum(np.diff(pe[i:j + 2, axis]) - np.where(jump[steps], d_err[steps, axis], 0.0)))
            if abs(true_m) > 1e-6:
                legs.append(LegScale(float(t[i]), float(t[j + 1]), "climb" if mode[i] == 2 else "level", axis,
                                     true_m, est_m / true_m - 1.0, int(np.count_nonzero(jump[steps]))))
        i = j + 1
    return legs
