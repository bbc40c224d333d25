"""The HTML report of a run folder: every trajectory it holds (as flown, smoothed, on the model) is in the error
figure and the key figures, and a broken one does not stop it."""

import logging

import numpy as np
import pytest

from swarmscan.evaluation.report import error_curves, trajectory_figures, write_report
from swarmscan.geometry import Pose
from swarmscan.run_folder import RunFolder, merge_metrics
from swarmscan.trajectory_file import write_tum


def _run_folder(tmp_path, kinds=("est", "smoothed", "photogrammetry")):
    rf = RunFolder(tmp_path / "run").ensure()
    rf.trajectories.mkdir(parents=True, exist_ok=True)
    t = np.arange(0.0, 20.0, 0.5)
    truth = [Pose(np.eye(3), [x, -5.0, 2.0]) for x in t]
    write_tum(rf.trajectory("d0", "gt"), t, truth)
    for k, kind in enumerate(kinds):
        off = 0.3 / (k + 1)
        write_tum(rf.trajectory("d0", kind), t, [Pose(p.R, p.t + [off, 0.0, 0.0]) for p in truth])
    return rf


def test_the_error_figure_and_the_key_figures_show_the_smoothed_trajectories(tmp_path):
    rf = _run_folder(tmp_path)
    merge_metrics(rf.metrics, "trajectory_errors", {"d0": {"mae_m": 0.3, "std_m": 0.0, "max_m": 0.3}})
    merge_metrics(rf.metrics, "smoothing", {"d0": {"mae_m": 0.15, "std_m": 0.0, "max_m": 0.15, "est_mae_m": 0.3}})
    merge_metrics(rf.metrics, "smoothing_with_model", {"d0": {"mae_m": 0.1, "std_m": 0.0, "max_m": 0.1}})
    captions = [c for c, _ in trajectory_figures(rf)]
    assert captions == ["Trajectories, true vs estimated", "Position error of the estimated trajectories"]
    curves = {kind: e["mae_m"] for kind, _, _, e in error_curves(rf, "d0", rf.trajectory("d0", "gt"))}
    assert curves == pytest.approx({"est": 0.3, "smoothed": 0.15, "photogrammetry": 0.1})
    html = write_report(rf.root).read_text(encoding="utf-8")
    assert "d0 MAE ± std, max, smoothed after the flight on the target sightings</td><td>0.150 ± 0.000 m, 0.150 m" \
        in html
    assert "d0 MAE ± std, max, smoothed on the model put on the targets</td><td>0.100 ± 0.000 m, 0.100 m" in html


def test_a_broken_smoothed_trajectory_leaves_the_rest_of_the_report(tmp_path, caplog):
    rf = _run_folder(tmp_path, kinds=("est",))
    rf.trajectory("d0", "smoothed").write_text("not a trajectory\n", encoding="utf-8")
    with caplog.at_level(logging.WARNING):
        assert len(trajectory_figures(rf)) == 2  # the error figure still has the flown trajectory
        assert [kind for kind, *_ in error_curves(rf, "d0", rf.trajectory("d0", "gt"))] == ["est"]
    assert "smoothed trajectory errors of d0 unavailable" in caplog.text
    assert write_report(rf.root).exists()
