"""Feature front-end: FAST corners spread over the image, pyramidal KLT tracking with a forward-backward check.

FAST is the paper's choice; KLT instead of descriptor matching because consecutive frames are close and it is
both faster and more accurate here (DESIGN.md section 8: ORB + brute force was 15 fps and less accurate).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from swarmscan.errors import ConfigError


@dataclass(frozen=True)
class FeatureConfig:
    """FAST detection and KLT tracking parameters."""

    fast_threshold: int = 12
    """FAST intensity threshold (0..255); lower finds more corners on low-contrast walls."""
    max_corners: int = 600
    """Upper bound on tracked corners per image."""
    grid_cells: tuple[int, int] = (8, 6)
    """Detection buckets (columns, rows): the strongest corners per cell, so features cover the image."""
    min_distance_px: int = 8
    """New corners closer than this to an existing track are not added."""
    border_px: int = 8
    """Corners closer than this to the image border are ignored."""
    klt_window_px: int = 21
    """KLT window size (square), pixels."""
    klt_levels: int = 3
    """Number of pyramid levels above the full image."""
    fb_max_error_px: float = 0.7
    """A track survives only if tracking it back lands within this distance of where it started."""
    refine_levels: int = 0
    """Pyramid levels above the full image for the refinement of a track on the image it was born in
    (:meth:`KltTracker.refine`): 0 searches only near the frame-to-frame position."""
    refine_max_px: float = 3.0
    """A track whose refined position is farther than this from its frame-to-frame position is a mistrack and
    dies, pixels."""

    def __post_init__(self) -> None:
        if self.max_corners < 8:
            raise ConfigError(f"max_corners must be >= 8, got {self.max_corners}")
        if self.klt_window_px < 5 or self.klt_window_px % 2 == 0:
            raise ConfigError(f"klt_window_px must be odd and >= 5, got {self.klt_window_px}")
        if self.refine_levels < 0 or not self.refine_max_px > 0:
            raise ConfigError(f"refine_levels must be >= 0 and refine_max_px > 0, got {self.refine_levels} and "
                              f"{self.refine_max_px}")


def to_gray(image_rgb: np.ndarray) -> np.ndarray:
    """uint8 grey image (H, W) from an RGB (H, W, 3) or already grey image."""
    if image_rgb.ndim == 2:
        return image_rgb
    return cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY)


class FastDetector:
    """FAST corners with non-maximum suppression, bucketed on a grid and kept away from existing tracks."""

    def __init__(self, config: FeatureConfig) -> None:
        self.config = config
        self._fast = cv2.FastFeatureDetector_create(threshold=config.fast_threshold, nonmaxSuppression=True)

    def __getstate__(self) -> dict:  # OpenCV's detector does not pickle: it is rebuilt from the config
        return {"config": self.config}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["config"])

    def detect(self, gray: np.ndarray, existing_px: np.ndarray | None, n_wanted: int) -> np.ndarray:
        """Up to ``n_wanted`` new corners (M, 2) float32, not within ``min_distance_px`` of ``existing_px``."""
        c = self.config
        if n_wanted <= 0:
            return np.zeros((0, 2), np.float32)
        h, w = gray.shape[:2]
        mask = np.zeros((h, w), np.uint8)
        mask[c.border_px:h - c.border_px, c.border_px:w - c.border_px] = 255
        if existing_px is not None and len(existing_px):
            for x, y in np.round(existing_px).astype(int):
                cv2.circle(mask, (int(x), int(y)), c.min_distance_px, 0, -1)
        kps = self._fast.detect(gray, mask)
        if not kps:
            return np.zeros((0, 2), np.float32)
        pts = np.array([k.pt for k in kps], np.float32)
        resp = np.array([k.response for k in kps], np.float32)
        gx, gy = c.grid_cells
        cell = (np.minimum((pts[:, 0] * gx / w).astype(int), gx - 1)
                + gx * np.minimum((pts[:, 1] * gy / h).astype(int), gy - 1))
        per_cell = max(1, int(np.ceil(n_wanted / (gx * gy))))
        order = np.lexsort((-resp, cell))  # by cell, strongest first within a cell
        cell_sorted = cell[order]
        first = np.searchsorted(cell_sorted, cell_sorted, side="left")
        rank = np.arange(len(order)) - first
        chosen = order[rank < per_cell]
        chosen = chosen[np.argsort(-resp[chosen])][:n_wanted]
        return pts[chosen]


class KltTracker:
    """Pyramidal Lucas-Kanade with a forward-backward consistency check."""

    def __init__(self, config: FeatureConfig) -> None:
        self.config = config
        self._params = dict(winSize=(config.klt_window_px, config.klt_window_px), maxLevel=config.klt_levels,
                            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))

    def track(self, prev_gray: np.ndarray, gray: np.ndarray, pts: np.ndarray,
              guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Track ``pts`` (N, 2) from ``prev_gray`` to ``gray``: new positions (N, 2) and a validity mask (N,).

        ``guess`` (N, 2), e.g. predicted from the rotation, starts the search closer to the answer.
        """
        if len(pts) == 0:
            return np.zeros((0, 2), np.float32), np.zeros(0, bool)
        p0 = np.ascontiguousarray(pts, np.float32).reshape(-1, 1, 2)
        flags = 0
        p1 = None
        if guess is not None:
            p1 = np.ascontiguousarray(guess, np.float32).reshape(-1, 1, 2).copy()
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, p0, p1, flags=flags, **self._params)
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, p1, p0.copy(),
                                               flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._params)
        fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
        h, w = gray.shape[:2]
        p1 = p1.reshape(-1, 2)
        b = self.config.border_px / 2
        inside = (p1[:, 0] >= b) & (p1[:, 0] < w - b) & (p1[:, 1] >= b) & (p1[:, 1] < h - b)
        ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < self.config.fb_max_error_px) & inside
        return p1, ok

    def refine(self, ref_gray: np.ndarray, gray: np.ndarray, ref_px: np.ndarray,
               px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track positions ``px`` (N, 2) in ``gray`` refined against where they were in an older image (``ref_px``
        in ``ref_gray``, their first): positions (N, 2) and a mask (N,) of those the refinement kept.

        Why: frame-to-frame tracking takes each frame's patch as the next one's template, so its sub-pixel errors
        add up along a track (a random walk, and on fine gravel the odd slip by a grain). The same search started
        at the frame-to-frame position but with the track's first patch as the template does not accumulate.
        ``bench/bench_tracking.py`` (the paper's front facade, rendered): after 20 frames the tracks' error p90 0.71
        -> 0.35 px, over 2 px 5.7 -> 1.6 %. On a flight's recorded frames (seed 7, one-off against the truth): the
        facade's after 24 frames 0.20 -> 0.12 px median, 3.2 -> 0.5 px p90; the roof's gravel after 10 frames
        0.45 -> 0.18 px median."""
        c = self.config
        px = np.asarray(px, np.float32).reshape(-1, 2)
        if len(px) == 0:
            return np.zeros((0, 2), np.float32), np.zeros(0, bool)
        p0 = np.ascontiguousarray(ref_px, np.float32).reshape(-1, 1, 2)
        r, st, _ = cv2.calcOpticalFlowPyrLK(ref_gray, gray, p0, px.reshape(-1, 1, 2).copy(),
                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, winSize=self._params["winSize"],
                                            maxLevel=c.refine_levels, criteria=self._params["criteria"])
        r = r.reshape(-1, 2)
        ok = (st.ravel() == 1) & (np.linalg.norm(r - px, axis=1) < c.refine_max_px)
        return np.where(ok[:, None], r, px), ok
