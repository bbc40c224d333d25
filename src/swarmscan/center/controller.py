"""Waypoint following on the *estimated* pose, as in the paper: the drone flies by visual odometry,
so its true path deviates from the plan by the estimation error plus the control error.

The follower turns the current waypoint into a velocity set-point in the yaw-aligned body frame
(what every drone adapter accepts), a yaw rate and a gimbal pitch. On facade segments it keeps the
distance D to the wall by shifting the target along the viewing direction by the measured error
(the paper's "keep the desired distance ... using a distance approximation from the online map").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmscan.center.schedule import plan_progress_s
from swarmscan.geometry import wrap_angle
from swarmscan.planning.mission import FACADE_YAW_DEG

_FACING_TOL_RAD = np.radians(5.0)
"""A facade waypoint keeps the distance D only when its camera looks this close to straight at the wall."""


@dataclass(frozen=True)
class FollowerConfig:
    """Tuning of the waypoint follower."""

    speed_mps: float = 1.0
    """Cruise speed along the path, m/s (the mission's speed)."""
    reach_tolerance_m: float = 0.2
    """A waypoint counts as reached within this distance of the estimated position, metres."""
    pass_tolerance_m: float = 0.6
    """... or once the drone has passed it along the path while no farther than this from it, metres
    (at a camera-rate control loop a drone can step over a small sphere and would circle back)."""
    slow_radius_m: float = 0.8
    """Within this distance of a waypoint where the path turns sharply, the speed ramps down, metres."""
    min_speed_mps: float = 0.15
    """Speed floor while ramping down, m/s (so the follower never stalls)."""
    yaw_gain_per_s: float = 1.5
    """Proportional gain of the yaw loop, 1/s."""
    max_yaw_rate_radps: float = np.radians(45.0)
    """Largest commanded yaw rate, rad/s."""
    distance_gain: float = 0.2
    """Fraction of the measured wall-distance error applied to the target per update (low-pass)."""
    max_distance_correction_m: float = 2.0
    """Largest shift of the facade target along the viewing direction, metres."""
    max_distance_correction_fraction: float = 0.4
    """... and towards the wall never more than this fraction of the wanted distance D (backing off keeps the
    whole ``max_distance_correction_m``): a wrong reading must not pull the drone most of D in (the tiny end-to-end
    flight, D = 3 m, was once pulled to 0.77 m from a side wall by 2 m of correction). The price: where the rough
    bounds are off by more than 0.4 D, the drone scans from farther than D. The paper's D = 5 m keeps the 2 m its
    rough bounds' margin needs."""
    distance_max_yaw_error_rad: float = np.radians(10.0)
    """Wall-distance readings count only while the camera heads within this of the waypoint's planned yaw: a
    camera still turning towards the wall (after a corner view) reads a slanted, longer distance
    and would pull the drone in, rad."""

    def distance_correction_cap_m(self, distance_m: float) -> float:
        """The largest distance-keeping shift towards the wall at the wanted distance ``distance_m``, metres."""
        return min(self.max_distance_correction_m, self.max_distance_correction_fraction * distance_m)


@dataclass
class Command:
    """What the follower asks the drone to do now."""

    v_flu_mps: np.ndarray
    yaw_rate_radps: float
    gimbal_pitch_rad: float
    waypoint_index: int
    done: bool


def world_to_flu(v_world: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Rotate a world velocity into the yaw-aligned body frame (x forward, y left, z up)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1], v_world[2]])


class WaypointFollower:
    """Follows a list of waypoints (positions (N, 3), yaw and pitch in radians, segment names)."""

    def __init__(self, positions: np.ndarray, yaw_rad: np.ndarray, pitch_rad: np.ndarray, segments: list[str],
                 capture: np.ndarray, config: FollowerConfig, yaw_offset_rad: float = 0.0,
                 plan_t_s: np.ndarray | None = None):
        self.positions = np.asarray(positions, float).copy()
        if plan_t_s is None:  # no timetable given: the path flown at the cruise speed
            steps = np.linalg.norm(np.diff(self.positions, axis=0), axis=1) if len(self.positions) > 1 else []
            plan_t_s = np.concatenate([[0.0], np.cumsum(steps)]) / max(config.speed_mps, 1e-9)
        self.plan_t_s = np.asarray(plan_t_s, float).copy()
        """Planned arrival time of each waypoint, seconds since the mission start (the schedule keeper's
        measure of progress; trimming the path drops waypoints with their times)."""
        self.yaw_rad = np.asarray(yaw_rad, float)
        self.pitch_rad = np.asarray(pitch_rad, float)
        self.segments = list(segments)
        self.capture = np.asarray(capture, bool)
        self.cfg = config
        self.yaw_offset_rad = float(yaw_offset_rad)
        """The plan's camera yaw A to the facade normal: facade waypoints look along normal + A."""
        self.index = 0
        # shift of the target along the viewing direction, per facade (distance keeping): the front's
        # correction says nothing about the back wall, which the rough bounds may miss by another margin
        self._offset_m = {seg: 0.0 for seg in FACADE_YAW_DEG}

    @property
    def done(self) -> bool:
        return self.index >= len(self.positions)

    @property
    def segment(self) -> str:
        return self.segments[min(self.index, len(self.segments) - 1)]

    @property
    def distance_offset_m(self) -> float:
        """The distance-keeping shift of the current facade's targets along the view, metres (0 elsewhere)."""
        return self._offset_m.get(self.segment, 0.0)

    def progress_s(self, p_world_est: np.ndarray) -> float:
        """How far through the plan the drone at ``p_world_est`` is, in plan time, seconds."""
        return plan_progress_s(self.plan_t_s, self.positions, self.index, p_world_est)

    def keeps_distance(self, i: int | None = None) -> bool:
        """Whether waypoint ``i`` (default: the current one) is on a wall (front, back, left, right) and looks
        straight at it: there the distance D is measured and kept. A corner view, or a leg whose
        camera already turns to one, would measure the distance to the corner along the diagonal."""
        i = min(self.index if i is None else i, len(self.segments) - 1)
        seg = self.segments[i]
        if seg not in FACADE_YAW_DEG:
            return False
        want = np.radians(FACADE_YAW_DEG[seg]) + self.yaw_offset_rad
        return abs(wrap_angle(float(self.yaw_rad[i]) - want)) < _FACING_TOL_RAD

    def target(self, i: int | None = None) -> np.ndarray:
        i = self.index if i is None else i
        p = self.positions[i].copy()
        if self.keeps_distance(i):
            yaw = self.yaw_rad[i]
            p[:2] += self._offset_m[self.segments[i]] * np.array([np.cos(yaw), np.sin(yaw)])
        return p

    def observe_wall_distance(self, measured_m: float | None, wanted_m: float, p_world_est: np.ndarray,
                              yaw_est_rad: float | None = None) -> None:
        """Feed a wall-distance measurement (metres along the view) taken at the estimated position (and, if
        known, the estimated camera heading: readings while it is still turning are ignored).

        The wanted offset of the target along the viewing direction is where the drone is now plus the
        distance error; it is low-pass filtered. (Integrating the error instead winds up while the drone
        is still moving and makes it swing in and out.)
        """
        if measured_m is None or not np.isfinite(measured_m) or not self.keeps_distance():
            return
        if yaw_est_rad is not None and abs(wrap_angle(float(self.yaw_rad[self.index]) - yaw_est_rad)) \
                > self.cfg.distance_max_yaw_error_rad:
            return
        yaw = self.yaw_rad[self.index]
        f = np.array([np.cos(yaw), np.sin(yaw)])
        here = float((np.asarray(p_world_est, float)[:2] - self.positions[self.index, :2]) @ f)
        wanted = here + (measured_m - wanted_m)
        new = self.distance_offset_m + self.cfg.distance_gain * (wanted - self.distance_offset_m)
        self._offset_m[self.segment] = float(np.clip(new, -self.cfg.max_distance_correction_m,
                                                     self.cfg.distance_correction_cap_m(wanted_m)))

    def _reached(self, p: np.ndarray) -> bool:
        delta = p - self.target()
        dist = float(np.linalg.norm(delta))
        if dist < self.cfg.reach_tolerance_m:
            return True
        if self.index == 0 or dist > self.cfg.pass_tolerance_m:
            return False
        incoming = self.positions[self.index] - self.positions[self.index - 1]
        n = float(np.linalg.norm(incoming))
        return n > 1e-6 and float(delta @ incoming) / n > 0.0  # beyond the waypoint along the leg

    def _turn_ahead(self) -> bool:
        """Whether the path turns sharply at the current waypoint (or ends there)."""
        i = self.index
        if i + 1 >= len(self.positions) or i == 0:
            return True
        a = self.positions[i] - self.positions[i - 1]
        b = self.positions[i + 1] - self.positions[i]
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na < 1e-6 or nb < 1e-6:
            return True
        return float(np.dot(a, b) / (na * nb)) < np.cos(np.radians(30))

    def update(self, p_world_est: np.ndarray, yaw_est_rad: float) -> tuple[Command, list[int]]:
        """One control step. Returns the command and the indices of waypoints reached in this step."""
        reached: list[int] = []
        while not self.done and self._reached(p_world_est):
            reached.append(self.index)
            self.index += 1
        if self.done:
            return Command(np.zeros(3), 0.0, float(self.pitch_rad[-1]), self.index, True), reached
        delta = self.target() - p_world_est
        dist = float(np.linalg.norm(delta))
        speed = self.cfg.speed_mps
        if self._turn_ahead() and dist < self.cfg.slow_radius_m:
            speed = max(self.cfg.min_speed_mps, speed * dist / self.cfg.slow_radius_m)
        v_world = delta / max(dist, 1e-9) * min(speed, dist / 0.2)
        yaw_err = wrap_angle(self.yaw_rad[self.index] - yaw_est_rad)
        yaw_rate = float(np.clip(self.cfg.yaw_gain_per_s * yaw_err, -self.cfg.max_yaw_rate_radps,
                                 self.cfg.max_yaw_rate_radps))
        cmd = Command(world_to_flu(v_world, yaw_est_rad), yaw_rate, float(self.pitch_rad[self.index]),
                      self.index, False)
        return cmd, reached

    def jump_to_segment(self, segment: str) -> None:
        """Skip ahead to the first remaining waypoint of ``segment`` (e.g. 'return' on low battery)."""
        for i in range(self.index, len(self.segments)):
            if self.segments[i] == segment:
                self.index = i
                return
        self.index = len(self.segments) - 1
