"""Procedural textures: deterministic per seed, cached on disk, seamless tiles, detail for corner detectors."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.sim import textures as tx


def _facade_spec(seed=1, w_m=6.0, h_m=6.0, tpm=128):
    return tx.TextureSpec("facade", int(w_m * tpm), int(h_m * tpm), (w_m, h_m), seed, False,
                          tx.make_params(ground_floor_m=3.2, floor_m=3.0, window_w_m=1.2, window_h_m=1.5,
                                         window_sill_m=0.9, window_spacing_m=2.4, door=True, wall_height_m=h_m))


def test_deterministic_per_seed():
    a, b, c = tx.generate(_facade_spec(1)), tx.generate(_facade_spec(1)), tx.generate(_facade_spec(2))
    assert a.dtype == np.uint8 and a.shape == (768, 768, 3)
    assert np.array_equal(a, b)
    assert np.mean(np.abs(a.astype(int) - c)) > 10


def test_disk_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARMSCAN_CACHE", str(tmp_path))
    spec = _facade_spec(3, 3.0, 3.0, 64)
    first = tx.load_or_generate(spec)
    files = list((tmp_path / "textures").glob("*.png"))
    assert len(files) == 1 and spec.cache_key() in files[0].name

    def boom(_spec):
        raise AssertionError("cache miss: generated again")

    monkeypatch.setattr(tx, "generate", boom)
    assert np.array_equal(tx.load_or_generate(spec), first)


def test_unknown_kind_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown texture kind"):
        tx.generate(tx.TextureSpec("marble", 8, 8, (1, 1), 0))


@pytest.mark.parametrize("kind,size", [("brick_tile", (2.0, 1.5)), ("concrete_tile", (2.0, 1.5)),
                                       ("railing_tile", (2.0, 1.0)), ("metal_tile", (1.0, 1.0))])
def test_tiles_are_seamless(kind, size):
    """Across the wrap-around seam the image changes no more than between any two interior neighbours."""
    spec = tx.TextureSpec(kind, int(size[0] * 128), int(size[1] * 128), size, 7, True)
    img = tx.generate(spec).astype(float).mean(axis=2)
    # Low-pass with a periodic (FFT) Gaussian: per-texel grain hides nothing then, smooth noise must wrap.
    fy, fx = np.fft.fftfreq(img.shape[0])[:, None], np.fft.fftfreq(img.shape[1])[None, :]
    smooth = np.real(np.fft.ifft2(np.fft.fft2(img) * np.exp(-2 * (np.pi * 1.5) ** 2 * (fx**2 + fy**2))))
    for a in (img, smooth):
        cols = np.abs(np.diff(a, axis=1)).mean(axis=0)
        rows = np.abs(np.diff(a, axis=0)).mean(axis=1)
        assert np.abs(a[:, -1] - a[:, 0]).mean() <= 1.1 * cols.max() + 0.5
        assert np.abs(a[-1] - a[0]).mean() <= 1.1 * rows.max() + 0.5
    # The smooth part has no seam line: the seam is an ordinary pair, not an outlier.
    cols = np.abs(np.diff(smooth, axis=1)).mean(axis=0)
    assert np.abs(smooth[:, -1] - smooth[:, 0]).mean() <= np.percentile(cols, 99) + 0.2


def test_facade_has_windows_that_differ_and_fine_detail():
    import cv2

    spec = _facade_spec(4, 12.0, 6.0)
    img = tx.generate(spec)
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    # Upper-floor windows: crop every window's glass and check they are not copies of each other.
    cols = tx.window_columns_m(12.0, 2.4, 1.2)
    assert len(cols) >= 4
    z_top = 6.0 - (3.2 + 0.9 + 1.5)  # metres below the texture top
    crops = [gray[int((z_top + 0.2) * 128):int((z_top + 1.3) * 128), int((c - 0.4) * 128):int((c - 0.4) * 128) + 100]
             for c in cols]
    diffs = [np.abs(crops[i].astype(int) - crops[j]).mean() for i in range(len(crops)) for j in range(i)]
    assert min(diffs) > 5
    # Enough corners for FAST on the brick wall at roughly the texel density a camera at 5 m sees.
    half = cv2.resize(gray, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    kps = cv2.FastFeatureDetector_create(threshold=20).detect(half)
    assert len(kps) > 1000


def test_window_layout_helpers():
    cols = tx.window_columns_m(12.0, 2.4, 1.2)
    assert np.allclose(cols - cols.mean(), (cols - 6.0))  # centred
    assert cols.min() - 0.6 >= 0.6 - 1e-9 and 12.0 - (cols.max() + 0.6) >= 0.6 - 1e-9
    assert len(tx.window_columns_m(1.0, 2.4, 1.2)) == 0
    assert list(tx.floor_bases_m(6.0, 3.2, 3.0, 2.6)) == [3.2]
    assert list(tx.floor_bases_m(12.0, 3.2, 3.0, 2.6)) == [3.2, 6.2, 9.2]
