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


def test_tracks_refined_on_their_first_image_do_not_drift(snake_sequence):
    """Frame-to-frame KLT takes each frame's patch as the next template, so a track's sub-pixel errors add up; the
    VO refines every track on the image it was born in. Tracks followed by the VO itself over 20 frames of the
    rendered facade (4 m of flight), scored against the truth (each corner's true 3D point from the first frame's
    depth, projected with the true poses): with the refinement their error's 90th percentile is well below the
    frame-to-frame tracks'."""
    from swarmscan.perception.vo import VisualOdometry, VOConfig

    seq = snake_sequence
    K = seq.intrinsics

    def errors(refine: bool, a: int, n: int = 20) -> np.ndarray:
        vo = VisualOdometry(K, VOConfig(refine_on_birth=refine))
        vo.process(seq.frames[a].image_rgb)
        ids0, px0 = vo.tracks.ids.copy(), vo.tracks.px.astype(float)
        depth = seq.depth_true[a][np.round(px0[:, 1]).astype(int), np.round(px0[:, 0]).astype(int)]
        X = seq.T_world_cam_true[a].apply(K.unproject(px0, depth))
        for k in range(a + 1, a + n + 1):
            vo.process(seq.frames[k].image_rgb)
        alive = np.isin(ids0, vo.tracks.ids)
        uv, _ = K.project(seq.T_world_cam_true[a + n].inverse().apply(X[alive]))
        at = {int(i): j for j, i in enumerate(vo.tracks.ids)}
        tracked = vo.tracks.px[[at[int(i)] for i in ids0[alive]]]
        return np.linalg.norm(tracked - uv, axis=1)

    p90 = {}
    for refine in (False, True):
        e = np.concatenate([errors(refine, a) for a in (30, 90)])
        assert len(e) > 150
        p90[refine] = float(np.percentile(e, 90))
    print(f"tracks' error after 20 frames, p90: frame to frame {p90[False]:.2f} px, refined {p90[True]:.2f} px")
    assert p90[True] < 0.7 * p90[False]
