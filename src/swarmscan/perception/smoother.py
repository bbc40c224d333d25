"""A drone's trajectory smoothed after the flight on every target sighting, the later ones included.

Why: in flight a surveyed-target sighting can only correct the estimate from then on; what the drone flew before it
keeps the error the sighting reveals. On the paper-targets flights that error is mostly one scale error of the drone's
map (0.3-2 % per drone, the same sign for a whole flight) and a slow heading error (docs/localization.md, "Where the
drift between sightings comes from"): between the bottom row's targets and the roof's, a whole facade climbed with its
rows 1 % long. Once both sightings are in, the mismatch between them measures that scale and heading, and the whole
stretch between them can be corrected — what a surveyor's post-processing does with a flight's ground control (PPK
rather than RTK).

The model: the true camera centre is ``p_k = e_k + c_k``, the estimate plus its error. Between two frames the
error grows by what the map's scale error ``s`` and heading error ``theta`` make of the motion in the map, plus
a random drift::

    c_{k+1} - c_k = s_k * dm_k + theta_k * (z x dm_k) - shift_{k+1} + w_k,   dm_k = e_{k+1} - e_k - shift_{k+1}

where ``shift`` is a jump of the estimate that was not motion (a frame shift the consensus filter made, recorded
in ``corrections.json``), ``s`` and ``theta`` are slow random walks, and ``w`` has a variance per metre moved and
per second. A sighting says ``c_k = z_j - e_j``; so does, after the reconstruction, a stored image's camera centre
in a photogrammetry model put on the targets (``camera_fixes``: one every few metres, to a few centimetres). Small
angles make it linear: one sparse least-squares solve over the whole flight (a few thousand frames: 5 unknowns
each); a fix far from what all the others say is dropped and the flight solved again. The orientations are
the flight's (the model observes the heading of the motion, not the camera's). Nothing of the truth is read.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import splu

from swarmscan.errors import ConfigError
from swarmscan.perception.corrections import DroneCorrections

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SmootherConfig:
    """The error model of :func:`smooth_trajectory` (standard deviations)."""

    sighting_std_m: float = 0.05
    """Error of one target sighting's camera centre, per axis, metres (the targets' PnP at 3-6 m)."""
    camera_fix_std_m: float = 0.03
    """Error of one camera centre of a georeferenced photogrammetry model (``DroneCorrections.camera_fixes``), per
    axis, metres."""
    drift_m_per_sqrt_m: float = 0.01
    """Random part of the estimate's error growth per metre moved, metres per square-root metre."""
    drift_m_per_sqrt_s: float = 0.003
    """... and per second (also while hovering), metres per square-root second."""
    scale_std: float = 0.03
    """Prior spread of the map's scale error at the start (the flow's 3 %), relative."""
    scale_walk_per_sqrt_s: float = 1e-4
    """Random walk of the map's scale error, per square-root second (persistent: 0.1 % in 100 s)."""
    heading_std_deg: float = 3.0
    """Prior spread of the map's heading error at the start, degrees."""
    heading_walk_deg_per_sqrt_s: float = 0.01
    """Random walk of the map's heading error, degrees per square-root second."""
    start_std_m: float = 0.3
    """Prior spread of the start's error, per axis (the hand placement), metres."""
    jump_kinds: tuple[str, ...] = ()
    """The kinds of the localizer's own corrections of its estimate (``DroneCorrections.estimate_jumps``:
    ``rescale``, ``heading``, ``anchor``, ``window``) taken as jumps, not motion, like the center's frame shifts.
    None by default: on paper-targets (seeds 3 and 42 re-flown to record them, the same flights to the digit) all
    four took the model-smoothed means 0.080 -> 0.077 and 0.078 -> 0.074 m, but the smoothing on the sightings
    alone went 0.208 -> 0.247 m on seed 3 (0.235 -> 0.220 on seed 42): not better on both
    (docs/localization.md, "After the flight")."""
    outlier_chi2: float = 100.0
    """A sighting is tested against what the flight and all the other sightings say (its deleted residual, whose
    squared norm in standard deviations is chi-square with 3 degrees of freedom): the worst beyond this is dropped
    and the flight solved again, until none is. A first solve's plain residuals would hide a wrong sighting that
    stands alone (the solve bends towards it). Far beyond the 99.9 % point (16.3) because the model is simpler
    than a flight: the sightings of one pass err together, and the drift between passes is more than a random
    walk; at 16.3 (and 50) seed 7's d1 lost five good sightings of its last pass (MAE 0.177 -> 0.272 m)."""
    max_dropped: int = 10
    """Most sightings dropped per drone."""

    def __post_init__(self) -> None:
        for name in ("sighting_std_m", "camera_fix_std_m", "drift_m_per_sqrt_m", "drift_m_per_sqrt_s", "scale_std",
                     "scale_walk_per_sqrt_s", "heading_std_deg", "heading_walk_deg_per_sqrt_s", "start_std_m",
                     "outlier_chi2"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"smoother.{name} must be > 0, got {getattr(self, name)}")
        if self.max_dropped < 0:
            raise ConfigError(f"smoother.max_dropped must be >= 0, got {self.max_dropped}")


@dataclass(frozen=True)
class SmoothedTrajectory:
    """The smoother's answer for one drone."""

    positions_m: np.ndarray
    """Smoothed camera centres (N, 3), world frame, metres."""
    scale_error: np.ndarray
    """The map's estimated scale error at each frame (N,), relative (0.01: the map's motion 1 % short)."""
    heading_error_deg: np.ndarray
    """... and its heading error (N,), degrees."""
    sightings_used: int
    """Absolute fixes it rests on (target sightings and model cameras)."""
    sightings_dropped: int
    """Fixes dropped as outliers."""


def smooth_trajectory(t_s: np.ndarray, positions_est_m: np.ndarray, corrections: DroneCorrections,
                      config: SmootherConfig | None = None) -> SmoothedTrajectory:
    """Smooth one drone's estimated camera centres (N, 3) at times ``t_s`` (N,) on its flight's corrections.

    Without any sighting nothing absolute is known: the estimate is returned as it is."""
    c = config or SmootherConfig()
    t = np.asarray(t_s, float).reshape(-1)
    e = np.asarray(positions_est_m, float).reshape(-1, 3)
    n = len(t)
    if n != len(e):
        raise ConfigError(f"smooth_trajectory: {n} times for {len(e)} positions")
    sightings = corrections.target_sightings
    if n < 2 or not (sightings or corrections.camera_fixes):
        return SmoothedTrajectory(e.copy(), np.zeros(n), np.zeros(n), 0, 0)
    if np.any(np.diff(t) < 0):
        raise ConfigError("smooth_trajectory: the times must not decrease")
    shift = np.zeros((n, 3))
    jumps = [(ts, s) for ts, s, kind in corrections.estimate_jumps if kind in c.jump_kinds]
    for ts, s in [*corrections.frame_shifts, *jumps]:
        k = _node(t, ts)
        if k > 0:
            shift[k] += s
    # every absolute fix: (frame, its error c = truth - estimate as the fix says, std, what it is)
    node = np.array([_node(t, s.t_s) for s in sightings] + [_node(t, ts) for ts, _ in corrections.camera_fixes], int)
    z = np.array([s.position_world_m - s.estimate_world_m for s in sightings]
                 + [p - e[k] for k, (_, p) in zip(node[len(sightings):], corrections.camera_fixes, strict=True)])
    std = np.array([c.sighting_std_m] * len(sightings) + [c.camera_fix_std_m] * len(corrections.camera_fixes))
    what = [f"target sighting at t={s.t_s:.1f} s (markers {s.ids})" for s in sightings] + \
        [f"model camera at t={ts:.1f} s" for ts, _ in corrections.camera_fixes]
    keep = np.ones(len(node), bool)
    while True:
        x, chi2 = _solve(t, e, shift, node, z, std, keep, c)
        worst = int(np.argmax(np.where(keep, chi2, -np.inf)))
        if chi2[worst] <= c.outlier_chi2 or int((~keep).sum()) >= c.max_dropped or keep.sum() <= 1:
            break
        log.info("smoother: %s dropped: %.2f m from what the rest say (chi2 %.0f)", what[worst],
                 float(np.linalg.norm(x[0][node[worst]] - z[worst])), chi2[worst])
        keep[worst] = False
    corr, scale, heading = x
    return SmoothedTrajectory(e + corr, scale, np.degrees(heading), int(keep.sum()), int((~keep).sum()))


def _node(t: np.ndarray, t_s: float) -> int:
    """Index of the frame nearest ``t_s``."""
    k = int(np.searchsorted(t, t_s))
    if k >= len(t):
        return len(t) - 1
    return k - 1 if k > 0 and t_s - t[k - 1] < t[k] - t_s else k


def _solve(t, e, shift, node_all, z_all, std_all, keep, c: SmootherConfig):
    """One weighted linear least-squares solve on the kept sightings; returns ((corrections (N, 3), scale (N,),
    heading rad (N,)), each kept sighting's deleted-residual chi-square (the others: 0))."""
    node, z, wf = node_all[keep], z_all[keep], 1.0 / std_all[keep]
    n = len(t)
    ic = lambda k, a: 3 * k + a  # noqa: E731
    i_s = lambda k: 3 * n + k  # noqa: E731
    i_h = lambda k: 4 * n + k  # noqa: E731
    row = 0
    k = np.arange(n - 1)
    dt = np.maximum(np.diff(t), 1e-3)
    dm = np.diff(e, axis=0) - shift[1:]
    w = 1.0 / np.sqrt(c.drift_m_per_sqrt_m ** 2 * np.linalg.norm(dm, axis=1) + c.drift_m_per_sqrt_s ** 2 * dt)
    zx = np.stack([-dm[:, 1], dm[:, 0], np.zeros(n - 1)], axis=1)  # z x dm
    R, C, V, B = [], [], [], []  # blocks of row indices, column indices, values; (rows, right-hand side)
    for a in range(3):  # c_{k+1} - c_k - s_k dm - theta_k (z x dm) = -shift_{k+1}
        r = row + 3 * k + a
        R += [r] * 4
        C += [ic(k + 1, a), ic(k, a), i_s(k), i_h(k)]
        V += [w, -w, -w * dm[:, a], -w * zx[:, a]]
        B.append((r, -w * shift[1:, a]))
    row += 3 * (n - 1)
    ws = 1.0 / (c.scale_walk_per_sqrt_s * np.sqrt(dt))
    wh = 1.0 / (np.radians(c.heading_walk_deg_per_sqrt_s) * np.sqrt(dt))
    for idx, wt in ((i_s, ws), (i_h, wh)):
        r = row + k
        R += [r, r]
        C += [idx(k + 1), idx(k)]
        V += [wt, -wt]
        row += n - 1
    priors = [(ic(0, 0), 1 / c.start_std_m), (ic(0, 1), 1 / c.start_std_m), (ic(0, 2), 1 / c.start_std_m),
              (i_s(0), 1 / c.scale_std), (i_h(0), 1 / np.radians(c.heading_std_deg))]
    for col, wt in priors:
        R.append(np.array([row]))
        C.append(np.array([col]))
        V.append(np.array([wt]))
        row += 1
    for j in range(len(node)):
        for a in range(3):
            R.append(np.array([row]))
            C.append(np.array([ic(node[j], a)]))
            V.append(np.array([wf[j]]))
            B.append((np.array([row]), np.array([wf[j] * z[j, a]])))
            row += 1
    Rr = np.concatenate([np.broadcast_to(np.asarray(r), np.shape(v)) for r, v in zip(R, V, strict=True)])
    Cc = np.concatenate([np.broadcast_to(np.asarray(cc), np.shape(v)) for cc, v in zip(C, V, strict=True)])
    Vv = np.concatenate([np.asarray(v, float) for v in V])
    A = coo_matrix((Vv, (Rr, Cc)), shape=(row, 5 * n)).tocsr()
    b = np.zeros(row)
    for r, v in B:
        b[r] = v
    lu = splu((A.T @ A).tocsc())
    x = lu.solve(A.T @ b)
    corr = x[:3 * n].reshape(n, 3)
    # deleted residuals: r_j whitened, P_jj = W Sigma_cc(node) W; chi2 = r^T (I - P_jj)^-1 r
    nodes = np.unique(node)
    E = np.zeros((5 * n, 3 * len(nodes)))
    for m, k_ in enumerate(nodes):
        E[3 * k_:3 * k_ + 3, 3 * m:3 * m + 3] = np.eye(3)
    X = lu.solve(E)
    chi2 = np.zeros(len(keep))
    for j_all, j in zip(np.flatnonzero(keep), range(len(node)), strict=True):
        m = int(np.searchsorted(nodes, node[j]))
        P = X[3 * node[j]:3 * node[j] + 3, 3 * m:3 * m + 3] * wf[j] ** 2
        r = wf[j] * (corr[node[j]] - z[j])
        chi2[j_all] = float(r @ np.linalg.solve(np.eye(3) - P, r))
    return (corr, x[3 * n:4 * n], x[4 * n:5 * n]), chi2
