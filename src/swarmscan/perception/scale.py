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
from collections import deque
from dataclasses import dataclass

import numpy as np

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
    global_corrections: bool = False
    """Apply the accumulated correction to the whole map about the start (the model of one scale error for the
    whole flight, from the bootstrap). False: the windows only feed the local map-scale filter
    (:mod:`swarmscan.perception.flow_scale`), which corrects the part of the map being tracked — the scale
    drifts, and a correction about the start moved a drone on the paper's back facade, 50 m from the start, by
    0.6-1.4 m."""


class BaroScaleObserver:
    """Accumulates (visual height, barometric height) pairs and proposes scale corrections."""

    def __init__(self, config: ScaleConfig | None = None) -> None:
        self.config = config or ScaleConfig()
        self._buf: deque[tuple[float, float, float]] = deque()
        self._info = 1.0 / self.config.prior_std ** 2
        self._info_err = 0.0  # information-weighted sum of relative scale errors
        self.n_windows = 0
        self.total_correction = 1.0
        """Product of every correction applied so far (1 = the bootstrap scale was right)."""
        self.last_window: tuple[float, float] | None = None
        """The latest accepted window: (slope of barometric against visual height, its relative error), for
        observers of the map scale that need the windows one by one."""

    def add(self, t_s: float, z_visual_m: float, height_baro_m: float) -> float | None:
        """Add one sample; returns a scale factor to apply to the map (about the start) or None."""
        c = self.config
        self._buf.append((t_s, z_visual_m, height_baro_m))
        while self._buf and self._buf[0][0] < t_s - c.window_s:
            self._buf.popleft()
        z = np.array([b[1] for b in self._buf])
        if len(z) < 10 or z.max() - z.min() < c.min_climb_m:
            return None
        h = np.array([b[2] for b in self._buf])
        zc, hc = z - z.mean(), h - h.mean()
        sxx, sxy = float(zc @ zc), float(zc @ hc)
        self._buf.clear()  # windows do not overlap: their errors stay independent
        if abs(sxy / sxx - 1.0) > c.max_correction:
            logger.debug("scale window rejected: slope %.3f", sxy / sxx)
            return None
        span = float(z.max() - z.min())
        info = (span / c.window_height_std_m) ** 2
        # slope of barometric against visual height, relative to the scale applied so far
        self.last_window = (sxy / sxx, c.window_height_std_m / span)
        if not c.global_corrections:
            self.n_windows += 1
            return None
        self._info_err += info * (sxy / sxx - 1.0)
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
        self._buf = deque((t, z0_m + factor * (z - z0_m), h) for t, z, h in self._buf)
