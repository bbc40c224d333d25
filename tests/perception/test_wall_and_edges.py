import numpy as np
from conftest import DISTANCE_M

from swarmscan.perception.edges import detect_roof_line, detect_vertical_border
from swarmscan.perception.features import to_gray
from swarmscan.perception.wall_distance import estimate_wall_distance, nearest_surface

BUILDING_X_M = 12.0  # the small scenario's building length (front-left-bottom corner at the origin)
ROOF_Z_M, PARAPET_M = 6.0, 0.6


def _true_central_depth(depth, fraction=0.5):
    """The same definition on the true depth image: median depth of the nearest dense surface ahead."""
    h, w = depth.shape
    win = depth[int(h * (1 - fraction) / 2):int(h * (1 + fraction) / 2), int(w * (1 - fraction) / 2):
                int(w * (1 + fraction) / 2)]
    z = win[np.isfinite(win)]
    near = np.percentile(z, 10)
    return float(np.median(z[z <= 1.35 * near]))


def test_wall_distance_on_the_uneven_facade(snake_sequence, localized):
    """The estimate against the TRUE depths of the very points it selected as the wall ahead.

    The facade has pilasters (0.25 m out) and balconies (1 m out): when a balcony fills enough of the view the
    nearest surface is the balcony (the drone should back off); which surface is picked is tested on synthetic
    points in test_wall_distance.py, the depth accuracy here.
    """
    seq = snake_sequence
    _, estimates, _ = localized
    errs, n_balcony = [], 0
    for k in range(15, len(estimates), 3):
        e = estimates[k]
        wd = estimate_wall_distance(e.visible_points_world, e.T_world_cam, seq.intrinsics)
        assert wd.ok, k
        px = np.round(e.visible_points_px).astype(int)
        # the central window as the estimator sees it: the landmarks projected by the estimated pose
        p_cam = e.T_world_cam.inverse().apply(e.visible_points_world)
        uv, _ = seq.intrinsics.project(p_cam)
        central = (p_cam[:, 2] > 0.1) & (np.abs(uv[:, 0] - seq.intrinsics.cx) <= 160) \
            & (np.abs(uv[:, 1] - seq.intrinsics.cy) <= 120)
        z_est = p_cam[central, 2]
        z_true = seq.depth_true[k][px[central, 1], px[central, 0]]
        chosen = nearest_surface(z_est)
        assert abs(np.median(z_est[chosen]) - wd.distance_m) < 0.02  # same points, up to the window edge
        truth = float(np.median(z_true[chosen]))
        n_balcony += truth < DISTANCE_M - 0.5
        errs.append(abs(wd.distance_m - truth))
    errs = np.array(errs)
    print(f"wall distance error: median {np.median(errs):.3f} m, max {errs.max():.3f} m (D = {DISTANCE_M} m, "
          f"{n_balcony} of {len(errs)} views with a balcony ahead)")
    assert n_balcony >= 2  # the wall really is uneven along this path
    assert np.median(errs) < 0.1 and errs.max() < 0.25


def test_corner_and_roof_line_detected(snake_sequence, localized):
    seq = snake_sequence
    _, estimates, _ = localized
    corners, roofs, false_corners = [], [], 0
    for k, e in enumerate(estimates):
        if not e.is_keyframe or len(e.track_px) == 0:
            continue
        x_true = seq.T_world_cam_true[k].t[0]
        moving_right = (seq.T_world_cam_true[min(k + 1, len(estimates) - 1)].t[0] - x_true) > 0.05
        if not moving_right:
            continue
        gray = to_gray(seq.frames[k].image_rgb)
        wd = estimate_wall_distance(e.visible_points_world, e.T_world_cam, seq.intrinsics)
        d = wd.distance_m if wd.ok else DISTANCE_M
        vb = detect_vertical_border(e.track_px, e.track_inv_depth, e.T_world_cam, seq.intrinsics, d, "right",
                                    gray=gray)
        corner_in_view = BUILDING_X_M - x_true < 0.8 * d  # the corner is well inside the image
        if vb.found and corner_in_view:
            # the corner relative to the camera (the detector's own error) and in the world (plus pose error)
            corners.append((vb.coordinate_m - e.T_world_cam.t[0], BUILDING_X_M - x_true, vb.coordinate_m))
        elif vb.found and BUILDING_X_M - x_true > 1.1 * d:
            false_corners += 1
        rl = detect_roof_line(e.track_px, e.track_inv_depth, e.T_world_cam, seq.intrinsics, d, gray=gray)
        if rl.found and seq.T_world_cam_true[k].t[2] > 4.0:
            roofs.append(rl.coordinate_m)
    corners, roofs = np.array(corners).reshape(-1, 3), np.array(roofs)
    print(f"corner x: {np.round(corners[:, 2], 2)}; roof z: {np.round(roofs, 2)}; false corners: {false_corners}")
    assert len(corners) >= 4
    assert np.all(np.abs(corners[:, 0] - corners[:, 1]) < 0.35)  # relative to the camera
    assert np.all(np.abs(corners[:, 2] - BUILDING_X_M) < 0.8)  # in the world, with the localization error
    assert false_corners == 0
    assert len(roofs) >= 5
    assert np.all((roofs > ROOF_Z_M - 0.4) & (roofs < ROOF_Z_M + PARAPET_M + 0.4))
