"""The trajectory smoother after the flight (perception/smoother.py) and the corrections it reads."""

import json

import numpy as np
import pytest

from swarmscan.errors import ConfigError, InputDataError
from swarmscan.perception.corrections import DroneCorrections, TargetSighting, load_corrections, save_corrections
from swarmscan.perception.smoother import SmootherConfig, smooth_trajectory


def _snake(rows=7, row_m=20.0, step_m=4.5, speed_mps=1.0, rate_hz=5.0):
    """Camera centres of a facade's snake at 5 m from the wall, rows joined by climbs, from 2 m up."""
    d = speed_mps / rate_hz
    pts, z = [], 2.0
    for r in range(rows):
        xs = np.arange(0.0, row_m, d)
        pts += [[x, -5.0, z] for x in (xs if r % 2 == 0 else xs[::-1])]
        pts += [[pts[-1][0], -5.0, z + h] for h in np.arange(d, step_m, d)]
        z += step_m
    p = np.array(pts)
    return np.arange(len(p)) / rate_hz, p


def _rz(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _drifted(p, scale, heading_deg, start_error_m, noise_m, rng):
    """An estimate whose map moves ``scale`` times the truth, turned by ``heading_deg``, from a misplaced start."""
    steps = np.diff(p, axis=0) @ _rz(heading_deg).T * scale
    e = np.vstack([p[:1], p[:1] + np.cumsum(steps, axis=0)]) + start_error_m
    return e + noise_m * rng.standard_normal(e.shape)


def _sightings(t, p, e, frames, rng, std_m=0.03):
    return [TargetSighting(float(t[k]), p[k] + std_m * rng.standard_normal(3), e[k].copy(), (0, 1), 0.3)
            for k in frames]


def test_sightings_at_both_ends_of_a_facade_take_out_the_maps_scale_and_heading_between_them():
    rng = np.random.default_rng(3)
    t, p = _snake()
    e = _drifted(p, 0.99, 0.5, np.array([0.25, -0.15, 0.05]), 0.02, rng)
    n = len(t)
    frames = [10, 15, 20, n - 25, n - 20, n - 15]  # the bottom row's pair, then the top's
    sm = smooth_trajectory(t, e, DroneCorrections(_sightings(t, p, e, frames, rng), []))
    before, after = np.linalg.norm(e - p, axis=1), np.linalg.norm(sm.positions_m - p, axis=1)
    assert before.mean() > 0.15 and before.max() > 0.3
    assert after.mean() < 0.05 and after.max() < 0.12
    # the map moved 1 % short and turned +0.5 deg: what turns its motion into the world's is +1 % and -0.5 deg
    assert sm.scale_error[n // 2] == pytest.approx(1 / 0.99 - 1, abs=0.002)
    assert sm.heading_error_deg[n // 2] == pytest.approx(-0.5, abs=0.1)
    assert (sm.sightings_used, sm.sightings_dropped) == (6, 0)


def test_a_frame_shift_is_a_jump_of_the_estimate_not_motion():
    rng = np.random.default_rng(4)
    t, p = _snake(rows=3)
    e = _drifted(p, 1.0, 0.0, np.array([0.3, 0.0, 0.0]), 0.0, rng)
    n = len(t)
    k_shift = 40  # the consensus took the frame back by its 0.3 m error there
    e[k_shift:] -= [0.3, 0.0, 0.0]
    seen = _sightings(t, p, e, [k_shift + 10, k_shift + 20, n - 30, n - 20], rng, std_m=0.0)
    with_shift = smooth_trajectory(t, e, DroneCorrections(seen, [(float(t[k_shift]), np.array([-0.3, 0.0, 0.0]))]))
    without = smooth_trajectory(t, e, DroneCorrections(seen, []))
    err = np.linalg.norm(with_shift.positions_m - p, axis=1)
    assert err.max() < 0.04  # before the shift too: the sightings after it and the shift say it was 0.3 m off
    assert np.linalg.norm(without.positions_m[:k_shift] - p[:k_shift], axis=1).mean() > 0.2


def test_without_sightings_the_estimate_is_kept_and_a_wrong_one_is_dropped():
    rng = np.random.default_rng(5)
    t, p = _snake(rows=3)  # (two rows would end where they began: nothing would tell the heading)
    e = _drifted(p, 1.01, 0.0, np.zeros(3), 0.01, rng)
    assert np.array_equal(smooth_trajectory(t, e, DroneCorrections()).positions_m, e)
    n = len(t)
    seen = _sightings(t, p, e, [5, 10, n - 10, n - 5], rng)
    wrong = TargetSighting(float(t[n // 2]), p[n // 2] + [1.5, 0.0, 0.0], e[n // 2].copy(), (4, 5), 2.0)
    sm = smooth_trajectory(t, e, DroneCorrections([*seen, wrong], []))
    assert (sm.sightings_used, sm.sightings_dropped) == (4, 1)
    assert np.linalg.norm(sm.positions_m - p, axis=1).max() < 0.1


def test_bad_input_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="sighting_std_m"):
        SmootherConfig(sighting_std_m=0)
    with pytest.raises(ConfigError, match="max_dropped"):
        SmootherConfig(max_dropped=-1)
    t, p = _snake(rows=1)
    with pytest.raises(ConfigError, match="times"):
        smooth_trajectory(t[:-1], p, DroneCorrections())
    with pytest.raises(InputDataError, match="not found"):
        load_corrections(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"drones": {"d0": {"target_sightings": [{"t_s": 1.0}]}}}))
    with pytest.raises(InputDataError, match="not a corrections file"):
        load_corrections(bad)


def test_corrections_round_trip(tmp_path):
    c = {"d0": DroneCorrections([TargetSighting(4.2, np.array([1.0, -5.0, 2.0]), np.array([1.3, -5.1, 2.0]),
                                                (0, 1), 0.41)], [(5.2, np.array([-0.3, 0.1, 0.0]))]),
         "d1": DroneCorrections(estimate_jumps=[(7.0, np.array([0.3, 0.0, 0.2]), "rescale")])}
    save_corrections(tmp_path / "trajectories" / "corrections.json", c)
    back = load_corrections(tmp_path / "trajectories" / "corrections.json")
    assert set(back) == {"d0", "d1"} and not back["d1"].target_sightings
    s = back["d0"].target_sightings[0]
    assert s.t_s == 4.2 and s.ids == (0, 1) and np.allclose(s.estimate_world_m, [1.3, -5.1, 2.0])
    assert np.allclose(back["d0"].frame_shifts[0][1], [-0.3, 0.1, 0.0])
    assert back["d1"].estimate_jumps[0][2] == "rescale" and np.allclose(back["d1"].estimate_jumps[0][1], [0.3, 0, 0.2])


def test_a_georeferenced_models_cameras_hold_the_whole_flight():
    rng = np.random.default_rng(6)
    t, p = _snake()
    e = _drifted(p, 0.99, 0.5, np.array([0.25, -0.15, 0.05]), 0.02, rng)
    e[200:] += np.cumsum(0.01 * rng.standard_normal((len(e) - 200, 3)), axis=0)  # and a random drift on top
    n = len(t)
    seen = _sightings(t, p, e, [10, n - 10], rng)
    cams = [(float(t[k]), p[k] + 0.02 * rng.standard_normal(3)) for k in range(0, n, 25)]  # one every 5 m
    only_targets = smooth_trajectory(t, e, DroneCorrections(seen, []))
    with_model = smooth_trajectory(t, e, DroneCorrections(seen, [], camera_fixes=cams))
    err_t = np.linalg.norm(only_targets.positions_m - p, axis=1)
    err_m = np.linalg.norm(with_model.positions_m - p, axis=1)
    # between the cameras what is left is the estimate's own jitter (3.5 cm) and the drift over 5 m
    assert err_t.mean() > 0.1 and err_m.mean() < 0.07 and err_m.max() < 0.2 and err_m.mean() < 0.4 * err_t.mean()
    assert with_model.sightings_used == 2 + len(cams)


def test_the_localizers_own_corrections_are_jumps_too():
    rng = np.random.default_rng(7)
    t, p = _snake(rows=3)
    e = _drifted(p, 1.0, 0.0, np.zeros(3), 0.0, rng)
    n = len(t)
    k_jump = n // 2  # the map rescaled about the start there: the estimate jumps by 0.3 m, the drone does not
    e[:k_jump] -= [0.3, 0.0, 0.2]
    seen = _sightings(t, p, e, [5, 10, n - 10, n - 5], rng, std_m=0.0)
    jump = [(float(t[k_jump]), np.array([0.3, 0.0, 0.2]), "rescale")]
    taken = smooth_trajectory(t, e, DroneCorrections(seen, [], jump), SmootherConfig(jump_kinds=("rescale",)))
    ignored = smooth_trajectory(t, e, DroneCorrections(seen, [], jump))  # by default the jumps are not taken
    assert np.linalg.norm(taken.positions_m - p, axis=1).max() < 0.02
    assert np.linalg.norm(ignored.positions_m - p, axis=1).max() > 0.1
