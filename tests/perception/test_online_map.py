import numpy as np
import trimesh

from swarmscan.perception.online_map import OnlineMap, OnlineMapConfig


def test_voxel_filter_merges_points_keeps_colours_and_drones(tmp_path):
    m = OnlineMap(OnlineMapConfig(voxel_size_m=0.1))
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.03, 0.04], [1.0, 1.0, 1.0]])
    rgb = np.array([[255, 0, 0], [255, 0, 0], [0, 0, 255]], np.uint8)
    assert m.add_points("d0", pts, rgb) == 2
    assert m.add_points("d1", np.array([[1.02, 1.01, 1.03], [5.0, 5.0, 5.0]])) == 1
    snap = m.points()
    assert len(snap) == 3
    i = int(np.argmin(np.linalg.norm(snap.xyz_world - [0.015, 0.02, 0.025], axis=1)))
    assert np.allclose(snap.xyz_world[i], [0.015, 0.02, 0.025])
    assert tuple(snap.rgb[i]) == (255, 0, 0) and snap.drone_ids[i] == "d0" and snap.n_obs[i] == 2
    j = int(np.argmin(np.linalg.norm(snap.xyz_world - [5, 5, 5], axis=1)))
    assert snap.drone_ids[j] == "d1"
    path = m.save_ply(tmp_path / "online_map.ply")
    cloud = trimesh.load(path)
    assert len(cloud.vertices) == 3
    assert np.allclose(np.sort(cloud.vertices[:, 0]), np.sort(snap.xyz_world[:, 0]), atol=1e-5)
