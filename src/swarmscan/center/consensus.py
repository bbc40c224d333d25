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
three drones the placement's part of each drone's error shrinks by about sqrt(3). From the maps alone nothing
absolute is observed — the mean of the placements stays — and nothing of the truth is read.

Two absolute references can join the same filter. Surveyed targets (:mod:`swarmscan.perception.targets`, when the
center is given a survey): a drone's keyframe showing a target pair gives its camera centre in the world frame
itself, an observation of ``e_i`` alone, which the maps' overlaps then carry to the others. The barometer
(``height_reference``): its height since the start is off only by its slow drift, bounded, where the map's z drifts
without bound; each drone's two drift states (now and at the start) are in the filter, and the comparison observes
``e_i,z`` against their difference.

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
from swarmscan.perception.corrections import DroneCorrections, TargetSighting
from swarmscan.perception.landmarks import LandmarkStore
from swarmscan.perception.targets import TargetConfig, TargetLocator

log = logging.getLogger(__name__)

_CHI2_GATE = {1: 10.83, 3: 14.16}  # 99.9 % by degrees of freedom


@dataclass(frozen=True)
class ConsensusConfig:
    """How the drones' frames are compared and pulled together."""

    enabled: bool = True
    """Compare the drones' maps where they meet and shift their frames towards each other. Flown on six seeds of
    the paper scenario (`bench/bench_error_budget.py --scenario paper --set seed=N --consensus on|off`): mean MAE
    0.707 -> 0.568 m, four seeds better, two worse (docs/localization.md)."""
    placement_std_m: float = 0.3
    """Prior spread of each frame's horizontal error (the hand placement), metres."""
    height_std_m: float = 0.15
    """Prior spread of each frame's vertical error (the barometer's offset), metres."""
    drift_m_per_sqrt_s: float = 0.01
    """Random walk of each frame's error with time (the map's drift), metres per square-root second."""
    height_drift_m_per_sqrt_s: float = 0.01
    """... of its vertical error (over the roof the map's z drifted by 0.4 m in 120 s, ~0.04 m per root second;
    only the barometer, ``height_reference``, observes it)."""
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
    confirm_map_observations: bool = True
    """A map observation is used only once a later one of the same two drones (either way round) agrees with it
    (within the 99.9 % point of their observation errors and the drift between them); until then it waits, for
    ``confirm_window_s``. The first observation of a pair meets a prior as wide as the placements (0.3 m a drone),
    so the filter's gate lets nearly anything through: on the `small` demo flight the only one taken, d0 on d1's
    roof map with 21 landmarks, was 1.4 m from the truth's offset and made both drones worse (MAE 0.38 / 0.77 m).
    Flown: six `small` seeds, mean MAE 0.494 -> 0.384 m (three better, three worse); `paper` seeds 42, 7, 3
    0.722 -> 0.516 m; `paper-targets` seeds 42 and 7 0.385 / 0.264 -> 0.405 / 0.274 m (docs/localization.md)."""
    confirm_window_s: float = 120.0
    """How long a map observation waits for another to agree with it, seconds (two drones' maps meet only where
    their sub-areas touch: on `small` the observations of a pair came 24-58 s apart)."""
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
    height_reference: bool = False
    """Observe each frame's vertical error against the barometer's height since the start (the map's z drifts
    without bound, over the roof by up to 1.3 m; the barometer's only by its slow drift), every ``height_every_s``.
    Off: flown on the paper scenario's seeds 42, 3, 11 (with ``height_drift_m_per_sqrt_s`` = 0.04) it bounded the
    one drifting drone (seed 11's d0: mean |z error| 0.70 -> 0.19 m) but the barometer's own drift cost the others
    up to 0.09 m of it; mean MAE 0.628 -> 0.563 m, all of it seed 11's (docs/localization.md)."""
    height_every_s: float = 10.0
    """How often each drone's height is compared with its barometer, seconds."""
    baro_drift_std_m: float = 0.15
    """Spread of the barometer's slow drift (stationary), metres: the reference is only this good."""
    baro_drift_tau_s: float = 60.0
    """Correlation time of the barometer's drift, seconds."""
    height_observation_std_m: float = 0.06
    """Error of one comparison besides the drift (the reading's noise, the estimate's own), metres."""
    targets: TargetConfig = field(default_factory=TargetConfig)
    """Surveyed targets, when the center is given a survey: each sighting observes one drone's frame error
    itself (absolute), which the maps' overlaps cannot."""

    def __post_init__(self) -> None:
        for name in ("placement_std_m", "height_std_m", "observation_std_m", "snapshot_every_s", "snapshot_window_s",
                     "confirm_window_s",
                     "max_offset_m", "height_every_s", "baro_drift_std_m", "baro_drift_tau_s",
                     "height_observation_std_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"consensus.{name} must be > 0, got {getattr(self, name)}")
        if min(self.drift_m_per_sqrt_s, self.height_drift_m_per_sqrt_s, self.min_interval_s, self.min_age_s) < 0 \
                or self.lag_s <= 0:
            raise ConfigError("consensus: drift_m_per_sqrt_s, height_drift_m_per_sqrt_s, min_interval_s and min_age_s "
                              "must be >= 0, lag_s > 0")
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
    j: int  # -1: the world frame itself (a surveyed target), whose error is 0; -2: the barometer (z only)
    offset_m: np.ndarray  # e_j(snapshot) - e_i(t_s); for the barometer (1,): its z minus the estimate's
    t_snapshot_s: float
    n_inliers: int  # landmarks, or markers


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
    last_target_s: float = -np.inf
    n_scale_fixes: int = 0  # times the targets' measurement of its map's scale rescaled its map
    n_flow_fixes: int = 0  # times two of its fixes measured its flow's scale
    last_height_s: float = -np.inf
    sightings: list[TargetSighting] = field(default_factory=list)
    taken: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (frame time it was taken at, shift)


def _copy_recent(store: LandmarkStore, t0_s: float, t1_s: float) -> LandmarkStore:
    """The landmarks created in [t0_s, t1_s], copied (what another drone's thread may search)."""
    created = store.created_s[:store.n]
    return store.subset(np.flatnonzero((created >= t0_s) & (created <= t1_s)))


class MapConsensus:
    """The drones' frame errors, estimated from their maps' overlaps (see the module docstring)."""

    def __init__(self, localizers: dict, config: ConsensusConfig | None = None, targets: TargetLocator | None = None):
        self.config = config or ConsensusConfig()
        c = self.config
        self.targets = targets
        """Finds the surveyed targets in a drone's keyframes (None: no survey, nothing absolute observed)."""
        self.ids = sorted(localizers)
        self._drones = {d: _Drone(k, localizers[d]) for k, d in enumerate(self.ids)}
        n = len(self.ids)
        # state: each frame's error e_d (3 per drone), then each barometer's drift now and at the start (2 per
        # drone; perfectly correlated at first) if they are used; the barometer's z since the start is off by their
        # difference
        self._m = (5 if c.height_reference else 3) * n
        self.x = np.zeros(self._m)
        self.P = np.zeros((self._m, self._m))
        self.P[:3 * n, :3 * n] = np.diag(np.tile([c.placement_std_m ** 2, c.placement_std_m ** 2,
                                                  c.height_std_m ** 2], n))
        if c.height_reference:
            self.P[3 * n:, 3 * n:] = np.kron(np.eye(n), np.full((2, 2), c.baro_drift_std_m ** 2))
        self._t_filter_s: float | None = None
        self._queue: list[_Observation] = []
        self._lock = threading.Lock()
        self._used = {"map": 0, "target": 0, "height": 0}
        self._refused = {"map": 0, "target": 0, "height": 0}
        self._pending: dict[tuple[int, int], list[_Observation]] = {}  # per pair of drones, map observations waiting
        self._unconfirmed = 0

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
            dr.taken.append((float(t_s), np.asarray(s, float).copy()))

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
        if c.height_reference and t_s - dr.last_height_s >= c.height_every_s:
            z_baro = getattr(loc, "barometric_z_m", lambda: None)()
            if z_baro is not None:
                dr.last_height_s = t_s
                with self._lock:  # the barometer's offset moved with the frame: back to where it was found
                    z_baro -= float(self._shift_until(dr, t_s)[2])
                    self._queue.append(_Observation(t_s, dr.index, -2,
                                                    np.array([z_baro - float(estimate.T_world_cam.t[2])]), t_s, 1))
        gray = getattr(estimate, "keyframe_gray", None)
        if not getattr(estimate, "is_keyframe", False) or gray is None:
            return
        if self.targets is not None and t_s - dr.last_target_s >= c.targets.every_s:
            fix = self.targets.locate(gray, estimate.T_world_cam)
            if fix is not None:
                dr.last_target_s = t_s
                dr.sightings.append(TargetSighting(float(t_s), fix.T_world_cam.t.copy(),
                                                   np.asarray(estimate.T_world_cam.t, float).copy(),
                                                   tuple(int(i) for i in fix.ids), float(fix.rms_px)))
                obs = _Observation(t_s, dr.index, -1, fix.T_world_cam.t - estimate.T_world_cam.t, t_s, len(fix.ids))
                with self._lock:
                    self._queue.append(obs)
                log.debug("%s t=%.1f: targets %s put it %s m from its own estimate (rms %.2f px)", drone_id, t_s,
                          fix.ids, np.round(obs.offset_m, 3), fix.rms_px)
                calibrate = getattr(loc, "calibrate_flow_on_fix", None)
                if c.targets.calibrate_flow_scale and calibrate is not None:
                    dr.n_flow_fixes += bool(calibrate(fix.T_world_cam.t, t_s))
                observe = getattr(loc, "observe_map_scale", None)
                if c.targets.observe_map_scale and observe is not None:
                    scale = self.targets.map_scale(fix, estimate.T_world_cam, estimate.visible_points_world,
                                                   estimate.visible_points_px)
                    if scale is not None:  # about the camera: the estimate, and so the offset above, stay put
                        since = t_s - c.targets.scale_window_s if c.targets.scale_window_s > 0 else None
                        b = observe(scale.ratio, scale.rel_std, estimate.T_world_cam.t, since_s=since)
                        dr.n_scale_fixes += b is not None
                        log.debug("%s t=%.1f: targets %s measure its map's scale %.4f on %d landmarks (rescaled by "
                                  "%s)", drone_id, t_s, fix.ids, scale.ratio, scale.n_points, b)
        if len(self.ids) < 2:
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

    def _predict(self, t_s: float) -> None:
        c = self.config
        if self._t_filter_s is not None and t_s > self._t_filter_s:
            dt = t_s - self._t_filter_s
            n = len(self.ids)
            e = np.arange(3 * n)
            self.P[e, e] += np.tile([c.drift_m_per_sqrt_s ** 2, c.drift_m_per_sqrt_s ** 2,
                                     c.height_drift_m_per_sqrt_s ** 2], n) * dt
            if self._m > 3 * n:  # the barometers' drift now decays towards 0; the start's stays
                phi = np.exp(-dt / c.baro_drift_tau_s)
                now = 3 * n + 2 * np.arange(n)
                F = np.ones(self._m)
                F[now] = phi
                self.x *= F
                self.P *= np.outer(F, F)
                self.P[now, now] += c.baro_drift_std_m ** 2 * (1.0 - phi ** 2)
        self._t_filter_s = t_s if self._t_filter_s is None else max(self._t_filter_s, t_s)

    @staticmethod
    def _kind(obs: _Observation) -> str:
        return "map" if obs.j >= 0 else ("target" if obs.j == -1 else "height")

    def _measurement(self, obs: _Observation) -> tuple[np.ndarray, np.ndarray]:
        """(z, H): what ``obs`` says of the state, in the frames as they are once every queued shift is taken."""
        kind = self._kind(obs)
        di = self._drones[self.ids[obs.i]]
        inf = np.inf
        n = len(self.ids)
        mine = self._shift_until(di, inf) - self._shift_until(di, obs.t_s)
        H = np.zeros((3, self._m))
        H[:, 3 * obs.i:3 * obs.i + 3] = -np.eye(3)
        if kind == "map":
            dj = self._drones[self.ids[obs.j]]
            z = obs.offset_m + (self._shift_until(dj, inf) - self._shift_until(dj, obs.t_snapshot_s)) - mine
            H[:, 3 * obs.j:3 * obs.j + 3] = np.eye(3)
        elif kind == "target":
            z = obs.offset_m - mine
        else:
            z = obs.offset_m - mine[2:]
            H = H[2:]
            H[0, 3 * n + 2 * obs.i] = 1.0
            H[0, 3 * n + 2 * obs.i + 1] = -1.0
        return z, H

    def _confirmed(self, a: _Observation, b: _Observation) -> bool:
        """Two map observations of the same pair of drones agree (each as e_high - e_low)."""
        c = self.config
        za, zb = self._measurement(a)[0], self._measurement(b)[0]
        za, zb = (za if a.i < a.j else -za), (zb if b.i < b.j else -zb)
        var = 2 * c.observation_std_m ** 2 + 2 * c.drift_m_per_sqrt_s ** 2 * abs(b.t_s - a.t_s)
        return float(np.sum((za - zb) ** 2)) / var <= _CHI2_GATE[3]

    def _observe(self, obs: _Observation) -> None:
        c = self.config
        if self._kind(obs) == "map" and c.confirm_map_observations:
            pair = (min(obs.i, obs.j), max(obs.i, obs.j))
            waiting = []
            for old in self._pending.get(pair, []):
                if obs.t_s - old.t_s <= c.confirm_window_s:
                    waiting.append(old)
                else:
                    self._unconfirmed += 1
                    log.debug("consensus: %s in %s's map at t=%.1f never confirmed: dropped", self.ids[old.i],
                              self.ids[old.j], old.t_s)
            agree, still = [], []
            for old in waiting:
                (agree if self._confirmed(old, obs) else still).append(old)
            self._pending[pair] = still
            if not agree:
                self._pending[pair].append(obs)
                return
            for old in agree:
                self._take(old, obs.t_s)
        self._take(obs, obs.t_s)

    def _take(self, obs: _Observation, t_now_s: float) -> None:
        """Filter one observation; the shifts it calls for take effect ``lag_s`` after ``t_now_s``."""
        c = self.config
        self._predict(obs.t_s)
        kind = self._kind(obs)
        z, H = self._measurement(obs)
        y = z - H @ self.x
        std = {"map": c.observation_std_m, "target": c.targets.observation_std_m,
               "height": c.height_observation_std_m}[kind]
        S = H @ self.P @ H.T + np.eye(len(z)) * std ** 2
        other = f"{self.ids[obs.j]}'s map" if kind == "map" else ("the survey's targets" if kind == "target"
                                                                   else "its barometer")
        # Absolute references are not gated on the filter's belief: their errors are bounded (the targets' own
        # checks refuse a doubtful pose), the frame's drift is not — a random walk only models it, and on a first
        # row it ran 0.9 m in 15 s (the bootstrap's scale): once refused, a growing drift would be refused for good.
        gated = kind == "map" and float(y @ np.linalg.solve(S, y)) > _CHI2_GATE[len(z)]
        if float(np.linalg.norm(y)) > c.max_offset_m or gated:
            self._refused[kind] += 1
            log.debug("consensus: %s in %s at t=%.1f refused (%s m from the expected)", self.ids[obs.i], other,
                      obs.t_s, np.round(y, 3))
            return
        K = self.P @ H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        self.P = (np.eye(self._m) - K @ H) @ self.P
        self.P = 0.5 * (self.P + self.P.T)
        self._used[kind] += 1
        t_eff = t_now_s + c.lag_s
        for d in self.ids:
            k = self._drones[d].index
            e = self.x[3 * k:3 * k + 3].copy()
            if float(np.linalg.norm(e)) > 1e-3:
                self._drones[d].shifts.append((t_eff, -e))
                self.x[3 * k:3 * k + 3] = 0.0
        log.log(logging.INFO if float(np.linalg.norm(z)) > 0.1 else logging.DEBUG,
                "consensus: %s seen in %s at t=%.1f (%d %s), offset %s m; frames shifted", self.ids[obs.i], other,
                obs.t_s, obs.n_inliers, {"map": "landmarks", "target": "markers", "height": "reading"}[kind],
                np.round(z, 2))

    @property
    def n_observations(self) -> int:
        return self._used["map"]

    @property
    def n_refused(self) -> int:
        return self._refused["map"]

    @property
    def n_target_observations(self) -> int:
        return self._used["target"]

    def corrections(self) -> dict[str, DroneCorrections]:
        """Per drone, what corrected its frame during the flight (for a smoother after it)."""
        return {d: DroneCorrections(list(self._drones[d].sightings),
                                    [(t, s.copy()) for t, s in self._drones[d].taken],
                                    list(getattr(self._drones[d].localizer, "corrections_taken", [])))
                for d in self.ids}

    def health(self) -> dict:
        """Observations used and refused, and each drone's total shift (for the run's metrics)."""
        return {"observations": int(self._used["map"]), "refused": int(self._refused["map"]),
                "unconfirmed": int(self._unconfirmed + sum(len(w) for w in self._pending.values())),
                "target_observations": int(self._used["target"]), "target_refused": int(self._refused["target"]),
                "height_observations": int(self._used["height"]), "height_refused": int(self._refused["height"]),
                "target_scale_fixes": int(sum(dr.n_scale_fixes for dr in self._drones.values())),
                "target_flow_fixes": int(sum(dr.n_flow_fixes for dr in self._drones.values())),
                "shift_m": {d: np.round(self._shift_until(self._drones[d], np.inf), 3).tolist() for d in self.ids}}
