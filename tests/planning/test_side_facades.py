"""Side facades (the building's x ends, not in the paper's plan): who flies them, where, and what stays as it was."""

import hashlib
import json
import math

import numpy as np
import pytest

from swarmscan.cli.main import main
from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3, Pose
from swarmscan.planning import PlanRequest, load_mission, plan_mission, save_mission
from swarmscan.planning.deconfliction import check_plans
from swarmscan.planning.mission import SEGMENTS, Mission

B = Box3.from_size((60.0, 40.0, 30.0))


def _req(**kw):
    base = dict(building=B, n_drones=3, speed_mps=1.0, distance_m=5.0, overlap=0.4, battery_s=300.0, gap_m=2.0)
    base.update(kw)
    return PlanRequest(**base)


def _digest(m) -> str:
    h = hashlib.sha256()
    for d in m.drones:
        for w in d.waypoints:
            h.update(f"{w.segment}{w.capture}{w.bridge}{w.sortie}{np.round(w.position, 4).tolist()}"
                     f"{round(w.yaw_deg, 4)}{round(w.pitch_deg, 4)}".encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("kw,digest,length", [
    ({}, "f58402885a130280", 855.371),
    ({"split_by_battery": True}, "68b69a72843dbd05", 2819.155),
    ({"building": Box3.from_size((30, 20, 15), (5, -3, 1)), "n_drones": 1, "speed_mps": 2.0, "distance_m": 4.0,
      "overlap": 0.5, "battery_s": None, "resource_m": 1e6, "gap_m": 1.0, "base_m": (0.0, -20.0, 1.0)},
     "e46b039ca934553a", 952.101),
])
def test_without_side_facades_the_plan_is_the_papers_as_before(kw, digest, length):
    """Digests and lengths recorded from the planner before side facades existed (commit aad20d5)."""
    m = plan_mission(_req(side_facades=False, **kw))
    assert _digest(m) == digest
    assert m.drones[0].path_length_m == pytest.approx(length, abs=1e-3)
    assert not any(w.segment in ("left", "right") for d in m.drones for w in d.waypoints)
    assert all(np.allclose(d.airspace.min[0], d.subarea.min[0]) and np.allclose(d.airspace.max[0], d.subarea.max[0])
               for d in m.drones)
    assert m.parameters.side_facades is False


def test_only_the_outer_drones_fly_the_side_facades_and_the_middle_one_is_unchanged():
    on, off = plan_mission(_req()), plan_mission(_req(side_facades=False))
    segs = [{w.segment for w in d.waypoints} for d in on.drones]
    assert "left" in segs[0] and "right" not in segs[0]
    assert "left" not in segs[1] and "right" not in segs[1]
    assert "right" in segs[2] and "left" not in segs[2]
    assert _digest(Mission(B, on.parameters, on.camera, [on.drones[1]])) == \
        _digest(Mission(B, off.parameters, off.camera, [off.drones[1]]))
    # the side is flown after the back facade, on the way home
    order = [w.segment for w in on.drones[0].waypoints]
    assert order.index("left") > max(i for i, s in enumerate(order) if s == "back")
    assert order[-1] == "return" and "left" not in order[order.index("return"):]


def test_a_single_drone_flies_both_side_facades():
    m = plan_mission(_req(n_drones=1, battery_s=None, resource_m=1e6))
    segs = {w.segment for w in m.drones[0].waypoints}
    assert {"left", "right", "front", "back", "roof"} <= segs
    assert m.deconfliction["min_distance_to_building_m"] == pytest.approx(5.0)


def test_corner_views_turn_in_30_degree_steps_aim_at_the_edges_and_keep_their_distance():
    m = plan_mission(_req())
    D = 5.0
    for d, side, x_wall, side_yaw in ((m.drones[0], "left", 0.0, 0.0), (m.drones[2], "right", 60.0, 180.0)):
        wps = d.waypoints
        corners = [i for i, w in enumerate(wps) if w.segment == side and w.bridge]
        assert len(corners) == 4 and all(wps[i].capture and wps[i].pitch_deg == 0.0 for i in corners)
        for i in corners:
            w = wps[i]
            y_edge = 0.0 if w.position[1] < 20.0 else 40.0
            edge = np.array([x_wall, y_edge])
            assert np.linalg.norm(w.position[:2] - edge) == pytest.approx(D * math.sqrt(1.25))
            T = Pose.from_yaw_pitch(w.position, math.radians(w.yaw_deg), 0.0)
            view = T.R[:, 2][:2]
            to_edge = (edge - w.position[:2]) / np.linalg.norm(edge - w.position[:2])
            assert math.degrees(math.acos(min(1.0, view @ to_edge))) < 5.0  # aimed at the edge
            # a point of each wall 2 m from the edge, at the capture's height, is in the image
            inward = np.sign(20.0 - y_edge)
            along_x = 1.0 if side == "left" else -1.0
            pts = np.array([[x_wall, y_edge + 2.0 * inward, w.position[2]],
                            [x_wall + 2.0 * along_x, y_edge, w.position[2]]])
            uv, z = m.camera.project(T.inverse().apply(pts))
            assert np.all(z > 0) and np.all((uv >= 0) & (uv < [m.camera.width, m.camera.height]))
        # in flight order the view turns by 30 degrees at a time from the front/back facade to the side
        for run in (corners[:2], corners[2:]):
            before = next(w for w in wps[run[0] - 1::-1] if w.capture)  # legs carry the next capture's yaw
            after = next(w for w in wps[run[1] + 1:] if w.capture) if run[1] + 1 < len(wps) and \
                any(w.capture for w in wps[run[1] + 1:]) else None
            if after is None:  # the side is the last part: the way home looks at the front
                after = type(before)(0.0, before.position, 90.0 if before.position[1] < 20 else -90.0, 0.0,
                                     "return", False)
            yaws = [before.yaw_deg] + [wps[i].yaw_deg for i in run] + [after.yaw_deg]
            steps = [abs((b - a + 180.0) % 360.0 - 180.0) for a, b in zip(yaws, yaws[1:], strict=False)]
            assert steps == pytest.approx([30.0, 30.0, 30.0]), yaws
            assert side_yaw in (round(before.yaw_deg) % 360, round(after.yaw_deg) % 360)
    assert m.deconfliction["min_distance_to_building_m"] == pytest.approx(D)
    none = plan_mission(_req(corner_captures=False))
    assert not any(w.bridge and w.segment in ("left", "right") for d in none.drones for w in d.waypoints)


def test_airspaces_grow_outwards_stay_disjoint_and_deconfliction_passes():
    m = plan_mission(_req())
    D, margin = 5.0, 0.5 * m.parameters.min_separation_m
    a = [d.airspace for d in m.drones]
    assert a[0].min[0] == pytest.approx(-D - margin) and a[2].max[0] == pytest.approx(60.0 + D + margin)
    assert a[1].min[0] == m.drones[1].subarea.min[0] and a[1].max[0] == m.drones[1].subarea.max[0]
    for s, t in zip(a, a[1:], strict=False):
        assert t.min[0] - s.max[0] >= 2.0 - 1e-9  # the gap G between neighbours is untouched
    for d in m.drones:
        assert d.airspace.contains(d.positions).all()
    rep = check_plans([d.id for d in m.drones], [d.times_s for d in m.drones], [d.positions for d in m.drones], B, a)
    assert rep.ok(m.parameters.min_separation_m) and rep.min_distance_to_building_m == pytest.approx(D)


def test_mission_json_round_trip_keeps_the_side_segments(tmp_path):
    m = plan_mission(_req())
    path = save_mission(m, tmp_path / "mission.json")
    raw = json.loads(path.read_text())
    segs = {w["segment"] for d in raw["drones"] for w in d["waypoints"]}
    assert {"left", "right"} <= segs <= set(SEGMENTS)
    assert raw["parameters"]["side_facades"] is True and raw["request"]["side_facades"] is True
    back = load_mission(path)
    assert back.parameters == m.parameters
    for d, e in zip(m.drones, back.drones, strict=True):
        assert [w.segment for w in d.waypoints] == [w.segment for w in e.waypoints]
        assert [w.bridge for w in d.waypoints] == [w.bridge for w in e.waypoints]
        assert np.allclose(d.airspace.min, e.airspace.min) and np.allclose(d.positions, e.positions, atol=1e-4)
    # a file from before side facades (no such parameter) reads as a plan without them
    del raw["parameters"]["side_facades"]
    path.write_text(json.dumps(raw))
    assert load_mission(path).parameters.side_facades is False


def test_battery_split_gives_the_side_facades_their_own_sorties():
    m = plan_mission(_req(split_by_battery=True))
    assert m.feasible and m.parameters.W_s_m is not None and m.parameters.W_s_m > 0
    budget = (1 - m.parameters.reserve_fraction) * m.parameters.resource_m
    for k, d in enumerate(m.drones):
        assert max(d.sortie_lengths_m) <= budget + 1e-6
        side_sorties = {w.sortie for w in d.waypoints if w.segment in ("left", "right")}
        assert bool(side_sorties) == (k in (0, 2))
        for s in side_sorties:  # a side sortie scans nothing else
            assert {w.segment for w in d.waypoints if w.sortie == s and w.capture} in ({"left"}, {"right"})
        assert not any(w.bridge for w in d.waypoints)
    whole = plan_mission(_req(battery_s=None, resource_m=1e6))
    for d, dw in zip(m.drones, whole.drones, strict=True):
        for side in ("left", "right"):
            a = {tuple(np.round(w.position, 6)) for w in d.waypoints if w.capture and w.segment == side}
            b = {tuple(np.round(w.position, 6)) for w in dw.waypoints
                 if w.capture and w.segment == side and not w.bridge}
            assert a == b


def test_advice_says_more_drones_do_not_shorten_a_side_facade():
    m = plan_mission(_req())
    assert not m.feasible
    assert "--no-side-facades" in m.messages[-1]


def test_bad_side_facades_value_is_a_clear_error():
    with pytest.raises(ConfigError, match="side_facades must be true or false"):
        plan_mission(_req(side_facades="yes"))


def test_cli_no_side_facades_flag(tmp_path, capsys):
    argv = ["-q", "plan", "--building", "14x10x7", "--drones", "2", "--speed-mps", "1.5", "--battery-s", "300",
            "--distance", "4", "--gap", "1", "--no-plot"]
    assert main([*argv, "--out", str(tmp_path / "on")]) == 0
    assert "side facades: left by d0, right by d1" in capsys.readouterr().out
    assert main([*argv, "--no-side-facades", "--out", str(tmp_path / "off")]) == 0
    on = load_mission(tmp_path / "on" / "mission.json")
    off = load_mission(tmp_path / "off" / "mission.json")
    assert {w.segment for d in on.drones for w in d.waypoints} >= {"left", "right"}
    assert not {w.segment for d in off.drones for w in d.waypoints} & {"left", "right"}
    assert off.request["side_facades"] is False
    assert all(d.path_length_m > e.path_length_m for d, e in zip(on.drones, off.drones, strict=True))
