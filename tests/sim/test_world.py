"""World construction: config round trip, features, bounds, the true mesh, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.sim.world import World, WorldConfig, build_world


def test_config_round_trip_and_validation():
    cfg = WorldConfig(size_m=(20, 10, 9), seed=4, wing_size_m=(6, 5, 9))
    d = cfg.to_dict()
    assert WorldConfig.from_dict(d) == cfg
    assert WorldConfig.from_dict({"size_m": "12x8x6"}).size_m == (12.0, 8.0, 6.0)
    with pytest.raises(ConfigError, match="unknown world option"):
        WorldConfig.from_dict({"size": [1, 2, 3]})
    with pytest.raises(ConfigError):
        WorldConfig(size_m=(12, -1, 6))
    with pytest.raises(ConfigError):
        WorldConfig(wing_size_m=(20, 4, 6))  # longer than the building
    with pytest.raises(ConfigError):
        WorldConfig(window_width_m=3.0, window_spacing_m=2.0)


def test_target_ids_must_be_in_the_markers_dictionary():
    plate = {"id": 60, "center_m": [3.0, -0.02, 1.5], "facing": "-y", "size_m": 0.6}
    with pytest.raises(ConfigError, match="DICT_4X4_250"):
        WorldConfig(targets=[plate])  # DICT_4X4_50 holds ids 0-49
    cfg = WorldConfig(targets=[plate], target_dictionary="DICT_4X4_250")
    assert build_world(cfg).target_survey().dictionary == "DICT_4X4_250"
    with pytest.raises(ConfigError, match="not an OpenCV ArUco dictionary"):
        WorldConfig(target_dictionary="DICT_NOPE")


def test_building_box_includes_protrusions_and_parapet():
    plain = build_world(WorldConfig(pilasters=False, balconies=False, parapet_height_m=0, roof_units=0,
                                    neighbours=False))
    assert np.allclose(plain.building_box.min, [0, 0, 0]) and np.allclose(plain.building_box.max, [12, 8, 6])
    full = build_world(WorldConfig(balcony_depth_m=1.0, parapet_height_m=0.6))
    assert full.building_box.min[1] == pytest.approx(-1.0)  # balconies stand out of the front
    assert full.building_box.max[2] >= 6.6  # parapet (and roof units) above the roof
    names = {p.name.split("/")[0].rstrip("0123456789_") for p in full.building_parts()}
    assert {"building", "parapet", "roof_unit"} <= names
    assert any(n.startswith("pilaster") for n in names) and any(n.startswith("balcony") for n in names)


def test_true_mesh_is_the_building_only_and_exports(tmp_path):
    w = build_world(WorldConfig(seed=1))
    m = w.true_mesh()
    assert np.allclose(m.bounds[0], w.building_box.min) and np.allclose(m.bounds[1], w.building_box.max)
    assert len(m.faces) > 12
    path = w.export_true_mesh(tmp_path / "true.ply")
    import trimesh

    back = trimesh.load(path, process=False)
    assert len(back.faces) == len(m.faces)
    # Neighbours and ground are in the scene but not in the true mesh.
    V, F, UV, N, pid = w.scene_arrays()
    assert V[:, 0].min() < w.building_box.min[0] - 5 and len(F) > len(m.faces)


def test_l_shape_wing_and_neighbour_clearance():
    cfg = WorldConfig(size_m=(20, 10, 9), wing_size_m=(6, 8, 9), neighbour_count=4, neighbour_clearance_m=10, seed=2)
    w = build_world(cfg)
    assert w.building_box.max[1] >= 18.0
    tm = w.true_mesh()
    # A point on the wing's back wall (y = 18) is on the true mesh.
    import trimesh

    closest, dist, _ = trimesh.proximity.closest_point(tm, np.array([[17.0, 18.0, 4.0]]))
    assert dist[0] < 1e-6
    neighbour_parts = [p for p in w.parts if p.name.startswith("neighbour")]
    assert neighbour_parts
    for p in neighbour_parts:
        d = w.building_box.distance(p.vertices)
        assert d.min() >= cfg.neighbour_clearance_m - 1e-9


def test_same_seed_same_world_other_seed_other_world():
    a, b = build_world(WorldConfig(seed=5)), build_world(WorldConfig(seed=5))
    c = build_world(WorldConfig(seed=6))
    assert isinstance(a, World)
    assert len(a.parts) == len(b.parts)
    assert all(np.array_equal(p.vertices, q.vertices) for p, q in zip(a.parts, b.parts, strict=True))
    assert a.texture_specs == b.texture_specs
    va = np.concatenate([p.vertices for p in a.parts])
    vc = np.concatenate([p.vertices for p in c.parts])
    assert va.shape != vc.shape or not np.allclose(va, vc)


def test_uvs_cover_unique_textures_and_normals_point_out():
    w = build_world(WorldConfig())
    centre = w.building_box.center
    for p in w.parts:
        spec = w.texture_specs[p.texture]
        if not spec.tiled:
            assert p.uv.min() >= 0 and p.uv.max() <= 1
        n = p.normals[0]
        assert np.isclose(np.linalg.norm(n), 1.0)
        # Triangle winding agrees with the stored normal (counter-clockwise seen from outside).
        a, b, c = p.vertices[p.faces[0]]
        assert np.dot(np.cross(b - a, c - a), n) > 0
        if p.name.startswith("building/") and not p.name.endswith("+z"):
            assert np.dot(p.vertices.mean(axis=0) - centre, n) > 0


def test_l_shape_joins_without_gaps():
    import trimesh

    # Same height: the parapet runs round the L, no hole where the wing meets the main box's corner.
    w = build_world(WorldConfig(size_m=(20, 10, 9), wing_size_m=(7, 9, 9), neighbours=False))
    pt, ph = w.config.parapet_thickness_m, w.config.parapet_height_m
    corner = np.array([20 - pt / 2, 10 - pt / 2, 9 + ph / 2])
    solids: dict[str, list] = {}
    for p in w.parts:
        if "parapet" in p.name:
            solids.setdefault(p.name.rsplit("/", 1)[0], []).append(p.vertices)
    boxes = [(np.concatenate(v).min(axis=0), np.concatenate(v).max(axis=0)) for v in solids.values()]
    assert any(np.all(corner > lo) and np.all(corner < hi) for lo, hi in boxes)
    # A taller wing shows its front wall above the main roof.
    tall = build_world(WorldConfig(size_m=(20, 10, 9), wing_size_m=(7, 9, 12), neighbours=False))
    _, dist, _ = trimesh.proximity.closest_point(tall.true_mesh(), np.array([[16.5, 10.0, 11.0]]))
    assert dist[0] < 1e-6
