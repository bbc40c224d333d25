"""Per-drone localization: visual odometry + Kalman filter + tracking against the drone's own map.

Inputs are only what a drone sends (:class:`CameraFrame`, :class:`Telemetry`), the configuration and the planned,
hand-placed start pose. How the pieces combine:

* **Rotation** — the IMU attitude and the gimbal pitch give a prediction; the IMU's yaw is off by the drone's
  placement error and drifts, so its bias and drift rate are estimated (:mod:`swarmscan.perception.heading`),
  observed absolutely whenever a wall is in view (walls are parallel to the mission frame's axes) and weakly by
  PnP; whenever the camera sees enough landmarks, PnP gives the fast part of the rotation.
* **Translation** — the paper's constant-velocity Kalman filter (section 3.2) integrates the optical-flow
  velocity rotated to world and observes the barometric height; the metric position from PnP against the
  landmarks is fused in as a position observation (gated).
* **Map** — at keyframes, tracks are triangulated into landmarks from the filtered poses (their scale comes from
  the telemetry); landmarks that left the view are searched again by patch matching when the drone comes back
  over them (the next snake row overlaps the previous one), and a pose from those older landmarks alone pulls
  the estimate back onto the map — the mechanism that keeps drift bounded.
* **Window** (off by default, ``LocalizerConfig.local_ba``) — after each keyframe the last keyframes' centres and
  the landmarks they share are bundle-adjusted together (:mod:`swarmscan.perception.local_ba`).
* **Loss** — if VO loses its tracks, the filter coasts on telemetry until landmarks are re-found or new ones
  triangulated.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.errors import ConfigError, InputDataError
from swarmscan.geometry import (
    CameraIntrinsics,
    Pose,
    R_world_cam_from_yaw_pitch,
    Rz,
    camera_yaw_rad,
    looks_down_within,
    wrap_angle,
)
from swarmscan.perception.features import to_gray
from swarmscan.perception.flow_scale import FlowMapScaleFilter, FlowScaleConfig
from swarmscan.perception.heading import HeadingConfig, YawBiasFilter, nadir_line_heading_error, wall_heading_error
from swarmscan.perception.kalman import ConstantVelocityKF, KalmanConfig
from swarmscan.perception.landmarks import (
    LandmarkStore,
    extract_patches,
    match_patches,
    refind_candidates,
    retriangulate,
    triangulate,
)
from swarmscan.perception.local_ba import KeyframeWindow, LocalBAConfig, adjust_window
from swarmscan.perception.range_scale import RangeScaleConfig, RangeScaleObserver, map_height_below
from swarmscan.perception.scale import BaroScaleObserver, HeightScaleConfig, HeightScaleObserver, ScaleConfig
from swarmscan.perception.vo import VisualOdometry, VOConfig, relative_pose

logger = logging.getLogger(__name__)

_CHI2_3DOF_GATE = 14.16  # 99.7 % of a 3-dof chi-square: the anchor gate


@dataclass(frozen=True)
class LocalizerConfig:
    """How VO, IMU, telemetry and the map are fused."""

    vo: VOConfig = field(default_factory=VOConfig)
    """Visual odometry front-end."""
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    """Constant-velocity filter noise."""
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    """Correction of the map scale from the barometer on climbs."""
    use_baro_scale: bool = True
    """Correct the map scale from the barometer (else the bootstrap scale stays)."""
    height_scale: HeightScaleConfig = field(default_factory=HeightScaleConfig)
    """The first facade's map scale from the height climbed since the start (barometer against the map)."""
    range_scale: RangeScaleConfig = field(default_factory=RangeScaleConfig)
    """The map's scale over level surfaces seen looking down, from the downward rangefinder (off by default)."""
    pnp_min_points: int = 12
    """Fewer landmarks in view than this: no PnP, the filter coasts on telemetry."""
    pnp_reprojection_px: float = 2.0
    """PnP RANSAC inlier threshold, pixels."""
    pnp_position_std_m: float = 0.02
    """Standard deviation assigned to one PnP camera position, metres (the map's own error dominates)."""
    pnp_off_within_nadir_deg: float = 0.0
    """While the optical axis is within this of straight down, degrees, PnP on the tracked landmarks is not used
    at all (0: always used): the filter flies on the flow, the barometer and the heading fixes, and the map goes
    on being built from its poses. Over the roof the map's PnP is mostly refused anyway. Off: with 20 degrees six
    ``paper-targets`` seeds flew 0.281 -> 0.323 m (+0.042 +- 0.020, lower on one): the roof no better (0.267 ->
    0.283 m, its z worse), the back facade, entered from it, 0.325 -> 0.449 m (docs/localization.md)."""
    drop_refused_map_after_s: float = 0.0
    """After the filter has refused PnP on the tracked landmarks for this long without a break, seconds, the
    tracks let go of those landmarks (0: never): the next keyframe triangulates a new piece of map from the
    filter's pose instead of going on extending the refused piece in its own frame, which PnP keeps placing the
    camera on. Over the roof such a piece drifted metres from the truth (seed 7's d2: 6 m in y at 470 s) while
    the filter, on the flow, stayed within 0.1 m, and was refused for 277 s at a stretch. Off: with 5 s, six
    ``paper-targets`` seeds flew 0.281 -> 0.307 m (+0.026 +- 0.015, lower on one; the refusals per drone 1412 ->
    223 frames from metrics.json, the roof 0.267 -> 0.304 m): a new piece built on the filter's poses is no
    better a guide over the roof than the flow it came from (docs/localization.md)."""
    relearn_new_map_scale: bool = True
    """When PnP resumes on a new piece of map (below), its scale is learnt afresh
    (``FlowScaleConfig.new_map_prior_std``); else the old map's scale uncertainty carries on."""
    new_map_gap_s: float = 1.0
    """PnP resuming after at least this long without it, on landmarks all triangulated since, tracks a new piece
    of map, seconds."""
    new_map_turn_deg: float = 20.0
    """PnP on landmarks all triangulated since the gimbal pitch last turned by at least this much tracks a new
    piece of map too, degrees (0: only gaps count). Tracking can go on through the turn from a facade to the roof;
    the roof's first landmarks are then triangulated from keyframes a rotation apart and came out 9-15 % off
    on the paper flights, a scale the flow/map filter, believing the map right to ~1 %, gated its windows out for."""
    pnp_max_rotation_jump_rad: float = np.radians(2.5)
    """A PnP rotation farther than this from the IMU prediction is rejected."""
    rotation_lowpass_s: float = 1.5
    """Complementary filter on rotation: the PnP rotation gives the fast part, the IMU/gimbal prediction pulls
    it towards itself with this time constant (its white noise averages out, PnP's slow map error does not
    accumulate), seconds; 0 = PnP rotation alone."""
    bootstrap_baseline_m: float = 0.8
    """The first landmarks are triangulated once the drone has moved this far from its start (the map's
    scale comes from the telemetry over this baseline, so longer is better), metres."""
    two_view_from_essential: bool = True
    """A keyframe that PnP could not place (the bootstrap, or no landmark in view) takes its rotation and the
    direction of its baseline from the previous keyframe from the essential matrix between the two (the
    baseline's length from the filter, i.e. the telemetry) before its tracks are triangulated; else both come
    from the IMU and the filter. The IMU's relative yaw between two frames a second apart is off by 0.3-0.6
    degrees, which at the bootstrap's parallax of ~8 degrees put the whole first map 5-11 % off scale on the
    paper flight (the first row flies on that scale until the first climb)."""
    two_view_max_direction_deg: float = 15.0
    """The essential matrix's baseline direction must agree with the filter's to within this, degrees, else the
    two-view pose is not used (the views are a rotation apart, as while the gimbal turns, or a too short
    baseline: the essential matrix is then degenerate and its direction arbitrary)."""
    heading: HeadingConfig = field(default_factory=HeadingConfig)
    """IMU yaw bias and drift rate, and the wall fixes that observe them."""
    min_parallax_rad: float = np.radians(1.5)
    """Tracks triangulated with less parallax than this do not become landmarks."""
    max_triangulation_error_px: float = 1.5
    """Largest reprojection error of a new landmark in either keyframe, pixels."""
    max_landmark_depth_m: float = 30.0
    """Landmarks farther than this from the camera are not kept (poorly conditioned)."""
    patch_half_px: int = 7
    """Half size of the patch stored with each landmark for re-finding it, pixels."""
    refind_radius_px: int = 24
    """Search radius around a landmark's predicted pixel when re-finding it, pixels."""
    refind_min_score: float = 0.85
    """Normalised cross-correlation a re-found patch must reach."""
    refind_max_candidates: int = 250
    """At most this many old landmarks are searched per keyframe."""
    refind_max_view_change_rad: float = np.radians(25.0)
    """Only landmarks seen now from within this angle of where they were first seen are searched (the patch
    must still look alike; the next snake row sees the previous one's points from the other side)."""
    retriangulate: bool = True
    """At each keyframe placed by PnP, landmarks of the younger map still tracked are triangulated again from the
    ray they were created along and the pixel now, once the parallax has grown ``retriangulate_min_gain``-fold
    (``landmarks.retriangulate``: a pair of keyframes ~0.6 m apart puts its landmarks a few per cent off in depth
    together). Replayed on the paper scenario's front facade (seeds 42 and 7, three drones, 0-195 s): MAE 0.482 ->
    0.402 m, five of six stretches better; on the rendered test snake (rows 1.5 m apart, which re-find each other
    anyway) 0.055 -> 0.063 m."""
    retriangulate_min_gain: float = 1.5
    """See ``retriangulate``: the parallax must have grown by this factor since the landmark was last placed (3 was
    replayed too: not better)."""
    refind_min_age_s: float = 4.0
    """Only landmarks created at least this long ago count as the older map to re-find."""
    anchor_min_points: int = 12
    """Re-found older landmarks needed to pull the pose back onto the older map."""
    anchor_position_std_m: float = 0.1
    """Standard deviation of a camera centre from re-found older landmarks, metres (on the rendered snake,
    consecutive keyframes' anchors on 13-40 landmarks differ by up to ~0.1 m, most of it in depth; there 0.03,
    0.05, 0.1 and 0.2 m gave MAE 0.053, 0.050, 0.042 and 0.051 m)."""
    anchor_drift_per_metre: float = 0.02
    """How far the younger map may have drifted from the older one per metre flown since the last anchor
    (relative), added to the filter's covariance before an anchor is gated and fused. The filter's own covariance
    knows only the younger map (a PnP position every frame at centimetres): gated against it alone, every anchor
    that moved the pose more than ~5 cm was refused — while the younger map was still moved onto the older one,
    and the PnP positions after it were then refused as well (the paper flight's d1, seed 7: none fused from
    45 s on)."""
    anchor_drift_floor_m: float = 0.05
    """The drift allowance never falls below this, metres."""
    anchor_drift_max_m: float = 0.3
    """Nor rises above this, metres: over the roof's gravel a wrong re-find can place the camera metres off, and
    with the allowance grown over a long stretch without anchors such poses were taken (a closed-loop flight of
    seed 42 without the cap: jumps of 1.4-1.6 m over the roof)."""
    anchor_max_excess_stds: float = 3.0
    """An anchor farther from the filter than the drift allowance plus this many of its own standard deviations is
    refused whatever the gate says (the allowance is a bound on the drift, not a spread: farther is a wrong re-find
    or a wrong older map). On seed 7's flight d0 took two anchors of 0.8 and 1.0 m at the roof's edge, each within
    the gate (2.6 sigma of the 0.3 m allowance), where the filter was right to 0.15 m."""
    anchor_yaw_std_deg: float = 0.0
    """Standard deviation of the camera yaw of a pose from re-found older landmarks as an observation of the IMU
    bias, degrees (0: not used). The older map's heading is the one the drone had when it built it, so over the
    roof's middle, where no wall or roof edge fixes the heading, each snake row's heading is tied to the previous
    row's instead of drifting with the gyro's unknown rate. Off by default: it holds the heading on a replayed
    roof stretch (0.5: the paper flight's d1, MAE over 300 s 1.02 -> 0.73 m), but closed-loop flights of three
    seeds were not better (docs/localization.md)."""
    anchor_yaw_max_tilt_deg: float = 20.0
    """The anchor's yaw is used only while the optical axis is within this of straight down, degrees (looking
    down at a plane, the yaw is the image's in-plane rotation, which PnP gets well; facing a facade, it trades
    against the lateral position, and the walls give the heading there)."""
    height_rebase_after: int = 15
    """After this many consecutive gated-out height samples (e.g. flying over the roof edge), the height
    reference is re-based to the current estimate."""
    use_height: bool = True
    """Fuse the barometric / time-of-flight height."""
    height_init_s: float = 1.0
    """The barometer's offset is averaged over this long at the start before its height is fused, seconds."""
    height_offset_tau_s: float = 30.0
    """Time constant with which the barometer's slowly drifting offset is re-estimated against the map, s."""
    flow_scale: FlowScaleConfig = field(default_factory=FlowScaleConfig)
    """The optical flow's scale and the local map scale, learnt together from flow windows and climbs."""
    local_ba: LocalBAConfig = field(default_factory=LocalBAConfig)
    """The bundle adjustment of the last keyframes and their landmarks after each keyframe."""
    start_position_std_m: float = 0.3
    """How well the drone was put at its planned start (by hand), metres: the floor of every position's
    absolute uncertainty, which nothing on board can remove."""
    drift_per_metre: float = 0.004
    """Absolute position drift per metre flown, relative (0.004 = 4 mm/m): the part of the uncertainty the
    filter's covariance does not see (slow map drift). Measured on the paper scenario: 1-3 m after ~800 m."""

    def __post_init__(self) -> None:
        if self.pnp_min_points < 6:
            raise ConfigError(f"pnp_min_points must be >= 6, got {self.pnp_min_points}")
        if self.anchor_drift_per_metre < 0 or not 0 < self.anchor_drift_floor_m <= self.anchor_drift_max_m:
            raise ConfigError(f"anchor_drift_per_metre ({self.anchor_drift_per_metre}) must be >= 0 and "
                              f"0 < anchor_drift_floor_m ({self.anchor_drift_floor_m}) <= anchor_drift_max_m "
                              f"({self.anchor_drift_max_m})")
        if not 0 < self.two_view_max_direction_deg <= 180:
            raise ConfigError(f"two_view_max_direction_deg must be in (0, 180], got {self.two_view_max_direction_deg}")
        if self.anchor_yaw_std_deg < 0 or not 0 <= self.anchor_yaw_max_tilt_deg <= 90:
            raise ConfigError(f"anchor_yaw_std_deg must be >= 0 (0: off) and anchor_yaw_max_tilt_deg in [0, 90], got "
                              f"{self.anchor_yaw_std_deg} and {self.anchor_yaw_max_tilt_deg}")


@dataclass(frozen=True)
class PoseEstimate:
    """The localizer's answer for one frame."""

    drone_id: str
    """Drone the frame came from."""
    seq: int
    """Frame sequence number."""
    t_s: float
    """Frame time, seconds."""
    T_world_cam: Pose
    """Estimated camera pose in the world."""
    velocity_world_mps: np.ndarray
    """(3,) filtered velocity in the world frame, m/s."""
    position_cov_m2: np.ndarray
    """(3, 3) position covariance of the filter, m^2."""
    status: str
    """'init' (first frame), 'map' (PnP on landmarks), 'vo' (tracking, no PnP: telemetry + IMU), 'lost'."""
    n_tracked: int
    """Feature tracks alive in this frame."""
    n_pnp_inliers: int
    """Landmarks that supported the PnP pose (0 if none)."""
    is_keyframe: bool
    """The frame was a keyframe."""
    n_refound: int = 0
    """Older landmarks re-found in this frame (keyframes only)."""
    new_points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(N, 3) landmarks triangulated in this frame — what the center adds to the online map."""
    new_points_rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    """(N, 3) their colours."""
    visible_points_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(M, 3) landmarks tracked in this frame (for the wall distance and the edges)."""
    visible_points_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(M, 2) their pixels in this frame."""
    track_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(K, 2) pixels of tracks triangulated at this keyframe (landmarks or not), for edge detection."""
    track_inv_depth: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(K,) their inverse depth in this camera, 1/m (about 0 for far background)."""
    keyframe_gray: np.ndarray | None = None
    """(H, W) uint8 grey (undistorted) image on keyframes, for the edge detectors' sky test; None otherwise."""
    pos_std_m: float = float("nan")
    """Absolute position uncertainty (one standard deviation, per axis), metres: the start placement, the
    drift grown with the distance flown, and the filter's covariance. What photogrammetry weights the pose
    priors by: the filter's covariance alone is small everywhere, the drift is not."""

    @property
    def position_world(self) -> np.ndarray:
        return self.T_world_cam.t

    @property
    def yaw_rad(self) -> float:
        return self.T_world_cam.yaw_pitch_roll()[0]


def _level_camera_yaw(R_world_cam: np.ndarray) -> float | None:
    """The camera's yaw, or None when its x axis is far from horizontal (rolled: no heading to read)."""
    if np.hypot(R_world_cam[0, 0], R_world_cam[1, 0]) < 0.5:
        return None
    return camera_yaw_rad(R_world_cam)


def _rot_angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


class DroneLocalizer:
    """Localizes one drone from its camera frames and telemetry, starting at the planned start pose."""

    def __init__(self, intrinsics: CameraIntrinsics, T_world_cam_start: Pose, config: LocalizerConfig | None = None):
        self.intrinsics = intrinsics
        self.config = config or LocalizerConfig()
        self.vo = VisualOdometry(intrinsics, self.config.vo)
        self.kf = ConstantVelocityKF(T_world_cam_start.t, self.config.kalman)
        self.landmarks = LandmarkStore(self.config.patch_half_px)
        self.R_world_cam = T_world_cam_start.R.copy()
        self._yaw0 = T_world_cam_start.yaw_pitch_roll()[0]
        self.heading: YawBiasFilter | None = None  # IMU yaw minus camera yaw, set from the first telemetry
        self._fix_pivot = T_world_cam_start.t.copy()  # where the heading was last fixed on a wall
        self._fix_t_s = -np.inf  # ... and when: landmarks younger than this were built with the unfixed heading
        self._pnp_yaw: float | None = None  # map-relative camera yaw of this frame's PnP
        self._height_offset_m: float | None = None  # world z minus reported height
        self._height_rejects = 0
        self._height_init: list[tuple[float, float]] = []
        self._height_offset0_m: float | None = None  # the barometer's offset as found at the start, kept fixed
        self.height_scale = HeightScaleObserver(self.config.height_scale)
        """The map's scale about the start from the height climbed, while the map is the first facade."""
        self.flow_filter = FlowMapScaleFilter(self.config.flow_scale)
        """Flow scale and local map scale (flow windows against PnP, climbs against the barometer)."""
        self._flow_disp_world = np.zeros(2)  # integrated raw horizontal flow displacement (world axes), m
        self._vz_height_m = 0.0  # the reported vertical speed integrated since the first sample, m
        self._vz_gap = False  # a sample without a vertical speed since the last frame: the integral missed a part
        self._map_disp = np.zeros(2)  # integrated horizontal PnP displacement, anchor jumps left out, map units
        self._last_pnp_c: np.ndarray | None = None  # the previous PnP camera centre (map)
        self._last_map_t_s = -np.inf  # when PnP last placed the camera on its landmarks
        self._turn_pitch_rad: float | None = None  # gimbal pitch when the last turn ended (or at the start)
        self._turn_t_s = np.inf  # when the gimbal last turned by new_map_turn_deg; inf once that piece was told
        self._piece_t_s = -np.inf  # creation time of the oldest landmark of the piece of map tracked now
        # windows: (t, flow disp, map disp, map position (3,) at the window's start)
        self._scale_hist: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self._t_s: float | None = None
        self._t_frame: float | None = None
        self.corrections_taken: list[tuple[float, np.ndarray, str]] = []
        """(frame time, jump (3,) of the position in metres, kind) for each correction of its estimate the
        localizer made itself, not motion: ``rescale`` (the map scaled about a pivot), ``heading`` (a heading
        fix's turn), ``anchor`` (older landmarks re-found), ``window`` (the local bundle adjustment); for a smoother
        after the flight (:mod:`swarmscan.perception.corrections`). The center's frame shifts are the center's."""
        self._last_att: np.ndarray | None = None
        self._last_v_world: np.ndarray | None = None
        self._last_height_m: float | None = None
        self._frame_yaw_imu = 0.0
        self._frame_height_m: float | None = None
        self._p_start = T_world_cam_start.t.copy()
        self.scale_observer = BaroScaleObserver(self.config.scale)
        self.range_scale = RangeScaleObserver(self.config.range_scale)
        """Windows of the rangefinder's height against the map's below the camera (``config.range_scale``)."""
        self._frame_ranges_m: list[float] = []  # this frame's rangefinder samples as vertical heights, m
        self.n_range_windows_taken = 0
        """Confirmed pairs of rangefinder windows the flow/map scale filter took."""
        self.n_range_rescales = 0
        """Times a piece of map was rescaled from the rangefinder."""
        self.n_anchors_refused_by_range = 0
        """Anchors not taken because the rangefinder said their landmarks' piece of map was off scale."""
        self._kf_pose: Pose | None = None
        self._kf_t_s = -np.inf  # when the keyframe of ``_kf_pose`` was taken
        self.ba_window = KeyframeWindow(self.config.local_ba)
        """The last keyframes' poses and observations (``LocalizerConfig.local_ba``), moved with the map."""
        self._boot: tuple[Pose, dict[int, np.ndarray]] | None = None
        self._rot_corr = np.zeros(3)  # low-passed rotation vector from the PnP rotation to the IMU prediction
        self.n_frames = 0
        self.path_m = 0.0
        """Estimated distance flown since the start, metres (drives the drift part of ``pos_std_m``)."""
        self._path_at_anchor_m = 0.0  # path_m at the last accepted anchor (the anchor gate's drift allowance)
        self._anchored = np.zeros(0, bool)
        """Per landmark: re-found for an anchor (the older map), so never moved onto another map. Every other
        landmark being tracked when an anchor is taken is the younger map, moved with the pose (by age alone —
        younger than ``refind_min_age_s`` — most of a row's tracked landmarks stayed behind, and PnP on them pulled
        the pose straight back off the older map)."""
        self.n_anchors = 0
        """Anchor poses fused (re-found older landmarks that moved the pose back towards the older map)."""
        self.n_retriangulated = 0
        """Landmark positions refined from a longer baseline (``LocalizerConfig.retriangulate``)."""
        self.n_anchors_refused = 0
        """Anchor poses refused by their gate (the re-found landmarks are then not used)."""
        self.n_pnp_refused = 0
        """PnP positions on the tracked landmarks the filter gated out (it then flew on the flow)."""
        self.longest_pnp_refusal_s = 0.0
        """The longest run of consecutive frames whose PnP position was refused, seconds (first to last)."""
        self._pnp_refused_since_s: float | None = None
        self.n_maps_dropped = 0
        """Times the tracks let go of a refused piece of map (``LocalizerConfig.drop_refused_map_after_s``)."""
        self._last_flow_window_s: float | None = None
        """When the flow/map filter last took a flow window (the climbs' link to the flow's scale ages from it)."""
        self._p_prev: np.ndarray | None = None
        self._fix_ref: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, xy, raw flow disp) at a fix
        self._undistort_maps: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def flow_scale(self) -> float:
        """Estimated ratio reported / true optical-flow speed (horizontal)."""
        return self.flow_filter.flow_scale

    # ----------------------------------------------------------------- telemetry -> filter
    def _yaw_est(self, att: np.ndarray) -> float:
        return wrap_angle(float(att[2]) - (self.heading.bias_rad if self.heading is not None else 0.0))

    def _apply_telemetry(self, telemetry: list[Telemetry]) -> None:
        yaws, heights = [], []
        self._frame_ranges_m = []
        for tm in sorted(telemetry, key=lambda m: m.t_s):
            att = np.asarray(tm.attitude_rpy_rad, float)
            if np.isfinite(tm.range_down_m):  # along the body's down axis: its vertical part
                self._frame_ranges_m.append(float(tm.range_down_m) * float(np.cos(att[0]) * np.cos(att[1])))
            if self.heading is None:
                self.heading = YawBiasFilter(wrap_angle(float(att[2]) - self._yaw0), self.config.heading)
                first_sample = True
            else:
                first_sample = False
            if self._t_s is None:
                self._t_s = tm.t_s
            if tm.t_s > self._t_s:
                dt = tm.t_s - self._t_s
                self.kf.predict(dt)
                self._t_s = tm.t_s
                if self._last_v_world is not None:
                    self._flow_disp_world += self._last_v_world[:2] * dt
                    if np.isfinite(self._last_v_world[2]):
                        self._vz_height_m += float(self._last_v_world[2]) * dt
                    else:
                        self._vz_gap = True
            self._last_att = att
            yaws.append(float(att[2]))
            yaw = self._yaw_est(att)
            c, s = np.cos(yaw), np.sin(yaw)
            v = np.asarray(tm.velocity_flu_mps, float)
            v_world = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
            self._last_v_world = v_world.copy()
            v_world[:2] /= self.flow_scale
            if np.all(np.isfinite(v_world)):
                if first_sample and self.n_frames <= 1:  # the filter starts at the first reported velocity
                    self.kf.x[3:] = v_world
                self.kf.update_velocity(v_world)
            if self.config.use_height and np.isfinite(tm.height_m):
                self._last_height_m = float(tm.height_m)
                heights.append(float(tm.height_m))
                if self._height_offset_m is None:
                    # the barometer's offset: averaged over the first second against the filter, which starts
                    # exactly at the planned start and has only integrated the velocity so far
                    self._height_init.append((tm.t_s, float(self.kf.x[2] - tm.height_m)))
                    if tm.t_s - self._height_init[0][0] < self.config.height_init_s:
                        continue
                    self._height_offset_m = float(np.mean([o for _, o in self._height_init]))
                    self._height_offset0_m = self._height_offset_m
                if self.kf.update_height(tm.height_m + self._height_offset_m):
                    self._height_rejects = 0
                else:
                    self._height_rejects += 1
                    if self._height_rejects >= self.config.height_rebase_after:
                        logger.info("height reference re-based (terrain under the drone changed?)")
                        self._height_offset_m = float(self.kf.x[2] - tm.height_m)
                        self._height_rejects = 0
                        self.height_scale.stop()  # the height no longer counts from the start
        self._frame_height_m = heights[-1] if heights else None  # the latest: a mean would lag on climbs
        if yaws:  # circular mean of this frame's IMU yaw samples
            self._frame_yaw_imu = float(np.arctan2(np.mean(np.sin(yaws)), np.mean(np.cos(yaws))))

    def _predicted_rotation(self, frame: CameraFrame) -> np.ndarray:
        if self._last_att is None:
            return self.R_world_cam
        return R_world_cam_from_yaw_pitch(self._yaw_est(np.array([0.0, 0.0, self._frame_yaw_imu])),
                                          float(frame.gimbal_pitch_rad))

    # ----------------------------------------------------------------- PnP
    def _pnp(self, obj: np.ndarray, img: np.ndarray, R_guess: np.ndarray, p_guess: np.ndarray,
             ransac: bool = True) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
        """Camera pose from 3D-2D matches: (ok, R_world_cam, camera centre, inlier mask)."""
        n = len(obj)
        none = (False, R_guess, p_guess, np.zeros(n, bool))
        if n < self.config.pnp_min_points:
            return none
        K = self.intrinsics.K
        R_cw = R_guess.T
        rvec0, _ = cv2.Rodrigues(R_cw)
        tvec0 = (-R_cw @ p_guess).reshape(3, 1)
        obj64 = np.ascontiguousarray(obj, np.float64).reshape(-1, 1, 3)
        img64 = np.ascontiguousarray(img, np.float64).reshape(-1, 1, 2)
        if ransac:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                obj64, img64, K, None, rvec0.copy(), tvec0.copy(), useExtrinsicGuess=True, iterationsCount=60,
                reprojectionError=self.config.pnp_reprojection_px, confidence=0.99, flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok or inl is None or len(inl) < self.config.pnp_min_points:
                return none
            mask = np.zeros(n, bool)
            mask[inl.ravel()] = True
        else:
            rvec, tvec, mask = rvec0.copy(), tvec0.copy(), np.ones(n, bool)
        rvec, tvec = cv2.solvePnPRefineLM(obj64[mask], img64[mask], K, None, rvec, tvec)
        proj, _ = cv2.projectPoints(obj64, rvec, tvec, K, None)
        err = np.linalg.norm(proj.reshape(-1, 2) - img64.reshape(-1, 2), axis=1)
        mask = err < self.config.pnp_reprojection_px
        if np.count_nonzero(mask) < self.config.pnp_min_points:
            return none
        R_cw, _ = cv2.Rodrigues(rvec)
        R_wc = R_cw.T
        if _rot_angle(R_wc.T @ R_guess) > self.config.pnp_max_rotation_jump_rad:
            logger.debug("PnP rotation jump rejected")
            return none
        return True, R_wc, (-R_wc @ tvec.ravel()), mask

    def _note_gimbal_turn(self, pitch_rad: float, t_s: float) -> None:
        """Remember when the gimbal pitch last moved ``new_map_turn_deg`` away from where it had settled."""
        if self._turn_pitch_rad is None or self.config.new_map_turn_deg <= 0:
            self._turn_pitch_rad = pitch_rad
            return
        if abs(pitch_rad - self._turn_pitch_rad) >= np.radians(self.config.new_map_turn_deg):
            self._turn_pitch_rad = pitch_rad
            self._turn_t_s = t_s

    def _check_new_map(self, created_s: np.ndarray, t_s: float) -> None:
        """Tell the scale filter when PnP resumes on a piece of map triangulated during a gap in tracking (its
        scale is the gap's, not the map's before), or when the landmarks it tracks were all triangulated since the
        gimbal turned, and restart the scale windows, which would straddle the change."""
        c = self.config
        gap = t_s - self._last_map_t_s
        oldest = float(np.min(created_s))
        after_gap = np.isfinite(gap) and gap >= c.new_map_gap_s and oldest > self._last_map_t_s
        after_turn = oldest > self._turn_t_s
        if c.relearn_new_map_scale and (after_gap or after_turn):
            logger.debug("t=%.1f: tracking a new piece of map (%s)", t_s,
                         f"after {gap:.1f} s without" if after_gap else "triangulated since the gimbal turned")
            self.flow_filter.new_map(placed_by_flow=after_gap)
            self._restart_scale_windows()
            self._turn_t_s = np.inf
            self._piece_t_s = oldest
        self._last_map_t_s = t_s

    def _since_flow_window_s(self) -> float | None:
        """Seconds since the flow/map filter last took a flow window (None: none yet)."""
        if self._last_flow_window_s is None or self._t_s is None:
            return None
        return self._t_s - self._last_flow_window_s

    def _restart_scale_windows(self) -> None:
        """The flow/map windows in progress would straddle a change of the map (a rescale, a turn, a new piece):
        start them again from the next PnP pose."""
        self._scale_hist = []
        self._last_pnp_c = None

    def _learn_flow_scale_and_height(self, c_world: np.ndarray, may_rescale: bool = True) -> np.ndarray:
        """Compare the raw flow with the map over a few seconds (flow and map scale), and the barometer with the
        map (its offset); returns ``c_world`` in the map as it is afterwards (rescaled if the map was)."""
        c = self.config
        fc = c.flow_scale
        t = self._t_s or 0.0
        if self._last_pnp_c is not None:
            step = c_world - self._last_pnp_c
            self._map_disp += step[:2]
            self.flow_filter.predict(float(np.linalg.norm(step)), 0.0)
        self._last_pnp_c = c_world.copy()
        self._scale_hist.append((t, self._flow_disp_world.copy(), self._map_disp.copy(), c_world.copy()))
        while len(self._scale_hist) > 2 and self._scale_hist[1][0] <= t - fc.window_s:
            self._scale_hist.pop(0)
        t0, f0, m0, p0 = self._scale_hist[0]
        if t - t0 >= fc.window_s:
            d_map = self._map_disp - m0
            d_flow = self._flow_disp_world - f0
            length = float(np.linalg.norm(d_map))
            if length >= fc.min_move_m:
                k = float(d_flow @ d_map / (d_map @ d_map))
                self.flow_filter.predict(0.0, t - t0)
                if self.flow_filter.observe_flow_window(k, length):
                    self._last_flow_window_s = t
                self._scale_hist = [self._scale_hist[-1]]
                b = self.flow_filter.proposed_correction()
                if b is not None and may_rescale:
                    self._rescale_local(b, p0, t0)
                    c_world = p0 + b * (c_world - p0)
        if self._height_offset_m is not None and self._last_height_m is not None:
            g = min(1.0, 0.1 / c.height_offset_tau_s)  # PnP arrives at about 10 Hz
            self._height_offset_m += g * (c_world[2] - (self._last_height_m + self._height_offset_m))
        return c_world

    def _translation_given_rotation(self, R_wc: np.ndarray, obj: np.ndarray, img: np.ndarray,
                                    c_guess: np.ndarray) -> np.ndarray:
        """Camera centre (3,) that best explains 3D-2D matches for a fixed rotation (linear least squares).

        With the rotation fixed (IMU-steadied), the rotation/translation ambiguity of a camera facing a nearly
        planar wall cannot trade a small yaw error for a lateral position error.
        """
        R_cw = R_wc.T
        xn = (img[:, 0] - self.intrinsics.cx) / self.intrinsics.fx
        yn = (img[:, 1] - self.intrinsics.cy) / self.intrinsics.fy
        RX = obj @ R_cw.T
        n = len(obj)
        A = np.zeros((2 * n, 3))
        b = np.zeros(2 * n)
        A[0::2, 0], A[0::2, 2] = -1.0, xn
        A[1::2, 1], A[1::2, 2] = -1.0, yn
        b[0::2] = RX[:, 0] - xn * RX[:, 2]
        b[1::2] = RX[:, 1] - yn * RX[:, 2]
        t_guess = -R_cw @ c_guess
        depth = np.maximum(RX[:, 2] + t_guess[2], 0.3)
        w = np.repeat(1.0 / depth, 2)  # normalises the algebraic error to an image error
        t, *_ = np.linalg.lstsq(A * w[:, None], b * w, rcond=None)
        return -R_wc @ t

    def _fused_rotation(self, R_pnp: np.ndarray, R_pred: np.ndarray, dt_s: float) -> np.ndarray:
        """Complementary filter: PnP rotation corrected by the low-passed difference to the IMU prediction."""
        from scipy.spatial.transform import Rotation

        tau = self.config.rotation_lowpass_s
        if self._last_att is None or tau <= 0:
            return R_pnp
        rv = Rotation.from_matrix(R_pnp.T @ R_pred).as_rotvec()
        g = float(np.clip(dt_s / tau, 0.0, 1.0))
        self._rot_corr = self._rot_corr + g * (rv - self._rot_corr)
        return R_pnp @ Rotation.from_rotvec(self._rot_corr).as_matrix()

    def _learn_yaw_bias(self, R_pnp: np.ndarray) -> None:
        """The PnP yaw as a weak observation of the IMU bias (it is relative to the drone's own map).

        Not before the first absolute fix (wall or roof line): until then the map's heading is the placement's,
        so its yaw says nothing of the placement error — yet at 5 frames/s the loose observations added up to a
        bias known to half a degree within seconds, and the first wall fix of a drone placed 5.6 degrees off
        was gated out as an outlier three times (paper flight, seed 3: 1.6 m of lateral error on the first row)."""
        self._pnp_yaw = None
        if self._last_att is None or self.heading is None:
            return
        self._pnp_yaw = _level_camera_yaw(R_pnp)
        if self._pnp_yaw is None:
            return
        hc = self.config.heading
        fixes_expected = hc.use_wall_fixes or hc.use_line_fixes
        if self.heading.n_wall_fixes + self.heading.n_line_fixes == 0 and fixes_expected \
                and not hc.pnp_yaw_before_first_fix:
            return
        self.heading.update(wrap_angle(self._frame_yaw_imu - self._pnp_yaw), np.radians(hc.pnp_yaw_std_deg),
                            source="pnp")

    def _anchor_yaw(self, R_pnp: np.ndarray) -> None:
        """The yaw of a pose on re-found older landmarks as an observation of the IMU bias (see
        ``LocalizerConfig.anchor_yaw_std_deg``)."""
        c = self.config
        if c.anchor_yaw_std_deg <= 0 or self.heading is None or self._last_att is None:
            return
        looking_down = looks_down_within(R_pnp, c.anchor_yaw_max_tilt_deg)  # as the line fixes test it
        yaw = _level_camera_yaw(R_pnp)
        if not looking_down or yaw is None:
            return
        self.heading.update(wrap_angle(self._frame_yaw_imu - yaw), np.radians(c.anchor_yaw_std_deg), source="anchor")

    def _wall_fix(self, wall_points_world: np.ndarray, pitch_rad: float, t_s: float) -> Pose | None:
        """Heading from the wall in view; the map built since the last fix turns with it.

        The wall's direction in the map against the nearest axis of the mission frame is the map's heading
        error; the IMU bias filter takes it as an absolute observation. Everything built with the unfixed
        heading since the previous fix — landmarks, the filter state, the keyframe pose — is turned about
        where that fix was taken (about the start for the first: a placement error in yaw rotates the
        whole map about the start point), so PnP on the map agrees with the new heading at once. Returns that
        world-to-world turn (None without a fix).
        """
        hc = self.config.heading
        if not hc.use_wall_fixes or self.heading is None or self._pnp_yaw is None:
            return None
        if abs(pitch_rad) > np.radians(hc.max_view_pitch_deg):
            return None
        if t_s - self._fix_t_s < hc.min_fix_interval_s:
            return None
        fix = wall_heading_error(wall_points_world, hc)
        if fix is None:
            return None
        return self._heading_fix(wrap_angle(self._pnp_yaw - fix.error_rad), hc.wall_fix_std_deg, "wall", t_s,
                                 f"{fix.n_inliers} landmarks over {fix.extent_m:.1f} m")

    def _line_fix(self, gray: np.ndarray, t_s: float) -> Pose | None:
        """Heading from the roof's straight edges while the camera looks down (see ``nadir_line_heading_error``);
        the map built since the last fix turns with it, as for a wall fix."""
        hc = self.config.heading
        if not hc.use_line_fixes or self.heading is None or self._last_att is None:
            return None
        if t_s - self._fix_t_s < hc.min_fix_interval_s:
            return None
        fix = nadir_line_heading_error(gray, self.R_world_cam, hc)
        if fix is None:
            return None
        true_yaw = wrap_angle(camera_yaw_rad(self.R_world_cam) - fix.error_rad)
        return self._heading_fix(true_yaw, hc.line_fix_std_deg, "line", t_s,
                                 f"{fix.n_segments} line segments, {fix.length_px:.0f} px")

    def _heading_fix(self, true_yaw_rad: float, std_deg: float, source: str, t_s: float, what: str) -> Pose | None:
        """Fuse an absolute heading of the camera into the IMU bias, and turn what was built since the last fix
        about where that fix was taken; returns that world-to-world turn (None: gated out)."""
        db = self.heading.update(wrap_angle(self._frame_yaw_imu - true_yaw_rad), np.radians(std_deg), source=source)
        if db is None:
            logger.debug("%s fix t=%.1f rejected", source, t_s)
            return None
        if source == "wall":
            self.heading.n_wall_fixes += 1
        else:
            self.heading.n_line_fixes += 1
        turn = -db  # the estimated heading changes by minus the bias change
        R_turn = Rz(turn)
        delta = Pose(R_turn, self._fix_pivot - R_turn @ self._fix_pivot)
        n = self.landmarks.n
        young = np.flatnonzero(self.landmarks.created_s[:n] > self._fix_t_s)
        if young.size:
            self.landmarks.move(young, delta)
        before = self.kf.x[:3].copy()
        self.kf.x[:3] = delta.apply(self.kf.x[:3][None])[0]
        self._note_correction(before, "heading")
        self.kf.x[3:] = R_turn @ self.kf.x[3:]
        self.R_world_cam = R_turn @ self.R_world_cam
        self._move_keyframes(lambda T: delta @ T)
        if self._boot is not None:
            self._boot = (delta @ self._boot[0], self._boot[1])
        if abs(turn) > np.radians(0.5):
            self._restart_scale_windows()
        logger.debug("%s fix t=%.1f: turn %.2f deg, bias %.2f deg, rate %.4f deg/s (%s)", source, t_s,
                     np.degrees(turn), np.degrees(self.heading.bias_rad), np.degrees(self.heading.rate_radps), what)
        if self.heading.n_wall_fixes + self.heading.n_line_fixes == 1 or abs(turn) > np.radians(1.0):
            logger.info("heading fixed on a %s: turned %.2f deg (%s)", source, np.degrees(turn), what)
        self._fix_pivot = self.kf.x[:3].copy()
        self._fix_t_s = t_s
        return delta

    def _fuse_pnp(self, R_wc: np.ndarray, c_world: np.ndarray, std_m: float) -> np.ndarray:
        """Fuse a PnP camera centre on the tracked landmarks; returns it as it is in the map afterwards (the
        tracked map may be rescaled)."""
        self.R_world_cam = R_wc
        t_s = self._t_s or 0.0
        if self.kf.update_position(c_world, np.eye(3) * std_m ** 2):
            self._pnp_refused_since_s = None
            return self._learn_flow_scale_and_height(c_world)
        self.n_pnp_refused += 1
        if self._pnp_refused_since_s is None:
            self._pnp_refused_since_s = t_s
        self.longest_pnp_refusal_s = max(self.longest_pnp_refusal_s, t_s - self._pnp_refused_since_s)
        logger.debug("t=%.1f: PnP position refused, %s m from the filter's (its std %s m)", t_s,
                     np.round(c_world - self.kf.position, 3), np.round(np.sqrt(np.diag(self.kf.position_cov)), 3))
        return c_world

    def _refused_too_long(self, t_s: float) -> bool:
        """True once PnP has been refused ``drop_refused_map_after_s`` without a break (the refusal then starts
        counting again)."""
        limit = self.config.drop_refused_map_after_s
        if limit <= 0 or self._pnp_refused_since_s is None or t_s - self._pnp_refused_since_s < limit:
            return False
        logger.debug("t=%.1f: PnP refused for %.1f s: the tracks let go of that piece of map", t_s,
                     t_s - self._pnp_refused_since_s)
        self._pnp_refused_since_s = None
        self.n_maps_dropped += 1
        return True

    def _fuse_anchor(self, c_world: np.ndarray) -> np.ndarray | None:
        """Fuse a camera centre from re-found older landmarks (an anchor); returns how far it moved the filter's
        position (the younger map is then moved by as much), or None if refused.

        The filter's covariance knows the pose only relative to the younger map it tracks; relative to the older
        map it is as uncertain as the younger map can have drifted since the last anchor
        (``anchor_drift_per_metre``), so that drift is added to it first: after a long stretch away the anchor
        moves the pose nearly all the way, while anchors taken at every keyframe of an overlapping row average
        their own noise (several centimetres in depth on a few dozen re-found landmarks)."""
        c = self.config
        drift_m = float(np.clip(c.anchor_drift_per_metre * (self.path_m - self._path_at_anchor_m),
                                c.anchor_drift_floor_m, c.anchor_drift_max_m))
        y = c_world - self.kf.position
        R = np.eye(3) * c.anchor_position_std_m ** 2
        P_rel = self.kf.position_cov + np.eye(3) * drift_m ** 2
        too_far = float(np.linalg.norm(y)) > drift_m + c.anchor_max_excess_stds * c.anchor_position_std_m
        if too_far or float(y @ np.linalg.solve(P_rel + R, y)) > _CHI2_3DOF_GATE:
            self.n_anchors_refused += 1
            logger.debug("t=%.1f: anchor %.2f m from the filter refused (drift allowance %.2f m; %s)",
                         self._t_s or 0.0, float(np.linalg.norm(y)), drift_m,
                         "beyond it" if too_far else "gated out")
            return None
        p_before = self.kf.position
        self.kf.P[:3, :3] += np.eye(3) * drift_m ** 2
        self.kf.update_position(c_world, R, gate=False)
        self._note_correction(p_before, "anchor")
        shift = self.kf.position - p_before
        if self._last_pnp_c is not None:  # the scale windows measure motion, not this correction
            self._last_pnp_c = self._last_pnp_c + shift
        self.scale_observer.shift_buffer(float(shift[2]))
        self._path_at_anchor_m = self.path_m
        self.n_anchors += 1
        return shift

    def barometric_z_m(self) -> float | None:
        """The last frame's barometric height as a z in this localizer's frame (the barometer's offset found on
        the ground at the start, moved with the frame's shifts): absolute to the barometer's slow drift, where the
        map's z drifts without bound; None before the offset is known or without a height."""
        if self._frame_height_m is None or self._height_offset0_m is None:
            return None
        return self._frame_height_m + self._height_offset0_m

    def shift_frame(self, delta_m: np.ndarray) -> None:
        """Translate this drone's whole frame by ``delta_m`` (3,): the filter's position, every landmark, the
        keyframe, bootstrap and start poses, the windows in progress and the barometer's offsets, so that
        everything the localizer holds agrees with itself afterwards — what the center does when the drones'
        maps, compared where they overlap, say where this one sits relative to the others
        (:mod:`swarmscan.center.consensus`)."""
        d = np.asarray(delta_m, float).reshape(3)
        if not np.all(np.isfinite(d)):
            raise InputDataError(f"shift_frame needs a finite (3,) translation, got {delta_m}")
        move = Pose(np.eye(3), d)
        if self.landmarks.n:
            self.landmarks.move(np.arange(self.landmarks.n), move)
        self.kf.x[:3] += d
        self._move_keyframes(lambda T: move @ T)
        if self._boot is not None:
            self._boot = (move @ self._boot[0], self._boot[1])
        self._p_start = self._p_start + d
        self._fix_pivot = self._fix_pivot + d
        if self._p_prev is not None:
            self._p_prev = self._p_prev + d
        if self._last_pnp_c is not None:
            self._last_pnp_c = self._last_pnp_c + d
        self._scale_hist = [(t, f, m, p + d) for t, f, m, p in self._scale_hist]
        if self._height_offset_m is not None:
            self._height_offset_m += float(d[2])
        if self._height_offset0_m is not None:
            self._height_offset0_m += float(d[2])
        self._height_init = [(t, o + float(d[2])) for t, o in self._height_init]
        self.scale_observer.shift_buffer(float(d[2]))

    def _note_correction(self, position_before: np.ndarray, kind: str) -> None:
        jump = self.kf.x[:3] - position_before
        if float(np.linalg.norm(jump)) > 1e-4:
            self.corrections_taken.append((float(self._t_frame or 0.0), jump.copy(), kind))

    def _move_keyframes(self, fn) -> None:
        """Apply a correction of the map (a function of a pose) to the keyframe poses held: the last one and the
        bundle-adjustment window's, which must stay in the frame of the landmarks they saw."""
        if self._kf_pose is not None:
            self._kf_pose = fn(self._kf_pose)
        self.ba_window.transform(fn)

    def _adjust_window(self, T_kf: Pose, t_s: float) -> Pose:
        """Add this keyframe to the window and bundle-adjust it (``LocalizerConfig.local_ba``); returns the
        keyframe's pose afterwards. The adjusted landmarks take their new positions (their creation rays turned
        through them, for ``retriangulate``) and, with ``move_filter``, the filter's position moves by the
        keyframe's correction, as for an anchor."""
        tracks = self.vo.tracks
        sel = np.flatnonzero(tracks.landmark >= 0)
        self.ba_window.add(t_s, T_kf, tracks.landmark[sel], tracks.px[sel].astype(float))
        res = adjust_window(self.ba_window, self.landmarks.xyz[:self.landmarks.n], self._anchored_mask(),
                            self.intrinsics)
        if res is None:
            return T_kf
        lm = self.landmarks
        lm.xyz[res.landmark_ids] = res.xyz
        d = res.xyz - lm.ray_origin[res.landmark_ids]
        lm.view_dir[res.landmark_ids] = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        T_new = res.poses[-1]
        shift = T_new.t - T_kf.t
        if self.config.local_ba.move_filter:
            self.kf.x[:3] += shift
            self._note_correction(self.kf.x[:3] - shift, "window")
            if self._last_pnp_c is not None:  # the scale windows measure motion, not this correction
                self._last_pnp_c = self._last_pnp_c + shift
            self.scale_observer.shift_buffer(float(shift[2]))
        logger.debug("t=%.1f: window of %d keyframes adjusted on %d observations (%.2f -> %.2f px): keyframe moved "
                     "%s m", t_s, len(self.ba_window), res.n_observations, res.rms_before_px, res.rms_after_px,
                     np.round(shift, 3))
        return T_new

    def _scale_about(self, b: float, pivot: np.ndarray, landmarks: np.ndarray, velocity: bool,
                     move_filter: bool = True) -> None:
        """Scale the metric state by ``b`` about ``pivot``: the landmarks selected by the mask ``landmarks`` (n,),
        the filter's position (if ``move_filter``; and its velocity if ``velocity``), the keyframe and bootstrap
        poses; the scale and flow windows in progress are restarted (they straddle the change)."""
        self.landmarks.scale_about(landmarks, pivot, b)
        if move_filter:
            before = self.kf.x[:3].copy()
            self.kf.x[:3] = pivot + b * (self.kf.x[:3] - pivot)
            self._note_correction(before, "rescale")
        if velocity:
            self.kf.x[3:] *= b
        self._move_keyframes(lambda T: Pose(T.R, pivot + b * (T.t - pivot)))
        if self._boot is not None:
            self._boot = (Pose(self._boot[0].R, pivot + b * (self._boot[0].t - pivot)), self._boot[1])
        self._restart_scale_windows()
        self.scale_observer.rescale_buffer(b, float(pivot[2]))
        self.range_scale.reset()

    def _height_scale_fix(self, T_vis: Pose, pitch_rad: float) -> Pose:
        """Scale the map about the start if the height climbed says so; returns ``T_vis`` in the map afterwards.

        The observation goes to the flow/map scale filter, which weighs it against what the flow windows said
        (so the flow's scale is re-learnt with it), and the filter's whole estimate of the map's error is then
        applied about the start: the filter ends believing the map right, and no local correction fights it."""
        z0 = float(self._p_start[2])
        dz_map = float(T_vis.t[2]) - z0
        dh = self._frame_height_m + self._height_offset0_m - z0
        obs = self.height_scale.observe(dz_map, dh, pitch_rad)
        b = None if obs is None else self.flow_filter.absolute_correction(
            *obs, self.config.height_scale.min_correction, since_flow_window_s=self._since_flow_window_s())
        if b is None:
            return T_vis
        logger.info("map scaled by %.4f about the start from the height climbed (%.1f m; flow scale %.4f)", b, dh,
                    self.flow_filter.flow_scale)
        return self._rescale(b, T_vis)

    def _range_scale_fix(self, T_vis: Pose, pnp_points: np.ndarray, t_s: float) -> Pose:
        """Looking down on a level surface: the rangefinder's height over the map's below the camera is one frame
        of a window; two windows that agree observe the scale of the piece of map in view, ungated (a piece begun
        afresh over a roof can be off by a fifth, far beyond what the filter believes possible), and the filter's
        correction rescales that piece (:meth:`_rescale_piece`). Returns ``T_vis`` in the map afterwards."""
        rc = self.config.range_scale
        ranges = self._frame_ranges_m
        if not ranges:
            return T_vis
        h_range = self._range_height_looking_down(T_vis.R)
        h_map = None if h_range is None else map_height_below(T_vis.t, pnp_points, rc)
        obs = self.range_scale.add(t_s, float(np.mean(ranges)), len(ranges), h_map)
        if obs is None:
            return T_vis
        self.n_range_windows_taken += 1
        b = self.flow_filter.absolute_correction(*obs, rc.min_correction, gate=False,
                                                 since_flow_window_s=self._since_flow_window_s())
        logger.debug("t=%.1f: rangefinder over the map's height below: %.4f +- %.4f", t_s, *obs)
        if b is None:
            return T_vis
        if abs(math.log(b)) >= rc.piece_correction:
            return self._rescale_piece(b, T_vis, t_s)
        # a small correction: the map near the camera (tracked, or made since the windows began), about the camera
        self._scale_about(b, T_vis.t, self._tracked_or_since(t_s - 2 * rc.window_s), velocity=False,
                          move_filter=False)
        self.flow_filter.total_correction *= b
        return T_vis

    def _range_refutes(self, c_world: np.ndarray, landmarks_world: np.ndarray, R_world_cam: np.ndarray) -> bool:
        """True if the rangefinder says the landmarks below ``c_world`` (an anchor's, re-found on an older piece of
        map) are not at the height below the camera their map gives: that piece is off scale (pieces of the paper
        flight's roof map were 10-26 % off), and an anchor on it would pull the pose onto it."""
        rc = self.config.range_scale
        h_range = self._range_height_looking_down(R_world_cam) if rc.enabled and rc.anchor_max_mismatch > 0 else None
        if h_range is None:
            return False
        h_map = map_height_below(c_world, landmarks_world, rc, rc.anchor_cone_deg)
        return h_map is not None and abs(h_range / h_map - 1.0) > rc.anchor_max_mismatch

    def _range_height_looking_down(self, R_world_cam: np.ndarray) -> float | None:
        """This frame's rangefinder height (its samples' mean, m) if the camera looks down and the samples lie on
        one surface; else None."""
        ranges = self._frame_ranges_m
        if not ranges or not self.range_scale.samples_agree(ranges) \
                or not looks_down_within(R_world_cam, self.config.range_scale.max_camera_tilt_deg):
            return None
        return float(np.mean(ranges))

    def _rescale_piece(self, b: float, T_vis: Pose, t_s: float) -> Pose:
        """Scale the piece of map being tracked by ``b`` about where it was begun (the camera centre its oldest
        landmarks were triangulated from); returns ``T_vis`` in it afterwards.

        A piece begun during a gap takes its place from the pose then and its scale from the first keyframes'
        triangulation, and keeps both as it grows on its own PnP, so it agrees with the world about where it began.
        If the filter was following the piece (its last PnP taken) it moves with it. If it was flying on the flow,
        refusing the piece's PnP — as over the paper flight's roof, on pieces a fifth too small — the piece, now
        to scale, is also moved under the filter's position: the filter is then the better of the two (the flow's
        drift since the piece began, against a wrong scale's error), and its PnP, consistent again, is taken."""
        lm = self.landmarks
        n = lm.n
        created = lm.created_s[:n]
        sel = self._tracked_or_since(self._piece_t_s)
        if not sel.any():
            return T_vis
        first = sel & (created <= float(np.min(created[sel])) + 1e-6)
        pivot = lm.ray_origin[:n][first].mean(axis=0)
        following = self._pnp_refused_since_s is None
        self._scale_about(b, pivot, sel, velocity=False, move_filter=following)
        self.flow_filter.total_correction *= b
        self.n_range_rescales += 1
        c_new = pivot + b * (T_vis.t - pivot)
        shift = np.zeros(3) if following else self.kf.position - c_new
        if np.any(shift):
            delta = Pose(np.eye(3), shift)
            lm.move(np.flatnonzero(sel), delta)
            self._move_keyframes(lambda T: delta @ T)
            self._pnp_refused_since_s = None
        logger.info("t=%.1f: piece of map since t=%.1f (%d landmarks) scaled by %.4f about %s from the rangefinder"
                    "%s", t_s, float(np.min(created[sel])), int(np.count_nonzero(sel)), b, np.round(pivot, 2),
                    f", moved {np.round(shift, 2)} m under the filter" if np.any(shift) else "")
        return Pose(T_vis.R, c_new + shift)

    def observe_map_scale(self, ratio: float, rel_std: float, pivot_world: np.ndarray,
                          max_deviation: float = 0.15, since_s: float | None = None) -> float | None:
        """An outside measurement of the scale of the map being tracked (true over map distance with its relative
        error; surveyed targets in view give one, :meth:`swarmscan.perception.targets.TargetLocator.map_scale`).

        It goes to the flow/map scale filter ungated (its own checks bound it; the filter's belief in the map
        comes from the flow's scale learnt on that same map), which weighs it against the flow windows and climbs
        and re-learns the flow's scale with it. The piece of map being tracked — landmarks tracked now or created
        since tracking began on that piece — is then scaled about ``pivot_world`` (3,), the camera, so the pose
        stays where it is, by the filter's correction; returns that factor, or None if no correction was due
        (or the measurement is more than ``max_deviation`` from 1: not this map's scale). ``since_s``: only the
        landmarks tracked now or created since then are rescaled (the map near the camera), not the whole piece."""
        if not (np.isfinite(ratio) and abs(ratio - 1.0) <= max_deviation):
            return None
        b = self.flow_filter.absolute_correction(ratio, rel_std, self.config.height_scale.min_correction, gate=False,
                                                 since_flow_window_s=self._since_flow_window_s())
        if b is None:
            return None
        sel = self._tracked_or_since(self._piece_t_s if since_s is None else max(self._piece_t_s, since_s))
        self._scale_about(b, np.asarray(pivot_world, float).reshape(3), sel, velocity=False)
        logger.info("map scaled by %.4f about the camera from an outside measurement (%.4f +- %.3f; flow scale %.4f)",
                    b, ratio, rel_std, self.flow_filter.flow_scale)
        return b

    def calibrate_flow_on_fix(self, c_world: np.ndarray, t_s: float) -> bool | None:
        """An absolute position of the camera now (3,), in the world frame (a surveyed-target fix), used to measure
        the optical flow's scale: the raw flow integrated since an earlier fix at least
        ``flow_scale.fix_baseline_m`` away horizontally, against the two fixes' displacement.

        Why: the flow windows and the climbs learn the flow's scale only to ~0.5-1 % (the barometer's drift over each
        climb), and the map's horizontal scale follows it (the paper-targets flights' error along each row grew at
        about the flow scale's own error, with its sign, for every drone). Two fixes 20 m apart measure it to ~0.5-1 %,
        independently of the map and of this drone's frame error. Returns whether the filter took a measurement
        (None: no earlier fix far enough yet; the first such fix is kept as the reference)."""
        fc = self.config.flow_scale
        p = np.asarray(c_world, float).reshape(3)[:2]
        if not np.all(np.isfinite(p)):
            raise InputDataError(f"calibrate_flow_on_fix needs a finite position, got {c_world}")
        if self._fix_ref is None:
            self._fix_ref = (t_s, p, self._flow_disp_world.copy())
            return None
        t0, p0, f0 = self._fix_ref
        d = p - p0
        length = float(np.linalg.norm(d))
        if length < fc.fix_baseline_m:
            return None
        ratio = float((self._flow_disp_world - f0) @ d) / length ** 2
        std_m = float(np.hypot(fc.fix_disp_std_m, fc.fix_flow_std_m_per_sqrt_s * np.sqrt(max(t_s - t0, 0.0))))
        before = self.flow_filter.flow_scale
        ok = self.flow_filter.observe_flow_scale(ratio, std_m / length)
        logger.log(logging.INFO if ok else logging.DEBUG, "t=%.1f: flow scale %.4f measured between fixes %.1f m "
                   "(%.0f s) apart (+- %.2f %%): %s, %.4f -> %.4f", t_s, ratio, length, t_s - t0,
                   100 * std_m / length, "taken" if ok else "refused", before, self.flow_filter.flow_scale)
        self._fix_ref = (t_s, p, self._flow_disp_world.copy())
        return ok

    def _rescale(self, b: float, T_vis: Pose) -> Pose:
        """Scale everything metric the localizer holds by ``b`` about the start position; returns ``T_vis`` in the
        rescaled map."""
        self._scale_about(b, self._p_start, np.ones(self.landmarks.n, bool), velocity=False)
        return Pose(T_vis.R, self._p_start + b * (T_vis.t - self._p_start))

    def _tracked_or_since(self, t_s: float) -> np.ndarray:
        """Mask (n,) of the landmarks tracked now or created at ``t_s`` or later: the map in view and near it."""
        lm = self.landmarks
        sel = lm.created_s[:lm.n] >= t_s
        tracked = self.vo.tracks.landmark[self.vo.tracks.landmark >= 0]
        sel[tracked[tracked < lm.n]] = True
        return sel

    def _rescale_local(self, b: float, pivot: np.ndarray, t_since_s: float) -> None:
        """Scale the part of the map being tracked by ``b`` about ``pivot`` (a camera centre ``t_since_s`` ago).

        The flow windows measure the scale of the map the camera tracks now, which drifts as triangulation extends
        it; the older map (out of view) is left as it is. Landmarks tracked now or created since the window began,
        the filter's state and the keyframe pose are scaled together, so PnP on them agrees with the corrected
        pose at once and the next triangulations extend the map at the corrected scale.
        """
        sel = self._tracked_or_since(t_since_s)
        self._scale_about(b, pivot, sel, velocity=True)
        self.flow_filter.map_rescaled(b)
        self.flow_filter.total_correction *= b
        logger.debug("tracked map rescaled by %.4f from the flow (%d landmarks; flow scale %.4f)", b,
                     int(np.count_nonzero(sel)), self.flow_filter.flow_scale)

    # ----------------------------------------------------------------- re-finding the older map
    def _anchored_mask(self) -> np.ndarray:
        """``_anchored`` grown to every landmark (n,), the ones added since it last grew not anchored."""
        if self._anchored.size < self.landmarks.n:
            self._anchored = np.concatenate([self._anchored, np.zeros(self.landmarks.n - self._anchored.size, bool)])
        return self._anchored

    def _refind(self, gray: np.ndarray, T_world_cam: Pose, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Search older landmarks not currently tracked; returns their ids (M,) and found pixels (M, 2)."""
        c = self.config
        lm = self.landmarks
        if lm.n == 0:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        tracked = set(self.vo.tracks.landmark[self.vo.tracks.landmark >= 0].tolist())
        ids = np.flatnonzero(lm.created_s[:lm.n] <= t_s - c.refind_min_age_s)
        if ids.size == 0:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        ids = np.array([i for i in ids if i not in tracked], np.int64)
        ids, uv = refind_candidates(lm, ids, T_world_cam, self.intrinsics, c.patch_half_px + c.refind_radius_px + 1,
                                    c.refind_max_view_change_rad, c.refind_max_candidates)
        return match_patches(lm, ids, uv, gray, c.refind_radius_px, c.refind_min_score)

    def locate_in(self, other: LandmarkStore, gray: np.ndarray, T_world_cam: Pose, radius_px: int,
                  max_view_change_rad: float) -> tuple[np.ndarray, int, int] | None:
        """Where the camera at ``T_world_cam`` (this drone's estimate for the keyframe ``gray``) is in another
        drone's map (a copy of the landmarks it offers): they are searched in the image (newest first: they carry
        that map's frame as it is now) and the camera centre solved on them with the rotation fixed (the IMU- and
        wall-steadied one); returns (centre (3,), inliers, landmarks found), or None with fewer than
        ``anchor_min_points`` found.
        Reads ``other`` only; the caller keeps its owner from changing it meanwhile."""
        c = self.config
        ids, uv = refind_candidates(other, np.arange(other.n), T_world_cam, self.intrinsics,
                                    c.patch_half_px + radius_px + 1, max_view_change_rad, c.refind_max_candidates,
                                    newest_first=True)
        found_ids, found_px = match_patches(other, ids, uv, gray, radius_px, c.refind_min_score)
        if len(found_ids) < c.anchor_min_points:
            return None
        ok, _, c_w, inl = self._pnp(other.xyz[found_ids], found_px, T_world_cam.R, T_world_cam.t)
        if not ok:
            return None
        c_w = self._translation_given_rotation(T_world_cam.R, other.xyz[found_ids[inl]], found_px[inl], c_w)
        return c_w, int(np.count_nonzero(inl)), len(found_ids)

    def _two_view_pose(self, T_ref: Pose, ref_px: np.ndarray, px: np.ndarray, T_now: Pose) -> Pose:
        """This keyframe's pose relative to the reference keyframe ``T_ref`` from the essential matrix (rotation and
        the baseline's direction), the baseline's length from the filter's ``T_now``; ``T_now`` itself when the
        essential matrix is not trusted or disagrees with the IMU's rotation or the filter's direction. ``ref_px``
        (NaN where a track was not in the reference view) and ``px``: (N, 2)."""
        vc = self.config.vo
        ok = np.isfinite(ref_px[:, 0])
        rel = relative_pose(ref_px[ok], px[ok], self.intrinsics, vc.ransac_threshold_px, vc.ransac_confidence,
                            vc.min_inliers, vc.distance_thresh, method=cv2.USAC_MAGSAC)
        if not rel.ok:
            logger.debug("two-view pose: essential matrix not trusted (%d inliers), IMU rotation kept", rel.n_inliers)
            return T_now
        R_new = T_ref.R @ rel.R_a_b
        if _rot_angle(R_new.T @ T_now.R) > self.config.pnp_max_rotation_jump_rad:
            logger.debug("two-view pose: essential-matrix rotation too far from the IMU's, IMU rotation kept")
            return T_now
        baseline = T_now.t - T_ref.t
        length = float(np.linalg.norm(baseline))
        direction = T_ref.R @ rel.t_a_b_dir
        min_cos = np.cos(np.radians(self.config.two_view_max_direction_deg))
        if length <= 0 or float(direction @ baseline) / length < min_cos:
            logger.debug("two-view pose: the essential matrix's baseline direction disagrees with the filter's")
            return T_now
        return Pose(R_new, T_ref.t + length * direction)

    def _undistort(self, image: np.ndarray) -> np.ndarray:
        """The image as the ideal pinhole camera with the same K would see it (identity without distortion)."""
        if not self.intrinsics.has_distortion:
            return image
        if self._undistort_maps is None:
            K = self.intrinsics.K
            size = (self.intrinsics.width, self.intrinsics.height)
            self._undistort_maps = cv2.initUndistortRectifyMap(K, self.intrinsics.dist_coeffs, None, K, size,
                                                               cv2.CV_16SC2)
        m1, m2 = self._undistort_maps
        return cv2.remap(image, m1, m2, cv2.INTER_LINEAR)

    # ----------------------------------------------------------------- main entry
    def update(self, frame: CameraFrame, telemetry: list[Telemetry]) -> PoseEstimate:
        """Fuse the telemetry received since the last frame, then the frame; returns the pose at ``frame.t_s``."""
        if not isinstance(frame, CameraFrame):
            raise InputDataError(f"DroneLocalizer.update needs a CameraFrame, got {type(frame).__name__}")
        c = self.config
        self.n_frames += 1
        dt_frame = 0.0 if self._t_frame is None else max(0.0, frame.t_s - self._t_frame)
        self._t_frame = frame.t_s
        self._note_gimbal_turn(float(frame.gimbal_pitch_rad), frame.t_s)
        self._apply_telemetry(telemetry)
        if self.heading is not None:
            self.heading.predict(dt_frame)
        if self._t_s is None:
            self._t_s = frame.t_s
        if frame.t_s > self._t_s:
            self.kf.predict(frame.t_s - self._t_s)
            self._t_s = frame.t_s
        image_rgb = self._undistort(frame.image_rgb)
        gray = to_gray(image_rgb)
        R_pred = self._predicted_rotation(frame)
        first = self.vo.prev_gray is None
        step = self.vo.process(gray)
        tracks = self.vo.tracks
        status = "init" if first else ("lost" if step.lost else "vo")
        n_inl = 0
        T_vis: Pose | None = None  # the purely visual pose (PnP), used to triangulate: it keeps the map's scale
        pnp_points = np.zeros((0, 3))  # the landmarks PnP placed it on (world)
        # 1. PnP on the tracked landmarks
        has_lm = tracks.landmark >= 0
        looking_down = c.pnp_off_within_nadir_deg > 0 and looks_down_within(R_pred, c.pnp_off_within_nadir_deg)
        if np.count_nonzero(has_lm) >= c.pnp_min_points and not looking_down:
            sel = np.flatnonzero(has_lm)
            ok, R_wc, c_w, inl = self._pnp(self.landmarks.xyz[tracks.landmark[sel]], tracks.px[sel], R_pred,
                                           self.kf.position)
            if ok:
                self._check_new_map(self.landmarks.created_s[tracks.landmark[sel[inl]]], frame.t_s)
                self._learn_yaw_bias(R_wc)
                R_wc = self._fused_rotation(R_wc, R_pred, dt_frame)
                obj_in = self.landmarks.xyz[tracks.landmark[sel[inl]]]
                c_w = self._translation_given_rotation(R_wc, obj_in, tracks.px[sel[inl]].astype(float), c_w)
                c_w = self._fuse_pnp(R_wc, c_w, c.pnp_position_std_m)
                T_vis = Pose(R_wc, c_w)
                pnp_points = obj_in
                if step.is_keyframe:
                    turn = self._wall_fix(obj_in, float(frame.gimbal_pitch_rad), frame.t_s)
                    if turn is not None:
                        T_vis = turn @ T_vis
                n_inl = int(np.count_nonzero(inl))
                status = "map"
                bad = np.zeros(len(tracks), bool)
                bad[sel[~inl]] = True
                tracks.keep(~bad)
                if step.prev_kf_px is not None:
                    step.prev_kf_px = step.prev_kf_px[~bad]
                if self._refused_too_long(frame.t_s):
                    tracks.landmark[:] = -1
                    T_vis, status, n_inl = None, "vo", 0
        if status != "map":
            self.R_world_cam = R_pred if not first else self.R_world_cam
        if T_vis is not None and c.use_baro_scale and self._frame_height_m is not None:
            n_windows = self.scale_observer.n_windows
            b = self.scale_observer.add(frame.t_s, float(T_vis.t[2]), self._frame_height_m,
                                        np.nan if self._vz_gap else self._vz_height_m)
            self._vz_gap = False
            if self.scale_observer.n_windows > n_windows and self.scale_observer.last_window is not None:
                self.flow_filter.observe_baro_window(*self.scale_observer.last_window,
                                                     since_flow_window_s=self._since_flow_window_s())
                b_local = self.flow_filter.proposed_correction()
                if b_local is not None:  # about the camera: T_vis stays where it is
                    self._rescale_local(b_local, T_vis.t, frame.t_s - c.scale.window_s)
            if b is not None:
                T_vis = self._rescale(b, T_vis)
                self.flow_filter.map_rescaled(b)
        if T_vis is not None and c.use_baro_scale and self._frame_height_m is not None \
                and self._height_offset0_m is not None:
            T_vis = self._height_scale_fix(T_vis, float(frame.gimbal_pitch_rad))
        if T_vis is not None and c.range_scale.enabled:
            T_vis = self._range_scale_fix(T_vis, pnp_points, frame.t_s)
        if step.is_keyframe and not first:
            turn = self._line_fix(gray, frame.t_s)
            if turn is not None and T_vis is not None:
                T_vis = turn @ T_vis
        T = Pose(self.R_world_cam, self.kf.position)
        new_xyz = np.zeros((0, 3))
        new_rgb = np.zeros((0, 3), np.uint8)
        track_px = np.zeros((0, 2))
        track_inv = np.zeros(0)
        n_refound = 0
        if step.is_keyframe:
            # 2. re-find older landmarks, and let them pull the pose back onto the older map
            found_ids, found_px = self._refind(gray, T, frame.t_s)
            n_refound = len(found_ids)
            if n_refound >= c.anchor_min_points:
                ok, R_wc, c_w, inl = self._pnp(self.landmarks.xyz[found_ids], found_px, T.R, T.t)
                shift = None
                if ok:
                    c_w = self._translation_given_rotation(self._fused_rotation(R_wc, R_pred, 0.0),
                                                           self.landmarks.xyz[found_ids[inl]], found_px[inl], c_w)
                    if self._range_refutes(c_w, self.landmarks.xyz[found_ids[inl]], R_wc):
                        self.n_anchors_refused_by_range += 1
                    else:
                        shift = self._fuse_anchor(c_w)
                if shift is not None:
                    self._anchor_yaw(R_wc)
                    T_young = T_vis if T_vis is not None else T  # this keyframe's pose in the younger map
                    T = Pose(self.R_world_cam, self.kf.position)
                    found_ids, found_px = found_ids[inl], found_px[inl]
                    # the younger map drifted from the older one: move what is tracked of it by the filter's
                    # correction (and the previous keyframe, so the next triangulation's baseline stays consistent)
                    delta = Pose(np.eye(3), shift)
                    T_vis = delta @ T_young
                    lm_idx = np.flatnonzero(tracks.landmark >= 0)
                    if lm_idx.size:
                        ids = tracks.landmark[lm_idx]
                        young = ~self._anchored_mask()[ids]
                        self.landmarks.move(ids[young], delta)
                        uv, z = self.intrinsics.project(T_vis.inverse().apply(self.landmarks.xyz[ids]))
                        err = np.linalg.norm(uv - tracks.px[lm_idx], axis=1)
                        tracks.landmark[lm_idx[(err > 2 * c.pnp_reprojection_px) | (z <= 0)]] = -1
                    self._move_keyframes(lambda T: delta @ T)
                    self._anchored_mask()[found_ids] = True
                    logger.debug("t=%.1f: anchor on %d re-found landmarks moved the pose %s m and %d tracked "
                                 "landmarks with it", frame.t_s, len(found_ids), np.round(delta.t, 3),
                                 int(np.count_nonzero(young)) if lm_idx.size else 0)
                    status = "map"
                    n_inl = max(n_inl, int(np.count_nonzero(inl)))
                else:
                    found_ids = found_ids[:0]
            else:
                found_ids = found_ids[:0]
            # 3. triangulate tracks seen at the previous keyframe (and refine the younger landmarks still tracked)
            T_tri = T_vis if T_vis is not None else T
            if c.retriangulate and T_vis is not None:
                lm_idx = np.flatnonzero(tracks.landmark >= 0)
                ids = tracks.landmark[lm_idx]
                young = ~self._anchored_mask()[ids]
                self.n_retriangulated += retriangulate(self.landmarks, ids[young], T_vis,
                                                       tracks.px[lm_idx[young]].astype(float), self.intrinsics,
                                                       c.retriangulate_min_gain, c.max_triangulation_error_px)
            ref_pose, ref_px = self._kf_pose, step.prev_kf_px
            if self.landmarks.n == 0:  # bootstrap: wait for a long baseline from the first frame (scale!)
                if self._boot is None:
                    self._boot = (T_tri, dict(zip(tracks.ids.tolist(), tracks.px.astype(float), strict=True)))
                    ref_pose = None
                elif np.linalg.norm(T_tri.t - self._boot[0].t) < c.bootstrap_baseline_m:
                    ref_pose = None
                else:
                    ref_pose = self._boot[0]
                    ref_px = np.array([self._boot[1].get(int(i), (np.nan, np.nan)) for i in tracks.ids], float)
            if T_vis is None and ref_pose is not None and ref_px is not None and c.two_view_from_essential:
                T_tri = self._two_view_pose(ref_pose, ref_px, tracks.px.astype(float), T_tri)
            if ref_pose is not None and ref_px is not None and len(tracks):
                has_prev = np.isfinite(ref_px[:, 0])
                idx = np.flatnonzero(has_prev)
                if idx.size:
                    X, inv_d, par, err = triangulate(self.intrinsics, ref_pose, T_tri, ref_px[idx],
                                                     tracks.px[idx].astype(float))
                    track_px, track_inv = tracks.px[idx].astype(float), inv_d
                    depth = np.where(inv_d > 1e-9, 1.0 / np.maximum(inv_d, 1e-9), np.inf)
                    good = ((tracks.landmark[idx] < 0) & (par >= c.min_parallax_rad)
                            & (err <= c.max_triangulation_error_px) & (depth > 0.3)
                            & (depth < c.max_landmark_depth_m))
                    gi = idx[good]
                    if gi.size:
                        patches, pok = extract_patches(gray, tracks.px[gi], c.patch_half_px)
                        gi, Xg, patches = gi[pok], X[good][pok], patches[pok]
                        px_i = np.round(tracks.px[gi]).astype(int)
                        rgb = image_rgb[px_i[:, 1], px_i[:, 0]] if image_rgb.ndim == 3 else \
                            np.repeat(gray[px_i[:, 1], px_i[:, 0], None], 3, axis=1)
                        first_map = self.landmarks.n == 0
                        ids = self.landmarks.add(Xg, rgb, patches, T_tri, frame.t_s, par[good][pok])
                        if first_map:  # the bootstrap: its baseline is the filter's, i.e. the flow's
                            self.flow_filter.map_from_flow()
                        tracks.landmark[gi] = ids
                        new_xyz, new_rgb = Xg, np.asarray(rgb, np.uint8)
                        if ref_pose is self._kf_pose and self.ba_window.frames \
                                and self.ba_window.frames[-1].t_s == self._kf_t_s:
                            self.ba_window.add_to_newest(ids, ref_px[gi])  # the previous keyframe saw them too
            # re-found landmarks become tracks (KLT follows them from now on)
            if len(found_ids):
                tracks.add(found_px.astype(np.float32), found_ids)
                tracks.kf_px[-len(found_ids):] = found_px.astype(np.float32)
            if c.local_ba.enabled and self.landmarks.n:
                if T_vis is None:  # not placed on the map: the window's poses would not fit it
                    self.ba_window.clear()
                T_tri = self._adjust_window(T_tri, frame.t_s)
            self._kf_pose, self._kf_t_s = T_tri, frame.t_s
        lm_sel = np.flatnonzero(tracks.landmark >= 0)
        if self._p_prev is not None:
            self.path_m += float(np.linalg.norm(T.t - self._p_prev))
        self._p_prev = T.t.copy()
        return PoseEstimate(
            drone_id=frame.drone_id, seq=frame.seq, t_s=frame.t_s, T_world_cam=T,
            velocity_world_mps=self.kf.velocity, position_cov_m2=self.kf.position_cov, status=status,
            n_tracked=len(tracks), n_pnp_inliers=n_inl, is_keyframe=step.is_keyframe, n_refound=n_refound,
            new_points_world=new_xyz, new_points_rgb=new_rgb,
            visible_points_world=self.landmarks.xyz[tracks.landmark[lm_sel]].copy(),
            visible_points_px=tracks.px[lm_sel].astype(float), track_px=track_px, track_inv_depth=track_inv,
            keyframe_gray=gray if step.is_keyframe else None, pos_std_m=self.position_std_m())

    def health(self) -> dict:
        """What the estimator has been through, for the run's metrics: how often the filter refused an observation
        (a long run of refused PnP positions means it flew on the flow alone), the anchors taken and refused, the
        heading fixes, the flow's learnt scale, the map's size."""
        h = self.heading
        return {
            "filter_observations_refused": int(self.kf.n_rejected),
            "anchors_fused": int(self.n_anchors),
            "anchors_refused": int(self.n_anchors_refused),
            "maps_dropped": int(self.n_maps_dropped),
            "pnp_refused": int(self.n_pnp_refused),
            "longest_pnp_refusal_s": round(float(self.longest_pnp_refusal_s), 1),
            "wall_fixes": int(h.n_wall_fixes) if h is not None else 0,
            "line_fixes": int(h.n_line_fixes) if h is not None else 0,
            "flow_scale": float(self.flow_scale),
            "flow_scale_std": float(np.exp(np.sqrt(self.flow_filter.P[0, 0])) - 1.0),
            "flow_scale_fixes": int(self.flow_filter.n_flow_fixes),
            "range_scale_windows": int(self.range_scale.n_windows),
            "range_scale_taken": int(self.n_range_windows_taken),
            "range_rescales": int(self.n_range_rescales),
            "anchors_refused_by_range": int(self.n_anchors_refused_by_range),
            "landmarks": int(self.landmarks.n),
            "landmarks_retriangulated": int(self.n_retriangulated),
            "window_adjustments": int(self.ba_window.n_adjustments),
            "window_adjustments_refused": int(self.ba_window.n_refused),
        }

    def position_std_m(self) -> float:
        """Absolute position uncertainty now (see ``PoseEstimate.pos_std_m``), metres."""
        c = self.config
        var = c.start_position_std_m ** 2 + (c.drift_per_metre * self.path_m) ** 2 \
            + float(np.trace(self.kf.position_cov)) / 3.0
        return float(np.sqrt(var))
