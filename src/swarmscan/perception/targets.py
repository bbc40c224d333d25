"""A camera's pose in the world from the surveyed targets in its image (OpenCV ArUco + planar PnP).

Where a target is in view, its four measured corners give the camera's pose in the world frame itself: absolute,
unlike everything else a drone senses. Rendered where the ``paper-targets`` flights saw their pairs
(`bench/bench_targets.py`: 0.8 m markers 2.4 m apart seen from 4.7-7.4 m, 640 x 480, HFOV 90 deg, the simulator's
camera effects, the survey's 1 cm noise), the markers alone gave the camera's centre to a median of 1.7-10.3 cm
per axis (the height across a side-by-side pair is the loose one: p90 up to 26 cm); with the drone's own tilt as a
prior 1.4-3.9 cm (p90 <= 7.8 cm), the along-wall position then following the pair's yaw; with its heading too 0.9-3.1
cm (p90 <= 6.1 cm); one marker alone up to 1.8 m off (its tilt is loose), hence ``min_markers`` = 2.

Only frames in which the drone's own estimate puts a target in view, facing the camera, are searched: the detector
costs 10-25 ms a frame here, and no marker of the survey's dictionary is then taken for one of the survey's.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.geometry.targets import TargetSurvey

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TargetConfig:
    """How targets are searched and which poses they give are trusted."""

    every_s: float = 1.0
    """A drone looks for targets at most this often (at keyframes), seconds: consecutive views of one target
    give nearly the same error, so more would only look like more information."""
    min_markers: int = 2
    """Markers a pose must rest on. One 0.8 m marker at 5 m leaves its tilt loose (rendered views: camera centres up
    to 0.9 m off with sub-pixel fits); two 2.4 m apart gave a few centimetres (see the module docstring)."""
    min_side_px: float = 20.0
    """A marker smaller than this in the image is not used (its corners are too close), pixels."""
    max_rms_px: float = 1.5
    """The pose must reproject the corners within this, pixels."""
    min_ambiguity_ratio: float = 3.0
    """A plane seen nearly head-on has two poses that fit; the second's reprojection error must be this many
    times the first's (else the pose is not used)."""
    observation_std_m: float = 0.05
    """Error of the camera centre so found, per axis, metres (rendered with the tilt prior: a median of 1.4-3.9 cm,
    p90 up to 7.8 cm, `bench/bench_targets.py`; in six flights the facades' fixes 5-10 cm along the wall)."""
    tilt_prior_deg: float = 0.5
    """The drone's own roll and pitch (its IMU's) weigh in on the pose with this spread, degrees (0: the markers
    alone); `bench/bench_targets.py` compares."""
    heading_prior_deg: float = 0.0
    """The drone's own heading weighs in on the pose with this spread, degrees (0: not used). Facing a facade, a
    pair's yaw trades against the camera's position along the wall: re-rendered from the true poses of six
    ``paper-targets`` flights' facade sightings (6-7 m from the plates), the fixes' yaw was 0.55-0.76 deg off
    (median) and their error along the wall followed it at ~0.1 m per degree (correlation 0.98-0.99), where the
    drones' own heading was right to 0.09-0.14 deg (the walls give it). With 0.3 the facades' fixes came within
    1-2.5 cm along the wall, but the flights were not better (five seeds: mean MAE +0.017 +- 0.010 m, lower on one;
    docs/localization.md): the drift between sightings, not the fixes, is what they lack. Off."""
    heading_gate_deg: float = 2.0
    """The heading prior is left out of a pose whose markers alone put its yaw farther than this from the drone's,
    degrees: right after take-off, before the walls have given the heading, the drones' estimates were 2.6-5 deg
    off, and a prior that tight would pull the fix with them (the markers alone were 1-2.8 deg off there)."""
    view_margin_px: float = 40.0
    """A target counts as in view when its projected centre is this far inside the image or closer, pixels."""
    max_off_plane_m: float = 0.1
    """The markers in view must lie on one plane to within this, metres (the planar solver needs one). The survey's
    own noise leaves a pair's corners up to ~3 cm off their fitted plane (1 cm per axis): a 2 cm limit silently
    refused five of the 54 pairs of six ``paper-targets`` seeds, all their sightings, for a whole facade or roof;
    targets on two surfaces (a facade and the roof) differ by metres."""
    observe_map_scale: bool = False
    """A fix also measures the scale of the drone's map in view (:meth:`TargetLocator.map_scale`): the landmarks
    around the plates lie on their plane, whose true distance the fix gives, and the localizer rescales the piece
    of map it tracks about the camera (:meth:`DroneLocalizer.observe_map_scale`). Off: on ``paper-targets`` the
    first sightings measured 1-3.6 % and later ones ~1 % either way (a 60 s flight's debug log), and flown on two
    seeds it was mixed (seed 42 MAE 0.345 / 0.414 / 0.397 -> 0.254 / 0.460 / 0.206 m, seed 11 0.286 / 0.287 /
    0.281 -> 0.304 / 0.320 / 0.303 m): each measurement rescales a whole piece about wherever the camera is, and a
    piece's scale error is not uniform. Flown again on six seeds side by side (twenty-third session,
    ``--consensus-set targets.observe_map_scale=true``, the short climb windows of then): it does what it is for,
    the first rows (flown up to 4.9 % off on the bootstrap's scale) come right at the first sightings, and the mean
    error in front of the front facade went 0.28 -> 0.23 m on every seed; the whole flight 0.323 -> 0.297 m (three
    seeds better, one the same, two worse). With the whole-climb windows now on (``ScaleConfig.whole_climbs``,
    0.285 m alone) it did not add: six seeds 0.285 -> 0.293 m, three better and three worse (the front 0.26 ->
    0.23 m, the roof 0.27 -> 0.29 m): still off."""
    calibrate_flow_scale: bool = False
    """Fixes also measure the drone's optical-flow scale: the raw flow integrated between two fixes far enough
    apart against their displacement (:meth:`DroneLocalizer.calibrate_flow_on_fix`). The map's horizontal scale
    follows the flow's learnt scale, off by 0.5-1 % after the climbs. Off: flown on paper-targets, seed 42 0.345 /
    0.414 / 0.397 -> 0.380 / 0.282 / 0.278 m, seed 7 0.286 / 0.265 / 0.240 -> 0.209 / 0.422 / 0.330 m (two such
    pairs of fixes per drone)."""
    scale_window_s: float = 0.0
    """With ``observe_map_scale``: only the landmarks tracked now or created within this long are rescaled, seconds
    (0: the whole piece of map being tracked). 10 s, flown: seed 42 the same as the whole piece to the digit, seed
    11 0.341 / 0.382 / 0.343 m (the whole piece 0.304 / 0.320 / 0.303, neither 0.286 / 0.287 / 0.281)."""
    scale_radius_m: float = 3.0
    """Landmarks whose ray meets the plates' plane within this of their centre count as on it, metres (the wall
    around the plates; farther, pilasters, balconies and the roof's edge break the plane)."""
    scale_min_points: int = 12
    """Landmarks on the plane a scale measurement needs."""
    scale_max_spread: float = 0.05
    """The landmarks' depth ratios must agree to this (relative median absolute deviation), else no scale."""
    scale_rel_std: float = 0.01
    """Relative error assigned to a scale so measured (the fix's depth is good to ~0.5 %, the wall is not quite the
    plates' plane)."""

    def __post_init__(self) -> None:
        if not self.tilt_prior_deg >= 0:
            raise ConfigError(f"targets.tilt_prior_deg must be >= 0, got {self.tilt_prior_deg}")
        if not self.heading_gate_deg > 0:
            raise ConfigError(f"targets.heading_gate_deg must be > 0, got {self.heading_gate_deg}")
        if not self.heading_prior_deg >= 0:
            raise ConfigError(f"targets.heading_prior_deg must be >= 0 (0: not used), got {self.heading_prior_deg}")
        if not self.scale_window_s >= 0:
            raise ConfigError(f"targets.scale_window_s must be >= 0 (0: the whole piece), got {self.scale_window_s}")
        for name in ("every_s", "min_side_px", "max_rms_px", "observation_std_m", "max_off_plane_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"targets.{name} must be > 0, got {getattr(self, name)}")
        if self.scale_min_points < 3 or not self.scale_radius_m > 0 or not self.scale_max_spread > 0 \
                or not self.scale_rel_std > 0:
            raise ConfigError("targets: scale_min_points must be >= 3 and scale_radius_m, scale_max_spread, "
                              f"scale_rel_std > 0, got {self.scale_min_points}, {self.scale_radius_m}, "
                              f"{self.scale_max_spread}, {self.scale_rel_std}")
        if self.min_markers < 1:
            raise ConfigError(f"targets.min_markers must be >= 1, got {self.min_markers}")
        if self.min_ambiguity_ratio < 1:
            raise ConfigError(f"targets.min_ambiguity_ratio must be >= 1, got {self.min_ambiguity_ratio}")


@dataclass(frozen=True)
class TargetFix:
    """A camera pose solved on targets."""

    T_world_cam: Pose
    """The camera's pose in the world frame itself."""
    ids: tuple[int, ...]
    """The markers it rests on."""
    rms_px: float
    """Reprojection error of their corners, pixels."""


@dataclass(frozen=True)
class MapScaleMeasurement:
    """How the drone's map compares in size with the world where a fix is."""

    ratio: float
    """True over map distance of the landmarks around the plates (1.05: the map is 5 % small)."""
    rel_std: float
    """Its relative error."""
    n_points: int
    """Landmarks it rests on."""


def _yaw_between(R_world_cam: np.ndarray, R_world_cam_ref: np.ndarray) -> float:
    """The rotation from the reference attitude to ``R_world_cam`` about the world's vertical, radians (its rotation
    vector's z, in the world: whichever way the camera looks, down at a roof or at a wall)."""
    from scipy.spatial.transform import Rotation

    return float(Rotation.from_matrix(R_world_cam @ R_world_cam_ref.T).as_rotvec()[2])


def load_survey(path: str | Path) -> TargetSurvey:
    """The survey file (``{"dictionary", "targets": [{"id", "corners_m"}]}``), or a ConfigError saying what is wrong."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"target survey {path} not found: give the file of the targets' measured corners") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"target survey {path} is not JSON ({exc}): write it as the run folder's targets.json "
                          "is written") from None
    return TargetSurvey.from_dict(d)


def _aruco_dictionary(survey: TargetSurvey) -> int:
    """OpenCV's id of the survey's ArUco dictionary; an unknown name is a ConfigError."""
    import cv2

    name = survey.dictionary
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise ConfigError(f"target survey: unknown ArUco dictionary {name!r} (e.g. DICT_4X4_50)")
    return int(getattr(cv2.aruco, name))


def detect_markers(gray: np.ndarray, survey: TargetSurvey, min_side_px: float) -> dict[int, np.ndarray]:
    """The survey's markers found in ``gray``: id -> its four corners (4, 2), pixels, in the survey's corner order;
    those smaller than ``min_side_px`` left out. Needs no pose nor intrinsics (a photogrammetry model's images have
    no estimate to decide what to search)."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(_aruco_dictionary(survey)), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return {}
    out: dict[int, np.ndarray] = {}
    for px, i in zip(corners, ids.ravel(), strict=True):
        i = int(i)
        px = px.reshape(4, 2).astype(np.float64)
        side = np.linalg.norm(np.diff(np.vstack([px, px[:1]]), axis=0), axis=1).min()
        if i in survey.corners_m and side >= min_side_px and i not in out:
            out[i] = px
    return out


class TargetLocator:
    """Finds the survey's targets in an image and solves the camera's pose on them."""

    def __init__(self, survey: TargetSurvey, intrinsics: CameraIntrinsics, config: TargetConfig | None = None):
        self.survey = survey
        self.intrinsics = intrinsics
        self.config = config or TargetConfig()
        _aruco_dictionary(survey)  # an unknown dictionary is an error now, not at the first sighting
        self._ids = sorted(survey.corners_m)
        self._corners = {i: np.asarray(survey.corners_m[i], float) for i in self._ids}
        self._centres = np.array([self._corners[i].mean(axis=0) for i in self._ids]).reshape(-1, 3)
        normals = []
        for i in self._ids:
            c = self._corners[i]
            n = np.cross(c[1] - c[0], c[3] - c[0])  # right x down = into the plate; the front is its opposite
            normals.append(-n / np.linalg.norm(n))
        self._normals = np.array(normals).reshape(-1, 3)

    def in_view(self, T_world_cam: Pose) -> list[int]:
        """The targets the pose ``T_world_cam`` should see, facing it (the estimate decides what to search)."""
        if not self._ids:
            return []
        K = self.intrinsics
        p = T_world_cam.inverse().apply(self._centres)
        to_cam = T_world_cam.t - self._centres
        facing = np.einsum("ij,ij->i", to_cam, self._normals) > 0.3 * np.linalg.norm(to_cam, axis=1)
        z = np.maximum(p[:, 2], 1e-6)
        u = K.fx * p[:, 0] / z + K.cx
        v = K.fy * p[:, 1] / z + K.cy
        m = self.config.view_margin_px
        ok = facing & (p[:, 2] > 0.5) & (u > -m) & (u < K.width + m) & (v > -m) & (v < K.height + m)
        return [self._ids[k] for k in np.flatnonzero(ok)]

    def locate(self, gray: np.ndarray, T_world_cam_guess: Pose) -> TargetFix | None:
        """The camera's pose from the targets in ``gray``, or None (none in view, none found, or not trusted)."""
        expected = self.in_view(T_world_cam_guess)
        if not expected:
            return None
        found = {i: px for i, px in self.detect(gray).items() if i in expected}
        if len(found) < self.config.min_markers:
            return None
        used = tuple(found)
        return self._solve(np.vstack([self._corners[i] for i in used]), np.vstack([found[i] for i in used]), used,
                           T_world_cam_guess)

    def detect(self, gray: np.ndarray) -> dict[int, np.ndarray]:
        """The survey's markers found in ``gray`` (:func:`detect_markers` with this locator's ``min_side_px``)."""
        return detect_markers(gray, self.survey, self.config.min_side_px)

    def map_scale(self, fix: TargetFix, T_world_cam_map: Pose, points_map: np.ndarray,
                  points_px: np.ndarray) -> MapScaleMeasurement | None:
        """The scale of the drone's map at a fix: the landmarks tracked in the fix's image, ``points_map`` (N, 3) in
        the drone's map at pixels ``points_px`` (N, 2, undistorted), against the plates' plane.

        A landmark on that plane lies, in the world, where its pixel's ray from the fix's pose meets the plane; its
        depth there over its depth in the camera as the map places it (``T_world_cam_map``, the drone's estimate)
        is the map's scale, whatever the map's offset. Their median over the wall around the plates is the
        measurement; None when too few landmarks are on the plane or they disagree (a broken wall)."""
        c = self.config
        pts = np.asarray(points_map, float).reshape(-1, 3)
        px = np.asarray(points_px, float).reshape(-1, 2)
        if len(pts) < c.scale_min_points or len(px) != len(pts):
            return None
        corners = np.vstack([self._corners[i] for i in fix.ids])
        centre = corners.mean(axis=0)
        normal = np.linalg.svd(corners - centre)[2][2]
        rays_world = self.intrinsics.unproject(px) @ fix.T_world_cam.R.T  # camera rays at z = 1, in the world
        along = rays_world @ normal
        ok = np.abs(along) > 1e-6
        depth_true = np.full(len(px), np.nan)
        depth_true[ok] = ((centre - fix.T_world_cam.t) @ normal) / along[ok]  # along the optical axis (ray z = 1)
        on_plane = fix.T_world_cam.t + rays_world * depth_true[:, None]
        depth_map = T_world_cam_map.inverse().apply(pts)[:, 2]
        near = ok & (depth_true > 0) & (depth_map > 0) & (np.linalg.norm(on_plane - centre, axis=1) <= c.scale_radius_m)
        if np.count_nonzero(near) < c.scale_min_points:
            return None
        r = depth_true[near] / depth_map[near]
        ratio = float(np.median(r))
        spread = float(np.median(np.abs(r - ratio))) / ratio
        if spread > c.scale_max_spread:
            log.debug("targets %s: the map's scale not measured (landmark ratios spread %.3f)", fix.ids, spread)
            return None
        return MapScaleMeasurement(ratio, c.scale_rel_std, int(np.count_nonzero(near)))

    def _solve(self, obj_world: np.ndarray, img_px: np.ndarray, ids: tuple[int, ...],
               T_world_cam_guess: Pose) -> TargetFix | None:
        import cv2

        c = self.config
        K, dist = self.intrinsics.K, self.intrinsics.dist_coeffs
        # IPPE wants the plane's own coordinates (it failed on a roof plane 30 m up in world coordinates)
        origin = obj_world.mean(axis=0)
        _, _, Vt = np.linalg.svd(obj_world - origin)
        R_world_plane = Vt.T if np.linalg.det(Vt.T) > 0 else Vt.T * np.array([1.0, 1.0, -1.0])
        local = (obj_world - origin) @ R_world_plane
        off_plane_m = float(np.abs(local[:, 2]).max())
        if off_plane_m > c.max_off_plane_m:  # targets on different planes in one view: not handled (IPPE needs one)
            log.debug("targets %s: corners up to %.3f m off their common plane, not used", ids, off_plane_m)
            return None
        local[:, 2] = 0.0
        # candidates: both poses that fit a plane (IPPE) and the general solver's, each refined on every corner
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(local, img_px, K, dist, flags=cv2.SOLVEPNP_IPPE)
        starts = list(zip(rvecs, tvecs, strict=True))[:n]
        ok, rv, tv = cv2.solvePnP(local, img_px, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        if ok:
            starts.append((rv, tv))
        sols = []
        for rv, tv in starts:
            rv, tv = cv2.solvePnPRefineLM(local, img_px, K, dist, rv.copy(), tv.copy())
            proj, _ = cv2.projectPoints(local, rv, tv, K, dist)
            rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img_px) ** 2, axis=1))))
            centre = -cv2.Rodrigues(rv)[0].T @ tv.ravel()
            sols.append((rms, rv, tv, centre))
        if not sols:
            return None
        sols.sort(key=lambda s: s[0])
        rms, rv, tv, centre = sols[0]
        rivals = [s[0] for s in sols[1:] if np.linalg.norm(s[3] - centre) > 0.1]
        if rms > c.max_rms_px or (rivals and rivals[0] < c.min_ambiguity_ratio * max(rms, 0.05)):
            log.debug("targets %s: pose not trusted (rms %.2f px, another pose %.2f px)", ids, rms,
                      rivals[0] if rivals else np.nan)
            return None
        gate_rad = np.radians(c.heading_gate_deg)
        use_heading = c.heading_prior_deg > 0 and \
            abs(_yaw_between(R_world_plane @ cv2.Rodrigues(rv)[0].T, T_world_cam_guess.R)) <= gate_rad
        if c.tilt_prior_deg > 0 or use_heading:
            rv, tv = self._with_attitude_prior(local, img_px, rv, tv, R_world_plane, T_world_cam_guess.R, use_heading)
        R_cam_plane = cv2.Rodrigues(rv)[0]
        T_cam_plane = Pose(R_cam_plane, tv.ravel())
        T_world_plane = Pose(R_world_plane, origin)
        return TargetFix(T_world_plane @ T_cam_plane.inverse(), ids, rms)

    def _with_attitude_prior(self, local, img_px, rv, tv, R_world_plane, R_world_cam_guess, use_heading: bool):
        """The pose refined with the drone's own attitude as a prior. Its tilt: a pair side by side leaves the
        rotation about the line joining them loose, and with it the camera's centre across that line (the height
        on a facade); the IMU's roll and pitch are good to a few tenths of a degree. Its heading: facing a wall,
        the pair's yaw trades against the position along it (``heading_prior_deg``)."""
        import cv2
        from scipy.optimize import least_squares

        c = self.config
        K, dist = self.intrinsics.K, self.intrinsics.dist_coeffs
        down_cam_guess = R_world_cam_guess.T @ np.array([0.0, 0.0, -1.0])
        down_plane = R_world_plane.T @ np.array([0.0, 0.0, -1.0])
        sigma_px = 0.5

        def residuals(p):
            proj, _ = cv2.projectPoints(local, p[:3], p[3:], K, dist)
            R_cam_plane = cv2.Rodrigues(p[:3])[0]
            r = [(proj.reshape(-1, 2) - img_px).ravel() / sigma_px]
            if c.tilt_prior_deg > 0:
                r.append((R_cam_plane @ down_plane - down_cam_guess) / np.radians(c.tilt_prior_deg))
            if use_heading:
                yaw = _yaw_between(R_world_plane @ R_cam_plane.T, R_world_cam_guess)
                r.append([yaw / np.radians(c.heading_prior_deg)])
            return np.concatenate(r)

        p = least_squares(residuals, np.concatenate([rv.ravel(), tv.ravel()]), method="lm").x
        return p[:3].reshape(3, 1), p[3:].reshape(3, 1)
