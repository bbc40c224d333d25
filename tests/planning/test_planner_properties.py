"""Property tests of the planner on random buildings and fleets (hypothesis).

Coverage and overlap are checked by projecting facade points into every capture camera with the
geometry module's camera model, i.e. independently of how the planner spaced its capture points.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3, Pose
from swarmscan.planning.planner import PlanRequest, plan_mission

SETTINGS = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def requests(draw, split=False):
    size = (draw(st.floats(15, 120)), draw(st.floats(8, 60)), draw(st.floats(4, 40)))
    n = draw(st.integers(1, 5))
    D = draw(st.floats(2, 12))
    overlap = draw(st.floats(0.0, 0.7))
    hfov = draw(st.floats(50, 110))
    vfov = draw(st.floats(35, 80))
    a = 2 * D * math.tan(math.radians(hfov) / 2)
    limit = min((1 - overlap) * a, size[0] / (2 * n))
    gap = draw(st.floats(0.05, 0.95)) * limit
    resource = draw(st.floats(200, 3000)) if split else 1e6
    origin = (draw(st.floats(-50, 50)), draw(st.floats(-50, 50)), draw(st.floats(0, 10)))
    return PlanRequest(Box3.from_size(size, origin), n, speed_mps=draw(st.floats(0.5, 8)), distance_m=D,
                       overlap=overlap, resource_m=resource, gap_m=gap, hfov_deg=hfov, vfov_deg=vfov,
                       split_by_battery=split)


def _captures(mission, segment, bridges: bool = False):
    """Capture waypoints of a segment (the bridge captures over the roof edges only when asked)."""
    return [w for d in mission.drones for w in d.waypoints
            if w.capture and w.segment == segment and (bridges or not w.bridge)]


def _visible(camera, wp, points):
    """Mask (N,) of world points (N, 3) inside the image of the capture ``wp`` (pixel-edge tolerance)."""
    T = Pose.from_yaw_pitch(wp.position, math.radians(wp.yaw_deg), math.radians(wp.pitch_deg))
    uv, z = camera.project(T.inverse().apply(points))
    tol = 1e-6 * camera.width
    return (z > 0) & (uv[:, 0] >= -0.5 - tol) & (uv[:, 0] <= camera.width - 0.5 + tol) \
        & (uv[:, 1] >= -0.5 - tol) & (uv[:, 1] <= camera.height - 0.5 + tol)


def _plan(req):
    try:
        return plan_mission(req)
    except ConfigError:
        assume(False)


@SETTINGS
@given(requests())
def test_subareas_are_disjoint_with_gap_and_cover_the_building(req):
    m = _plan(req)
    subs = [d.subarea for d in m.drones]
    assert subs[0].min[0] == req.building.min[0] and subs[-1].max[0] == req.building.max[0]
    for s, t in itertools.pairwise(subs):
        assert t.min[0] - s.max[0] >= req.gap_m - 1e-9
    widths = [s.size[0] for s in subs]
    assert max(widths) - min(widths) < 1e-6


@SETTINGS
@given(requests())
def test_facade_waypoints_keep_distance_d_and_rows_are_h_apart(req):
    m = _plan(req)
    b, D = req.building, req.distance_m
    for d in m.drones:
        for w in d.waypoints:
            if w.segment == "front":
                assert abs(w.position[1] - (b.min[1] - D)) < 1e-9
                assert abs(w.yaw_deg - 90.0) < 1e-9 and w.pitch_deg == 0.0
            elif w.segment == "back":
                assert abs(w.position[1] - (b.max[1] + D)) < 1e-9
                assert abs(w.yaw_deg + 90.0) < 1e-9 and w.pitch_deg == 0.0
            elif w.segment == "roof" and w.capture and not w.bridge:
                assert abs(w.position[2] - (b.max[2] + D)) < 1e-9 and w.pitch_deg == req.roof_pitch_deg
            elif w.segment == "left" and w.capture and not w.bridge:  # side rows: D beyond the x ends, facing in
                assert abs(w.position[0] - (b.min[0] - D)) < 1e-9
                assert abs(w.yaw_deg) < 1e-9 and w.pitch_deg == 0.0
            elif w.segment == "right" and w.capture and not w.bridge:
                assert abs(w.position[0] - (b.max[0] + D)) < 1e-9
                assert abs(w.yaw_deg - 180.0) < 1e-9 and w.pitch_deg == 0.0
        sides = {w.segment for w in d.waypoints} & {"left", "right"}
        k = m.drones.index(d)
        assert sides == {s for s, mine in (("left", k == 0), ("right", k == len(m.drones) - 1)) if mine}
        front_zs = np.unique(np.round([w.position[2] for w in d.waypoints if w.capture and w.segment == "front"], 9))
        for side in sorted(sides):  # the same rows as on the front, captures along y as along x on the front
            caps = [w for w in d.waypoints if w.capture and w.segment == side and not w.bridge]
            assert np.array_equal(np.unique(np.round([w.position[2] for w in caps], 9)), front_zs)
            ys = np.unique(np.round([w.position[1] for w in caps], 9))
            assert abs(ys[0] - b.min[1]) < 1e-6 and abs(ys[-1] - b.max[1]) < 1e-6
            assert np.diff(ys).max(initial=0.0) <= (1 - m.parameters.overlap_horizontal) * m.parameters.footprint_m[0] \
                + 1e-6
        for side in ("front", "back"):
            zs = np.unique(np.round([w.position[2] for w in d.waypoints if w.capture and w.segment == side], 9))
            steps = np.diff(zs)
            H = m.parameters.H_m
            assert abs(zs[-1] - b.max[2]) < 1e-6
            if len(steps):
                assert np.allclose(steps, H, atol=1e-6)
                assert H <= (1 - req.overlap) * m.parameters.footprint_m[1] + 1e-9
    # the whole path keeps at least D from the building
    assert m.deconfliction["min_distance_to_building_m"] >= D - 1e-6


@SETTINGS
@given(requests())
def test_captures_cover_facades_and_roof_at_target_overlap(req):
    m = _plan(req)
    cam, b = m.camera, req.building
    xs = np.linspace(b.min[0], b.max[0], 23)
    for side, y in (("front", b.min[1]), ("back", b.max[1])):
        zs = np.linspace(b.min[2], b.max[2], 11)
        pts = np.array([[x, y, z] for x in xs for z in zs])
        caps = _captures(m, side)
        seen = np.zeros(len(pts), bool)
        for w in caps:
            seen |= _visible(cam, w, pts)
        assert seen.all(), f"{(~seen).sum()} points of the {side} facade are seen by no image"
        _check_neighbour_overlap(cam, caps, y, req)
    ys = np.linspace(b.min[1], b.max[1], 11)
    for side, x in (("left", b.min[0]), ("right", b.max[0])):
        zs = np.linspace(b.min[2], b.max[2], 11)
        pts = np.array([[x, y, z] for y in np.linspace(b.min[1], b.max[1], 17) for z in zs])
        caps = _captures(m, side)
        seen = np.zeros(len(pts), bool)
        for w in caps:
            seen |= _visible(cam, w, pts)
        assert seen.all(), f"{(~seen).sum()} points of the {side} side facade are seen by no image"
        _check_neighbour_overlap(cam, caps, x, req, along=1)
    roof = np.array([[x, y, b.max[2]] for x in xs for y in ys])
    seen = np.zeros(len(roof), bool)
    for w in _captures(m, "roof"):
        seen |= _visible(cam, w, roof)
    assert seen.all(), f"{(~seen).sum()} roof points are seen by no image"


def _check_neighbour_overlap(cam, caps, wall, req, along=0):
    """Each image shares >= the target fraction of its footprint with its next neighbours along the row and up.

    ``along``: world axis of the rows (0: x on the front and back; 1: y on the side facades); the wall is the
    plane where the other horizontal axis equals ``wall``."""
    pos = np.array([w.position for w in caps])
    normal = 1 - along
    grid = np.array([[u, v] for u in np.linspace(0, cam.width - 1, 21) for v in np.linspace(0, cam.height - 1, 21)])
    for w in caps:
        T = Pose.from_yaw_pitch(w.position, math.radians(w.yaw_deg), math.radians(w.pitch_deg))
        depth = abs(w.position[normal] - wall)
        on_wall = T.apply(cam.unproject(grid, depth))
        same_row = np.where((np.abs(pos[:, 2] - w.position[2]) < 1e-6) & (pos[:, along] > w.position[along] + 1e-9))[0]
        above = np.where((np.abs(pos[:, along] - w.position[along]) < 1e-6) & (pos[:, 2] > w.position[2] + 1e-9))[0]
        for group, o in ((same_row, req.overlap if req.overlap_horizontal is None else req.overlap_horizontal),
                         (above, req.overlap)):
            if len(group) == 0:
                continue
            j = group[np.argmin(np.linalg.norm(pos[group] - w.position, axis=1))]
            frac = _visible(cam, caps[j], on_wall).mean()
            # the 21-sample grid quantises the fraction by 1/20 per axis
            assert frac >= o - 0.06, f"overlap {frac:.2f} < {o:.2f}"


@SETTINGS
@given(requests())
def test_planned_separation_never_below_the_limit(req):
    m = _plan(req)
    limit = m.parameters.min_separation_m
    assert m.deconfliction["min_separation_m"] >= limit - 1e-6 or len(m.drones) == 1
    # independent check by sampling every drone's position on a common clock
    if len(m.drones) > 1:
        t_end = max(d.waypoints[-1].t for d in m.drones)
        t = np.linspace(0.0, t_end, 2000)
        P = np.stack([np.stack([np.interp(t, d.times_s, d.positions[:, k]) for k in range(3)], 1) for d in m.drones])
        for i, j in itertools.combinations(range(len(m.drones)), 2):
            sampled = np.linalg.norm(P[i] - P[j], axis=1).min()
            assert sampled >= limit - 1e-6
            assert sampled >= m.deconfliction["min_separation_m"] - 1e-6


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(requests(split=True))
def test_battery_split_sorties_fit_and_capture_the_same_points(req):
    from swarmscan.errors import InfeasiblePlanError

    try:
        m = plan_mission(req)
    except (ConfigError, InfeasiblePlanError):
        assume(False)
    whole = plan_mission(PlanRequest(**{**req.__dict__, "split_by_battery": False, "resource_m": 1e6}))
    budget = (1 - req.reserve_fraction) * req.resource_m
    assert m.feasible
    for d, dw in zip(m.drones, whole.drones, strict=True):
        assert max(d.sortie_lengths_m) <= budget + 1e-6
        for s in range(d.n_sorties):
            wps = [w for w in d.waypoints if w.sortie == s]
            assert np.allclose(wps[0].position, d.base) and np.allclose(wps[-1].position, d.base)
            seg_len = np.sum(np.linalg.norm(np.diff([w.position for w in wps], axis=0), axis=1))
            assert seg_len == np.float64(d.sortie_lengths_m[s]) or abs(seg_len - d.sortie_lengths_m[s]) < 1e-6
        key = sorted((w.segment, *np.round(w.position, 6)) for w in d.waypoints if w.capture)
        key_whole = sorted((w.segment, *np.round(w.position, 6)) for w in dw.waypoints if w.capture and
                           (not w.bridge or d.n_sorties == 1))  # battery sorties fly no bridges
        assert set(key) == set(key_whole)


def test_paper_footprint_leaves_gaps_for_a_real_camera():
    """DESIGN.md §5 fact 1: rows spaced by the paper's footprint do not cover the wall for a pinhole camera."""
    seen_share = {}
    for model in ("pinhole", "paper"):
        m = plan_mission(PlanRequest(Box3.from_size((40, 20, 20)), 2, 1.0, 10.0, overlap=0.0, resource_m=1e6,
                                     gap_m=1.0, footprint_model=model))
        pts = np.array([[x, 0.0, z] for x in np.linspace(0, 40, 41) for z in np.linspace(0, 20, 21)])
        seen = np.zeros(len(pts), bool)
        for w in _captures(m, "front"):
            seen |= _visible(m.camera, w, pts)
        seen_share[model] = seen.mean()
    assert seen_share["pinhole"] == 1.0
    assert seen_share["paper"] < 0.9


def test_oblique_roof_camera_still_covers_the_roof():
    import pytest

    for R in (-90.0, -60.0, -45.0):
        m = plan_mission(PlanRequest(Box3.from_size((40, 25, 20)), 2, 1.0, 8.0, overlap=0.3, resource_m=1e6,
                                     gap_m=1.0, roof_pitch_deg=R))
        roof = np.array([[x, y, 20.0] for x in np.linspace(0, 40, 41) for y in np.linspace(0, 25, 26)])
        seen = np.zeros(len(roof), bool)
        for w in _captures(m, "roof"):
            assert w.pitch_deg == R
            seen |= _visible(m.camera, w, roof)
        assert seen.all(), f"R = {R}: {(~seen).sum()} roof points unseen"
        assert m.deconfliction["min_distance_to_building_m"] == pytest.approx(8.0)


def test_bridge_captures_turn_the_view_over_both_roof_edges():
    b = Box3.from_size((30.0, 20.0, 15.0))
    D = 5.0
    m = plan_mission(PlanRequest(b, 2, 1.0, D, overlap=0.4, resource_m=1e6, gap_m=2.0))
    for d in m.drones:
        br = [w for w in d.waypoints if w.bridge and w.segment == "roof"]  # the side facades' corner views apart
        assert [w.pitch_deg for w in br] == [-30.0, -60.0, -60.0, -30.0]
        assert all(w.capture and w.segment == "roof" and abs(w.position[2] - (b.max[2] + D)) < 1e-9 for w in br)
        assert [w.yaw_deg for w in br] == [90.0, 90.0, -90.0, -90.0]  # towards the front, then the back facade
        assert br[0].position[1] == pytest.approx(b.min[1] - D) and br[-1].position[1] == pytest.approx(b.max[1] + D)
        order = [w.segment for w in d.waypoints]
        i_roof = [i for i, w in enumerate(d.waypoints) if w.segment == "roof" and w.capture and not w.bridge]
        i_br = [d.waypoints.index(w) for w in br]
        assert i_br[1] < i_roof[0] and i_br[2] > i_roof[-1] and order.index("back") > i_br[3]
    none = plan_mission(PlanRequest(b, 2, 1.0, D, overlap=0.4, resource_m=1e6, gap_m=2.0, bridge_captures=False))
    assert not any(w.bridge and w.segment == "roof" for d in none.drones for w in d.waypoints)


def test_scale_climb_rises_and_returns_before_the_first_row_without_captures():
    b = Box3.from_size((30.0, 20.0, 15.0))
    plain = plan_mission(PlanRequest(b, 2, 1.0, 5.0, overlap=0.4, resource_m=1e6, gap_m=2.0))
    climb = plan_mission(PlanRequest(b, 2, 1.0, 5.0, overlap=0.4, resource_m=1e6, gap_m=2.0, scale_climb_m=6.0))
    assert climb.parameters.scale_climb_m == 6.0 and plain.parameters.scale_climb_m == 0.0
    for dp, dc in zip(plain.drones, climb.drones, strict=True):
        first = next(w for w in dc.waypoints if w.capture)
        before = dc.waypoints[:dc.waypoints.index(first)]
        top = before[-1]
        assert top.segment == "deploy" and not top.capture and top.pitch_deg == first.pitch_deg
        assert np.allclose(top.position, first.position + [0.0, 0.0, 6.0])  # straight up above the row's start
        assert [w.position.tolist() for w in dc.waypoints if w.capture] == \
            [w.position.tolist() for w in dp.waypoints if w.capture]  # the same captures, nothing else changed
        assert dc.path_length_m == pytest.approx(dp.path_length_m + 12.0)
    assert climb.deconfliction["min_separation_m"] == pytest.approx(plain.deconfliction["min_separation_m"])
    with pytest.raises(ConfigError, match="scale climb"):
        plan_mission(PlanRequest(b, 2, 1.0, 5.0, resource_m=1e6, scale_climb_m=-1.0))
