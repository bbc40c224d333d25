import numpy as np

from swarmscan.perception.features import FastDetector, FeatureConfig, KltTracker, to_gray
from swarmscan.perception.vo import relative_pose


def _angle_deg(R):
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def test_relative_pose_between_rendered_frames(snake_sequence):
    seq = snake_sequence
    cfg = FeatureConfig()
    det, klt = FastDetector(cfg), KltTracker(cfg)
    for a, b in ((20, 23), (80, 82), (140, 143)):
        g0 = to_gray(seq.frames[a].image_rgb)
        p0 = det.detect(g0, None, 600)
        p1 = p0.copy()
        ok = np.ones(len(p0), bool)
        for k in range(a + 1, b + 1):  # track frame to frame, as the front-end does
            gk_prev = to_gray(seq.frames[k - 1].image_rgb)
            gk = to_gray(seq.frames[k].image_rgb)
            p1, ok_k = klt.track(gk_prev, gk, p1)
            ok &= ok_k
        assert ok.sum() > 200
        rel = relative_pose(p0[ok], p1[ok], seq.intrinsics)
        assert rel.ok and rel.n_inliers > 150
        T_true = seq.T_world_cam_true[a].inverse() @ seq.T_world_cam_true[b]
        assert _angle_deg(rel.R_a_b.T @ T_true.R) < 0.3
        t_dir = T_true.t / np.linalg.norm(T_true.t)
        assert np.degrees(np.arccos(np.clip(rel.t_a_b_dir @ t_dir, -1, 1))) < 3.0
