"""mission.json round trip and contract shape; deconfliction and refusal of unsafe plans."""

import json

import numpy as np
import pytest

from swarmscan.errors import ConfigError, InfeasiblePlanError, InputDataError
from swarmscan.geometry import Box3
from swarmscan.planning import PlanRequest, load_mission, plan_mission, save_mission
from swarmscan.planning.deconfliction import check_plans
from swarmscan.planning.mission import SEGMENTS


def _small(**kw):
    base = dict(building=Box3.from_size((60, 40, 30)), n_drones=3, speed_mps=1.0, distance_m=5.0, overlap=0.4,
                battery_s=300.0, gap_m=2.0)
    base.update(kw)
    return PlanRequest(**base)


def test_mission_json_contract_and_round_trip(tmp_path):
    m = plan_mission(_small())
    path = save_mission(m, tmp_path / "mission.json")
    raw = json.loads(path.read_text())
    assert raw["version"] == 1
    assert raw["building"] == {"min": [0.0, 0.0, 0.0], "max": [60.0, 40.0, 30.0]}
    assert isinstance(raw["parameters"], dict) and raw["parameters"]["D_m"] == 5.0
    assert len(raw["drones"]) == 3
    for d in raw["drones"]:
        assert set(d["subarea"]) == {"min", "max"} and isinstance(d["id"], str)
        for w in d["waypoints"]:
            assert {"t", "position", "yaw_deg", "pitch_deg", "segment", "capture"} <= set(w)
            assert w["segment"] in SEGMENTS and isinstance(w["capture"], bool) and len(w["position"]) == 3
        ts = [w["t"] for w in d["waypoints"]]
        assert ts == sorted(ts)
    segs = {w["segment"] for w in raw["drones"][0]["waypoints"]}
    assert {"takeoff", "front", "roof", "back", "return"} <= segs
    back = load_mission(path)
    assert back.camera == m.camera and back.parameters == m.parameters and back.feasible == m.feasible
    d0, e0 = m.drones[0], back.drones[0]
    assert d0.id == e0.id and np.allclose(d0.subarea.min, e0.subarea.min)
    assert len(d0.waypoints) == len(e0.waypoints)
    assert isinstance(e0.waypoints[3].position, np.ndarray) and e0.waypoints[3].position.shape == (3,)
    assert np.allclose(d0.positions, e0.positions, atol=1e-4)


def test_times_follow_the_speed():
    m = plan_mission(_small(speed_mps=2.0))
    d = m.drones[1]
    dist = np.linalg.norm(np.diff(d.positions, axis=0), axis=1)
    assert np.allclose(np.diff(d.times_s), dist / 2.0)


def test_load_mission_errors(tmp_path):
    with pytest.raises(InputDataError, match="does not exist"):
        load_mission(tmp_path / "nope.json")
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"version": 99}))
    with pytest.raises(InputDataError, match="version"):
        load_mission(p)
    p.write_text("{broken")
    with pytest.raises(InputDataError, match="unreadable"):
        load_mission(p)


def test_infeasible_battery_is_flagged_with_advice():
    m = plan_mission(_small())
    assert not m.feasible
    text = " ".join(m.messages)
    assert "battery too small" in text and "drones" in text and "--split-by-battery" in text


def test_refuses_a_separation_larger_than_the_subarea_pitch():
    with pytest.raises(InfeasiblePlanError, match="deconfliction"):
        plan_mission(_small(min_separation_m=25.0, resource_m=1e5, battery_s=None))


def test_gap_wider_than_images_can_bridge_is_refused():
    with pytest.raises(InfeasiblePlanError, match="gap"):
        plan_mission(_small(gap_m=8.0))


@pytest.mark.parametrize("kw", [dict(n_drones=0), dict(distance_m=0.0), dict(overlap=1.0), dict(gap_m=40.0),
                                dict(hfov_deg=180.0), dict(speed_mps=-1.0), dict(gap_m=0.0),
                                dict(base_m=(10.0, -5.0, 0.0)), dict(reserve_fraction=1.0)])
def test_bad_requests_are_config_errors(kw):
    with pytest.raises(ConfigError):
        plan_mission(_small(**kw))


def test_deconfliction_finds_a_crossing_and_an_intrusion():
    b = Box3.from_size((10, 10, 10))
    t = np.array([0.0, 10.0])
    pa = np.array([[-5.0, -5.0, 5.0], [15.0, -5.0, 5.0]])
    pb = np.array([[15.0, -5.0, 5.0], [-5.0, -5.0, 5.0]])
    air_a = Box3(np.array([-6.0, -7.0, 0.0]), np.array([4.0, 17.0, 17.0]))
    air_b = Box3(np.array([6.0, -7.0, 0.0]), np.array([16.0, 17.0, 17.0]))
    rep = check_plans(["a", "b"], [t, t], [pa, pb], b, [air_a, air_b])
    assert rep.min_separation_m == pytest.approx(0.0, abs=1e-9) and rep.closest_time_s == pytest.approx(5.0)
    assert rep.min_distance_to_building_m == pytest.approx(5.0)
    assert len(rep.intrusions) == 2 and not rep.ok(1.0)


def test_shared_base_plan_is_deconflicted_and_stays_out_of_other_airspaces():
    m = plan_mission(_small(battery_s=450.0, split_by_battery=True, base_m=(30.0, -25.0, 0.0)))
    assert m.feasible and m.deconfliction["intrusions"] == []
    assert m.deconfliction["min_separation_m"] >= m.parameters.min_separation_m
    for d in m.drones:
        assert d.n_sorties > 1 and max(d.sortie_lengths_m) <= 0.9 * 450.0 + 1e-6
        assert any(w.segment == "deploy" for w in d.waypoints)


def test_snake_order_start_corner_and_return():
    m = plan_mission(_small(resource_m=1e5, battery_s=None))
    for d in m.drones:
        w = d.waypoints
        assert np.allclose(w[0].position, [d.subarea.min[0], -5.0, 0.0])  # lower-left corner, D in front
        assert np.allclose(w[-1].position, w[0].position)  # back to the start
        order = [x.segment for x in w]
        first = {s: order.index(s) for s in ("takeoff", "front", "roof", "back", "return")}
        assert first["takeoff"] < first["front"] < first["roof"] < first["back"] < first["return"]
        front_z = [x.position[2] for x in w if x.segment == "front"]
        back_z = [x.position[2] for x in w if x.segment == "back" and x.capture]
        assert front_z == sorted(front_z) and back_z == sorted(back_z, reverse=True)
        roof_y = [x.position[1] for x in w if x.segment == "roof" and x.capture]
        assert roof_y == sorted(roof_y)  # front edge to back edge
        first_row = [x.position[0] for x in w if x.segment == "front" and x.position[2] == front_z[0]]
        assert first_row == sorted(first_row)  # the first row goes right


def test_split_by_battery_keeps_one_sortie_when_it_fits():
    m = plan_mission(_small(resource_m=1e5, battery_s=None, split_by_battery=True))
    assert all(d.n_sorties == 1 for d in m.drones)
    assert any("no sub-sub-areas needed" in s for s in m.messages)
    assert m.request["n_drones"] == 3 and m.request["split_by_battery"] is True


def test_waypoint_pose_faces_the_facade_and_position_at_interpolates():
    m = plan_mission(_small(resource_m=1e5, battery_s=None))
    d = m.drones[0]
    front = next(w for w in d.waypoints if w.segment == "front")
    back = next(w for w in d.waypoints if w.segment == "back")
    roof = next(w for w in d.waypoints if w.segment == "roof" and w.capture and not w.bridge)
    assert np.allclose(front.T_world_cam.R[:, 2], [0, 1, 0], atol=1e-12)  # optical axis towards the front wall
    assert np.allclose(back.T_world_cam.R[:, 2], [0, -1, 0], atol=1e-12)
    assert np.allclose(roof.T_world_cam.R[:, 2], [0, 0, -1], atol=1e-12)  # nadir
    w0, w1 = d.waypoints[1], d.waypoints[2]
    mid = d.position_at(0.5 * (w0.t + w1.t))
    assert np.allclose(mid, 0.5 * (w0.position + w1.position))
    assert np.allclose(d.position_at(-10.0), d.waypoints[0].position)


def test_parameter_aliases_in_object_and_json(tmp_path):
    m = plan_mission(_small(distance_m=6.0, resource_m=1e5, battery_s=None))
    assert m.parameters.distance_m == 6.0 and m.parameters.gap_m == 2.0 and m.parameters.row_step_m == m.parameters.H_m
    raw = json.loads(save_mission(m, tmp_path / "m.json").read_text())["parameters"]
    assert raw["distance_m"] == 6.0 and raw["D_m"] == 6.0 and raw["speed_mps"] == 1.0
    assert load_mission(tmp_path / "m.json").parameters == m.parameters
