"""The offline chain on a small rendered run folder: registration, metric scale, accuracy, outputs, resume."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
import trimesh

from swarmscan.evaluation.recon_metrics import evaluate_reconstruction
from swarmscan.recon.pipeline import ReconPaths, reconstruct
from swarmscan.run_folder import RunFolder

pytestmark = pytest.mark.slow

# Stated bound of the test: median distance of the fused dense points to the true mesh. On this fixture
# (640x480, 5 m from the wall, ~1.1 cm pixel footprint) we measure about 1 cm.
MEDIAN_ACCURACY_BOUND_M = 0.03


@pytest.fixture(scope="module")
def metrics(recon_run):
    return evaluate_reconstruction(recon_run["root"])


def test_registers_at_least_95_percent(recon_run, metrics):
    assert metrics["images"] == recon_run["n"]
    assert metrics["registered_fraction"] >= 0.95

    # each kept model got the final adjustment, run to convergence, and it did not make things worse
    mapping = recon_run["summary"]["stages"]["mapping"]["summary"]
    assert len(mapping["final_ba"]) == mapping["num_kept_models"]
    assert all(r["converged"] and r["final_cost"] <= r["initial_cost"] for r in mapping["final_ba"])


def test_metric_scale_within_2_percent_from_priors(metrics):
    cams = metrics["cameras"]
    assert cams["num_compared"] >= 0.95 * metrics["images"]
    assert cams["scale_error"] < 0.02
    # the model is in the mission frame without any alignment to truth: cameras within a few cm
    assert cams["position_mission_frame"]["median_m"] < 0.10


def test_dense_model_accuracy(metrics):
    dense = metrics["dense"]
    assert dense["num_points"] > 20000
    assert dense["accuracy_median_m"] < MEDIAN_ACCURACY_BOUND_M
    assert dense["precision_5cm"] > 0.8
    # the fixture only flies the front and right facades: about a third of facade+roof area
    assert 0.15 < dense["completeness_10cm"] < 0.6


def test_alignment_to_the_truth_and_its_surface_refinement(recon_run):
    from swarmscan.evaluation.recon_metrics import ReconEvalConfig
    from swarmscan.evaluation.registration import IcpConfig

    m = evaluate_reconstruction(recon_run["root"], cfg=ReconEvalConfig(align=True, icp=IcpConfig(max_points=4000)))
    aligned, refined = m["dense_aligned"], m["dense_refined"]
    ref = m["alignment_refinement"]
    assert "stopped" not in ref and ref["moved_median_m"] < 0.05 and ref["rotation_deg"] < 0.5
    # the refinement lays the surface on the truth at least as well as the cameras' fit did
    assert refined["accuracy_median_m"] <= aligned["accuracy_median_m"] + 1e-3
    assert refined["accuracy_median_m"] < MEDIAN_ACCURACY_BOUND_M / 2
    assert refined["completeness_5cm"] >= aligned["completeness_5cm"] - 0.01


def test_outputs_exist_and_load(recon_run):
    paths = ReconPaths(RunFolder(recon_run["root"]))
    mesh = trimesh.load(paths.out.model_ply, process=False)
    assert len(mesh.faces) > 1000
    colors = np.asarray(mesh.visual.vertex_colors)
    assert colors.shape[0] == len(mesh.vertices) and colors[:, :3].std() > 5  # real colours, not one value
    glb = trimesh.load(paths.out.model_glb)
    assert sum(len(g.faces) for g in glb.geometry.values()) == len(mesh.faces)
    for name in ("cameras.txt", "images.txt", "points3D.txt"):
        assert (paths.model_text / name).stat().st_size > 0
    assert (paths.model / "images.bin").exists()
    assert paths.fused.exists()


def test_pose_guided_pairs_are_few_and_connect_everything(recon_run):
    paths = ReconPaths(RunFolder(recon_run["root"]))
    pairs = [line.split() for line in paths.pairs.read_text().splitlines() if line.strip()]
    n = recon_run["n"]
    assert len(pairs) < 0.6 * n * (n - 1) / 2
    assert len({name for p in pairs for name in p}) == n
    matching = recon_run["summary"]["stages"]["matching"]["summary"]
    assert matching["matcher"] == "pose"


def test_resume_skips_everything_and_rerun_from_redoes_only_later_stages(recon_run, tmp_path):
    import shutil

    from conftest import small_config

    # work on a copy so the session's reconstruction stays untouched
    run = tmp_path / "run"
    shutil.copytree(recon_run["root"], run)
    t0 = time.perf_counter()
    s = reconstruct(run, cfg=small_config())
    assert all(v["skipped"] for v in s["stages"].values())
    assert time.perf_counter() - t0 < 10
    for suffix in ("", "-wal"):  # what evaluating the run may do to the frame store's files
        p = run / f"frames.sqlite{suffix}"
        p.touch()
        os.utime(p, (time.time() + 5, time.time() + 5))
    s = reconstruct(run, cfg=small_config())
    assert all(v["skipped"] for v in s["stages"].values())
    before = (run / "sparse" / "0" / "images.bin").stat().st_mtime
    s = reconstruct(run, cfg=small_config(), rerun_from="mesh")
    assert [k for k, v in s["stages"].items() if not v["skipped"]] == ["mesh"]
    assert (run / "sparse" / "0" / "images.bin").stat().st_mtime == before
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["reconstruct"]["registered"] >= 0.95 * recon_run["n"]


def test_plain_folder_without_poses_registers_most_images(photo_folder):
    from conftest import small_config

    cfg = small_config()
    cfg.dense.enabled = False
    s = reconstruct(photo_folder, cfg=cfg)
    assert s["out"].endswith("facade_recon")
    assert s["stages"]["import"]["summary"]["has_poses"] is False
    assert s["stages"]["matching"]["summary"]["matcher"] == "exhaustive"
    assert s["registered"] >= 0.8 * 14


def test_evaluate_and_report_commands(recon_run, capsys):
    from swarmscan.cli.main import main

    root = str(recon_run["root"])
    assert main(["evaluate", root]) == 0
    out = capsys.readouterr().out
    assert "registered images" in out and "Facade coverage" in out
    rec = json.loads((recon_run["root"] / "metrics.json").read_text())["reconstruction"]
    assert rec["registered_fraction"] >= 0.95
    assert rec["coverage"]["front (-y)"]["seen_3"] > 0.9 and rec["coverage"]["back (+y)"]["seen_1"] == 0.0
    assert main(["report", root]) == 0
    page = (recon_run["root"] / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 2
    for heading in ("Key figures", "Facade coverage", "Model preview", "Metrics: reconstruction"):
        assert heading in page
