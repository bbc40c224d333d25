"""The optical flow's scale and the local scale of the map, estimated together.

Two unknown scales meet whenever the drone moves horizontally under PnP:

* ``g = log(reported / true flow speed)`` — a constant of the drone (a few per cent, its flow sensor's error);
* ``a = log(map / true length)`` of the part of the map the camera is tracking now — zero after the bootstrap
  and the barometer's corrections, but it drifts slowly wherever the map is extended by triangulation alone
  (monocular scale drift: over a 45 m roof crossing a few per cent, i.e. metres).

A window of flow displacement against map displacement observes only their difference, ``g - a``. The barometer
separates them: on every climb its slope against the visual height observes ``-a`` (metric and unbiased), so on
the facades, where the snake climbs one row at a time, ``g`` is learnt against a map the barometer vouches for.
Over a roof there are no climbs; ``g`` is then known (a constant) and the flow windows keep observing ``a`` —
the drift the map would otherwise carry into the back facade. Learning the flow scale against the map alone (a
low-pass of the ratio, the former approach) made the flow follow the map's drift instead of measuring it.

:class:`FlowMapScaleFilter` is a two-state linear Kalman filter on ``x = [g, a]``; ``a`` random-walks with the
distance flown. The localizer applies a correction when the filter's ``a`` is significant and tells the filter
(``map_rescaled``), which moves ``a`` back by the applied amount.

When tracking resumes on a piece of map triangulated afresh (after a gap with no landmark in view, e.g. while
the gimbal turned from a roof to the next facade), that piece's scale owes nothing to the map before: it comes
from a few keyframes placed by the flow and an IMU-predicted rotation, and a fraction of a degree of rotation
error over a metre's baseline puts its depths off by several per cent. ``new_map`` gives ``a`` its new-map prior again;
without it, the first windows on such a piece (6-7 % off on the paper flight's back facade) were gated out as
outliers against a map believed right to 1 %, and the drone flew on the wrong scale for metres.

The map can also change scale within metres with no gap to tell: each stretch of it is triangulated from
keyframe pairs ~0.6 m apart, placed to a few centimetres and tenths of a degree, so a stretch's landmarks can all
come out several per cent off (4-9 % on the paper flight's top row). The windows then disagree with the filter
one after another, by about twice their expected spread each; a two-sided CUSUM test on their normalised
innovations notices the run and gives the map's scale its uncertainty back (``detect_scale_changes``). Off by
default: replayed on recorded stretches it helped the top rows, but in closed-loop flights of three seeds of the
paper scenario it did not (mean MAE 0.85 m without it, 0.96 m with it; see docs/localization.md).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError

logger = logging.getLogger(__name__)

_CHI2_1DOF_GATE = 8.81  # 99.7 %


@dataclass(frozen=True)
class FlowScaleConfig:
    """Noise model of the flow/map scale filter and when its map corrections are applied."""

    window_s: float = 2.0
    """Flow displacement is compared with the map's displacement over windows this long, seconds."""
    min_move_m: float = 0.8
    """A window counts once the drone has moved at least this far horizontally in it, metres."""
    window_disp_std_m: float = 0.03
    """Error of one window's displacement comparison (flow white noise integrated, the two PnP end points),
    metres; the window's relative error is this over its length."""
    flow_prior_std: float = 0.05
    """Prior uncertainty of the flow scale (relative): low-cost flow sensors are off by a few per cent."""
    map_prior_std: float = 0.02
    """Prior uncertainty of the map's scale before the barometer has seen a climb (relative)."""
    map_drift_per_sqrt_m: float = 0.0015
    """Random walk of the local map scale per square root of a metre flown (monocular scale drift)."""
    flow_drift_per_sqrt_s: float = 1e-5
    """Random walk of the flow scale per square root of a second (it is a constant of the drone)."""
    max_window_deviation: float = 0.2
    """A window whose ratio is farther than this from 1 (relative) is an outlier (a PnP jump, a turn)."""
    correct_map: bool = True
    """Apply the estimated map scale error to the map being tracked (else only the flow scale is learnt)."""
    min_baro_windows_for_correction: int = 1
    """The map is corrected only once the barometer has seen this many climbs: before, a flow window cannot
    tell the flow's error from the map's. (Waiting for the flow scale to be known to 1 % kept a nadir test
    flight with 1.5 m climbs from ever correcting: MAE 0.48 m against 0.20 m.)"""
    min_correction: float = 0.003
    """A map correction is applied once the estimated relative scale error exceeds this (the posterior mean is
    applied as it is: waiting for significance would leave a saw-tooth of errors the size of its uncertainty)."""
    max_step_correction: float = 0.02
    """At most this relative correction at a time (the rest follows on the next windows)."""
    flow_placed_maps_correlated: bool = False
    """The first map and every piece triangulated afresh during a gap take their scale from the keyframes the flow
    placed (the filter's position, the flow's speed over its learnt scale), so their scale error is the flow
    scale's error plus the triangulation's: start them with that correlation (``map_prior_std`` and
    ``new_map_prior_std`` then being the triangulation's part). Without it the two start independent, and the
    first row's windows, which see only the triangulation's error (the bootstrap map is off by 2-3 %, the flow by
    its own error, which the map shares), put most of it into the flow's scale: on a paper flight one drone's
    flow scale was learnt 2.3 % low on its first row from a flow right to 0.05 %, the climbs pulled it back only
    to -1.2 % over the facade, and the windows kept the map ~1.5 % too large against the barometer all the way up.
    Off: replayed on the paper scenario's first 200 s, seed 7 MAE 0.440 -> 0.417 m, seed 42 0.350 -> 0.421 m."""
    fix_baseline_m: float = 15.0
    """Two absolute fixes of the camera (surveyed targets) this far apart horizontally, or farther, measure the
    flow's scale directly: the raw flow integrated between them against the fixes' displacement, metres
    (:meth:`FlowMapScaleFilter.observe_flow_scale`)."""
    fix_disp_std_m: float = 0.1
    """Error of that displacement comparison from the two fixes (a few centimetres each), metres; the
    measurement's relative error is the total over the baseline."""
    fix_flow_std_m_per_sqrt_s: float = 0.015
    """... and from the flow between them, growing with the time between the fixes, metres per square-root second:
    its white noise integrated (0.05 m/s at 20 Hz: 0.011) and the estimated heading's wander, which turns the
    flow's displacement on each snake row by a different angle."""
    climbs_move_flow_within_s: float = 20.0
    """A climb moves the flow's scale (through the correlation the flow windows left between it and the map's)
    only if a flow window was taken within this long before it, seconds (0: always). Why: a window says "the flow
    over the map in view", and what a climb later finds of the map's scale says something of the flow only while
    the map in view is the one the windows compared the flow with. Without windows for minutes (the position
    filter refusing PnP, which is when they are not taken) that link is stale, and each climb's correction moved
    the flow's scale anyway: on a flight with a perfect barometer one drone's flow scale went 1.03 -> 1.078 (the
    truth 0.986) over twelve climbs and 140 s without a window, and its roof came out 8 % short; replayed with
    20 s, MAE 0.593 -> 0.387 m, the flow's scale 0.989 at the end. Flown on twelve ``paper-targets`` seeds against
    0 (docs/localization.md): mean MAE 0.295 -> 0.291 m, lower on eight, the same on
    three, higher on one. (With ``flow_placed_maps_correlated``, off, a new piece's correlation with the flow is
    its prior's, which this age does not see: the rule holds that back too.)"""
    new_map_prior_std: float = 0.05
    """Prior uncertainty of the scale of a piece of map triangulated afresh during a gap with no landmark in view
    (relative): its keyframes' rotations came from the IMU alone."""

    detect_scale_changes: bool = False
    """Watch the flow windows for a run of same-signed innovations (a two-sided CUSUM test on the normalised
    innovations) and, when it fires, give the map's scale ``scale_change_std`` more uncertainty: the map can
    change scale within metres (a new stretch triangulated from a few noisy keyframe pairs: 4-9 % on the paper
    flight's top row, where the flow was right to 0.2 %), far faster than its random walk allows, and the filter
    then discounted window after window as noise. Off by default: not better in closed-loop flights (module
    docstring)."""
    cusum_slack: float = 0.5
    """CUSUM slack per window, in innovation standard deviations (the drift of the test under no change)."""
    cusum_threshold: float = 3.0
    """CUSUM decision threshold, in innovation standard deviations."""
    scale_change_std: float = 0.03
    """Uncertainty added to the map's scale when a change is detected (relative)."""
    scale_change_max_flow_std: float = 0.01
    """The test may fire only once the flow's scale is known to this (relative): before, a run of windows cannot
    tell a change of the map from the flow's own error, and firing would hand the flow's error to the map (on the
    rendered test sequence it fired after 10 windows at 1.8 % and the map was scaled 3 % more than without it)."""

    def __post_init__(self) -> None:
        for name in ("window_s", "min_move_m", "window_disp_std_m", "flow_prior_std", "map_prior_std",
                     "fix_baseline_m", "fix_disp_std_m", "fix_flow_std_m_per_sqrt_s",
                     "new_map_prior_std", "cusum_threshold", "scale_change_std",
                     "scale_change_max_flow_std"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"flow_scale.{name} must be > 0, got {getattr(self, name)}")
        if not self.climbs_move_flow_within_s >= 0:
            raise ConfigError(f"flow_scale.climbs_move_flow_within_s must be >= 0 (0: always), got "
                              f"{self.climbs_move_flow_within_s}")
        if self.map_drift_per_sqrt_m < 0 or self.flow_drift_per_sqrt_s < 0:
            raise ConfigError("flow_scale random walks must be >= 0")
        if self.cusum_slack < 0:
            raise ConfigError(f"flow_scale.cusum_slack must be >= 0, got {self.cusum_slack}")


class FlowMapScaleFilter:
    """Kalman filter on ``[log flow scale, log local map scale]`` (both relative to the truth)."""

    def __init__(self, config: FlowScaleConfig | None = None) -> None:
        self.config = config or FlowScaleConfig()
        c = self.config
        self.x = np.zeros(2)
        self.P = np.diag([c.flow_prior_std ** 2, c.map_prior_std ** 2])
        self.n_flow_windows = 0
        self.n_baro_windows = 0
        self.total_correction = 1.0
        """Product of every map correction applied from this filter."""
        self.n_new_maps = 0
        """How many times tracking resumed on a piece of map triangulated afresh."""
        self.n_flow_fixes = 0
        """How many direct measurements of the flow's scale (between absolute fixes) were taken."""
        self.n_scale_changes = 0
        """How many times the flow windows' CUSUM test found the map's scale changed."""
        self._cusum = np.zeros(2)  # (rising, falling) sums of normalised innovations

    @property
    def flow_scale(self) -> float:
        """Estimated reported / true optical-flow speed."""
        return float(math.exp(self.x[0]))

    @property
    def map_scale_error(self) -> float:
        """Estimated map / true length of the map being tracked, minus 1."""
        return float(math.expm1(self.x[1]))

    def predict(self, distance_m: float, dt_s: float) -> None:
        """The map scale random-walks with the distance flown, the flow scale (barely) with time."""
        c = self.config
        self.P[1, 1] += c.map_drift_per_sqrt_m ** 2 * max(distance_m, 0.0)
        self.P[0, 0] += c.flow_drift_per_sqrt_s ** 2 * max(dt_s, 0.0)

    def _innovation(self, y: float, H: np.ndarray, r: float) -> tuple[float, float]:
        """An observation ``y = H x + noise(r)``'s innovation and its variance."""
        return y - float(H @ self.x), float(H @ self.P @ H) + r

    def _update(self, y: float, H: np.ndarray, r: float, gate: bool = True, move_flow: bool = True) -> bool:
        innov, S = self._innovation(y, H, r)
        if gate and innov * innov > _CHI2_1DOF_GATE * S:
            return False
        K = self.P @ H / S
        if not move_flow:
            K[0] = 0.0  # the flow's scale considered, not estimated, by this update (Joseph form stays right)
        self.x = self.x + K * innov
        I_KH = np.eye(2) - np.outer(K, H)
        self.P = I_KH @ self.P @ I_KH.T + np.outer(K, K) * r
        return True

    def observe_flow_window(self, ratio: float, length_m: float) -> bool:
        """One window: flow displacement over map displacement (projected), over ``length_m`` metres of map.

        Returns False if rejected (outlier or gated out)."""
        c = self.config
        if not (np.isfinite(ratio) and ratio > 0 and abs(ratio - 1.0) <= c.max_window_deviation):
            return False
        rel_std = c.window_disp_std_m / max(length_m, 1e-6)
        H = np.array([1.0, -1.0])
        if c.detect_scale_changes:
            self._watch_for_scale_change(math.log(ratio), H, rel_std ** 2)
        ok = self._update(math.log(ratio), H, rel_std ** 2)
        self.n_flow_windows += ok
        return ok

    def _watch_for_scale_change(self, y: float, H: np.ndarray, r: float) -> None:
        """Two-sided CUSUM on this window's normalised innovation (clipped at the gate, so that one PnP jump
        cannot fire it alone); when it fires, the map's scale gets ``scale_change_std`` more variance."""
        c = self.config
        innov, S = self._innovation(y, H, r)
        gate = math.sqrt(_CHI2_1DOF_GATE)
        z = float(np.clip(innov / math.sqrt(S), -gate, gate))
        self._cusum = np.maximum(0.0, self._cusum + np.array([z, -z]) - c.cusum_slack)
        if float(self._cusum.max()) > c.cusum_threshold and math.sqrt(self.P[0, 0]) <= c.scale_change_max_flow_std:
            self.P[1, 1] += c.scale_change_std ** 2
            self._cusum[:] = 0.0
            self.n_scale_changes += 1
            logger.debug("map scale change detected by the flow windows (%d so far)", self.n_scale_changes)

    def observe_baro_window(self, slope: float, rel_std: float, gate: bool = True,
                            since_flow_window_s: float | None = None) -> bool:
        """One climb: barometric over visual height change (true / map length), with its relative error; ``gate``
        False takes it whatever the filter believes (a measurement whose own checks bound its error).
        ``since_flow_window_s``: how long ago the last flow window was taken, which decides with
        ``climbs_move_flow_within_s`` whether the climb may move the flow's scale (None: none yet, or not told;
        then it may: a correlation there is the prior's, not a window's)."""
        if not (np.isfinite(slope) and slope > 0 and rel_std > 0):
            return False
        within = self.config.climbs_move_flow_within_s
        move_flow = within <= 0 or since_flow_window_s is None or since_flow_window_s <= within
        ok = self._update(math.log(slope), np.array([0.0, -1.0]), rel_std ** 2, gate, move_flow)
        self.n_baro_windows += ok
        return ok

    def observe_flow_scale(self, ratio: float, rel_std: float) -> bool:
        """A direct measurement of the flow's scale (reported over true displacement, with its relative error): the
        raw flow integrated between two absolute fixes of the drone against the fixes' displacement. It observes
        ``g`` alone, where a flow window observes ``g - a`` and a climb ``a``; gated like them (a wrong fix is
        refused). Returns False if refused."""
        if not (np.isfinite(ratio) and ratio > 0 and rel_std > 0):
            return False
        ok = self._update(math.log(ratio), np.array([1.0, 0.0]), rel_std ** 2)
        self.n_flow_fixes += ok
        return ok

    def absolute_correction(self, slope: float, rel_std: float, min_correction: float,
                            gate: bool = True, since_flow_window_s: float | None = None) -> float | None:
        """An observation of the map's whole scale (true over map length, like a climb's, with its relative
        error), and the factor to scale the map by so that it agrees with the posterior — already booked
        (:meth:`map_rescaled`). None if the observation is gated out (``gate``) or the correction is below
        ``min_correction``: the caller then leaves the map as it is. ``since_flow_window_s`` as for
        :meth:`observe_baro_window`."""
        if not self.observe_baro_window(slope, rel_std, gate, since_flow_window_s):
            return None
        b = 1.0 / (1.0 + self.map_scale_error)
        if abs(b - 1.0) < min_correction:
            return None
        self.map_rescaled(b)
        return b

    def map_rescaled(self, factor: float) -> None:
        """The map being tracked was multiplied by ``factor`` (by this filter's correction or another's)."""
        self.x[1] += math.log(factor)

    def new_map(self, placed_by_flow: bool = False) -> None:
        """The camera now tracks a piece of map triangulated afresh: its scale error is new, independent of the
        old one, and as uncertain as the new-map prior. ``placed_by_flow``: its keyframes were placed by the flow
        (a gap with no landmark in view), so with ``flow_placed_maps_correlated`` it shares the flow scale's error
        (:meth:`map_from_flow`); else it is independent of it too."""
        self._restart_map(self.config.new_map_prior_std, placed_by_flow)
        self.n_new_maps += 1

    def map_from_flow(self) -> None:
        """The first map was just triangulated from keyframes the flow placed: with ``flow_placed_maps_correlated``
        its scale error is the flow scale's error plus ``map_prior_std`` of triangulation (else nothing changes)."""
        if self.config.flow_placed_maps_correlated:
            self._restart_map(self.config.map_prior_std, True)

    def _restart_map(self, triangulation_std: float, placed_by_flow: bool) -> None:
        # the map's length over the truth is the flow's error left after its learnt scale, times the triangulation's:
        # a = (g_true - x[0]) + e, so its error has the flow scale's variance, and covariance with it
        shared = float(self.P[0, 0]) if placed_by_flow and self.config.flow_placed_maps_correlated else 0.0
        self.x[1] = 0.0
        self.P[0, 1] = self.P[1, 0] = shared
        self.P[1, 1] = shared + triangulation_std ** 2
        self._cusum[:] = 0.0

    def proposed_correction(self) -> float | None:
        """Factor to multiply the tracked map by, or None while the error is small."""
        c = self.config
        if not c.correct_map:
            return None
        a = float(self.x[1])
        if abs(a) < c.min_correction or self.n_baro_windows < c.min_baro_windows_for_correction:
            return None
        step = float(np.clip(-a, -c.max_step_correction, c.max_step_correction))
        return math.exp(step)
