"""The map's scale over a roof, from the downward rangefinder against the landmarks below.

Over a roof there are no climbs: the barometer tells the map's scale nothing, and the flow's scale, learnt on
the facades to ~1 %, is all that sets the depth of every new row's landmarks — the map's error over the roof and
on the back facade entered from it (docs/localization.md). Looking straight down, the camera's height above the
surface in view is a length the map holds (the camera's PnP centre above its landmarks below) and the downward
time-of-flight sensor measures it in metres, with no drift: their ratio is the scale of the piece of map in
view, at every frame, wherever the drone is over a flat surface within the sensor's range.

Two windows of frames that agree give one observation ``true / map length`` with its relative error, like a
climb's, for the flow/map scale filter, taken ungated
(:meth:`swarmscan.perception.flow_scale.FlowMapScaleFilter.absolute_correction`): on the paper flight the roof's
pieces of map came out 10-26 % small, far beyond what the filter believes possible. A frame counts only where the
landmarks below form one level surface (their heights below the camera agree) and the range agrees with them
within the window (no roof unit, parapet or edge under the sensor). The sensor's constant offset (~2 cm) does not
average out; it is in each window's error as its part of the height.

Off by default (``LocalizerConfig.range_scale``): it puts the roof's maps to scale and their PnP is then taken,
but on twelve ``paper-targets`` seeds the flights were no better (mean MAE 0.291 -> 0.300 m; docs/localization.md,
"The downward rangefinder over the roof").
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RangeScaleConfig:
    """When the rangefinder's heights are compared with the map's, and how much one window is trusted."""

    enabled: bool = False
    """Observe the scale of the map being tracked from the downward rangefinder over level surfaces seen looking
    down, and correct it."""
    max_camera_tilt_deg: float = 15.0
    """Only while the optical axis is within this of straight down, degrees."""
    cone_deg: float = 25.0
    """Landmarks whose direction from the camera is within this of straight down count, degrees."""
    min_points: int = 12
    """Fewer such landmarks in a frame: the frame does not count."""
    max_relative_spread: float = 0.04
    """The landmarks' heights below the camera must agree to this (median absolute deviation over the median,
    relative): one level surface."""
    window_s: float = 2.0
    """One observation per window this long, seconds."""
    min_frames: int = 5
    """... made of at least this many frames."""
    max_deviation: float = 0.35
    """A frame whose range-derived height over the map's is farther than this from 1 does not count (the landmarks
    below are the ground past the roof's edge, the sensor's the roof): no piece of map is that far off. (Pieces of a
    roof's map triangulated afresh came out 10-26 % small on the paper flight.)"""
    confirm_within: float = 0.02
    """A window is used once the next one agrees with it to this (relative): then both, averaged."""
    min_correction: float = 0.003
    """The map in view is rescaled once the filter's estimate of its error exceeds this (relative)."""
    anchor_max_mismatch: float = 0.05
    """An anchor (older landmarks re-found) looking down is refused when their height below it and the range differ
    by more than this (relative; 0: never): their piece of map is off scale."""
    anchor_cone_deg: float = 60.0
    """An anchor's landmarks within this of straight down count, degrees: they are the previous row's, at the side
    of the view, and on a level surface every point is as far below the camera."""
    piece_correction: float = 0.03
    """A correction at least this large (relative) is a wrong piece of map: the whole piece is rescaled about where
    it began (and moved under the filter if the filter was not following it); a smaller one is the map near the
    camera drifting, rescaled about the camera, as the flow windows' corrections are."""
    max_range_mismatch: float = 0.03
    """A frame whose ratio is farther than this from the window's so far, relative, ends the window and starts the
    next (an edge or a unit came under the sensor, or under the landmarks, part way)."""
    max_sample_spread_stds: float = 5.0
    """A frame whose range samples spread wider than this many of their noise's standard deviations does not count
    (the sensor crossed an edge)."""
    max_gap_s: float = 1.0
    """A window in progress is dropped when no frame has counted for this long, seconds (another surface, or the
    map in view changed)."""
    offset_std_m: float = 0.02
    """The rangefinder's constant offset, unknown, as it enters each window's error, metres."""
    noise_m: float = 0.02
    """White noise of one range sample at zero distance, metres ..."""
    noise_frac: float = 0.01
    """... plus this fraction of the range."""
    map_height_std: float = 0.003
    """Relative error of a window's map height beyond its landmarks' spread (PnP centre, triangulation)."""

    def __post_init__(self) -> None:
        if not 0 < self.max_camera_tilt_deg <= 90 or not 0 < self.cone_deg < 90 or not 0 < self.anchor_cone_deg < 90:
            raise ConfigError(f"range_scale max_camera_tilt_deg ({self.max_camera_tilt_deg}) must be in (0, 90], "
                              f"cone_deg ({self.cone_deg}) and anchor_cone_deg ({self.anchor_cone_deg}) in (0, 90)")
        if self.min_points < 3 or self.min_frames < 1 or not self.window_s > 0:
            raise ConfigError(f"range_scale min_points ({self.min_points}) must be >= 3, min_frames "
                              f"({self.min_frames}) >= 1 and window_s ({self.window_s}) > 0")
        for name in ("max_relative_spread", "max_deviation", "max_range_mismatch", "max_sample_spread_stds",
                     "max_gap_s", "confirm_within", "min_correction", "anchor_max_mismatch", "piece_correction",
                     "offset_std_m", "noise_m", "noise_frac", "map_height_std"):
            if getattr(self, name) < 0:
                raise ConfigError(f"range_scale {name} = {getattr(self, name)} must be >= 0")


def map_height_below(c_world: np.ndarray, landmarks_world: np.ndarray, config: RangeScaleConfig,
                     cone_deg: float | None = None) -> float | None:
    """The camera's height (m, in the map's length) above the level surface below it: the median height below
    ``c_world`` (3,) of the landmarks (N, 3) within ``cone_deg`` (default ``config.cone_deg``) of straight down;
    None if too few, or if they do not lie on one level surface."""
    d = np.asarray(landmarks_world, float).reshape(-1, 3) - np.asarray(c_world, float).reshape(1, 3)
    below = -d[:, 2]
    horizontal = np.hypot(d[:, 0], d[:, 1])
    cone = config.cone_deg if cone_deg is None else cone_deg
    sel = (below > 0) & (horizontal <= below * math.tan(math.radians(cone)))
    if np.count_nonzero(sel) < config.min_points:
        return None
    h = below[sel]
    med = float(np.median(h))
    if float(np.median(np.abs(h - med))) > config.max_relative_spread * med:
        return None
    return med


class RangeScaleObserver:
    """Collects (rangefinder height, map height) per frame into windows; two consecutive windows that agree are one
    observation."""

    def __init__(self, config: RangeScaleConfig) -> None:
        self.config = config
        self._frames: list[tuple[float, float, float, int]] = []  # (t, range height m, map height, n samples)
        self.n_windows = 0
        """Windows closed (each pair that agrees is one observation)."""
        self.n_broken = 0
        """Windows ended early by a frame that did not fit (an edge, a unit under the sensor)."""
        self.n_unconfirmed = 0
        """Windows the next one did not agree with (neither used)."""
        self._pending: tuple[float, float] | None = None  # the last window, waiting for the next to agree

    def reset(self) -> None:
        """Forget the window in progress and the one waiting (the map in view was rescaled or changed)."""
        self._frames.clear()
        self._pending = None

    def samples_agree(self, heights_m: list[float]) -> bool:
        """A frame's range samples (as heights, m) lie on one surface: their spread is within the noise's."""
        c = self.config
        h = float(np.mean(heights_m))
        return max(heights_m) - min(heights_m) <= c.max_sample_spread_stds * (c.noise_m + c.noise_frac * h)

    def add(self, t_s: float, range_height_m: float, n_samples: int,
            map_height: float | None) -> tuple[float, float] | None:
        """One frame: the rangefinder's mean vertical height over its ``n_samples`` samples since the last frame, and
        the map's height below the camera (None: none this frame); returns ``(true / map length, relative std)``
        when a window closes. A frame that does not count leaves the window as it is, unless none has counted for
        ``max_gap_s``."""
        c = self.config
        if self._frames and t_s - self._frames[-1][0] > c.max_gap_s:
            self._frames.clear()
        if map_height is None or not (np.isfinite(range_height_m) and range_height_m > 0 and np.isfinite(map_height)
                                      and map_height > 0) or abs(range_height_m / map_height - 1.0) > c.max_deviation:
            return None
        if self._frames:
            ratio = sum(f[1] for f in self._frames) / sum(f[2] for f in self._frames)
            if abs(range_height_m / (ratio * map_height) - 1.0) > c.max_range_mismatch:
                self.n_broken += 1
                self._frames.clear()
        self._frames.append((float(t_s), float(range_height_m), float(map_height), int(n_samples)))
        if len(self._frames) < c.min_frames or self._frames[-1][0] - self._frames[0][0] < c.window_s:
            return None
        fr = np.array(self._frames, float)
        self._frames.clear()
        h_range, h_map = float(fr[:, 1].mean()), float(fr[:, 2].mean())
        ratio = h_range / h_map
        # the white part: the range's noise model over its samples, or the frames' own scatter if larger (the
        # map's heights below the camera scatter too, frame to frame)
        noise = (c.noise_m + c.noise_frac * h_range) / math.sqrt(max(float(fr[:, 3].sum()), 1.0)) / h_range
        scatter = float(np.std(fr[:, 1] / fr[:, 2])) / ratio / math.sqrt(len(fr))
        rel_std = math.sqrt((c.offset_std_m / h_range) ** 2 + max(noise, scatter) ** 2 + c.map_height_std ** 2)
        self.n_windows += 1
        pending, self._pending = self._pending, (ratio, rel_std)
        if pending is None:
            return None
        if abs(ratio / pending[0] - 1.0) > c.confirm_within:
            self.n_unconfirmed += 1
            return None
        self._pending = None
        offset2 = (c.offset_std_m / h_range) ** 2  # the offset's part does not average out
        white2 = max((rel_std ** 2 + pending[1] ** 2) / 2 - offset2, 0.0)
        return math.sqrt(ratio * pending[0]), math.sqrt(white2 / 2 + offset2)
