"""Merging of SfM models that share images, on a synthetic scene whose truth is known."""

from __future__ import annotations

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from synthetic_model import _centres, _model, _scene, _visible  # noqa: E402

from swarmscan.recon.config import MergeConfig  # noqa: E402
from swarmscan.recon.merge import estimate_similarity, merge_models  # noqa: E402


def _random_sim3(seed: int = 3):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    return pycolmap.Sim3d(1.7, pycolmap.Rotation3d(q / np.linalg.norm(q)), rng.normal(0, 5, 3))


def _shape_errors(model, cams) -> tuple[np.ndarray, object]:
    """Each of the 12 cameras' distance to the truth after the best similarity, and that similarity."""
    got = np.array([_centres(model)[f"im{i:03d}.jpg"] for i in range(12)])
    true = np.array([c for _, c in cams])
    to_truth = pycolmap.estimate_sim3d(got, true)
    return np.linalg.norm(got @ (to_truth.scale * to_truth.rotation.matrix()).T + to_truth.translation - true,
                          axis=1), to_truth


def test_models_sharing_two_images_merge_onto_the_truth():
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 8), rng)  # images 6 and 7 are in both models; the first is the larger
    b = _model(pts, cams, range(6, 12), rng)
    b.transform(_random_sim3())  # the second model lives in a frame of its own
    merged, reports = merge_models([b, a], MergeConfig(), pose_priors=[])
    assert len(merged) == 1 and len(reports) == 1
    rep = reports[0]
    assert sorted(rep.shared_images) == ["im006.jpg", "im007.jpg"]
    assert rep.method == "tracks" and rep.common_points > 100
    assert rep.scale == pytest.approx(1 / 1.7, rel=1e-3)
    assert max(rep.camera_residuals_m) < 0.01 and max(rep.camera_residuals_deg) < 0.2
    model = merged[0]
    assert model.num_reg_images() == 12
    # without priors the bundle adjustment may move the whole model (gauge); its shape must be the truth's
    err, to_truth = _shape_errors(model, cams)
    assert err.max() < 0.01  # metres, on a 4 m scene
    assert to_truth.scale == pytest.approx(1.0, abs=0.03)
    assert model.compute_mean_reprojection_error() < 0.5


def test_two_shared_cameras_alone_determine_the_similarity():
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 8), rng, noise_px=0.0)
    b = _model(pts, cams, range(6, 12), rng, noise_px=0.0)
    truth = _random_sim3()
    b.transform(truth)
    sim, rep = estimate_similarity(a, b, MergeConfig(min_common_points=10**9))  # no tracks: poses only
    assert rep.method == "cameras"
    assert sim.scale == pytest.approx(1 / 1.7, rel=1e-6)
    assert np.allclose(sim.matrix(), truth.inverse().matrix(), atol=1e-6)


def test_models_without_shared_images_stay_apart():
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 6), rng)
    b = _model(pts, cams, range(6, 12), rng)
    b.transform(_random_sim3())
    before = _centres(b)
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[])
    assert len(merged) == 2 and reports == []
    after = _centres(merged[1])
    assert all(np.allclose(before[n], after[n]) for n in before)


def _misregister(rec, cams, i: int, thin: bool = False) -> None:
    """Image ``i`` of ``rec`` registered wrongly: 40 cm above its true place (its points stay); with ``thin``
    resting on half of its points only (a wrong registration rests on few)."""
    im = rec.images[i + 1]
    if thin:
        for k, p2 in enumerate(im.points2D):
            if p2.has_point3D() and k % 2:
                rec.delete_observation(i + 1, k)
    R = im.cam_from_world().rotation.matrix()
    rec.frame(im.frame_id).set_cam_from_world(im.camera_id, pycolmap.Rigid3d(pycolmap.Rotation3d(R),
                                                                            -R @ (cams[i][1] + [0, 0, 0.4])))


def test_disagreeing_models_are_not_merged():
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 8), rng)
    b = _model(pts, cams, range(6, 12), rng)
    _misregister(b, cams, 7)  # one of the two shared images is registered wrongly in the second model
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[])
    assert len(merged) == 2 and reports == []


def test_a_disputed_shared_image_is_dropped_and_the_rest_merge():
    # Three shared images, one of them registered wrongly in the smaller model (40 cm off, resting on few of its
    # points): the merge drops it from there and goes on with the two the models agree about.
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 8), rng)
    b = _model(pts, cams, range(5, 12), rng)
    _misregister(b, cams, 7, thin=True)
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[])
    assert len(merged) == 1 and len(reports) == 1
    assert sorted(reports[0].shared_images) == ["im005.jpg", "im006.jpg"]
    assert max(reports[0].camera_residuals_m) < 0.01
    model = merged[0]
    assert model.num_reg_images() == 12
    err, to_truth = _shape_errors(model, cams)
    assert err[7] < 0.01  # the larger model's registration of the disputed image stands
    # without the rule the models stay apart
    apart, _ = merge_models([a, b], MergeConfig(drop_disputed_images=False), pose_priors=[])
    assert len(apart) == 2


def test_models_without_shared_images_are_bridged_by_their_matches():
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 7), rng)
    b = _model(pts, cams, range(7, 12), rng)
    b.transform(_random_sim3())
    # the database's verified matches between the last images of the first part and the second part
    matches = {}
    for i in range(4, 7):
        for j in range(7, 10):
            vi, vj = _visible(pts, cams, i)[0], _visible(pts, cams, j)[0]
            common, ki, kj = np.intersect1d(vi, vj, return_indices=True)
            if len(common) >= 15:
                matches[(i + 1, j + 1)] = np.column_stack([ki, kj])
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[], matches=matches)
    assert len(merged) == 1 and len(reports) == 1
    rep = reports[0]
    assert len(rep.bridged_images) >= 2 and set(rep.bridged_images) == set(rep.shared_images)
    assert max(rep.camera_residuals_m) < 0.02
    err, to_truth = _shape_errors(merged[0], cams)
    assert err.max() < 0.02
    # without the matches they stay apart
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[])
    assert len(merged) == 2 and reports == []


def test_a_disputed_image_left_with_one_shared_image_is_bridged_without_coming_back():
    # Two shared images, one disputed (wrong in the smaller model): one shared image is left, so bridging must
    # find the second; the dropped image exists, unregistered, in the model it was dropped from and is not
    # registered into it again (that is what the models disagreed about).
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 8), rng)
    b = _model(pts, cams, range(6, 12), rng)
    _misregister(b, cams, 7, thin=True)
    matches = {**_pair_matches(pts, cams, 5, 8), **_pair_matches(pts, cams, 7, 8)}
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[], matches=matches)
    assert len(merged) == 1 and len(reports) == 1
    assert "im007.jpg" not in reports[0].bridged_images and reports[0].bridged_images
    assert merged[0].num_reg_images() == 12


def _pair_matches(pts, cams, i: int, j: int) -> dict:
    """The verified matches of one image pair (image ids = index + 1), as the database would hold them."""
    vi, vj = _visible(pts, cams, i)[0], _visible(pts, cams, j)[0]
    _, ki, kj = np.intersect1d(vi, vj, return_indices=True)
    return {(i + 1, j + 1): np.column_stack([ki, kj])}


def test_models_seen_from_one_image_pair_are_bridged_both_ways():
    # Round a building corner the only link may be one pair: image 6 of the first model and image 7 of the second.
    # Image 7 registers into the first model and image 6 into the second: two shared images, one each way.
    pts, cams, rng = _scene()
    a = _model(pts, cams, range(0, 7), rng)
    b = _model(pts, cams, range(7, 12), rng)
    b.transform(_random_sim3())
    matches = _pair_matches(pts, cams, 6, 7)
    merged, reports = merge_models([a, b], MergeConfig(), pose_priors=[], matches=matches)
    assert len(merged) == 1 and len(reports) == 1
    assert sorted(reports[0].bridged_images) == ["im006.jpg", "im007.jpg"]
    err, to_truth = _shape_errors(merged[0], cams)
    assert err.max() < 0.02


def test_export_after_a_merge_leaves_no_stale_text_model(tmp_path):
    from swarmscan.recon.sfm import export_model

    pts, cams, rng = _scene(6)
    sparse = tmp_path / "sparse"
    (sparse / "0").mkdir(parents=True)
    _model(pts, cams, range(6), rng).write_binary(str(sparse / "0"))
    (sparse / "text_1").mkdir()  # left by an earlier run that had two models
    export_model(sparse, sparse / "text", sparse / "points.ply")
    assert (sparse / "text" / "images.txt").exists() and not (sparse / "text_1").exists()
