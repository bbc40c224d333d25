"""Where each drone's map sits relative to the others': the drones' frames pulled together where their maps meet.

Each drone's localizer builds its map in its own copy of the world frame, offset from the true one by the hand
placement of the drone at its start (0.3 m per axis in the paper scenario, which nothing on board observes) and by
its drift since. Neighbouring drones' sub-areas share a strip of the building (a camera at D = 5 m sees ~5 m past
its sub-area's border), so at a keyframe there a drone can find its neighbour's landmarks in its image and solve
its camera's centre on them: the difference to its own estimate is the offset between the two frames. Replayed on
the paper scenario's front facade (seed 42, 0-195 s; `bench/bench_consensus_offsets.py`), such offsets matched the
truth's to a median of 2-4 cm per axis (90th percentile 5-13 cm, the largest along the row), while
the frames themselves were 0.3-0.7 m apart — except on the other drone's first row (its bootstrap scale: 0.2-0.3 m
along the row, hence ``skip_first_s``); over the roof one direction's offsets were up to 0.8 m off (a piece of
the other map triangulated off scale), which the filter's gate refuses.

:class:`MapConsensus` is a Kalman filter on the stacked frame errors ``e_d`` (3 per drone: prior the placement's
spread, a random walk for the drift). An observation says ``e_j - e_i``; after each, every drone's estimated error
is removed from its frame (``DroneLocalizer.shift_frame``), so that all frames move towards their common mean: with
three drones the placement's part of each drone's error shrinks by about sqrt(3). Nothing absolute is observed —
the mean of the placements stays — and nothing of the truth is read.

Determinism: the localizers run in worker threads, so nothing here reads a map while its owner changes it, and
nothing depends on which drone's thread ran first. Each drone publishes a copy of its recent landmarks every
``snapshot_every_s``; another uses only copies published at least ``lag_s`` before its frame (in lock-step every
drone has passed that time). Observations are queued and filtered in time order once every drone is past them
(``lag_s`` later), and the shifts they call for take effect ``lag_s`` after the observation, at each drone's first
frame from then on; the offsets are converted for the shifts applied between the copy, the observation and now.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.perception.landmarks import LandmarkStore

log = logging.getLogger(__name__)

_CHI2_3DOF_GATE = 14.16


@dataclass(frozen=True)
class ConsensusConfig:
    """How the drones' frames are compared and pulled together."""

    enabled: bool = True
    """Compare the drones' maps where they meet and shift their frames towards each other. Flown on six seeds of
    the paper scenario (`bench/bench_error_budget.py --scenario paper --set seed=N --consensus on|off`): mean MAE
    0.707 -> 0.568 m, four seeds better, two worse (README)."""
    placement_std_m: float = 0.3
    """Prior spread of each frame's horizontal error (the hand placement), metres."""
    height_std_m: float = 0.15
    """Prior spread of each frame's vertical error (the barometer's offset), metres."""
    drift_m_per_sqrt_s: float = 0.01
    """Random walk of each frame's error with time (the map's drift), metres per square-root second."""
    observation_std_m: float = 0.05
    """Error of one offset observation per axis, metres (replayed: median 2-4 cm, 90th percentile 5-13 cm)."""
    min_interval_s: float = 5.0
    """At most one observation per ordered pair of drones in this long (consecutive keyframes see the same
    landmarks: their errors are not independent), seconds."""
    min_inliers: int = 20
    """Landmarks of the other map an observation must rest on."""
    min_inlier_ratio: float = 0.6
    """... and the share of the landmarks found that they must be (fewer: wrong matches, or a map bent there)."""
    skip_first_s: float = 30.0
    """Landmarks a drone triangulated in this long after its first frame are not offered to the others, seconds:
    the first row's map has the bootstrap's scale (3-5 % off until the climbs correct it), so the offsets found
    on it were 0.2-0.3 m off along the row where later ones were within 5 cm (replayed, seed 42)."""
    max_offset_m: float = 2.0
    """An observation farther than this from what the filter expects is refused (a wrong match), metres."""
    snapshot_every_s: float = 2.0
    """How often each drone publishes a copy of its recent landmarks, seconds."""
    snapshot_window_s: float = 60.0
    """The copy holds the landmarks created in this long before it, seconds."""
    min_age_s: float = 2.0
    """Only landmarks at least this old are copied (younger ones are still being refined), seconds."""
    lag_s: float = 1.0
    """Copies, observations and shifts are used this long after they were made, seconds (see the module
    docstring: in lock-step every drone has passed that time)."""
    search_radius_px: int = 40
    """Search radius around a landmark's predicted pixel, pixels (the frames can be 0.7 m apart at first)."""
    max_view_change_deg: float = 45.0
    """Landmarks seen from within this angle of their creating view are searched, degrees (two neighbours see
    their shared strip from either side)."""

    def __post_init__(self) -> None:
        for name in ("placement_std_m", "height_std_m", "observation_std_m", "snapshot_every_s", "snapshot_window_s",
                     "max_offset_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"consensus.{name} must be > 0, got {getattr(self, name)}")
        if self.drift_m_per_sqrt_s < 0 or self.min_interval_s < 0 or self.min_age_s < 0 or self.lag_s <= 0:
            raise ConfigError("consensus: drift_m_per_sqrt_s, min_interval_s and min_age_s must be >= 0, lag_s > 0")
        if not 0 <= self.min_inlier_ratio <= 1 or self.skip_first_s < 0:
            raise ConfigError(f"consensus: min_inlier_ratio ({self.min_inlier_ratio}) must be in [0, 1] and "
                              f"skip_first_s ({self.skip_first_s}) >= 0")
        if self.min_inliers < 6 or self.search_radius_px < 1:
            raise ConfigError(f"consensus: min_inliers ({self.min_inliers}) must be >= 6 and search_radius_px "
                              f"({self.search_radius_px}) >= 1")


@dataclass
class _Snapshot:
    t_s: float
    store: LandmarkStore


@dataclass
class _Observation:
    t_s: float
    i: int
    j: int
    offset_m: np.ndarray  # e_j(snapshot) - e_i(t_s)
    t_snapshot_s: float
    n_inliers: int


@dataclass
class _Drone:
    index: int
    localizer: object
    snapshots: list[_Snapshot] = field(default_factory=list)
    shifts: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (effective time, shift), queued in order
    applied: int = 0  # how many of ``shifts`` the localizer has taken
    last_snapshot_s: float = -np.inf
    first_frame_s: float | None = None
    last_obs_s: dict[str, float] = field(default_factory=dict)


def _copy_recent(store: LandmarkStore, t0_s: float, t1_s: float) -> LandmarkStore:
    """The landmarks created in [t0_s, t1_s], copied (what another drone's thread may search)."""
    created = store.created_s[:store.n]
    return store.subset(np.flatnonzero((created >= t0_s) & (created <= t1_s)))


class MapConsensus:
    """The drones' frame errors, estimated from their maps' overlaps (see the module docstring)."""

    def __init__(self, localizers: dict, config: ConsensusConfig | None = None):
        self.config = config or ConsensusConfig()
        c = self.config
        self.ids = sorted(localizers)
        self._drones = {d: _Drone(k, localizers[d]) for k, d in enumerate(self.ids)}
        n = len(self.ids)
        self.x = np.zeros(3 * n)
        self.P = np.diag(np.tile([c.placement_std_m ** 2, c.placement_std_m ** 2, c.height_std_m ** 2], n))
        self._t_filter_s: float | None = None
        self._queue: list[_Observation] = []
        self._lock = threading.Lock()
        self.n_observations = 0
        self.n_refused = 0

    # ------------------------------------------------------------------ called from each drone's thread
    def before_update(self, drone_id: str, t_s: float) -> None:
        """Filter the observations every drone is past, then give this drone the shifts now due."""
        with self._lock:
            self._process(t_s - self.config.lag_s)
            dr = self._drones[drone_id]
            if dr.first_frame_s is None:
                dr.first_frame_s = t_s
            due = [s for te, s in dr.shifts[dr.applied:] if te <= t_s]
            dr.applied += len(due)
        for s in due:
            dr.localizer.shift_frame(s)

    def after_update(self, drone_id: str, estimate, t_s: float) -> None:
        """Publish this drone's recent landmarks when due, and on keyframes look for the others' in its image."""
        c = self.config
        dr = self._drones[drone_id]
        loc = dr.localizer
        if t_s - dr.last_snapshot_s >= c.snapshot_every_s:
            t0 = max(t_s - c.snapshot_window_s, (dr.first_frame_s or 0.0) + c.skip_first_s)
            store = _copy_recent(loc.landmarks, t0, t_s - c.min_age_s)
            with self._lock:
                dr.snapshots = [*dr.snapshots[-2:], _Snapshot(t_s, store)]
            dr.last_snapshot_s = t_s
        gray = getattr(estimate, "keyframe_gray", None)
        if not getattr(estimate, "is_keyframe", False) or gray is None:
            return
        for other in self.ids:
            if other == drone_id or t_s - dr.last_obs_s.get(other, -np.inf) < c.min_interval_s:
                continue
            with self._lock:
                snaps = [s for s in self._drones[other].snapshots if s.t_s <= t_s - c.lag_s]
            if not snaps or snaps[-1].store.n < c.min_inliers:
                continue
            snap = snaps[-1]
            found = loc.locate_in(snap.store, gray, estimate.T_world_cam, c.search_radius_px,
                                  np.radians(c.max_view_change_deg))
            if found is None or found[1] < max(c.min_inliers, c.min_inlier_ratio * found[2]):
                continue
            centre, n_inl, _ = found
            dr.last_obs_s[other] = t_s
            obs = _Observation(t_s, dr.index, self._drones[other].index, centre - estimate.T_world_cam.t,
                               snap.t_s, n_inl)
            with self._lock:
                self._queue.append(obs)
            log.debug("%s t=%.1f: in %s's map (copy of t=%.1f) %s m from its own estimate, %d landmarks", drone_id,
                      t_s, other, snap.t_s, np.round(obs.offset_m, 3), n_inl)

    # ------------------------------------------------------------------ the filter (under the lock)
    @staticmethod
    def _shift_until(dr: _Drone, t_s: float) -> np.ndarray:
        total = np.zeros(3)
        for te, s in dr.shifts:
            if te <= t_s:
                total = total + s
        return total

    def _process(self, t_until_s: float) -> None:
        ready = sorted((o for o in self._queue if o.t_s <= t_until_s), key=lambda o: (o.t_s, o.i, o.j))
        if not ready:
            return
        self._queue = [o for o in self._queue if o.t_s > t_until_s]
        for obs in ready:
            self._observe(obs)

    def _observe(self, obs: _Observation) -> None:
        c = self.config
        if self._t_filter_s is not None and obs.t_s > self._t_filter_s:
            self.P[np.diag_indices_from(self.P)] += c.drift_m_per_sqrt_s ** 2 * (obs.t_s - self._t_filter_s)
        self._t_filter_s = obs.t_s if self._t_filter_s is None else max(self._t_filter_s, obs.t_s)
        di, dj = self._drones[self.ids[obs.i]], self._drones[self.ids[obs.j]]
        inf = np.inf
        # in the frames as they are once every queued shift is taken
        z = (obs.offset_m + (self._shift_until(dj, inf) - self._shift_until(dj, obs.t_snapshot_s))
             - (self._shift_until(di, inf) - self._shift_until(di, obs.t_s)))
        n = len(self.ids)
        H = np.zeros((3, 3 * n))
        H[:, 3 * obs.j:3 * obs.j + 3] = np.eye(3)
        H[:, 3 * obs.i:3 * obs.i + 3] = -np.eye(3)
        y = z - H @ self.x
        S = H @ self.P @ H.T + np.eye(3) * c.observation_std_m ** 2
        if float(np.linalg.norm(y)) > c.max_offset_m or float(y @ np.linalg.solve(S, y)) > _CHI2_3DOF_GATE:
            self.n_refused += 1
            log.debug("consensus: %s in %s's map at t=%.1f refused (%s m from the expected)", self.ids[obs.i],
                      self.ids[obs.j], obs.t_s, np.round(y, 3))
            return
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        self.P = (np.eye(3 * n) - K @ H) @ self.P
        self.P = 0.5 * (self.P + self.P.T)
        self.n_observations += 1
        t_eff = obs.t_s + c.lag_s
        for d in self.ids:
            k = self._drones[d].index
            e = self.x[3 * k:3 * k + 3].copy()
            if float(np.linalg.norm(e)) > 1e-3:
                self._drones[d].shifts.append((t_eff, -e))
                self.x[3 * k:3 * k + 3] = 0.0
        log.log(logging.INFO if float(np.linalg.norm(z)) > 0.1 else logging.DEBUG,
                "consensus: %s seen in %s's map at t=%.1f (%d landmarks), offset %s m; frames shifted",
                self.ids[obs.i], self.ids[obs.j], obs.t_s, obs.n_inliers, np.round(z, 2))

    def health(self) -> dict:
        """Observations used and refused, and each drone's total shift (for the run's metrics)."""
        return {"observations": int(self.n_observations), "refused": int(self.n_refused),
                "shift_m": {d: np.round(self._shift_until(self._drones[d], np.inf), 3).tolist() for d in self.ids}}
