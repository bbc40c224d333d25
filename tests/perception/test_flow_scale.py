"""The flow/map scale filter on synthetic windows: facade climbs teach it the flow scale, the roof's level flight
then shows the map's scale drift through the flow."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmscan.errors import ConfigError
from swarmscan.perception.flow_scale import FlowMapScaleFilter, FlowScaleConfig

WINDOW_M = 2.0
"""Horizontal length of one flow window, metres (2 s at 1 m/s)."""


def _fly(flt: FlowMapScaleFilter | None, rng: np.random.Generator, flow_scale: float, n_facade: int, n_roof: int,
         drift_per_window: float, map_scale0: float = 1.0) -> tuple[list[float], float]:
    """Simulate windows: the true map scale (``map_scale0`` at first) drifts by ``drift_per_window`` (relative) each
    window; on the facade every 12th window is also a climb the barometer sees. Corrections the filter proposes are
    applied to the map. Returns the true map scale error (map / true - 1) after every window and the filter's flow
    scale."""
    map_scale = map_scale0
    errors = []
    for i in range(n_facade + n_roof):
        map_scale *= 1.0 + drift_per_window
        if flt is None:
            errors.append(map_scale - 1.0)
            continue
        flt.predict(WINDOW_M, 2.0)
        disp_noise = 0.02 * rng.standard_normal()
        ratio = flow_scale / map_scale * (1.0 + disp_noise / WINDOW_M)
        flt.observe_flow_window(ratio, WINDOW_M)
        if i < n_facade and i % 12 == 11:
            span = 4.4
            slope = (1.0 / map_scale) * (1.0 + 0.05 * rng.standard_normal() / span)
            flt.observe_baro_window(slope, 0.05 / span)
        b = flt.proposed_correction()
        if b is not None:
            map_scale *= b
            flt.map_rescaled(b)
        errors.append(map_scale - 1.0)
    return errors, (flt.flow_scale if flt is not None else float("nan"))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_flow_scale_learnt_on_climbs_then_holds_the_map_scale_on_level_flight(seed):
    rng = np.random.default_rng(seed)
    true_flow = 1.0 + 0.03 * (1 if seed % 2 else -1)
    drift = 0.0003  # 3 % over 100 windows (200 m): the size seen over the paper scenario's roof
    flt = FlowMapScaleFilter(FlowScaleConfig())
    errors, flow_est = _fly(flt, rng, true_flow, n_facade=100, n_roof=100, drift_per_window=drift)
    uncorrected, _ = _fly(None, rng, true_flow, 100, 100, drift)
    assert abs(flow_est / true_flow - 1.0) < 0.01
    roof = np.abs(errors[100:])
    assert roof.max() < 0.012, roof.max()
    assert abs(uncorrected[-1]) > 0.05  # what the drift would have been without the filter
    # the position error the map scale makes over the 200 m of level flight
    assert np.sum(roof) * WINDOW_M < 0.15 * np.sum(np.abs(uncorrected[100:])) * WINDOW_M


def test_without_climbs_the_flow_scale_stays_near_its_prior_and_corrections_stay_small():
    """Flow windows alone see only flow scale / map scale: the split follows the priors, nothing runs away."""
    rng = np.random.default_rng(3)
    flt = FlowMapScaleFilter(FlowScaleConfig())
    errors, flow_est = _fly(flt, rng, 1.0, n_facade=0, n_roof=200, drift_per_window=0.0)
    assert abs(flow_est - 1.0) < 0.01
    assert np.max(np.abs(errors)) < 0.01


def test_outlier_windows_are_rejected():
    flt = FlowMapScaleFilter(FlowScaleConfig())
    assert not flt.observe_flow_window(1.5, WINDOW_M)  # a PnP jump in the window
    assert not flt.observe_flow_window(float("nan"), WINDOW_M)
    assert flt.observe_flow_window(1.01, WINDOW_M)
    assert flt.n_flow_windows == 1


def test_map_rescaled_moves_the_map_scale_state():
    flt = FlowMapScaleFilter(FlowScaleConfig())
    flt.x[1] = math.log(1.02)
    flt.map_rescaled(1.0 / 1.02)
    assert abs(flt.map_scale_error) < 1e-12


def test_config_validation():
    with pytest.raises(ConfigError):
        FlowScaleConfig(window_disp_std_m=0.0)
    with pytest.raises(ConfigError):
        FlowScaleConfig(map_drift_per_sqrt_m=-1.0)


def _climb(obs, map_scale: float, rng: np.random.Generator) -> tuple[list, list]:
    """Feed a 4 m climb at 0.5 m/s (25 Hz) seen in a map scaled by ``map_scale``; returns what ``add`` returned
    and every window the observer handed on."""
    returned, windows = [], []
    for k in range(250):
        t = k / 25.0
        z_true = 0.5 * t
        n = obs.n_windows
        returned.append(obs.add(t, map_scale * z_true, z_true + 0.02 * rng.standard_normal()))
        if obs.n_windows > n:
            windows.append(obs.last_window)
    return returned, windows


def test_baro_windows_are_handed_on_one_by_one_without_global_corrections():
    from swarmscan.perception.scale import BaroScaleObserver, ScaleConfig

    rng = np.random.default_rng(0)
    obs = BaroScaleObserver(ScaleConfig(whole_climbs=False))  # short windows: several in one climb
    returned, windows = _climb(obs, 1.03, rng)
    assert all(r is None for r in returned)  # the observer corrects nothing itself
    assert len(windows) >= 3 and obs.total_correction == 1.0
    flt = FlowMapScaleFilter(FlowScaleConfig())
    for slope, rel_std in windows:
        assert 0.0 < rel_std < 0.1 and abs(slope - 1.0 / 1.03) < 3 * rel_std
        flt.observe_baro_window(slope, rel_std)
    # the filter takes the windows as observations of the map's scale error (+3 %)
    assert 0.01 < flt.map_scale_error < 0.05


def test_a_pose_moved_onto_the_older_map_mid_climb_is_not_taken_for_climbing():
    """An anchor moves the pose (and the map being tracked) by centimetres in the middle of a climb window; the
    window's map heights before it are moved with it, so the slope measures the climb alone. Without that, a 0.15 m
    correction in a 1.5 m window read as a 12 % scale error (seed 7's d0, replayed: its second row flown 3-4 % off)."""
    from swarmscan.perception.scale import BaroScaleObserver, ScaleConfig

    def first_window(shift_buffer: bool) -> float:
        obs = BaroScaleObserver(ScaleConfig(whole_climbs=False))  # the anchor falls inside the first short window
        dz = 0.0
        for k in range(250):
            t = k / 25.0
            if k == 40:  # mid-window: the anchor moves the pose down 0.15 m
                dz = -0.15
                if shift_buffer:
                    obs.shift_buffer(dz)
            obs.add(t, 0.5 * t + dz, 0.5 * t)
            if obs.n_windows:
                return obs.last_window[0]
        raise AssertionError("no window")

    assert abs(first_window(True) - 1.0) < 0.005
    assert abs(first_window(False) - 1.0) > 0.05


def test_global_corrections_still_rescale_about_the_start_when_asked():
    from swarmscan.perception.scale import BaroScaleObserver, ScaleConfig

    obs = BaroScaleObserver(ScaleConfig(global_corrections=True, whole_climbs=False))
    returned, _ = _climb(obs, 1.03, np.random.default_rng(1))
    factors = [r for r in returned if r is not None]
    assert factors and abs(float(np.prod(factors)) - 1.0 / 1.03) < 0.015


def _windows_on(flt: FlowMapScaleFilter, rng: np.random.Generator, map_scale: float,
                n: int) -> tuple[list[float], list[bool]]:
    """``n`` level windows with a 1.02 flow over a map ``map_scale`` times too long, the filter's corrections
    applied; returns the map's scale error after each window and whether the filter took each window."""
    errors, accepted = [], []
    for _ in range(n):
        flt.predict(WINDOW_M, 2.0)
        accepted.append(flt.observe_flow_window(1.02 / map_scale * (1.0 + 0.02 * rng.standard_normal() / WINDOW_M),
                                                WINDOW_M))
        b = flt.proposed_correction()
        if b is not None:
            map_scale *= b
            flt.map_rescaled(b)
        errors.append(map_scale - 1.0)
    return errors, accepted


@pytest.mark.parametrize("told", [True, False])
def test_a_new_piece_of_map_has_its_scale_learnt_afresh(told):
    """After the facade has taught the filter the flow scale, tracking resumes on a piece of map triangulated
    afresh 6 % short (as on the paper flight's back facade): told so, the filter corrects it within a few
    windows; not told, it believes the map right to 1 % and gates the windows out as outliers (the scale-change
    test, off here as by default, would catch this too)."""
    rng = np.random.default_rng(4)
    flt = FlowMapScaleFilter(FlowScaleConfig(detect_scale_changes=False))
    _fly(flt, rng, 1.02, n_facade=100, n_roof=0, drift_per_window=0.0)
    if told:
        flt.new_map()
        assert flt.n_new_maps == 1
    errors, accepted = _windows_on(flt, rng, 0.94, 8)
    assert abs(flt.flow_scale / 1.02 - 1.0) < 0.01  # the flow's scale is not dragged along
    if told:
        assert abs(errors[-1]) < 0.01, errors
        assert all(accepted)
    else:
        assert errors[-1] < -0.05, errors
        assert sum(accepted) <= 2, accepted  # gated out as outliers


def _step(detect: bool) -> tuple[list[float], int]:
    """After a facade has taught the flow scale, the map's scale steps 4 % down; returns the map's scale error
    after each of the next 10 windows and how many changes the filter detected."""
    rng = np.random.default_rng(5)
    flt = FlowMapScaleFilter(FlowScaleConfig(detect_scale_changes=detect))
    _fly(flt, rng, 1.02, n_facade=100, n_roof=0, drift_per_window=0.0)
    assert flt.n_scale_changes == 0
    errors, _ = _windows_on(flt, rng, 0.96, 10)
    assert abs(flt.flow_scale / 1.02 - 1.0) < 0.01  # the flow's scale is not dragged along
    return errors, flt.n_scale_changes


def test_a_sudden_change_of_the_map_scale_is_found_by_the_flow_windows():
    """The map's scale steps 4 % within metres with no gap to tell (the paper flight's top row, where the flow
    was right to 0.2 %): the CUSUM test on the windows' innovations fires and the filter follows within three
    windows; without it, the filter believes the map right to ~1 % and takes ten to get halfway."""
    found, n_found = _step(True)
    plain, n_plain = _step(False)
    assert n_found >= 1 and n_plain == 0
    assert abs(found[2]) < 0.01 and abs(found[-1]) < 0.005, found
    assert plain[4] < -0.02, plain
    # the position error a scale error makes is its sum over the distance flown
    assert np.sum(np.abs(found)) < 0.4 * np.sum(np.abs(plain))


@pytest.mark.parametrize("seed", [6, 7, 8])
def test_the_scale_change_test_does_not_fire_on_plain_noise(seed):
    """400 windows (800 m) of a map whose scale only random-walks as modelled: no false alarm (at most one), and
    the filter does as well as without the test."""
    with_test = FlowMapScaleFilter(FlowScaleConfig(detect_scale_changes=True))
    errors, _ = _fly(with_test, np.random.default_rng(seed), 1.0, n_facade=200, n_roof=200, drift_per_window=0.0)
    without = FlowMapScaleFilter(FlowScaleConfig(detect_scale_changes=False))
    plain, _ = _fly(without, np.random.default_rng(seed), 1.0, n_facade=200, n_roof=200, drift_per_window=0.0)
    assert with_test.n_scale_changes <= 1
    assert np.max(np.abs(errors)) < np.max(np.abs(plain)) + 0.003


def test_a_direct_flow_scale_measurement_observes_the_flow_alone():
    """Between two absolute fixes the flow's scale is measured directly: it moves the flow's state towards the
    measurement, and the map's through their correlation only (none yet, so not at all); one far off the filter's
    belief is refused."""
    flt = FlowMapScaleFilter()
    assert flt.observe_flow_scale(1.02, 0.005)
    assert abs(flt.flow_scale - 1.02) < 0.002 and flt.map_scale_error == 0.0
    P_before = flt.P.copy()
    assert not flt.observe_flow_scale(0.9, 0.005)  # 12 % off a scale known to 0.5 %
    assert np.array_equal(flt.P, P_before) and flt.n_flow_fixes == 1
    assert not flt.observe_flow_scale(float("nan"), 0.005)


def test_a_first_map_placed_by_the_flow_shares_its_scale_error():
    """The first map's scale comes from keyframes the flow placed: flow 3 % off and triangulation 2.5 % off give a
    map off by both. Started independent, the first row's windows (which see only the triangulation's part) move
    the flow's scale by most of it; started with the correlation they leave it alone (they say nothing about it),
    and after the facade's climbs it is learnt better (worst of six drones)."""
    worst = {}
    for correlated in (False, True):
        moved_row, errs_end = [], []
        for seed in range(6):
            rng = np.random.default_rng(10 + seed)
            true_flow = 1.0 + 0.03 * rng.standard_normal()
            tri = 1.0 + 0.025 * (1 if seed % 2 else -1)
            flt = FlowMapScaleFilter(FlowScaleConfig(flow_placed_maps_correlated=correlated))
            flt.map_from_flow()
            _fly(flt, rng, true_flow, n_facade=11, n_roof=0, drift_per_window=0.0, map_scale0=true_flow * tri)
            moved_row.append(abs(flt.flow_scale - 1.0))
            _fly(flt, rng, true_flow, n_facade=96, n_roof=0, drift_per_window=0.0)
            errs_end.append(abs(flt.flow_scale / true_flow - 1.0))
        worst[correlated] = (max(moved_row), max(errs_end))
        print(f"correlated {correlated}: flow scale moved on the first row by up to {max(moved_row):.4f}; "
              f"its error after the facade up to {max(errs_end):.4f}")
    assert worst[False][0] > 0.015 and worst[True][0] < 0.005
    assert worst[True][1] < 0.6 * worst[False][1]


def test_a_new_piece_placed_by_the_flow_shares_the_flow_scales_uncertainty_only_when_asked():
    """A piece triangulated during a gap was placed by the flow: with the option its scale's error is the flow
    scale's plus the new-map prior, correlated with it; a piece from a gimbal turn (placed by PnP through the turn)
    and the option off stay independent."""
    for correlated, placed, expect_shared in ((True, True, True), (True, False, False), (False, True, False)):
        flt = FlowMapScaleFilter(FlowScaleConfig(flow_placed_maps_correlated=correlated))
        flt.P[0, 0] = 0.01 ** 2
        flt.new_map(placed_by_flow=placed)
        shared = 0.01 ** 2 if expect_shared else 0.0
        assert flt.P[0, 1] == flt.P[1, 0] == pytest.approx(shared)
        assert flt.P[1, 1] == pytest.approx(shared + flt.config.new_map_prior_std ** 2)
        assert flt.n_new_maps == 1


def _climb_slopes(config, rng: np.random.Generator, map_scale: float = 1.0,
                  vz_noise_mps: float | None = None) -> tuple[float, float, int]:
    """One 4.5 m climb at 0.9 m/s between level stretches, seen by the paper scenario's barometer (25 Hz, 5 cm white
    noise, 0.15 m drift over 60 s) in a map scaled by ``map_scale``: the windows' slopes combined by their stated
    errors, that combined error, and how many windows. With ``vz_noise_mps`` the vertical speed too (that white
    noise, no bias), integrated."""
    from swarmscan.perception.scale import BaroScaleObserver

    obs = BaroScaleObserver(config)
    windows = []
    drift, phi = 0.15 * rng.standard_normal(), np.exp(-0.04 / 60.0)
    h_vz = 0.0
    for k in range(int(25 * (6.0 + 4.5 / 0.9))):
        t = k / 25.0
        z = float(np.clip((t - 3.0) * 0.9, 0.0, 4.5))
        drift = phi * drift + 0.15 * np.sqrt(1.0 - phi ** 2) * rng.standard_normal()
        if vz_noise_mps is not None:
            t_prev = t - 0.04  # the speed over the last step, as the localizer integrates it
            h_vz += 0.04 * ((0.9 if 3.0 <= t_prev < 8.0 else 0.0) + vz_noise_mps * rng.standard_normal())
        n = obs.n_windows
        obs.add(t, map_scale * z, z + drift + 0.05 * rng.standard_normal(),
                h_vz if vz_noise_mps is not None else np.nan)
        if obs.n_windows > n:
            windows.append(obs.last_window)
    w = np.array(windows)
    info = 1.0 / w[:, 1] ** 2
    return float(np.sum(w[:, 0] * info) / info.sum()), float(1.0 / np.sqrt(info.sum())), len(w)


def test_one_window_per_whole_climb_tells_the_scale_better_than_short_windows():
    """Short windows close at 0.8 m climbed, where the barometer's white noise alone is ~4 % of the slope: five of
    them per climb tell the map's scale to ~2.3 %; one window over the whole climb to ~1.5 %, and says so."""
    from swarmscan.perception.scale import ScaleConfig

    spread, stated, count = {}, {}, {}
    for whole in (False, True):
        rng = np.random.default_rng(0)
        r = np.array([_climb_slopes(ScaleConfig(whole_climbs=whole), rng, map_scale=1.02) for _ in range(120)])
        spread[whole], stated[whole], count[whole] = float(np.std(r[:, 0])), float(np.mean(r[:, 1])), r[:, 2]
        assert abs(np.mean(r[:, 0]) - 1.0 / 1.02) < 0.004  # unbiased: the map is 2 % too large
        print(f"whole climbs {whole}: {np.mean(r[:, 2]):.1f} windows per climb, combined slope spread "
              f"{spread[whole]:.4f} (stated {stated[whole]:.4f})")
    assert np.all(count[True] == 1) and np.mean(count[False]) > 3
    assert spread[True] < 0.75 * spread[False]
    assert 0.7 < stated[True] / spread[True] < 1.3  # its stated error is about right
    with pytest.raises(ConfigError):
        ScaleConfig(climb_end_m=0.0)


def test_the_vertical_speed_halves_a_climbs_scale_error():
    """The barometer's drift over a climb's seconds limits its window to ~1.5 %; the vertical speed (8 cm/s white
    noise at 25 Hz, the paper scenario's) integrated over the same window tells the climb to ~0.9 %, and the two
    together to ~0.75 %, each window saying so. A vertical speed off by more than ``max_correction`` (a sensor
    fault) is left out of its window rather than taken."""
    from swarmscan.perception.scale import BaroScaleObserver, ScaleConfig

    spread, stated = {}, {}
    for vz in (None, 0.08):
        rng = np.random.default_rng(3)
        config = ScaleConfig(climb_vz_std_m=0.04)
        r = np.array([_climb_slopes(config, rng, map_scale=1.02, vz_noise_mps=vz) for _ in range(150)])
        assert np.all(r[:, 2] == 1) and abs(np.mean(r[:, 0]) - 1.0 / 1.02) < 0.003  # unbiased
        spread[vz], stated[vz] = float(np.std(r[:, 0])), float(np.mean(r[:, 1]))
        assert 0.7 < stated[vz] / spread[vz] < 1.3
    assert spread[0.08] < 0.65 * spread[None]
    # a vertical speed reading twice the climb: the window keeps the barometer's slope alone
    obs = BaroScaleObserver(ScaleConfig(climb_vz_std_m=0.04))
    for k in range(250):
        t = k / 25.0
        z = float(np.clip((t - 3.0) * 0.9, 0.0, 4.5))
        obs.add(t, z, z, 2.0 * z)
    assert obs.n_windows == 1 and obs.n_vz_windows == 0 and obs.last_window[0] == pytest.approx(1.0)
    with pytest.raises(ConfigError):
        ScaleConfig(climb_vz_std_m=-0.01)


@pytest.mark.parametrize("within_s", [0.0, 30.0])
def test_climbs_long_after_the_last_flow_window_leave_the_flow_scale_alone(within_s):
    """Two windows on a map 3 % large leave the flow's scale correlated with the map's; a climb soon after moves
    both (either setting), but climbs minutes after the last window, each finding the map 0.5 % tall again (its
    corrections not sticking), move the flow's scale only when nothing bounds the link's age (``within_s`` 0)."""
    flt = FlowMapScaleFilter(FlowScaleConfig(climbs_move_flow_within_s=within_s))
    for _ in range(2):
        flt.predict(WINDOW_M, 2.0)
        assert flt.observe_flow_window(1.0 / 1.03, WINDOW_M)  # a perfect flow over a map 3 % large
    before = flt.flow_scale
    assert flt.observe_baro_window(1.0 / 1.03, 0.01, since_flow_window_s=3.0)
    assert abs(flt.flow_scale - before) > 0.002  # a fresh link: the climb says the flow was right after all
    flt.map_rescaled(1.0 / (1.0 + flt.map_scale_error))
    after_fresh = flt.flow_scale
    for k in range(12):
        flt.predict(10.0, 10.0)
        assert flt.observe_baro_window(1.0 / 1.005, 0.012, since_flow_window_s=60.0 + 10.0 * k)
        flt.map_rescaled(1.0 / (1.0 + flt.map_scale_error))
    moved = abs(flt.flow_scale - after_fresh)
    if within_s:
        assert moved == 0.0
        assert np.all(np.linalg.eigvalsh(flt.P) > 0)
    else:
        assert moved > 0.002
    with pytest.raises(ConfigError):
        FlowScaleConfig(climbs_move_flow_within_s=-1.0)
