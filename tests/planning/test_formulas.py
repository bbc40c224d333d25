"""The formulas against the paper's own numbers (section 4.1, Table 2) and the two footprint models."""

import math

import pytest

from swarmscan.errors import ConfigError, InfeasiblePlanError
from swarmscan.planning import formulas as fm
from swarmscan.planning.table2 import PAPER_TABLE2, round_half_up, row_matches, table2_estimate

TELLO_RESOURCE_M = 13 * 60 * 8  # 13 min at 8 m/s


def test_tello_resource_is_6240_m():
    assert fm.trajectory_resource_m(8.0, 13 * 60) == pytest.approx(6240.0)
    assert TELLO_RESOURCE_M == 6240


def test_tello_single_drone_makes_six_turns():
    n = fm.max_turns_single(6240, 300, 200, 50)
    assert math.floor(n) == 6


def test_tello_four_drones_make_almost_80_turns():
    n = fm.max_turns_multi(6240, 300, 200, 50, 4)
    assert 78 < n < 80


def test_formula3_at_formula5_budget_uses_exactly_the_resource():
    x, y, z, n_drones, R = 300.0, 200.0, 50.0, 4, 6240.0
    turns = fm.max_turns_multi(R, x, y, z, n_drones)
    x_sub = fm.subarea_width_m(x, n_drones)
    # any split of 2N + M = turns gives the same length (formula 5 is formula 3 solved for 2N + M)
    for N in (10.0, 20.0, 30.0):
        M = turns - 2 * N
        assert fm.trajectory_length_formula_m(N, M, x_sub, z, y) == pytest.approx(R)


def test_paper_footprint_gives_h_12_m_at_40_percent():
    a, b = fm.footprint_paper_m(10.0, math.pi / 2, math.pi / 3)
    assert b == pytest.approx(20.0)
    assert a == pytest.approx(20.0 * math.sqrt(2))
    assert fm.row_step_m(b, 0.4) == pytest.approx(12.0)


def test_pinhole_footprint_differs_from_paper_and_matches_intrinsics():
    from swarmscan.geometry import CameraIntrinsics

    a, b = fm.footprint_pinhole_m(10.0, math.pi / 2, math.pi / 3)
    assert a == pytest.approx(20.0) and b == pytest.approx(11.547, abs=1e-3)
    cam = CameraIntrinsics.from_fov(640, 480, math.pi / 2, math.pi / 3)
    assert cam.footprint_m(10.0) == pytest.approx((a, b))
    # the paper's H = 12 m would leave a gap between rows of a real camera
    assert fm.overlap_for_step(12.0, b) == 0.0


def test_paper_footprint_has_no_solution_for_wide_fovs():
    with pytest.raises(ConfigError, match="no solution"):
        fm.footprint_paper_m(10.0, math.radians(120), math.radians(90))


def _row_id(r) -> str:
    return f"{r.x_m:g}x{r.y_m:g}x{r.z_m:g}-n{r.n_drones}-R{r.resource_m:g}-D{r.distance_m:g}"


@pytest.mark.parametrize("row", PAPER_TABLE2, ids=_row_id)
def test_every_row_of_table2(row):
    est = table2_estimate(row.x_m, row.y_m, row.z_m, row.n_drones, row.resource_m, row.distance_m)
    assert round_half_up(est.overlap) == pytest.approx(row.overlap)
    assert est.quality == row.quality
    assert row_matches(row, est)


def test_table2_has_18_rows():
    assert len(PAPER_TABLE2) == 18


def test_table2_convention_equals_params_with_paper_footprint_at_90x60():
    # the paper's "FOV factor ~ 1" is exactly 90 x 60 degrees with its own footprint model
    req = fm.ParamsRequest((100, 50, 30), 2, 1200, 10, math.radians(90), math.radians(60), "paper")
    out = fm.estimate(req)
    assert round(out["overlap"], 2) == 0.59 and out["quality"] == "high"
    assert out["spiral_turns"] == pytest.approx(21.8)


@pytest.mark.parametrize("overlap,quality", [(0.0, "fail"), (0.01, "low"), (0.399, "low"), (0.4, "average"),
                                             (0.499, "average"), (0.5, "high"), (0.9, "high")])
def test_quality_levels(overlap, quality):
    assert fm.quality_for_overlap(overlap) == quality


def test_inverse_fewest_drones_reaches_target_and_one_fewer_does_not():
    size, R, b, target = (100, 50, 30), 1200.0, 20.0, 0.7
    n = fm.fewest_drones_for_overlap(size, R, b, target)
    ok = table2_estimate(*size, n, R, 10.0).overlap
    worse = table2_estimate(*size, n - 1, R, 10.0).overlap
    assert ok >= target > worse


def test_inverse_resource_needed_gives_exactly_the_target():
    size, n, b = (200, 100, 50), 3, 20.0
    R = fm.resource_needed_m(size, n, b, 0.5)
    assert table2_estimate(*size, n, R, 10.0).overlap == pytest.approx(0.5)
    assert fm.battery_needed_s(size, n, b, 0.5, 4.0) == pytest.approx(R / 4.0)


def test_inverse_min_distance_gives_exactly_the_target():
    req = fm.ParamsRequest((100, 50, 30), 2, 1200, 5, math.radians(90), math.radians(60), "paper")
    d = fm.min_distance_for_overlap(req, 0.5)
    req2 = fm.ParamsRequest((100, 50, 30), 2, 1200, d, math.radians(90), math.radians(60), "paper")
    assert fm.estimate(req2)["overlap"] == pytest.approx(0.5)


def test_infeasible_resource_says_what_would_help():
    with pytest.raises(InfeasiblePlanError, match="more than 200 m"):
        fm.fewest_drones_for_overlap((100, 100, 50), 150.0, 20.0, 0.4)
    req = fm.ParamsRequest((200, 100, 50), 3, 1200, 5, math.radians(90), math.radians(60), "paper")
    tips = fm.feasibility_advice(req, 0.5, speed_mps=4.0)
    assert any("drones" in t for t in tips) and any("D >=" in t for t in tips)
    assert any(" s of battery" in t for t in tips)


def test_largest_distance_for_resolution():
    assert fm.max_distance_for_resolution(0.005, 800.0) == pytest.approx(4.0)


@pytest.mark.parametrize("kwargs", [dict(size_m=(0, 1, 1)), dict(n_drones=0), dict(resource_m=-1),
                                    dict(distance_m=0), dict(hfov_rad=math.pi), dict(vfov_rad=0.0),
                                    dict(footprint_model="fisheye"), dict(gap_m=100.0)])
def test_params_request_rejects_bad_input(kwargs):
    base = dict(size_m=(100, 50, 30), n_drones=2, resource_m=1200, distance_m=10)
    base.update(kwargs)
    with pytest.raises(ConfigError):
        fm.ParamsRequest(**base)


@pytest.mark.parametrize("bad", [-0.1, 1.0, 1.5, float("nan")])
def test_overlap_outside_range_is_rejected(bad):
    with pytest.raises(ConfigError):
        fm.check_overlap(bad)
