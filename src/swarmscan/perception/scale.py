"""The map's metric scale, observed from the barometer whenever the drone climbs or descends.

A monocular map gets its scale once, from the telemetry over the first baseline, and keeps it (the localizer
triangulates from visual poses) — and loses it slowly as triangulation extends the map. The optical flow cannot
correct it on its own: its scale error is a constant of the drone (a few per cent) that must first be learnt. The
barometer's *changes* over a few seconds, however, are metric and unbiased — its drift is slow — and the snake
trajectory climbs one row height H after every row (the take-off first). Over each window in which the visual
height changes by at least ``min_climb_m`` the slope of barometric height against visual height is the map's
scale error on that climb. By default each window is handed on one by one (``last_window``) to the local
map-scale filter (:mod:`swarmscan.perception.flow_scale`), which also learns the optical flow's scale from it;
with ``global_corrections`` the windows are accumulated here (least squares, all windows together) into one factor
by which the whole map is scaled about the start — right for the bootstrap's error, wrong for the drift that
follows (a drone far from the start jumps with every correction).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScaleConfig:
    """How climbs are cut into windows, and whether the observer itself corrects the map (globally)."""

    window_s: float = 3.0
    """Length of one comparison window, seconds (short enough for the barometer's drift to be negligible)."""
    prior_std: float = 0.02
    """Prior uncertainty of the bootstrap scale (relative): corrections are shrunk towards none by it."""
    window_height_std_m: float = 0.05
    """Effective error of the height change seen in one window (barometer drift, visual error), metres."""
    min_climb_m: float = 0.8
    """A window counts once the visual height spans at least this much, metres."""
    min_correction: float = 0.002
    """Corrections smaller than this relative amount are not applied."""
    max_correction: float = 0.15
    """A window implying a larger relative scale error than this is treated as an outlier."""
    whole_climbs: bool = True
    """One window per climb: the window closes when the climb is over (the visual height rose less than
    ``climb_end_m`` in the last second) rather than as soon as it spans ``min_climb_m``, and it may be up to
    ``climb_window_s`` long. Why: at 25 Hz the barometer's white noise (5 cm per sample) puts a window of
    ``min_climb_m`` = 0.8 m climbed in ~1 s off by ~4 % in slope on its own, so a 4.5 m climb cut into five such
    windows told the map's scale to ~2.5 %, where one window over all of it tells it to ~1.2 % (the drift over
    the climb's few seconds, ``window_height_std_m``, then dominates). The flow's scale is learnt from the climbs,
    and the roof, which has none, flies on it. Flown on six seeds of ``paper-targets`` side by side with the short
    windows (``bench/bench_error_budget.py --scenario paper-targets --set seed=N --localizer
    scale.whole_climbs=BOOL``, seeds 42, 7, 3, 11, 5, 21): mean MAE 0.323 -> 0.285 m, five seeds better, the worst
    drone 0.462 -> 0.365 m, the largest maximum 1.41 -> 1.27 m; the mean error over the back facade 0.42 -> 0.33 m,
    over the roof 0.29 -> 0.27 m. (Replayed open loop on the paper scenario's first 200 s before: seed 42 0.350 ->
    0.368 m, seed 7 0.440 -> 0.425 m.)"""
    climb_window_s: float = 10.0
    """With ``whole_climbs``: the longest a window may be, seconds (a climb and a little level flight either side)."""
    climb_end_m: float = 0.1
    """With ``whole_climbs``: less than this rise over the last second ends the climb, metres."""
    climb_height_std_m: float = 0.065
    """With ``whole_climbs``: the effective error of the height change over one whole climb, metres (the
    barometer's drift over its few seconds and its white noise; 300 simulated 4.5 m climbs at 0.9 m/s with the
    paper scenario's barometer gave slopes spread by 1.5 %, i.e. 0.066 m; the short windows' five per climb, 2.3 %
    together)."""
    climb_vz_std_m: float = 0.0
    """The effective error of the climbed height told by the drone's vertical speed, integrated, over one whole
    climb (a window), metres; 0 (the default) leaves the vertical speed out, 0.04 m is what it is in the paper
    scenario. With it each window's slope is the barometer's and the vertical speed's (fitted alike against the
    visual height) combined by their errors. Only with ``whole_climbs``. Why: the barometer's drift over a climb's
    few seconds limits its window (~1.5 % of a 4.5 m climb), where the vertical speed (8 cm/s of white noise at
    25 Hz in the paper scenario, no scale error: an inertial and barometric fusion on board) integrates over the
    same seconds to ~4 cm: 2000 simulated climbs gave slopes spread by 0.85 % (barometer 1.47 %, both 0.76 %);
    the 24 climbs of seed 7's first 260 s (recorded) were off by 0.6 / 0.7 / 1.3 % rms per drone against the
    barometer's 1.2 / 1.2 / 2.3 %. Flown on the twelve ``paper-targets`` seeds at 0.04 m: the roof's rows came out
    right to 0.76 % rms instead of 0.99 % (the flow's scale, learnt on the facades' climbs, better on ten seeds),
    the front facade 0.230 -> 0.208 m, the roof 0.288 -> 0.274 m, but the back facade 0.348 -> 0.407 m; mean MAE
    0.291 -> 0.295 m (+0.004 +- 0.018, lower on six): off (docs/localization.md)."""
    global_corrections: bool = False
    """Apply the accumulated correction to the whole map about the start (the model of one scale error for the
    whole flight, from the bootstrap). False: the windows only feed the local map-scale filter
    (:mod:`swarmscan.perception.flow_scale`), which corrects the part of the map being tracked — the scale
    drifts, and a correction about the start moved a drone on the paper's back facade, 50 m from the start, by
    0.6-1.4 m."""

    def __post_init__(self) -> None:
        for name in ("window_s", "window_height_std_m", "min_climb_m", "climb_window_s", "climb_end_m",
                     "climb_height_std_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"scale.{name} must be > 0, got {getattr(self, name)}")
        if not self.climb_vz_std_m >= 0:
            raise ConfigError(f"scale.climb_vz_std_m must be >= 0 (0: the vertical speed left out), got "
                              f"{self.climb_vz_std_m}")


class BaroScaleObserver:
    """Accumulates (visual height, barometric height) pairs and proposes scale corrections."""

    def __init__(self, config: ScaleConfig | None = None) -> None:
        self.config = config or ScaleConfig()
        self._buf: deque[tuple[float, float, float, float]] = deque()
        self._info = 1.0 / self.config.prior_std ** 2
        self._info_err = 0.0  # information-weighted sum of relative scale errors
        self.n_windows = 0
        self.n_vz_windows = 0
        """Windows whose slope the vertical speed's took part in."""
        self.total_correction = 1.0
        """Product of every correction applied so far (1 = the bootstrap scale was right)."""
        self.last_window: tuple[float, float] | None = None
        """The latest accepted window: (slope of barometric against visual height, its relative error), for
        observers of the map scale that need the windows one by one."""

    def add(self, t_s: float, z_visual_m: float, height_baro_m: float,
            height_vz_m: float = math.nan) -> float | None:
        """Add one sample; returns a scale factor to apply to the map (about the start) or None.
        ``height_vz_m``: the drone's vertical speed integrated since any fixed time (NaN: not reported)."""
        c = self.config
        self._buf.append((t_s, z_visual_m, height_baro_m, height_vz_m))
        while self._buf and self._buf[0][0] < t_s - (c.climb_window_s if c.whole_climbs else c.window_s):
            self._buf.popleft()
        z = np.array([b[1] for b in self._buf])
        if len(z) < 10 or z.max() - z.min() < c.min_climb_m:
            return None
        if c.whole_climbs:
            last_s = np.array([b[0] for b in self._buf]) >= t_s - 1.0
            if np.ptp(z[last_s]) >= c.climb_end_m:
                return None  # still climbing
        h = np.array([b[2] for b in self._buf])
        h_vz = np.array([b[3] for b in self._buf])
        zc = z - z.mean()
        sxx = float(zc @ zc)
        slope = float(zc @ (h - h.mean())) / sxx
        self._buf.clear()  # windows do not overlap: their errors stay independent
        if abs(slope - 1.0) > c.max_correction:
            logger.debug("scale window rejected: slope %.3f", slope)
            return None
        span = float(z.max() - z.min())
        std_m = c.climb_height_std_m if c.whole_climbs else c.window_height_std_m
        if c.whole_climbs and c.climb_vz_std_m > 0 and np.all(np.isfinite(h_vz)):
            slope_vz = float(zc @ (h_vz - h_vz.mean())) / sxx
            if abs(slope_vz - 1.0) <= c.max_correction:  # both sensors' slopes, weighed by their errors
                w_baro, w_vz = 1.0 / std_m ** 2, 1.0 / c.climb_vz_std_m ** 2
                slope = (w_baro * slope + w_vz * slope_vz) / (w_baro + w_vz)
                std_m = 1.0 / math.sqrt(w_baro + w_vz)
                self.n_vz_windows += 1
            else:
                logger.debug("vertical speed's scale window left out: slope %.3f", slope_vz)
        info = (span / std_m) ** 2
        # slope of the true (barometric, vertical speed's) against the visual height, relative to the scale so far
        self.last_window = (slope, std_m / span)
        if not c.global_corrections:
            self.n_windows += 1
            return None
        self._info_err += info * (slope - 1.0)
        self._info += info
        self.n_windows += 1
        b = 1.0 + self._info_err / self._info  # posterior estimate of the remaining correction
        if abs(b - 1.0) < c.min_correction:
            return None
        # after scaling the map by b, every accumulated window is expressed in the new units
        self._info_err -= (b - 1.0) * self._info
        self.total_correction *= b
        logger.info("map scale corrected by %.4f from the barometer (%d climbs)", b, self.n_windows)
        return b

    def rescale_buffer(self, factor: float, z0_m: float) -> None:
        """Express buffered visual heights in the rescaled map (about height ``z0_m``)."""
        self._buf = deque((t, z0_m + factor * (z - z0_m), h, h_vz) for t, z, h, h_vz in self._buf)

    def shift_buffer(self, dz_m: float) -> None:
        """The pose was moved by ``dz_m`` vertically onto another part of the map (an anchor): buffered visual
        heights follow it, so that the window measures the climb and not the correction."""
        self._buf = deque((t, z + dz_m, h, h_vz) for t, z, h, h_vz in self._buf)


@dataclass(frozen=True)
class HeightScaleConfig:
    """The first facade's map scale from the height climbed (barometer against the map, both from the start)."""

    enabled: bool = True
    """Observe the map's scale from the absolute height climbed (corrections about the start)."""
    min_span_m: float = 5.0
    """No observation until the drone has climbed this far above (or below) its start, metres."""
    height_abs_std_m: float = 0.2
    """Error of the barometric height relative to its value at the start (its slow drift since), metres."""
    refine_factor: float = 0.8
    """A new observation is made once its relative error is this fraction of the last one's (the pairs share the
    barometer's drift, so each supersedes the last rather than adding to it)."""
    min_correction: float = 0.002
    """A correction smaller than this relative amount is not applied."""
    until_pitch_deg: float = -45.0
    """Observations stop for good once the camera has looked further down than this (the first roof, degrees):
    from there on the map grows in a new direction and its scale drifts locally (the flow filter's domain)."""

    def __post_init__(self) -> None:
        for name in ("height_abs_std_m", "min_span_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"height_scale.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.refine_factor < 1:
            raise ConfigError(f"height_scale.refine_factor must be in (0, 1), got {self.refine_factor}")


class HeightScaleObserver:
    """The map's scale on the first facade from the total height climbed since the start.

    Why: the monocular map takes its scale from the telemetry over the bootstrap's short baseline, a few per
    cent off (the flow's own error), and keeps it: the climbs' short windows (:class:`BaroScaleObserver`)
    each see it only to a few per cent, and their corrections, applied to the part of the map in view, are
    pulled back by the older map as soon as it is re-found. On the paper's front facade one drone's map
    stayed 2.4 % too large over the whole 30 m climb (its height 0.8 m off at the top, its flow scale learnt
    wrong from it, the roof then drifting by that). The barometer's height relative to its start value is
    metric to its slow drift (~0.2 m) whatever the height: at 30 m that is the map's scale to 0.7 %. While the
    map is one piece grown from the start (the first facade), its scale error is the bootstrap's — uniform —
    so its correction is a scaling of everything about the start.

    Each observation is ``(slope, rel_std)`` like a climb window's (true over map height), for the flow/map scale
    filter to weigh against the flow; the localizer applies that filter's posterior about the start. The pairs
    share the barometer's drift, so a new one is made only once it is markedly better than the last.
    """

    def __init__(self, config: HeightScaleConfig | None = None) -> None:
        self.config = config or HeightScaleConfig()
        self.n_observations = 0
        self.active = self.config.enabled
        """False once the camera has looked down past ``until_pitch_deg`` (or the height reference changed)."""
        self._last_rel_std = np.inf

    def stop(self) -> None:
        """No more observations (the map is no longer one facade, or the height lost its reference)."""
        self.active = False

    def observe(self, dz_map_m: float, dh_baro_m: float, pitch_rad: float) -> tuple[float, float] | None:
        """One PnP frame: map and barometric height above the start. Returns ``(slope, rel_std)`` — barometric
        over map height, and its relative error — when it is a new observation, else None."""
        c = self.config
        if not self.active:
            return None
        if np.degrees(pitch_rad) < c.until_pitch_deg:
            self.stop()
            return None
        if not (np.isfinite(dz_map_m) and np.isfinite(dh_baro_m)) or abs(dh_baro_m) < c.min_span_m:
            return None
        rel_std = c.height_abs_std_m / abs(dh_baro_m)
        if rel_std > c.refine_factor * self._last_rel_std:
            return None
        slope = dh_baro_m / dz_map_m
        if not 0.8 < slope < 1.25:
            logger.debug("height scale pair rejected: slope %.3f", slope)
            return None
        self._last_rel_std = rel_std
        self.n_observations += 1
        return float(slope), float(rel_std)
