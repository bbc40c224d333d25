"""The final bundle adjustment: a model left bent by an unconverged adjustment is straightened."""

from __future__ import annotations

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from synthetic_model import _centres, _model, _scene  # noqa: E402

from swarmscan.geometry import umeyama  # noqa: E402
from swarmscan.recon.bundle import bundle_adjust  # noqa: E402


def _bend(rec, amount_m: float) -> None:
    """Bend the model smoothly along x, cameras and points alike (the shape an unconverged adjustment of a
    long facade strip leaves): every pose and point moved by amount * (x / length)^2 towards the wall."""
    xs = [im.projection_center()[0] for im in rec.images.values()]
    x0, length = min(xs), max(xs) - min(xs)

    def shift(x):
        return np.array([0.0, amount_m * ((x - x0) / length) ** 2, 0.0])

    for im in rec.images.values():
        c = im.projection_center()
        R = im.cam_from_world().rotation.matrix()
        c2 = c + shift(c[0])
        im.frame.rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(R), -R @ c2)
    for p in rec.points3D.values():
        p.xyz = p.xyz + shift(p.xyz[0])


def _aligned_error_m(rec, truth: dict) -> float:
    got = _centres(rec)
    names = sorted(got)
    A = np.array([got[n] for n in names])
    B = np.array([truth[n] for n in names])
    s, R, t = umeyama(A, B)
    return float(np.median(np.linalg.norm(s * A @ R.T + t - B, axis=1)))


def test_a_bent_model_is_straightened_by_an_adjustment_run_to_convergence():
    pts, cams, rng = _scene(n_cams=14)
    rec = _model(pts, cams, range(14), rng, noise_px=0.1)
    truth = {f"im{i:03d}.jpg": cams[i][1] for i in range(14)}
    _bend(rec, 0.3)
    bent = _aligned_error_m(rec, truth)
    early = pycolmap.Reconstruction(rec)
    stopped = bundle_adjust(early, [], False, 1, 1.0, max_iterations=1)
    report = bundle_adjust(rec, [], False, 1, 1.0, max_iterations=300, function_tolerance=1e-10)
    straight = _aligned_error_m(rec, truth)
    print(f"bent {bent:.4f} m, after 1 step {_aligned_error_m(early, truth):.4f} m, converged {straight:.4f} m")
    assert bent > 0.015
    assert report.converged and not stopped.converged
    assert report.final_cost < report.initial_cost
    assert straight < 0.2 * bent and straight < 0.005
    assert _aligned_error_m(early, truth) > straight


def test_a_final_adjustment_that_breaks_the_fit_to_the_priors_is_undone(monkeypatch):
    # What exhaustive matching of the small scenario did: the final adjustment, pulled by false matches across a
    # repetitive facade, left the model 40 % out of scale. The model must come back as it was, not as broken.
    from pathlib import Path

    from swarmscan.geometry import CameraIntrinsics, Pose
    from swarmscan.recon import sfm
    from swarmscan.recon.bundle import BundleReport
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.inputs import ImageRecord, ImageSet

    pts, cams, rng = _scene(n_cams=14)
    rec = _model(pts, cams, range(14), rng, noise_px=0.1)
    K = CameraIntrinsics(320.0, 320.0, 320.0, 240.0, 640, 480)
    images = ImageSet(Path("/nonexistent"), tuple(
        ImageRecord(name=f"im{i:03d}.jpg", path=Path(f"/nonexistent/{i}.jpg"), camera_key="drone:d0", intrinsics=K,
                    intrinsics_known=True, T_world_cam_prior=Pose(cams[i][0].T, cams[i][1]), pos_std_m=0.05,
                    drone_id="d0", seq=i, t_s=float(i)) for i in range(14)), "run")
    before = _centres(rec)

    def folding_adjustment(model, *args, **kwargs):
        _bend(model, 20.0)  # metres: far beyond the priors (floored at min_prior_std_m)
        return BundleReport(3, 0.0, 1.0, 0.5, True, 0.1)

    monkeypatch.setattr(sfm, "bundle_adjust", folding_adjustment)
    models = [rec]
    reports = sfm._final_bundle_adjustment(models, images, ReconConfig(), use_priors=True)
    assert reports[0]["reverted"]
    after = _centres(models[0])
    assert max(np.linalg.norm(after[n] - before[n]) for n in before) < 1e-6
