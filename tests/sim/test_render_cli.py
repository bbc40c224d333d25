"""The render and gallery commands: outputs written, errors as one line with exit code 2."""

from __future__ import annotations

import cv2
import numpy as np

from swarmscan.cli.main import main


def test_render_writes_image_and_depth(tmp_path, capsys):
    out, depth = tmp_path / "view.png", tmp_path / "depth.npy"
    rc = main(["-q", "render", "--building", "12x8x6", "--position", "6,-5,3", "--yaw-deg", "90",
               "--pitch-deg", "0", "--out", str(out), "--depth-out", str(depth), "--size", "320x240"])
    assert rc == 0
    img = cv2.imread(str(out))
    assert img.shape == (240, 320, 3)
    d = np.load(depth)
    # Looking straight at the front wall from 5 m: the image centre is 5 m deep (or nearer: a pilaster/balcony).
    assert 3.9 <= d[120, 160] <= 5.0 + 1e-3
    assert np.isinf(d[0]).all()  # sky along the top row


def test_render_bad_input_is_one_line_exit_2(tmp_path, capsys):
    rc = main(["render", "--building", "12x8x6", "--position", "6,-5", "--out", str(tmp_path / "v.png")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--position" in err[0]
    rc = main(["render", "--building", "12x8x6", "--position", "6,-5,3", "--size", "big",
               "--out", str(tmp_path / "v.png")])
    assert rc == 2


def test_gallery_writes_every_view(tmp_path):
    rc = main(["-q", "gallery", "--building", "12x8x6", "--out", str(tmp_path), "--size", "160x120"])
    assert rc == 0
    names = sorted(p.stem for p in tmp_path.glob("*.png"))
    assert names == sorted(["front", "back", "left", "right", "roof_oblique", "corner", "grazing", "overview"])
    # Every view shows mostly world, not an empty sky: the cameras point at the building.
    for p in tmp_path.glob("*.png"):
        img = cv2.imread(str(p)).astype(float)
        assert img.std() > 10, p.name


def test_render_accepts_a_scenario_preset(tmp_path):
    out = tmp_path / "s.png"
    rc = main(["-q", "render", "--scenario", "small", "--position", "6,-5,3", "--out", str(out),
               "--size", "160x120", "--effects"])
    assert rc == 0 and cv2.imread(str(out)).shape == (120, 160, 3)
