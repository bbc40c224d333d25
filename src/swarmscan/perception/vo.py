"""Monocular visual odometry front-end: tracks, keyframes, relative pose from the essential matrix.

Per frame the FAST corners are tracked by KLT (forward-backward checked); when the image has moved enough since
the last keyframe (median parallax) or too many tracks died, the frame becomes a keyframe: the relative pose
keyframe -> frame is estimated from the essential matrix (5-point RANSAC + ``recoverPose``) and new corners are
detected where tracks are missing. If almost every track is lost, tracking restarts from fresh corners and
reports ``lost`` so the localizer coasts on its filter until it has landmarks again.

Monocular VO has no scale: the translation it returns is a unit direction; the localizer scales it with the
drone's telemetry (DESIGN.md section 8).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics
from swarmscan.perception.features import FastDetector, FeatureConfig, KltTracker, to_gray

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class VOConfig:
    """Keyframe and geometry parameters of the VO front-end."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    """Corner detection and tracking."""
    min_tracks: int = 350
    """Detect new corners when fewer tracks than this are alive."""
    lost_tracks: int = 25
    """Fewer surviving tracks than this: tracking is lost and restarts."""
    keyframe_parallax_px: float = 30.0
    """A frame becomes a keyframe once the median track has moved this far since the last keyframe."""
    keyframe_survival: float = 0.6
    """... or once fewer than this fraction of the keyframe's tracks survive."""
    ransac_threshold_px: float = 1.0
    """Essential-matrix RANSAC threshold, pixels."""
    ransac_confidence: float = 0.999
    """Essential-matrix RANSAC confidence."""
    min_inliers: int = 30
    """Fewer essential-matrix inliers than this: the relative pose is not trusted."""
    distance_thresh: float = 1000.0
    """recoverPose's depth limit in baselines (OpenCV 5 drops points beyond 50 by default)."""
    refine_on_birth: bool = False
    """Refine every track, each frame, against the image it was born in (:meth:`KltTracker.refine`): the
    frame-to-frame errors stop adding up along the track. The images that tracks were born in are kept while
    any of their tracks lives. Off: better tracks (p90 after 20 frames 0.71 -> 0.35 px, ``bench/bench_tracking.py``)
    and landmarks, but twelve ``paper-targets`` seeds flown with it 0.291 -> 0.295 m (+0.004 +- 0.015, lower on
    six; docs/localization.md)."""

    def __post_init__(self) -> None:
        if self.lost_tracks >= self.min_tracks:
            raise ConfigError("lost_tracks must be smaller than min_tracks")
        if self.keyframe_parallax_px <= 0:
            raise ConfigError("keyframe_parallax_px must be positive")


@dataclass(frozen=True)
class RelativePose:
    """Relative motion between two views from the essential matrix, up to scale."""

    ok: bool
    """True if enough inliers support it."""
    R_a_b: np.ndarray
    """(3, 3) rotation of view b in view a's camera frame."""
    t_a_b_dir: np.ndarray
    """(3,) unit direction of b's centre in a's frame (scale unknown)."""
    n_inliers: int
    """Number of inlier correspondences that passed the cheirality check."""
    inlier_mask: np.ndarray
    """(N,) bool over the input correspondences."""


def relative_pose(pts_a: np.ndarray, pts_b: np.ndarray, intrinsics: CameraIntrinsics,
                  threshold_px: float = 1.0, confidence: float = 0.999, min_inliers: int = 30,
                  distance_thresh: float = 1000.0, method: int = cv2.RANSAC) -> RelativePose:
    """Relative pose of view b in view a from matched pixels (N, 2) by 5-point RANSAC + recoverPose.

    ``method``: OpenCV's robust estimator. Plain RANSAC returns the best minimal sample's model unrefined (on a
    bootstrap pair of the paper flight 0.2-0.6 degrees off, depending on the threshold); ``cv2.USAC_MAGSAC``
    refines it on the inliers (0.02 degrees), and on those 339 tracks took 6 ms a call against RANSAC's 9 ms."""
    n = len(pts_a)
    fail = RelativePose(False, np.eye(3), np.zeros(3), 0, np.zeros(n, bool))
    if n < max(8, min_inliers):
        return fail
    K = intrinsics.K
    a = np.ascontiguousarray(pts_a, np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(pts_b, np.float64).reshape(-1, 2)
    E, mask = cv2.findEssentialMat(a, b, K, method=method, prob=confidence, threshold=threshold_px)
    if E is None or E.shape != (3, 3):
        return fail
    # OpenCV 5: distanceThresh must be passed by keyword, or far points are all rejected
    n_good, R, t, mask2, _ = cv2.recoverPose(E, a, b, K, distanceThresh=distance_thresh, mask=mask.copy())
    inl = mask2.ravel() > 0
    if n_good < min_inliers:
        return RelativePose(False, np.eye(3), np.zeros(3), int(n_good), inl)
    # recoverPose gives x_b = R x_a + t; the pose of b in a is (R^T, -R^T t)
    R_a_b = R.T
    t_dir = -R.T @ t.ravel()
    t_dir /= max(np.linalg.norm(t_dir), 1e-12)
    return RelativePose(True, R_a_b, t_dir, int(n_good), inl)


class TrackSet:
    """The live tracks: ids, current pixels, pixels at the last keyframe (NaN if born later), landmark ids."""

    def __init__(self) -> None:
        self.ids = np.zeros(0, np.int64)
        self.px = np.zeros((0, 2), np.float32)
        self.kf_px = np.zeros((0, 2), np.float32)
        self.landmark = np.zeros(0, np.int64)
        """Landmark id of each track, -1 if none (the localizer fills this in)."""
        self.birth_key = np.zeros(0, np.int64)
        """Key of the image each track was born in (the VO's keyframe count then; -1: none kept)."""
        self.birth_px = np.zeros((0, 2), np.float32)
        """Each track's pixel in the image it was born in."""
        self.current_key = -1
        """The key new tracks are born with: the keyframe they are added on (the VO sets it)."""
        self._next_id = 0

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def keep(self, mask: np.ndarray) -> None:
        self.ids, self.px, self.kf_px, self.landmark = (self.ids[mask], self.px[mask], self.kf_px[mask],
                                                        self.landmark[mask])
        self.birth_key, self.birth_px = self.birth_key[mask], self.birth_px[mask]

    def add(self, px: np.ndarray, landmark: np.ndarray | None = None) -> np.ndarray:
        m = len(px)
        new_ids = np.arange(self._next_id, self._next_id + m, dtype=np.int64)
        self._next_id += m
        self.ids = np.concatenate([self.ids, new_ids])
        self.px = np.vstack([self.px, np.asarray(px, np.float32).reshape(-1, 2)])
        self.kf_px = np.vstack([self.kf_px, np.full((m, 2), np.nan, np.float32)])
        lm = np.full(m, -1, np.int64) if landmark is None else np.asarray(landmark, np.int64)
        self.landmark = np.concatenate([self.landmark, lm])
        self.birth_key = np.concatenate([self.birth_key, np.full(m, self.current_key, np.int64)])
        self.birth_px = np.vstack([self.birth_px, np.asarray(px, np.float32).reshape(-1, 2)])
        return new_ids


@dataclass
class VOStep:
    """What the front-end made of one frame."""

    is_keyframe: bool
    """The frame became a keyframe (triangulate now)."""
    lost: bool
    """Tracking was lost and restarted on this frame."""
    relative: RelativePose | None
    """Keyframe -> this frame relative pose (only on keyframes; None otherwise)."""
    n_tracked: int
    """Tracks alive after this frame."""
    prev_kf_px: np.ndarray | None = None
    """(N, 2) pixels at the previous keyframe of the tracks in ``tracks`` (NaN for tracks born later); on
    keyframes only, captured before the keyframe pixels are reset."""


class VisualOdometry:
    """FAST + KLT tracking with keyframes; relative poses between keyframes from the essential matrix."""

    def __init__(self, intrinsics: CameraIntrinsics, config: VOConfig | None = None) -> None:
        self.intrinsics = intrinsics
        self.config = config or VOConfig()
        self.detector = FastDetector(self.config.features)
        self.tracker = KltTracker(self.config.features)
        self.tracks = TrackSet()
        self.prev_gray: np.ndarray | None = None
        self.kf_gray: np.ndarray | None = None
        self._kf_count = 0
        self.n_keyframes = 0
        self.n_lost = 0
        self._birth_gray: dict[int, np.ndarray] = {}
        """The images live tracks were born in, by key (``TrackSet.birth_key``)."""
        self.n_refine_dropped = 0
        """Tracks the refinement on their first image found to have slipped (mistracks), dropped."""

    def _replenish(self, gray: np.ndarray) -> None:
        c = self.config
        want = c.features.max_corners - len(self.tracks)
        if len(self.tracks) < c.min_tracks and want > 0:
            new = self.detector.detect(gray, self.tracks.px, want)
            self.tracks.add(new)

    def _make_keyframe(self, gray: np.ndarray) -> None:
        self.tracks.current_key = self.n_keyframes + 1  # tracks born from here on: on this image
        if self.config.refine_on_birth:
            self._birth_gray[self.tracks.current_key] = gray
        self._replenish(gray)
        self.tracks.kf_px = self.tracks.px.copy()
        self.kf_gray = gray
        self._kf_count = len(self.tracks)
        self.n_keyframes += 1

    def _refine_on_birth(self, gray: np.ndarray) -> None:
        """Each track refined against its first image; tracks that slipped die; images no track needs are let go."""
        tr = self.tracks
        keep = np.ones(len(tr), bool)
        for key in np.unique(tr.birth_key):
            ref = self._birth_gray.get(int(key))
            if ref is None:
                continue
            sel = np.flatnonzero(tr.birth_key == key)
            px, ok = self.tracker.refine(ref, gray, tr.birth_px[sel], tr.px[sel])
            tr.px[sel] = px
            keep[sel[~ok]] = False
        self.n_refine_dropped += int(np.count_nonzero(~keep))
        tr.keep(keep)
        alive = set(np.unique(tr.birth_key).tolist()) | {tr.current_key}
        for key in [k for k in self._birth_gray if k not in alive]:
            del self._birth_gray[key]

    def process(self, image: np.ndarray, guess_px_fn=None) -> VOStep:
        """Track one frame (RGB or grey). ``guess_px_fn(px) -> px`` may predict track positions (rotation)."""
        gray = to_gray(image)
        c = self.config
        if self.prev_gray is None:
            self._make_keyframe(gray)
            self.prev_gray = gray
            return VOStep(True, False, None, len(self.tracks), np.full((len(self.tracks), 2), np.nan, np.float32))
        guess = guess_px_fn(self.tracks.px) if guess_px_fn is not None and len(self.tracks) else None
        px, ok = self.tracker.track(self.prev_gray, gray, self.tracks.px, guess)
        self.tracks.px = px.astype(np.float32)
        self.tracks.keep(ok)
        if c.refine_on_birth:
            self._refine_on_birth(gray)
        self.prev_gray = gray
        if len(self.tracks) < c.lost_tracks:
            logger.warning("VO lost: %d tracks left; restarting from fresh corners", len(self.tracks))
            self.n_lost += 1
            self.tracks.keep(np.zeros(len(self.tracks), bool))
            self._make_keyframe(gray)
            return VOStep(True, True, None, len(self.tracks), np.full((len(self.tracks), 2), np.nan, np.float32))
        has_kf = np.isfinite(self.tracks.kf_px[:, 0])
        n_kf = int(np.count_nonzero(has_kf))
        parallax = (float(np.median(np.linalg.norm(self.tracks.px[has_kf] - self.tracks.kf_px[has_kf], axis=1)))
                    if n_kf else 0.0)
        survival = n_kf / max(self._kf_count, 1)
        enough = len(self.tracks) >= c.lost_tracks * 2
        if parallax < c.keyframe_parallax_px and survival > c.keyframe_survival and enough:
            return VOStep(False, False, None, len(self.tracks))
        rel = relative_pose(self.tracks.kf_px[has_kf], self.tracks.px[has_kf], self.intrinsics,
                            c.ransac_threshold_px, c.ransac_confidence, c.min_inliers, c.distance_thresh)
        prev_kf_px = self.tracks.kf_px.copy()
        if rel.ok:  # drop the essential-matrix outliers: they are mistracks
            keep = np.ones(len(self.tracks), bool)
            keep[np.flatnonzero(has_kf)[~rel.inlier_mask]] = False
            self.tracks.keep(keep)
            prev_kf_px = prev_kf_px[keep]
        n_before = len(self.tracks)
        self._make_keyframe(gray)
        prev_kf_px = np.vstack([prev_kf_px, np.full((len(self.tracks) - n_before, 2), np.nan, np.float32)])
        return VOStep(True, False, rel, len(self.tracks), prev_kf_px)
