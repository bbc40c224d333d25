"""VO alone, for comparison: essential-matrix relative poses chained, each step scaled by the flow telemetry."""

from __future__ import annotations

import numpy as np

from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.perception.vo import VisualOdometry, relative_pose


class VOOnly:
    """Frame-to-frame (keyframe-to-keyframe) monocular VO; scale of each step from the integrated flow speed."""

    def __init__(self, intrinsics: CameraIntrinsics, T_world_cam_start: Pose):
        self.vo = VisualOdometry(intrinsics)
        self.T_kf = T_world_cam_start
        self.T = T_world_cam_start
        self._dist_since_kf = 0.0
        self._t: float | None = None
        self._speed = 0.0

    def update(self, frame: CameraFrame, telemetry: list[Telemetry]) -> Pose:
        for tm in telemetry:
            if self._t is not None:
                self._dist_since_kf += self._speed * (tm.t_s - self._t)
            self._t = tm.t_s
            self._speed = float(np.linalg.norm(tm.velocity_flu_mps))
        step = self.vo.process(frame.image_rgb)
        if step.is_keyframe and step.relative is not None and step.relative.ok:
            rel = Pose(step.relative.R_a_b, step.relative.t_a_b_dir * self._dist_since_kf)
            self.T_kf = self.T_kf @ rel
            self.T = self.T_kf
            self._dist_since_kf = 0.0
        elif step.is_keyframe:  # no usable relative pose: keep the keyframe, carry the distance on
            self.T_kf = self.T
        else:  # between keyframes: the pose relative to the last keyframe, scaled the same way
            tr = self.vo.tracks
            has = np.isfinite(tr.kf_px[:, 0])
            rel = relative_pose(tr.kf_px[has], tr.px[has], self.vo.intrinsics)
            if rel.ok and self._dist_since_kf > 0.02:
                self.T = self.T_kf @ Pose(rel.R_a_b, rel.t_a_b_dir * self._dist_since_kf)
        return self.T
