"""Pieces of the chain on synthetic data: pair selection, fusion, the stage chain, the manifest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swarmscan.errors import InputDataError, ReconstructionError
from swarmscan.geometry import CameraIntrinsics, Pose
from swarmscan.recon.dense import estimate_normals, fuse_points
from swarmscan.recon.pairs import estimate_depths_from_points, pose_guided_pairs
from swarmscan.recon.stages import Stage, StageChain

K = CameraIntrinsics.from_fov(640, 480, np.radians(70))


def test_pose_guided_pairs_link_overlapping_views_only():
    # a row of 10 cameras facing the front facade, plus one camera facing away, plus a far one
    poses = [Pose.from_yaw_pitch([x, -5.0, 2.0], np.pi / 2, 0.0) for x in np.arange(10) * 1.0]
    poses.append(Pose.from_yaw_pitch([4.0, -5.0, 2.0], -np.pi / 2, 0.0))
    poses.append(Pose.from_yaw_pitch([100.0, -5.0, 2.0], np.pi / 2, 0.0))
    pairs = set(pose_guided_pairs(poses, [K] * len(poses), 5.0, max_neighbors=20, min_overlap=0.15))
    assert (0, 1) in pairs and (3, 5) in pairs
    assert (0, 9) not in pairs  # 9 m apart, footprint 7 m wide: no overlap
    assert not any(10 in p for p in pairs)  # looks the other way
    assert not any(11 in p for p in pairs)  # far away
    assert len(pairs) < 45


def test_pose_guided_pairs_across_drones_and_streams():
    a = [Pose.from_yaw_pitch([x, -5.0, 2.0], np.pi / 2, 0.0) for x in np.arange(5) * 1.0]
    b = [Pose.from_yaw_pitch([x, -5.0, 4.0], np.pi / 2, 0.0) for x in np.arange(5) * 1.0]
    streams = [("d0", k) for k in range(5)] + [("d1", k) for k in range(5)]
    pairs = set(pose_guided_pairs(a + b, [K] * 10, 5.0, streams=streams, max_neighbors=3))
    assert any(i < 5 <= j for i, j in pairs)  # neighbouring sub-areas get linked
    assert all((k, k + 1) in pairs for k in range(4))  # each drone's own stream is linked


def test_scene_depth_is_the_nearest_surface_not_what_lies_behind_it():
    # a wall 5 m in front of the cameras, and four times as many points behind it (the back facade, the
    # scenery: the online map holds them all, without occlusion)
    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(-10, 20, 4000), rng.normal(0, 0.05, 4000), rng.uniform(0, 10, 4000)])
    behind = np.column_stack([rng.uniform(-30, 40, 16000), rng.uniform(15, 60, 16000), rng.uniform(0, 20, 16000)])
    stray = np.array([[3.0, -3.0, 2.0], [4.0, -2.0, 2.5]])  # a few noisy points in front of the wall
    poses = [Pose.from_yaw_pitch([x, -5.0, 3.0], np.pi / 2, 0.0) for x in (0.0, 5.0, 10.0)]
    poses.append(Pose.from_yaw_pitch([5.0, -5.0, 3.0], -np.pi / 2, 0.0))  # looks away: nothing in view
    d = estimate_depths_from_points(poses, [K] * 4, np.vstack([wall, behind, stray]), default_m=7.0)
    assert np.allclose(d[:3], 5.0, atol=0.25)
    assert d[3] == 7.0


def test_fusion_keeps_only_points_confirmed_by_two_pairs():
    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(0, 1, 5000), np.zeros(5000), rng.uniform(0, 1, 5000)])
    noise = rng.uniform(-1, 2, (300, 3))
    col = np.full((5000, 3), 100, np.uint8)
    chunks = [(wall + rng.normal(0, 0.002, wall.shape), col, np.array([0.5, -3, 0.5])),
              (wall + rng.normal(0, 0.002, wall.shape), col, np.array([0.6, -3, 0.5])),
              (noise, np.full((300, 3), 7, np.uint8), np.array([0.5, -3, 0.5]))]
    pts, cols, vdir = fuse_points(chunks, voxel_m=0.05, min_views=2)
    assert len(pts) > 300
    assert np.abs(pts[:, 1]).max() < 0.03  # the unconfirmed noise is gone
    assert np.all(cols == 100)
    normals = estimate_normals(pts, vdir)
    assert np.median(normals[:, 1]) < -0.99  # wall normal points towards the cameras (-y)


def _chain(tmp_path, calls, fail=None):
    src = tmp_path / "src.txt"
    if not src.exists():
        src.write_text("x")

    def make(name, out):
        def run():
            calls.append(name)
            if fail == name:
                raise ReconstructionError("no luck")
            out.write_text(name)
            return {"ok": name}
        return run

    a, b = tmp_path / "a.out", tmp_path / "b.out"
    stages = [Stage("a", make("a", a), lambda: [src], [a]),
              Stage("b", make("b", b), lambda: [tmp_path / "state" / "a.json"], [b])]
    return StageChain(stages, tmp_path / "state"), src


def test_stage_chain_skips_reruns_and_names_the_failed_stage(tmp_path):
    calls: list[str] = []
    chain, src = _chain(tmp_path, calls)
    chain.run()
    chain.run()
    assert calls == ["a", "b"]  # second run skipped both
    chain.run(rerun_from="b")
    assert calls == ["a", "b", "b"]
    import os
    import time

    later = time.time() + 5
    os.utime(src, (later, later))  # input changed: everything is stale
    chain.run()
    assert calls[-2:] == ["a", "b"]
    calls.clear()
    chain2, _ = _chain(tmp_path, calls, fail="b")
    with pytest.raises(ReconstructionError, match="stage 'b' failed: no luck"):
        chain2.run(rerun_from="b")
    assert (tmp_path / "state" / "a.json").exists() and (tmp_path / "a.out").read_text() == "a"
    assert not (tmp_path / "state" / "b.json").exists()
    with pytest.raises(ReconstructionError, match="no such stage"):
        chain.run(rerun_from="nope")


def test_manifest_roundtrip_is_relative(tmp_path):
    from swarmscan.recon.inputs import ImageRecord, ImageSet
    from swarmscan.recon.pipeline import load_manifest, save_manifest

    root = tmp_path / "run" / "images"
    rec = ImageRecord("d0/000001.jpg", root / "d0/000001.jpg", "drone:d0", K, True,
                      Pose.from_yaw_pitch([1, 2, 3], 0.5, -0.2), 0.03, "d0", 1, 0.2)
    save_manifest(tmp_path / "run" / "sparse" / "images.json", ImageSet(root, (rec,), "run"))
    d = json.loads((tmp_path / "run" / "sparse" / "images.json").read_text())
    assert d["image_root"] == "../images"
    back = load_manifest(tmp_path / "run" / "sparse" / "images.json")
    r = back.records[0]
    assert r.path == (root / "d0/000001.jpg").resolve() and np.allclose(r.T_world_cam_prior.t, [1, 2, 3])
    assert back.has_poses


def test_missing_source_is_input_error(tmp_path):
    from swarmscan.recon.pipeline import reconstruct

    with pytest.raises(InputDataError, match="does not exist"):
        reconstruct(tmp_path / "nothing")


def test_plain_photos_take_focal_length_from_exif_else_a_guess(tmp_path):
    from PIL import Image

    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.inputs import load_image_folder

    rng = np.random.default_rng(0)
    for k in range(3):
        im = Image.fromarray(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
        exif = Image.Exif()
        exif.get_ifd(0x8769)[0xA405] = 24  # 24 mm equivalent: fx = 24/36 * width
        im.save(tmp_path / f"e{k}.jpg", exif=exif)
        Image.fromarray(rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)).save(tmp_path / f"g{k}.png")
    ims = {r.name: r for r in load_image_folder(tmp_path, ReconConfig(default_hfov_deg=60.0)).records}
    assert ims["e0.jpg"].intrinsics.fx == pytest.approx(24 / 36 * 320)
    assert ims["g0.png"].intrinsics.hfov_rad == pytest.approx(np.radians(60.0))
    assert ims["e0.jpg"].camera_key != ims["g0.png"].camera_key
    assert not any(r.intrinsics_known or r.T_world_cam_prior is not None for r in ims.values())


def test_matcher_choice_follows_what_is_known():
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.inputs import ImageRecord, ImageSet
    from swarmscan.recon.sfm import choose_matcher

    def images(n, poses):
        return ImageSet(Path("."), tuple(ImageRecord(f"{k}.jpg", Path(f"{k}.jpg"), "c", K, poses,
                                                     Pose.identity() if poses else None) for k in range(n)), "x")

    cfg = ReconConfig()
    assert choose_matcher(images(500, True), cfg) == "pose"
    assert choose_matcher(images(20, False), cfg) == "exhaustive"
    assert choose_matcher(images(200, False), cfg) == "sequential"
    cfg.matching.matcher = "pose"
    with pytest.raises(ReconstructionError, match="needs estimated poses"):
        choose_matcher(images(20, False), cfg)


def test_fusion_merging_rows_midway_changes_nothing():
    from swarmscan.recon.dense import VoxelFuser

    rng = np.random.default_rng(1)
    clouds = [(rng.uniform(0, 1, (3000, 3)), rng.integers(0, 255, (3000, 3)).astype(np.uint8),
               rng.normal(0, 0.1, (3000, 3)) + [0, -1, 0]) for _ in range(4)]
    plain, merged = VoxelFuser(0.1), VoxelFuser(0.1)
    for k, (p, c, n) in enumerate(clouds):
        plain.add(p, c, np.array([0.5, -3, 0.5]), n)
        merged.add(p, c, np.array([0.5, -3, 0.5]), n)
        if k == 1:
            merged._merge()
    a, b = plain.result(3, with_normals=True), merged.result(3, with_normals=True)
    assert len(a[0]) > 100
    for x, y in zip(a, b, strict=True):
        assert np.allclose(x, y)


def test_a_run_folders_smoothed_trajectory_gives_the_priors_positions(tmp_path):
    from dataclasses import replace

    from swarmscan.center.store import FrameStore
    from swarmscan.recon.config import ReconConfig
    from swarmscan.recon.inputs import load_run_folder
    from swarmscan.run_folder import RunFolder
    from swarmscan.trajectory_file import write_tum

    run = RunFolder(tmp_path).ensure()
    store = FrameStore(run.frames_db)
    rng = np.random.default_rng(0)
    small = CameraIntrinsics.from_fov(64, 48, np.radians(70))
    flown = [Pose.from_yaw_pitch([float(k), -5.0, 2.0], np.pi / 2, 0.0) for k in range(4)]
    for k, T in enumerate(flown):
        store.add("d0", k, 0.2 * k, rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), T, small, pos_std_m=0.3)
    store.close()
    # the smoothed trajectory has every frame the drone saw (more than it stored), 0.25 m higher
    t_all = np.arange(0.0, 0.7, 0.1)
    write_tum(run.trajectory("d0", "smoothed"), t_all,
              [Pose(flown[0].R, [t / 0.2, -5.0, 2.25]) for t in t_all])
    cfg = replace(ReconConfig(), min_images=2)
    priors = [r.T_world_cam_prior for r in load_run_folder(tmp_path, cfg).records]
    assert np.allclose([T.t[2] for T in priors], 2.25) and np.allclose([T.t[0] for T in priors], [0, 1, 2, 3])
    assert all(np.allclose(T.R, F.R) for T, F in zip(priors, flown, strict=True))  # the orientations stay
    plain = replace(cfg, mapping=replace(cfg.mapping, smoothed_priors=False))
    assert np.allclose([r.T_world_cam_prior.t[2] for r in load_run_folder(tmp_path, plain).records], 2.0)
