"""Model-against-truth metrics and coverage on synthetic geometry with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from swarmscan.evaluation.coverage import facade_coverage
from swarmscan.evaluation.recon_metrics import (
    ReconEvalConfig,
    camera_metrics,
    facade_roof_faces,
    point_cloud_metrics,
    sample_surface,
    seen_samples,
)
from swarmscan.geometry import Box3, CameraIntrinsics, Pose


@pytest.fixture(scope="module")
def building():
    m = trimesh.creation.box(extents=(10.0, 6.0, 5.0))
    m.apply_translation([5.0, 3.0, 2.5])
    return m, Box3([0, 0, 0], [10, 6, 5])


def test_facade_roof_faces_exclude_bottom(building):
    mesh, _ = building
    mask = facade_roof_faces(mesh)
    assert mask.sum() == 10  # 4 walls + roof, two triangles each
    assert np.all(mesh.face_normals[~mask][:, 2] < -0.9)


def test_perfect_cloud_scores_full(building):
    mesh, box = building
    pts = sample_surface(mesh, facade_roof_faces(mesh), 1000000, seed=3)  # ~1.5 cm spacing
    m = point_cloud_metrics(pts, mesh, ReconEvalConfig(max_samples=20000), box)
    assert m["accuracy_median_m"] < 1e-6
    assert m["completeness_2cm"] > 0.95 and m["fscore_5cm"] > 0.97  # base 8 cm of the walls is cropped


def test_offset_front_facade_only(building):
    mesh, box = building
    rng = np.random.default_rng(0)
    # only the front wall (y = 0), 3 cm in front of it
    pts = np.column_stack([rng.uniform(0, 10, 50000), np.full(50000, -0.03), rng.uniform(0.08, 5, 50000)])
    m = point_cloud_metrics(pts, mesh, ReconEvalConfig(max_samples=50000), box)
    assert m["accuracy_median_m"] == pytest.approx(0.03, abs=1e-3)
    assert m["precision_2cm"] < 0.01 and m["precision_5cm"] > 0.99
    front_share = 10 * 5 / (2 * 10 * 5 + 2 * 6 * 5 + 10 * 6)
    assert m["completeness_5cm"] == pytest.approx(front_share * 4.92 / 5, abs=0.03)
    assert m["completeness_2cm"] < 0.01
    by_face = m["completeness_by_face"]
    assert by_face["front (-y)"]["5cm"] == pytest.approx(4.92 / 5, abs=0.02)  # all of the front but its base
    assert by_face["front (-y)"]["2cm"] < 0.01
    assert by_face["back (+y)"]["10cm"] == 0.0
    for face in ("left (-x)", "right (+x)", "roof (+z)"):  # only their strip along the front edge
        assert by_face[face]["10cm"] < 0.03
    assert sum(f["samples"] for f in by_face.values()) == 50000


def test_points_outside_the_building_are_not_judged(building):
    mesh, box = building
    ground = np.column_stack([np.linspace(-20, 30, 1000), np.full(1000, -5.0), np.zeros(1000)])
    assert point_cloud_metrics(ground, mesh, ReconEvalConfig(), box)["num_points"] == 0


def test_camera_metrics_scale_and_frame():
    rng = np.random.default_rng(2)
    true = {f"i{k}": Pose(np.eye(3), rng.uniform(-10, 10, 3)) for k in range(20)}
    sfm = {k: Pose(np.eye(3), 1.01 * p.t + [0.05, 0, 0]) for k, p in true.items()}
    c = camera_metrics(sfm, true)
    assert c["sim3_scale"] == pytest.approx(1 / 1.01, rel=1e-6)
    assert c["scale_error"] == pytest.approx(1 - 1 / 1.01, rel=1e-3)
    assert c["position_aligned"]["max_m"] < 1e-9 and c["position_mission_frame"]["median_m"] > 0.03


def test_coverage_counts_views_and_occlusion(building):
    mesh, box = building
    K = CameraIntrinsics.from_fov(320, 240, np.radians(90))
    front = [Pose.from_yaw_pitch([x, -6.0, 2.5], np.pi / 2, 0.0) for x in (2.0, 5.0, 8.0)]
    cov = {c.name: c for c in facade_coverage(mesh, box, front, K, cell_m=0.5)}
    assert cov["front (-y)"].fraction_seen(1) > 0.95
    assert cov["front (-y)"].counts.max() == 3
    assert cov["back (+y)"].fraction_seen(1) == 0.0  # hidden behind the building
    assert cov["roof (+z)"].fraction_seen(1) == 0.0  # level cameras cannot see the roof


def test_completeness_seen_counts_only_what_the_cameras_saw(building):
    mesh, box = building
    K = CameraIntrinsics.from_fov(320, 240, np.radians(90))
    front = [Pose.from_yaw_pitch([x, -6.0, 2.5], np.pi / 2, 0.0) for x in (2.0, 5.0, 8.0)]
    cfg = ReconEvalConfig(max_samples=20000)
    seen = seen_samples(mesh, cfg, front, K)
    front_share = 10 * 5 / (2 * 10 * 5 + 2 * 6 * 5 + 10 * 6)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0, 10, 200000), np.zeros(200000), rng.uniform(0.08, 5, 200000)])
    m = point_cloud_metrics(pts, mesh, cfg, box, seen)
    assert m["seen_fraction"] == pytest.approx(front_share, abs=0.03)  # only the front wall is seen by 2+
    assert m["completeness_5cm"] == pytest.approx(front_share, abs=0.03)
    assert m["completeness_seen_5cm"] > 0.95  # all that was seen is there
    assert "completeness_seen_5cm" not in point_cloud_metrics(pts, mesh, cfg, box)


def test_per_model_alignment_moves_each_model_by_its_own_similarity(tmp_path):
    import json

    from swarmscan.evaluation.recon_metrics import _align_per_model

    pts = np.arange(15, dtype=float).reshape(5, 3)
    (tmp_path / "summary.json").write_text(json.dumps({"models": ["0", "1"], "model_points": [2, 3]}))
    eye = np.eye(3).tolist()
    sims = {"0": {"scale": 1.0, "R": eye, "t": [1.0, 0, 0]}, "1": {"scale": 2.0, "R": eye, "t": [0, 0, 0]}}
    out = _align_per_model(pts, tmp_path / "summary.json", sims, sims["0"])
    assert np.allclose(out[:2], pts[:2] + [1, 0, 0]) and np.allclose(out[2:], 2 * pts[2:])
    (tmp_path / "old.json").write_text(json.dumps({"fused_points": 5}))
    assert _align_per_model(pts, tmp_path / "old.json", sims, sims["0"]) is None  # no per-model record
    assert _align_per_model(pts, tmp_path / "summary.json", {"0": sims["0"]}, sims["0"]) is None  # one model


def test_a_mesh_is_judged_by_samples_of_its_surface_near_the_building(building, tmp_path):
    from swarmscan.evaluation.recon_metrics import mesh_surface_samples

    mesh, box = building
    far = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    far.apply_translation([40.0, 40.0, 0.5])  # a neighbour far off: no samples wasted on it
    path = tmp_path / "model.ply"
    trimesh.util.concatenate([mesh, far]).export(path)
    cfg = ReconEvalConfig(max_samples=20000, mesh_sample_spacing_m=0.02)
    pts = mesh_surface_samples(path, box, cfg)
    assert abs(len(pts) - mesh.area / 0.02 ** 2) < 0.01 * len(pts)
    assert np.all(box.contains(pts, 1e-6))
    m = point_cloud_metrics(pts, mesh, cfg, box)
    assert m["accuracy_median_m"] < 1e-6 and m["completeness_5cm"] > 0.95


def test_faces_buried_in_another_part_are_not_surface():
    # A pilaster (1 x 0.5 x 5 m) stands on the front wall of a 10 x 6 x 5 m block, as the simulator builds
    # them: two boxes, the wall face running on behind the pilaster. That strip of wall is nobody's surface.
    import trimesh

    from swarmscan.evaluation.recon_metrics import truth_samples

    block = trimesh.creation.box(extents=(10.0, 6.0, 5.0))
    block.apply_translation([5.0, 3.0, 2.5])
    pilaster = trimesh.creation.box(extents=(1.0, 0.5, 5.0))
    pilaster.apply_translation([5.0, -0.25, 2.5])
    mesh = trimesh.util.concatenate([block, pilaster])
    cfg = ReconEvalConfig(max_samples=40000)
    truth = truth_samples(mesh, cfg)
    front_wall = (np.abs(truth.points[:, 1]) < 1e-6) & (truth.normals[:, 1] < -0.9)
    behind = front_wall & (np.abs(truth.points[:, 0] - 5.0) < 0.5)
    assert front_wall.sum() > 1000 and behind.sum() == 0
    exterior = 2 * 10 * 5 + 2 * 6 * 5 + 10 * 6 - 1 * 5 + (2 * 0.5 * 5 + 1 * 5 + 1 * 0.5)  # the pilaster's 3 sides + top
    assert truth.area_m2 == pytest.approx(exterior, rel=0.02)
    # a cloud of the exterior only is complete
    pts = sample_surface(mesh, facade_roof_faces(mesh), 1000000, seed=3)
    keep = ~((np.abs(pts[:, 1]) < 1e-6) & (np.abs(pts[:, 0] - 5.0) < 0.5))
    m = point_cloud_metrics(pts[keep], mesh, cfg, Box3([0, -0.5, 0], [10, 6, 5]))
    assert m["completeness_5cm"] > 0.97


def _rot_z_x(deg_z: float, deg_x: float) -> np.ndarray:
    a, b = np.radians(deg_z), np.radians(deg_x)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return Rz @ Rx


def test_icp_refinement_lays_a_misplaced_cloud_back_on_the_surface(building):
    from swarmscan.evaluation.registration import icp_to_mesh
    from swarmscan.geometry import Sim3

    mesh, box = building
    rng = np.random.default_rng(1)
    truth_pts = sample_surface(mesh, facade_roof_faces(mesh), 400000, seed=5)  # ~2.3 cm apart
    noisy = truth_pts + rng.normal(0, 0.004, truth_pts.shape)
    strays = rng.uniform([0, -1, 0], [10, 0, 5], (8000, 3))  # 2 % floating in front of the building
    off = Sim3(1.004, _rot_z_x(0.3, 0.2), np.array([0.06, -0.04, 0.03]))
    cloud = off.apply(np.vstack([noisy, strays]))
    cfg = ReconEvalConfig(max_samples=20000)
    placed = point_cloud_metrics(np.vstack([noisy, strays]), mesh, cfg, box)  # the best one can do
    before = point_cloud_metrics(cloud, mesh, cfg, box)
    T, info = icp_to_mesh(cloud, mesh)
    after = point_cloud_metrics(T.apply(cloud), mesh, cfg, box)
    assert "stopped" not in info and len(info["rounds"]) == 3
    assert before["completeness_2cm"] < 0.5 and before["accuracy_median_m"] > 0.02
    assert after["completeness_2cm"] > placed["completeness_2cm"] - 0.01 and after["accuracy_median_m"] < 0.005
    recovered = T.after(off)  # should be the identity
    assert recovered.rotation_deg() < 0.02 and abs(recovered.scale - 1) < 5e-4
    assert np.abs(recovered.apply(truth_pts) - truth_pts).max() < 0.01


def test_icp_refinement_refuses_a_cloud_nowhere_near_the_truth(building):
    from swarmscan.evaluation.registration import icp_to_mesh

    mesh, _ = building
    far = sample_surface(mesh, facade_roof_faces(mesh), 5000, seed=2) + np.array([0.0, 0.0, 30.0])
    T, info = icp_to_mesh(far, mesh)
    assert "stopped" in info
    assert np.allclose(T.apply(far), far)
