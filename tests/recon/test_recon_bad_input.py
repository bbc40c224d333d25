"""Bad input gives a clear error naming the problem, and never destroys what was already computed."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image

from swarmscan.cli.main import main
from swarmscan.errors import InputDataError, ReconstructionError
from swarmscan.recon.config import ReconConfig
from swarmscan.recon.pipeline import reconstruct


def _noise_images(folder, n, size=(160, 120), seed=0):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for k in range(n):
        Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(folder / f"n{k}.png")


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputDataError, match="no images"):
        reconstruct(tmp_path / "empty")


def test_empty_folder_cli_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["reconstruct", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no images" in err[0]


def test_too_few_images(tmp_path):
    _noise_images(tmp_path / "two", 2)
    with pytest.raises(InputDataError, match="only 2 usable images"):
        reconstruct(tmp_path / "two")


def test_truncated_and_unreadable_images_are_named(tmp_path):
    folder = tmp_path / "bad"
    _noise_images(folder, 4)
    data = (folder / "n1.png").read_bytes()
    (folder / "n1.png").write_bytes(data[: len(data) // 3])
    (folder / "notes.jpg").write_text("not an image")
    with pytest.raises(InputDataError) as exc:
        reconstruct(folder)
    assert "n1.png" in str(exc.value) and "notes.jpg" in str(exc.value)
    assert "n0.png" not in str(exc.value)


def test_images_that_do_not_overlap_fail_in_a_named_stage_and_keep_features(tmp_path):
    folder = tmp_path / "noise"
    _noise_images(folder, 5)
    cfg = ReconConfig()
    cfg.features.max_features = 500
    with pytest.raises(ReconstructionError, match="(matching|mapping)") as exc:
        reconstruct(folder, cfg=cfg)
    assert "stage" in str(exc.value)
    out = tmp_path / "noise_recon"
    assert (out / "sparse" / "database.db").exists()
    assert (out / "recon_stages" / "features.json").exists()


def test_a_later_bad_image_keeps_the_computed_model(photo_folder, tmp_path):
    """After a finished reconstruction, a truncated image stops the import but the model stays."""
    from conftest import small_config

    cfg = small_config()
    cfg.dense.enabled = False
    folder = tmp_path / "facade"
    shutil.copytree(photo_folder, folder)
    out = tmp_path / "out"
    reconstruct(folder, out, cfg, until="features")
    db_size = (out / "sparse" / "database.db").stat().st_size
    img = folder / "IMG_0003.jpg"
    img.write_bytes(img.read_bytes()[:2000])
    with pytest.raises(InputDataError, match="IMG_0003.jpg"):
        reconstruct(folder, out, cfg)
    assert (out / "sparse" / "database.db").stat().st_size == db_size
    assert (out / "recon_stages" / "features.json").exists()
    # skipping the bad image is possible on request
    cfg.skip_bad_images = True
    s = reconstruct(folder, out, cfg, until="import")
    assert s["stages"]["import"]["summary"]["images"] == 13
