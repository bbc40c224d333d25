"""Session fixtures: one small rendered run folder, one reconstruction of it, one plain photo folder."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from fixture_data import build_run_folder  # noqa: E402

from swarmscan.recon.config import ReconConfig  # noqa: E402


def small_config() -> ReconConfig:
    """Few features and a small dense stage: the test machine is shared."""
    cfg = ReconConfig()
    cfg.features.max_features = 1500
    cfg.dense.max_image_size_px = 640
    cfg.mesh.poisson_depth = 9
    return cfg


@pytest.fixture(scope="session")
def sim_run(tmp_path_factory) -> dict:
    """A rendered run folder: ~40 images of the small world, estimated poses = truth + 3 cm noise."""
    return build_run_folder(tmp_path_factory.mktemp("simrun") / "run")


@pytest.fixture(scope="session")
def recon_run(sim_run) -> dict:
    """The run folder reconstructed once (all stages); tests must not modify it."""
    from swarmscan.recon.pipeline import reconstruct

    summary = reconstruct(sim_run["root"], cfg=small_config())
    return {**sim_run, "summary": summary}


@pytest.fixture(scope="session")
def photo_folder(sim_run, tmp_path_factory) -> Path:
    """A plain folder of 14 photos of the front facade (no poses, no EXIF: the camera must be guessed)."""
    folder = tmp_path_factory.mktemp("photos") / "facade"
    folder.mkdir()
    for k in range(14):
        shutil.copy(sim_run["root"] / "images" / "d0" / f"{k:06d}.jpg", folder / f"IMG_{k:04d}.jpg")
    return folder
