"""Rendered test sequences: a scripted TRUE camera path past the simulated building, with noisy telemetry.

Truth is used here only to make the frames and telemetry and to score the estimate; the estimators get
nothing but CameraFrame / Telemetry messages and the planned start pose. The telemetry noise mirrors a
Tello-class drone (per-drone flow scale error, white flow noise, barometric drift, IMU yaw drift).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.sim.dynamics import DroneState
from swarmscan.sim.rangefinder import DownwardRangefinder
from swarmscan.sim.sensors import SensorNoiseConfig


@dataclass(frozen=True)
class TelemetryNoise:
    """Noise of the scripted telemetry (standard deviations)."""

    flow_noise_mps: float = 0.05
    """White noise on each optical-flow velocity axis, m/s."""
    flow_scale_error: float = 0.03
    """Relative scale error of the flow (a constant of the drone), e.g. 0.03."""
    vertical_noise_mps: float = 0.08
    """White noise of the vertical speed, m/s."""
    height_noise_m: float = 0.05
    """White noise of the barometric height, m."""
    height_drift_m: float = 0.10
    """Amplitude of a slow barometric drift (sinusoid over the sequence), m."""
    yaw_drift_dps: float = 0.02
    """IMU yaw drift rate, degrees/s."""
    attitude_noise_deg: float = 0.3
    """White noise on each reported attitude angle, degrees."""
    range_noise_m: float = 0.02
    """White noise of the downward rangefinder (when the sequence has one), metres, plus 1 % of the range."""
    range_offset_m: float = 0.02
    """Its constant offset, metres."""


NOISELESS = TelemetryNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass
class Sequence:
    """A rendered sequence: what the drone sends, and the truth kept for scoring."""

    frames: list[CameraFrame]
    telemetry: list[list[Telemetry]]
    """Telemetry received since the previous frame, one list per frame."""
    T_world_cam_true: list[Pose]
    depth_true: list[np.ndarray] = field(default_factory=list)
    intrinsics: CameraIntrinsics | None = None

    @property
    def positions_true(self) -> np.ndarray:
        return np.array([T.t for T in self.T_world_cam_true])


def polyline_path(waypoints: np.ndarray, speed_mps: float) -> tuple[np.ndarray, float]:
    """Cumulative arc length (N,) of a polyline and its duration at constant speed, seconds."""
    w = np.asarray(waypoints, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    return s, float(s[-1] / speed_mps)


def position_at(waypoints: np.ndarray, s_cum: np.ndarray, s: float) -> np.ndarray:
    s = float(np.clip(s, 0.0, s_cum[-1]))
    i = int(np.clip(np.searchsorted(s_cum, s, side="right") - 1, 0, len(s_cum) - 2))
    a = (s - s_cum[i]) / max(s_cum[i + 1] - s_cum[i], 1e-12)
    return waypoints[i] + a * (waypoints[i + 1] - waypoints[i])


def smooth_path(waypoints: np.ndarray, speed_mps: float, t_s: np.ndarray, smooth_s: float = 0.6) -> np.ndarray:
    """Positions (T, 3) along the polyline at constant speed, corners rounded by averaging over ``smooth_s``."""
    w = np.asarray(waypoints, float)
    s_cum, _ = polyline_path(w, speed_mps)
    offs = np.linspace(-smooth_s / 2, smooth_s / 2, 9)
    return np.array([np.mean([position_at(w, s_cum, (t + o) * speed_mps) for o in offs], axis=0) for t in t_s])


def iter_sequence(renderer, intrinsics: CameraIntrinsics, waypoints: np.ndarray, yaw_rad: float, pitch_rad: float,
                  speed_mps: float = 1.0, fps: float = 10.0, telemetry_hz: float = 20.0,
                  noise: TelemetryNoise | None = None, seed: int = 0, drone_id: str = "d0",
                  yaw_wobble_rad: float = np.radians(1.0), range_rays=None, range_max_m: float = 10.0):
    """Yield (CameraFrame, telemetry since the last frame, true T_world_cam, true depth) along the path.

    The camera flies ``waypoints`` (N, 3) at constant speed with a slowly wobbling heading; one frame is rendered
    at a time, so long paths need no memory for all their images. ``range_rays`` (a
    :class:`swarmscan.sim.rangefinder.SceneRays`) gives the drone a downward rangefinder (the body level: the
    scripted attitude has no roll or pitch); None: its range is NaN.
    """
    noise = TelemetryNoise() if noise is None else noise
    rng = np.random.default_rng(seed)
    w = np.asarray(waypoints, float)
    _, dur = polyline_path(w, speed_mps)
    dt_tm = 1.0 / telemetry_hz
    t_tm = np.arange(0.0, dur + 1e-9, dt_tm)
    t_fr = np.arange(0.0, dur + 1e-9, 1.0 / fps)
    t_all = np.union1d(t_tm, t_fr)
    pos = smooth_path(w, speed_mps, t_all)
    yaw = yaw_rad + yaw_wobble_rad * np.sin(2 * np.pi * t_all / 7.0)
    pitch = pitch_rad + 0.3 * yaw_wobble_rad * np.sin(2 * np.pi * t_all / 5.0)
    vel = np.gradient(pos, t_all, axis=0)
    scale = 1.0 + noise.flow_scale_error * (1.0 if rng.random() < 0.5 else -1.0)
    drift_phase = rng.uniform(0, 2 * np.pi)
    rangefinder = None if range_rays is None else DownwardRangefinder(  # its own stream: the rest stays as it was
        range_rays, 0.0, SensorNoiseConfig(range_max_m=range_max_m, range_offset_m=noise.range_offset_m,
                                           range_noise_m=noise.range_noise_m, range_noise_frac=0.01),
        np.random.default_rng([seed, 1]))
    pending: list[Telemetry] = []
    i_tm = 0
    for k, t in enumerate(t_fr):
        while i_tm < len(t_tm) and t_tm[i_tm] <= t + 1e-9:
            tt = t_tm[i_tm]
            j = int(np.searchsorted(t_all, tt - 1e-9))
            c, s = np.cos(yaw[j]), np.sin(yaw[j])
            v = vel[j]
            v_flu = np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])
            v_meas = np.array([v_flu[0] * scale, v_flu[1] * scale, v_flu[2]])
            v_meas[:2] += noise.flow_noise_mps * rng.standard_normal(2)
            v_meas[2] += noise.vertical_noise_mps * rng.standard_normal()
            att = np.array([0.0, 0.0, yaw[j] + np.radians(noise.yaw_drift_dps) * tt])
            att += np.radians(noise.attitude_noise_deg) * rng.standard_normal(3)
            h = pos[j, 2] + noise.height_noise_m * rng.standard_normal() \
                + noise.height_drift_m * np.sin(2 * np.pi * tt / 60.0 + drift_phase)
            rng_m = float("nan") if rangefinder is None else rangefinder.measure(DroneState(pos[j], float(yaw[j])))
            pending.append(Telemetry(drone_id, float(tt), att, float(h), v_meas, 1.0, rng_m))
            i_tm += 1
        j = int(np.searchsorted(t_all, t - 1e-9))
        T = Pose.from_yaw_pitch(pos[j], float(yaw[j]), float(pitch[j]))
        res = renderer.render(T, intrinsics)
        yield CameraFrame(drone_id, k, float(t), res.rgb, intrinsics, float(pitch[j])), pending, T, res.depth_m
        pending = []


def make_sequence(renderer, intrinsics: CameraIntrinsics, waypoints: np.ndarray, yaw_rad: float, pitch_rad: float,
                  speed_mps: float = 1.0, fps: float = 10.0, telemetry_hz: float = 20.0,
                  noise: TelemetryNoise | None = None, seed: int = 0, drone_id: str = "d0",
                  keep_depth: bool = False, yaw_wobble_rad: float = np.radians(1.0), range_rays=None) -> Sequence:
    """The whole rendered sequence in memory (see :func:`iter_sequence`)."""
    frames, tms, truths, depths = [], [], [], []
    for f, tm, T, d in iter_sequence(renderer, intrinsics, waypoints, yaw_rad, pitch_rad, speed_mps, fps,
                                     telemetry_hz, noise, seed, drone_id, yaw_wobble_rad, range_rays):
        frames.append(f)
        tms.append(tm)
        truths.append(T)
        if keep_depth:
            depths.append(d)
    return Sequence(frames, tms, truths, depths, intrinsics)


def front_snake(x0: float, x1: float, z0: float, rows: int, row_step_m: float, distance_m: float,
                takeoff_z_m: float | None = None) -> np.ndarray:
    """Waypoints (N, 3) of a snake on the front facade (plane y = 0), bottom to top, starting at x0.

    With ``takeoff_z_m`` the path starts with a vertical climb from that height, as a mission does.
    """
    pts = [] if takeoff_z_m is None else [(x0, -distance_m, takeoff_z_m)]
    for r in range(rows):
        z = z0 + r * row_step_m
        xs = (x0, x1) if r % 2 == 0 else (x1, x0)
        pts += [(xs[0], -distance_m, z), (xs[1], -distance_m, z)]
    return np.array(pts, float)
