"""TUM I/O and trajectory errors (paper Table 1 statistics)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.errors import InputDataError
from swarmscan.evaluation.trajectory import (
    associate,
    leg_scale_errors,
    read_tum,
    run_trajectory_errors,
    trajectory_errors,
    write_tum,
)
from swarmscan.geometry import Pose, umeyama
from swarmscan.run_folder import RunFolder


def _helix(n=50):
    t = np.linspace(0, 10, n)
    return t, [Pose.from_yaw_pitch([np.cos(a) * 5, np.sin(a) * 5, 0.2 * a], a + np.pi / 2, -0.1) for a in t]


def test_tum_roundtrip(tmp_path):
    t, poses = _helix()
    write_tum(tmp_path / "a.tum", t, poses)
    tr = read_tum(tmp_path / "a.tum")
    assert np.allclose(tr.t_s, t)
    assert np.allclose(tr.positions, [p.t for p in poses], atol=1e-6)
    assert np.allclose(tr.poses[7].R, poses[7].R, atol=1e-6)
    # the format evo reads: 8 numbers a line
    lines = [x for x in (tmp_path / "a.tum").read_text().splitlines() if not x.startswith("#")]
    assert all(len(x.split()) == 8 for x in lines)


def test_bad_tum_is_input_error(tmp_path):
    (tmp_path / "b.tum").write_text("0 1 2 3\n")
    with pytest.raises(InputDataError, match="8 numbers"):
        read_tum(tmp_path / "b.tum")


def test_errors_of_a_known_offset_and_alignment():
    t, gt = _helix()
    off = np.array([0.3, -0.4, 0.0])  # 0.5 m
    est = [Pose(p.R, p.t + off) for p in gt]
    e = trajectory_errors((t, est), (t, gt))
    assert e["n"] == len(t)
    assert e["mae_m"] == pytest.approx(0.5) and e["std_m"] == pytest.approx(0.0, abs=1e-9)
    assert e["max_m"] == pytest.approx(0.5) and e["ate_rmse_m"] == pytest.approx(0.5)
    assert trajectory_errors((t, est), (t, gt), align="se3")["mae_m"] < 1e-6
    # a start offset (the drone placed 0.5 m off the planned start) is removed by origin alignment, drift is not
    drift = [Pose(p.R, p.t + off + [0.01 * k, 0.0, 0.0]) for k, p in enumerate(gt)]
    o = trajectory_errors((t, drift), (t, gt), align="origin")
    assert o["errors_m"][0] == pytest.approx(0.0, abs=1e-9)
    assert o["max_m"] == pytest.approx(0.01 * (len(t) - 1))


def test_sim3_alignment_recovers_scale():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    R = Pose.from_yaw_pitch([0, 0, 0], 0.7, 0.2).R
    dst = 2.5 * src @ R.T + [1, 2, 3]
    s, R_est, t_est = umeyama(src, dst)
    assert s == pytest.approx(2.5) and np.allclose(R_est, R) and np.allclose(t_est, [1, 2, 3])


def test_association_by_time_stamp():
    ia, ib = associate(np.array([0.0, 0.1, 0.2, 5.0]), np.array([0.101, 0.0, 0.199]), max_dt_s=0.01)
    assert list(ia) == [0, 1, 2] and list(ib) == [1, 0, 2]


def test_run_folder_per_drone(tmp_path):
    rf = RunFolder(tmp_path)
    t, gt = _helix()
    for d, off in (("d0", 0.1), ("d1", 0.2)):
        write_tum(rf.trajectory(d, "gt"), t, gt)
        write_tum(rf.trajectory(d, "est"), t, [Pose(p.R, p.t + [off, 0, 0]) for p in gt])
    res = run_trajectory_errors(tmp_path)
    assert sorted(res) == ["d0", "d1"]
    assert res["d0"]["mae_m"] == pytest.approx(0.1) and res["d1"]["mae_m"] == pytest.approx(0.2)


def test_segment_errors_join_the_center_store_with_the_truth(tmp_path):
    from swarmscan.center.store import FrameStore
    from swarmscan.evaluation.trajectory import run_segment_errors
    from swarmscan.geometry import CameraIntrinsics
    from swarmscan.sim.truth_store import TruthStore

    K = CameraIntrinsics.from_fov(8, 6, np.radians(90))
    img = np.zeros((6, 8, 3), np.uint8)
    rf = RunFolder(tmp_path)
    with FrameStore(rf.frames_db) as store:
        for drone, seq, seg, p in [("d0", 0, "front", (0.1, 0, 0)), ("d0", 1, "roof", (0, 0.3, 0)),
                                   ("d0", 2, "roof", (0, 0.5, 0)), ("d0", 3, "back", (0, 0, 0)),
                                   ("d1", 0, "front", (0, 0, 0))]:
            store.add(drone, seq, float(seq), img, Pose(np.eye(3), np.array(p, float)), K, segment=seg)
    ts = TruthStore(rf.truth_db)
    for drone, seq, p in [("d0", 0, (0, 0, 0)), ("d0", 1, (0, 0, 0)), ("d0", 2, (0, 0, 0)), ("d1", 0, (0, 0, 0.2))]:
        ts.add(drone, seq, float(seq), Pose(np.eye(3), np.array(p, float)))  # d0's back frame has no truth
    ts.close()
    res = run_segment_errors(tmp_path)
    assert sorted(res) == ["d0", "d1"] and sorted(res["d0"]) == ["front", "roof"]
    assert res["d0"]["roof"]["mae_m"] == pytest.approx(0.4) and res["d0"]["roof"]["max_m"] == pytest.approx(0.5)
    assert res["d1"]["front"]["mae_m"] == pytest.approx(0.2)
    assert run_segment_errors(tmp_path / "nothing") == {}

def test_leg_scale_errors_find_a_map_too_large_on_rows_and_climbs_but_not_its_jumps():
    """A snake flown at 1 m/s (two 10 m rows joined by a 4 m climb) estimated by a map 2 % too large about the
    start, with one 0.2 m correction mid-row: every leg says +2 %, the correction is left out and counted."""
    t = np.arange(0.0, 24.01, 0.1)
    p = np.zeros((len(t), 3))
    p[:, 0] = np.clip(t, 0, 10) - np.clip(t - 14, 0, 10)
    p[:, 2] = 2.0 + np.clip(t - 10, 0, 4)
    start = p[0]
    est = start + 1.02 * (p - start)
    est[t >= 5.0] += [0.2, 0.0, 0.0]
    legs = leg_scale_errors(t, est, p)
    assert [(g.kind, g.axis) for g in legs] == [("level", 0), ("climb", 2), ("level", 0)]
    assert [round(g.true_m, 1) for g in legs] == [10.0, 4.0, -10.0]
    assert all(abs(g.scale_error - 0.02) < 5e-4 for g in legs)  # the jump's own step counts as true motion
    assert [g.n_jumps for g in legs] == [1, 0, 0]
    assert leg_scale_errors(t[:1], est[:1], p[:1]) == []
    with pytest.raises(InputDataError):
        leg_scale_errors(t, est[:, :2], p)
