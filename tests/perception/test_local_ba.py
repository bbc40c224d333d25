"""The windowed bundle adjustment: a window whose later keyframes drifted in scale comes back onto the fixed ones."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.geometry import CameraIntrinsics, Pose, R_world_cam_from_yaw_pitch
from swarmscan.perception.local_ba import KeyframeWindow, LocalBAConfig, adjust_window

K = CameraIntrinsics.from_fov(640, 480, np.radians(70.0))


def _scene(rng: np.random.Generator, drift: float = 0.04, rot_deg: float = 0.15, **config):
    """Eight keyframes 0.6 m apart along a wall 10 m ahead; the estimate of each after the first two is placed
    ``drift`` too far along the row (the map's scale drifting) plus 2 cm and ``rot_deg`` of noise, and the
    landmarks are where the drifted poses' two-view triangulation would put them (scaled about the start)."""
    R = R_world_cam_from_yaw_pitch(np.pi / 2, 0.0)
    c_true = np.array([[0.6 * j, 0.0, 0.0] for j in range(8)])
    X_true = np.column_stack([rng.uniform(-5, 10, 400), 10.0 + rng.uniform(-0.5, 0.5, 400), rng.uniform(-3, 3, 400)])
    poses_est = []
    for j, c in enumerate(c_true):
        if j < 2:
            poses_est.append(Pose(R, c))
            continue
        rv = np.radians(rot_deg) * rng.standard_normal(3)
        from scipy.spatial.transform import Rotation

        poses_est.append(Pose(Rotation.from_rotvec(rv).as_matrix() @ R,
                              c * (1 + drift) + 0.02 * rng.standard_normal(3)))
    X_est = X_true * (1 + drift / 2) + 0.03 * rng.standard_normal(X_true.shape)
    window = KeyframeWindow(LocalBAConfig(enabled=True, **config))
    for j, c in enumerate(c_true):
        uv, z = K.project(Pose(R, c).inverse().apply(X_true))
        seen = np.flatnonzero((z > 0) & (uv[:, 0] > 0) & (uv[:, 0] < 640) & (uv[:, 1] > 0) & (uv[:, 1] < 480))
        window.add(float(j), poses_est[j], seen, uv[seen] + 0.3 * rng.standard_normal((seen.size, 2)))
    return window, c_true, X_true, X_est


@pytest.mark.parametrize("rotation", [False, True])
def test_a_window_drifted_in_scale_is_pulled_back_onto_its_fixed_keyframes(rotation):
    """With the orientations free, they may be off; without, they are right and the centres alone move."""
    rng = np.random.default_rng(1)
    window, c_true, X_true, X_est = _scene(rng, rot_deg=0.15 if rotation else 0.0, optimize_rotation=rotation)
    before = np.linalg.norm(np.stack([f.T_world_cam.t for f in window.frames]) - c_true, axis=1)
    res = adjust_window(window, X_est, np.zeros(len(X_est), bool), K)
    assert res is not None and window.n_adjustments == 1
    after = np.linalg.norm(np.stack([p.t for p in res.poses]) - c_true, axis=1)
    lm_before = np.linalg.norm(X_est[res.landmark_ids] - X_true[res.landmark_ids], axis=1)
    lm_after = np.linalg.norm(res.xyz - X_true[res.landmark_ids], axis=1)
    print(f"keyframes off {before[2:].mean():.3f} -> {after[2:].mean():.3f} m; landmarks {np.median(lm_before):.3f} "
          f"-> {np.median(lm_after):.3f} m; rms {res.rms_before_px:.1f} -> {res.rms_after_px:.2f} px")
    assert np.all(after[:2] == 0)  # the gauge stays
    assert after[2:].mean() < 0.25 * before[2:].mean()
    assert np.median(lm_after) < 0.25 * np.median(lm_before)
    assert res.rms_after_px < 0.6 < res.rms_before_px
    # the window holds the adjusted poses
    assert np.allclose(window.frames[-1].T_world_cam.t, res.poses[-1].t)


def test_constant_landmarks_stay_and_a_wild_adjustment_is_refused():
    rng = np.random.default_rng(2)
    window, c_true, X_true, X_est = _scene(rng)
    constant = np.zeros(len(X_est), bool)
    constant[:50] = True
    X_const = X_est.copy()
    X_const[:50] = X_true[:50]  # the older map, re-found: right where it is
    res = adjust_window(window, X_const, constant, K)
    assert res is not None and not np.isin(np.arange(50), res.landmark_ids).any()
    # a window 1 m off its fixed keyframes cannot be adjusted within max_pose_change_m: nothing is applied
    window, *_ = _scene(np.random.default_rng(3), drift=0.5)
    kept = [f.T_world_cam for f in window.frames]
    assert adjust_window(window, X_est, np.zeros(len(X_est), bool), K) is None
    assert window.n_refused == 1 and all(f.T_world_cam is p for f, p in zip(window.frames, kept, strict=True))


@pytest.mark.parametrize("kw", [dict(fixed_keyframes=0), dict(min_keyframes=2), dict(window_keyframes=3),
                                dict(robust_px=0.0), dict(max_evaluations=1)])
def test_bad_window_settings_are_config_errors(kw):
    with pytest.raises(ConfigError):
        LocalBAConfig(**kw)


def test_the_closed_form_derivatives_agree_with_finite_differences(monkeypatch):
    """The centres' and landmarks' derivatives are written out (finite differences cost ~20 residual evaluations an
    iteration): at the solver's start they must be what differencing the residuals gives."""
    from scipy.optimize import least_squares
    from scipy.optimize._numdiff import approx_derivative

    import swarmscan.perception.local_ba as local_ba

    checked = []

    def checking(fun, x0, **kw):
        if not checked:
            J = kw["jac"](x0).toarray()
            J_fd = approx_derivative(fun, x0, method="3-point")
            checked.append(float(np.max(np.abs(J - J_fd)) / np.max(np.abs(J_fd))))
        return least_squares(fun, x0, **kw)

    monkeypatch.setattr(local_ba, "least_squares", checking)
    window, c_true, X_true, X_est = _scene(np.random.default_rng(4), rot_deg=0.0)
    assert adjust_window(window, X_est, np.zeros(len(X_est), bool), K) is not None
    assert checked and checked[0] < 1e-5


def test_a_mistrack_is_dropped_from_the_window_and_does_not_pull():
    """Plain squares: an observation 25 px off (a mistrack that passed the outlier tests) is dropped after the
    first solve, the window is solved again without it, and the window forgets it."""
    window, c_true, X_true, X_est = _scene(np.random.default_rng(5), rot_deg=0.0)
    f = window.frames[5]
    bad_id = int(f.landmark_ids[0])
    f.px[0] += 25.0
    seen_by = [j for j, g in enumerate(window.frames) if j != 5 and bad_id in g.landmark_ids.tolist()]
    assert len(seen_by) >= 1
    res = adjust_window(window, X_est, np.zeros(len(X_est), bool), K)
    assert res is not None
    assert bad_id not in window.frames[5].landmark_ids.tolist()
    assert all(bad_id in window.frames[j].landmark_ids.tolist() for j in seen_by)  # its other sightings stay
    after = np.linalg.norm(np.stack([p.t for p in res.poses]) - c_true, axis=1)
    assert after[2:].mean() < 0.01
