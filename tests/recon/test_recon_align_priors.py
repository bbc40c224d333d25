"""Placing a model in the mission frame by the flight's pose priors, each weighted by its own uncertainty."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from swarmscan.geometry import CameraIntrinsics, Pose  # noqa: E402
from swarmscan.recon.config import ReconConfig  # noqa: E402
from swarmscan.recon.inputs import ImageRecord, ImageSet  # noqa: E402
from swarmscan.recon.sfm import align_to_priors  # noqa: E402

K = CameraIntrinsics(320.0, 320.0, 320.0, 240.0, 640, 480)
STEP_M = 20.0  # distance flown between two images


def _flight(n: int = 40, seed: int = 0):
    """True camera centres spread over a building's volume, in flight order, and the flown distance."""
    rng = np.random.default_rng(seed)
    return rng.uniform([0, -8, 2], [60, 50, 35], (n, 3)), STEP_M * np.arange(n)


def _model(centres_true: np.ndarray, sim: pycolmap.Sim3d | None = None):
    """A model whose cameras are the true ones, in a frame of its own (moved by ``sim``)."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(camera_id=1, model="PINHOLE", width=640, height=480,
                                                    params=[320.0, 320.0, 320.0, 240.0]))
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    for i, c in enumerate(centres_true):
        im = pycolmap.Image(name=f"d0/{i:04d}.jpg", keypoints=np.zeros((0, 2)), camera_id=1, image_id=i + 1)
        rec.add_image_with_trivial_frame(im, pycolmap.Rigid3d(pycolmap.Rotation3d(R), -R @ c))
    if sim is not None:
        rec.transform(sim)
    return rec


def _images(priors: np.ndarray, stds: np.ndarray) -> ImageSet:
    recs = tuple(ImageRecord(name=f"d0/{i:04d}.jpg", path=Path(f"/nonexistent/{i}.jpg"), camera_key="drone:d0",
                             intrinsics=K, intrinsics_known=True, T_world_cam_prior=Pose(np.eye(3), p),
                             pos_std_m=float(s), drone_id="d0", seq=i, t_s=float(i))
                 for i, (p, s) in enumerate(zip(priors, stds, strict=True)))
    return ImageSet(Path("/nonexistent"), recs, "run")


def _centres(rec) -> np.ndarray:
    return np.array([rec.images[i + 1].projection_center() for i in range(len(rec.images))])


def _drifted(truth: np.ndarray, path_m: np.ndarray, rng) -> np.ndarray:
    """The flight's estimate: 0.3 m placement error, then 0.3 % drift of the distance flown, plus noise."""
    drift = np.outer(path_m, [0.001, 0.003, 0.0005])
    return truth + [0.1, -0.25, 0.05] + drift + rng.normal(0, 0.05, truth.shape)


def _flight_with_priors(seed: int):
    """True centres, the distance flown, the flight's drifted estimates and the deviations it reports."""
    truth, path = _flight()
    priors = _drifted(truth, path, np.random.default_rng(seed))
    return truth, path, priors, np.sqrt(0.3 ** 2 + (0.004 * path) ** 2)  # what the localizer reports


def test_drifting_priors_place_the_model_by_their_certain_part():
    truth, path, priors, stds = _flight_with_priors(1)
    sim = pycolmap.Sim3d(0.6, pycolmap.Rotation3d(np.array([0.1, 0.3, -0.2, 0.93]) / np.linalg.norm(
        [0.1, 0.3, -0.2, 0.93])), np.array([3.0, -1.0, 7.0]))
    weighted = _model(truth, sim)
    assert align_to_priors(weighted, _images(priors, stds), ReconConfig())
    flat = _model(truth, sim)
    # one deviation for all (what the store gave before): whether the check passes is not the point here,
    # the placement is (the model is moved either way)
    align_to_priors(flat, _images(priors, np.full(len(path), 0.5)), ReconConfig())
    err_w = np.linalg.norm(_centres(weighted) - truth, axis=1)
    err_f = np.linalg.norm(_centres(flat) - truth, axis=1)
    first = slice(0, 10)  # the first 200 m of the flight
    print(f"weighted: first {err_w[first].mean():.3f} m, all {err_w.mean():.3f} m; one std: first "
          f"{err_f[first].mean():.3f} m, all {err_f.mean():.3f} m")
    assert err_w[first].mean() < 0.6 * err_f[first].mean()
    assert err_w.mean() < err_f.mean()
    assert err_w[first].mean() < 0.45  # about the placement error, not the drift


def test_a_model_folded_in_two_is_rejected_even_with_loose_priors():
    truth, path, priors, stds = _flight_with_priors(2)
    broken = truth.copy()
    # the second half registered 8 m off along the wall (a repeated window bay) and turned
    half = len(truth) // 2
    c = broken[half:].mean(0)
    a = np.radians(25)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    broken[half:] = (broken[half:] - c) @ Rz.T + c + [8.0, 0, 0]
    assert not align_to_priors(_model(broken), _images(priors, stds), ReconConfig())
    assert align_to_priors(_model(truth), _images(priors, stds), ReconConfig())


def test_models_are_counted_by_the_images_that_agree_with_the_flight():
    from swarmscan.recon.sfm import _kept_models

    truth, path, priors, stds = _flight_with_priors(3)
    broken = truth.copy()
    broken[20:] = broken[20:][::-1]  # the second half registered in reverse order: a wrong model
    sound_ids = np.arange(25)
    sound = _model(truth[sound_ids])
    kept, n_reg, n_sound = _kept_models({0: _model(broken), 1: sound}, _images(priors, stds), ReconConfig(), True)
    assert n_reg == len(truth)  # the broken largest is kept (it is the largest) ...
    assert n_sound == len(sound_ids)  # ... but only the sound model's images count as agreeing
