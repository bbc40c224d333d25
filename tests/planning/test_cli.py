"""CLI contracts of `swarmscan params` and `swarmscan plan`; bad input is one line, exit 2, nothing written."""

import json

import pytest

from swarmscan.cli.main import main


def run(argv: list[str]) -> int:
    """Exit code of the CLI; argparse's own usage errors exit through SystemExit(2)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


PARAMS_CONTRACT = ["params", "--building", "100x50x30", "--drones", "2", "--resource", "1200", "--distance", "10",
                   "--hfov-deg", "90", "--vfov-deg", "60", "--footprint", "paper", "--json"]
PLAN_CONTRACT = ["plan", "--building", "60x40x30", "--drones", "3", "--speed-mps", "1", "--battery-s", "300",
                 "--distance", "5", "--overlap", "0.4", "--gap", "2"]


def test_params_contract_json(capsys):
    assert run(["-q", *PARAMS_CONTRACT]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 0.0 <= out["overlap"] <= 1.0 and round(out["overlap"], 2) == 0.59
    assert out["quality"] == "high"
    assert out["H_m"] == pytest.approx(180 / 21.8)
    assert out["spiral_turns"] == pytest.approx(21.8)
    assert out["footprint_m"] == pytest.approx([28.2843, 20.0], abs=1e-3)
    assert out["footprint_pinhole_m"] == pytest.approx([20.0, 11.547], abs=1e-3)


def test_params_speed_and_battery_alternative_and_inverse(capsys):
    argv = ["-q", "params", "--building", "200x100x50", "--drones", "3", "--speed-mps", "4", "--battery-s", "300",
            "--distance", "5", "--footprint", "paper", "--target-quality", "high", "--json"]
    assert run(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["resource_m"] == 1200 and out["quality"] == "fail"
    inv = out["inverse"]
    assert not inv["feasible"] and inv["fewest_drones"] > 3 and inv["battery_needed_s"] > 300
    assert inv["advice"]


def test_params_table2_prints_all_rows_reproduced(capsys):
    assert run(["-q", "params", "table2"]) == 0
    text = capsys.readouterr().out
    assert "18/18 rows reproduced" in text and text.count(" yes") == 18


@pytest.mark.parametrize("extra", [["--building", "0x50x30"], ["--building", "100x50"], ["--building", "axbxc"],
                                   ["--drones", "0"], ["--distance", "-1"], ["--hfov-deg", "180"],
                                   ["--vfov-deg", "0"], ["--resource", "nan"]])
def test_params_bad_input_is_one_line_exit_2(capsys, extra):
    argv = ["-q", *PARAMS_CONTRACT]
    for i in range(0, len(extra), 2):
        k = argv.index(extra[i])
        argv[k + 1] = extra[i + 1]
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


def test_plan_contract_writes_mission_plans_png_and_flags_the_battery(tmp_path, capsys):
    out = tmp_path / "run"
    code = run(["-q", *PLAN_CONTRACT, "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 2  # 5 minutes at 1 m/s cannot cover this plan; it says so and what would
    assert "battery" in cap.err and "drones" in cap.err
    assert "d0" in cap.out and "images" in cap.out
    mission = json.loads((out / "mission.json").read_text())
    assert mission["version"] == 1 and mission["feasible"] is False
    assert mission["building"] == {"min": [0.0, 0.0, 0.0], "max": [60.0, 40.0, 30.0]}
    assert len(mission["drones"]) == 3 and all(d["waypoints"] for d in mission["drones"])
    assert sorted(p.name for p in out.glob("*.plan")) == ["d0.plan", "d1.plan", "d2.plan"]
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_allow_infeasible_exits_0(tmp_path, capsys):
    assert run(["-q", *PLAN_CONTRACT, "--out", str(tmp_path / "r"), "--allow-infeasible", "--no-plot"]) == 0


def test_plan_split_by_battery_is_feasible(tmp_path, capsys):
    out = tmp_path / "r"
    assert run(["-q", *PLAN_CONTRACT, "--out", str(out), "--split-by-battery", "--no-plot", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["feasible"] and all(d["sorties"] > 1 for d in summary["drones"])
    mission = json.loads((out / "mission.json").read_text())
    assert mission["parameters"]["W_f_m"] > 0 and mission["parameters"]["W_r_m"] > 0
    assert (out / "d0_sortie00.plan").exists()


@pytest.mark.parametrize("key,value", [("--building", "-60x40x30"), ("--drones", "0"), ("--distance", "0"),
                                       ("--overlap", "1"), ("--overlap", "-0.1"), ("--gap", "40"),
                                       ("--speed-mps", "abc"), ("--battery-s", "-5")])
def test_plan_bad_input_writes_nothing(tmp_path, capsys, key, value):
    out = tmp_path / "never"
    argv = ["-q", *PLAN_CONTRACT, "--out", str(out)]
    argv[argv.index(key) + 1] = value
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
    assert not out.exists()


def test_plan_fov_out_of_range_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert run(["-q", *PLAN_CONTRACT, "--hfov-deg", "0", "--out", str(out)]) == 2
    assert not out.exists() and capsys.readouterr().err.count("\n") == 1


def test_params_largest_distance_for_a_resolution(capsys):
    argv = ["-q", "params", "--building", "100x50x30", "--drones", "2", "--resource", "1200", "--distance", "10",
            "--image-width", "640", "--gsd-mm", "20", "--json"]
    assert run(argv) == 0
    out = json.loads(capsys.readouterr().out)
    fx = 320.0  # 640 px over a 90 deg HFOV
    assert out["gsd_mm_per_px"] == pytest.approx(1000 * 10 / fx)
    assert out["max_distance_for_gsd_m"] == pytest.approx(0.020 * fx)
    assert run(["-q", "params", "--building", "100x50x30", "--drones", "2", "--resource", "1200", "--distance", "10",
                "--gsd-mm", "20"]) == 2
