"""Core math: rigid poses, similarities, the camera model, boxes. Pure numpy; imports nothing else of SwarmScan."""

from swarmscan.geometry.box import Box3
from swarmscan.geometry.camera import CameraIntrinsics
from swarmscan.geometry.se3 import (
    Pose,
    R_world_cam_from_yaw_pitch,
    Rz,
    camera_yaw_rad,
    look_at,
    looks_down_within,
    wrap_angle,
)
from swarmscan.geometry.similarity import Sim3, umeyama

__all__ = ["Box3", "CameraIntrinsics", "Pose", "R_world_cam_from_yaw_pitch", "Rz", "Sim3", "camera_yaw_rad", "look_at",
           "looks_down_within", "umeyama", "wrap_angle"]
