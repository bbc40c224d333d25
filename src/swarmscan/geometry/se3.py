"""Rigid transforms (SE3) named by their frames.

A :class:`Pose` named ``T_a_b`` maps coordinates in frame *b* to frame *a*: ``p_a = T_a_b @ p_b``.
Camera frames follow OpenCV (x right, y down, z forward); the world is right-handed, z up, metres.

Yaw and pitch of a camera (or of a drone's gimbal-stabilised camera) are defined once, here:

* ``yaw`` — heading of the optical axis in the world xy-plane, counter-clockwise from +x, radians.
  Looking at the front facade (plane y = 0, seen from y < 0) is yaw = +pi/2.
* ``pitch`` — elevation of the optical axis, radians; 0 is horizontal, negative looks down,
  -pi/2 is nadir (then the top of the image points along the yaw heading).
* ``roll`` — rotation about the optical axis, radians, positive clockwise in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


def Rz(yaw_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``yaw_rad`` about the world's vertical axis."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi), radians."""
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)


def R_world_cam_from_yaw_pitch(yaw_rad: float, pitch_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """Rotation (3, 3) whose columns are the camera's x (right), y (down), z (forward) axes in world."""
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    z = np.array([cp * cy, cp * sy, sp])
    x = np.array([sy, -cy, 0.0])
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    if roll_rad:
        R = R @ Rotation.from_rotvec([0.0, 0.0, roll_rad]).as_matrix()
    return R


def camera_yaw_rad(R_world_cam: np.ndarray) -> float:
    """The camera's yaw (as in :func:`R_world_cam_from_yaw_pitch`) from its x axis, which stays horizontal without
    roll: the same at any pitch, straight down too (where the optical axis gives none)."""
    x = np.asarray(R_world_cam)[:, 0]
    return float(np.arctan2(x[0], -x[1]))


def looks_down_within(R_world_cam: np.ndarray, max_tilt_deg: float) -> bool:
    """The optical axis (the camera's z) is within ``max_tilt_deg`` of straight down."""
    return bool(-np.asarray(R_world_cam)[2, 2] >= np.cos(np.radians(max_tilt_deg)))


def yaw_pitch_roll_from_R_world_cam(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`R_world_cam_from_yaw_pitch` (away from the nadir singularity for yaw)."""
    z = R[:, 2]
    pitch = float(np.arcsin(np.clip(z[2], -1.0, 1.0)))
    if np.hypot(z[0], z[1]) > 1e-9:
        yaw = float(np.arctan2(z[1], z[0]))
    else:  # nadir or zenith: take the heading of the image top (-y axis of the camera)
        up = -R[:, 1] * np.sign(-z[2])
        yaw = float(np.arctan2(up[1], up[0]))
    R0 = R_world_cam_from_yaw_pitch(yaw, pitch)
    rel = R0.T @ R
    roll = float(np.arctan2(rel[1, 0], rel[0, 0]))
    return yaw, pitch, roll


@dataclass(frozen=True)
class Pose:
    """A rigid transform T_a_b: rotation ``R`` (3, 3) and translation ``t`` (3,), metres."""

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "R", np.asarray(self.R, dtype=float).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=float).reshape(3))

    @staticmethod
    def identity() -> Pose:
        return Pose(np.eye(3), np.zeros(3))

    @staticmethod
    def from_matrix(T: np.ndarray) -> Pose:
        T = np.asarray(T, dtype=float)
        return Pose(T[:3, :3], T[:3, 3])

    @staticmethod
    def from_yaw_pitch(position: np.ndarray, yaw_rad: float, pitch_rad: float, roll_rad: float = 0.0) -> Pose:
        """T_world_cam of a camera at ``position`` (3,) with the module's yaw/pitch/roll convention."""
        return Pose(R_world_cam_from_yaw_pitch(yaw_rad, pitch_rad, roll_rad), position)

    @staticmethod
    def from_quat_xyzw(t: np.ndarray, q_xyzw: np.ndarray) -> Pose:
        return Pose(Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix(), t)

    @property
    def matrix(self) -> np.ndarray:
        """Homogeneous (4, 4) matrix."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    @property
    def quat_xyzw(self) -> np.ndarray:
        """Rotation as a unit quaternion (x, y, z, w), the TUM and evo order."""
        return Rotation.from_matrix(self.R).as_quat()

    def inverse(self) -> Pose:
        return Pose(self.R.T, -self.R.T @ self.t)

    def __matmul__(self, other: Pose) -> Pose:
        return Pose(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points (N, 3) or (3,) from frame b to frame a."""
        p = np.asarray(points, dtype=float)
        return p @ self.R.T + self.t

    def yaw_pitch_roll(self) -> tuple[float, float, float]:
        """Camera yaw, pitch, roll (radians) of a T_world_cam."""
        return yaw_pitch_roll_from_R_world_cam(self.R)


def look_at(position: np.ndarray, target: np.ndarray) -> Pose:
    """T_world_cam of a camera at ``position`` looking at ``target``, no roll (image x stays horizontal)."""
    d = np.asarray(target, float) - np.asarray(position, float)
    yaw = float(np.arctan2(d[1], d[0]))
    pitch = float(np.arctan2(d[2], np.hypot(d[0], d[1])))
    return Pose.from_yaw_pitch(np.asarray(position, float), yaw, pitch)
