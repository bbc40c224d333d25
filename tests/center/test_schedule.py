"""Schedule keeping and the separation margin: two drones whose plans are deconflicted in time only."""

import numpy as np

from swarmscan.center.controller import FollowerConfig, WaypointFollower
from swarmscan.center.safety import SafetyConfig, SafetyMonitor
from swarmscan.center.schedule import ScheduleConfig, ScheduleKeeper, neighbours, plan_progress_s
from swarmscan.geometry import Box3


def test_plan_progress_interpolates_along_the_current_leg():
    t = np.array([0.0, 10.0, 30.0])
    P = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0]], float)
    assert plan_progress_s(t, P, 0, P[0]) == 0.0
    assert plan_progress_s(t, P, 1, [4.0, 0.3, 0.0]) == 4.0
    assert plan_progress_s(t, P, 2, [10.0, 5.0, 0.0]) == 20.0
    assert plan_progress_s(t, P, 2, [10.0, -3.0, 0.0]) == 10.0  # behind the leg's start: clipped
    assert plan_progress_s(t, P, 3, P[2]) == 30.0


def test_neighbours_are_the_adjacent_airspaces_only():
    air = {"d0": Box3([0, 0, 0], [19, 10, 10]), "d1": Box3([21, 0, 0], [39, 10, 10]),
           "d2": Box3([41, 0, 0], [60, 10, 10])}
    nb = neighbours(air, 10.0)
    assert nb == {"d0": {"d1"}, "d1": {"d0", "d2"}, "d2": {"d1"}}


def test_a_drone_ahead_of_its_neighbour_waits_and_the_one_behind_never_does():
    air = {"a": Box3([0, 0, 0], [9, 10, 10]), "b": Box3([11, 0, 0], [20, 10, 10]), "c": Box3([60, 0, 0], [70, 1, 1])}
    k = ScheduleKeeper(air, ScheduleConfig(max_lead_s=8.0))
    k.update("a", 100.0)
    k.update("b", 80.0)
    k.update("c", 10.0)  # far away: not a neighbour, never waited for
    assert k.wait_for("a") == ("b", 20.0)
    assert k.wait_for("b") is None
    k.update("b", 94.0)
    assert k.wait_for("a") == ("b", 6.0)  # waiting: it goes on only once the lead is down to 4 s
    k.update("b", 96.5)
    assert k.wait_for("a") is None
    k.update("b", 93.0)
    assert k.wait_for("a") is None  # flying again: it may lead by up to 8 s
    k.update("b", 50.0)
    k.retire("b")  # landed (or returning): it no longer sets the pace
    assert k.wait_for("a") is None
    assert ScheduleKeeper(air, ScheduleConfig(enabled=False)).wait_for("a") is None


def test_the_separation_demanded_grows_with_the_uncertainty_and_the_drone_ahead_yields():
    vols = {"d0": Box3([-10, -10, 0], [5, 10, 20]), "d1": Box3([6, -10, 0], [20, 10, 20])}
    mon = SafetyMonitor(vols, SafetyConfig(min_separation_m=3.0, uncertainty_sigmas=2.0), priority=["d0", "d1"])
    mon.update_position("d0", [2.0, 0, 5], pos_std_m=0.1, progress_s=50.0)
    mon.update_position("d1", [6.0, 0, 5], pos_std_m=0.1, progress_s=40.0)
    assert mon.judge("d0", 0.9, False).action == "go" and mon.judge("d1", 0.9, False).action == "go"
    mon.update_position("d0", [2.0, 0, 5], pos_std_m=1.0, progress_s=50.0)  # 4 m apart, sigma 1.4 m: too close
    mon.update_position("d1", [6.0, 0, 5], pos_std_m=1.0, progress_s=40.0)
    assert abs(mon.required_separation_m("d0", "d1") - (3.0 + 2.0 * np.sqrt(2.0))) < 1e-9
    assert mon.judge("d0", 0.9, False).action == "hold"  # ahead in plan time: it yields despite its priority
    assert mon.judge("d1", 0.9, False).action == "go"
    mon.update_position("d0", [2.0, 0, 5], pos_std_m=float("nan"), progress_s=50.0)  # unknown: no margin
    mon.update_position("d1", [6.0, 0, 5], pos_std_m=float("nan"), progress_s=40.0)
    assert mon.judge("d0", 0.9, False).action == "go"


def _fly(schedule: ScheduleConfig, trim_b: bool) -> tuple[float, float]:
    """Two point-mass drones at 1 m/s on plans deconflicted in time: A climbs a line and leaves it sideways;
    B comes down the same line after A has left it, once a 60 s detour is flown. With ``trim_b`` B skips the
    detour (as a drone does that trims its path to a detected corner) and is 60 s ahead of the timetable.
    Returns (smallest distance between the two, B's time spent waiting)."""
    fc = FollowerConfig(speed_mps=1.0)
    a_pts = np.array([[0, 0, 5], [0, 40, 5], [20, 40, 5]], float)
    a_t = np.array([0.0, 40.0, 60.0])
    b_pts = np.array([[0, 60, 5], [-30, 60, 5], [0, 60, 5], [0, 0, 5]], float)
    b_t = np.array([0.0, 30.0, 60.0, 120.0])
    if trim_b:  # the detour's waypoints dropped; the kept ones keep their planned times
        b_pts, b_t = b_pts[[0, 2, 3]], b_t[[0, 2, 3]]
    n = 3
    fa = WaypointFollower(a_pts, np.zeros(n), np.zeros(n), ["front"] * n, np.zeros(n, bool), fc, plan_t_s=a_t)
    nb_ = len(b_pts)
    fb = WaypointFollower(b_pts, np.zeros(nb_), np.zeros(nb_), ["front"] * nb_, np.zeros(nb_, bool), fc,
                          plan_t_s=b_t)
    air = {"a": Box3([-1, -1, 0], [21, 41, 10]), "b": Box3([-31, 0, 0], [1, 61, 10])}
    keeper = ScheduleKeeper(air, schedule)
    pos = {"a": a_pts[0].copy(), "b": b_pts[0].copy()}
    fol = {"a": fa, "b": fb}
    dt, closest, waited = 0.1, np.inf, 0.0
    for _ in range(3000):
        for d, f in fol.items():
            keeper.update(d, f.progress_s(pos[d]))
        for d, f in fol.items():
            if f.done:
                keeper.retire(d)
                continue
            cmd, _ = f.update(pos[d], 0.0)
            if keeper.wait_for(d) is not None:
                waited += dt if d == "b" else 0.0
                continue
            pos[d] = pos[d] + cmd.v_flu_mps * dt  # heading 0: body axes are the world's
        closest = min(closest, float(np.linalg.norm(pos["a"] - pos["b"])))
        if fa.done and fb.done:
            break
    assert fa.done and fb.done
    return closest, waited


def test_a_drone_that_skips_part_of_its_plan_waits_so_the_plans_separation_holds():
    planned, _ = _fly(ScheduleConfig(), trim_b=False)
    loose, _ = _fly(ScheduleConfig(enabled=False), trim_b=True)
    kept, waited = _fly(ScheduleConfig(max_lead_s=8.0), trim_b=True)
    assert planned > 15.0
    assert loose < 1.0  # off the timetable B flies head-on into A
    assert kept > 15.0 and 40.0 < waited < 65.0  # B waits about the time it skipped, and they stay apart


def test_trimming_keeps_each_kept_waypoints_planned_time():
    from swarmscan.center.bounds_update import trim_path

    P = np.array([[0, 0, 5], [5, 0, 5], [10, 0, 5], [12, 0, 5], [12, 0, 9]], float)
    t = np.array([0.0, 5.0, 10.0, 12.0, 16.0])
    n = len(P)
    tp = trim_path(P, np.zeros(n), np.zeros(n), ["front"] * n, np.zeros(n, bool), start=1, x_max=6.0,
                   plan_t_s=t)
    # x clipped at 6: waypoints 2 and 3 collapse onto 1's neighbour at x=6, and 4 rises there
    assert np.allclose(tp.positions[:, 0], [0, 5, 6, 6])
    assert np.allclose(tp.plan_t_s, [0.0, 5.0, 12.0, 16.0])  # the merged point: the later of its times


def _fly_in_turns(order: list[str]) -> list[tuple]:
    """The trimmed two-drone flight of ``_fly``, but as the center's pilots run it: within each tick every drone in
    turn publishes its progress, decides and moves (the order is which localizer thread finished first). Returns
    every tick's (positions, waiting)."""
    fc = FollowerConfig(speed_mps=1.0)
    a_pts = np.array([[0, 0, 5], [0, 40, 5], [20, 40, 5]], float)
    b_pts = np.array([[0, 60, 5], [0, 60, 5], [0, 0, 5]], float)
    fol = {"a": WaypointFollower(a_pts, np.zeros(3), np.zeros(3), ["front"] * 3, np.zeros(3, bool), fc,
                                 plan_t_s=np.array([0.0, 40.0, 60.0])),
           "b": WaypointFollower(b_pts, np.zeros(3), np.zeros(3), ["front"] * 3, np.zeros(3, bool), fc,
                                 plan_t_s=np.array([0.0, 60.0, 120.0]))}
    air = {"a": Box3([-1, -1, 0], [21, 41, 10]), "b": Box3([-31, 0, 0], [1, 61, 10])}
    keeper = ScheduleKeeper(air, ScheduleConfig())
    mon = SafetyMonitor(air, SafetyConfig(min_separation_m=3.0), ["a", "b"])
    pos = {"a": a_pts[0].copy(), "b": b_pts[0].copy()}
    history = []
    for k in range(2000):
        t = 0.1 * k
        for d in order:
            f = fol[d]
            if f.done:
                keeper.retire(d, t)
                mon.retire(d, t)
                continue
            prog = f.progress_s(pos[d])
            keeper.update(d, prog, t_s=t)
            mon.update_position(d, pos[d], pos_std_m=0.1, progress_s=prog, t_s=t)
            cmd, _ = f.update(pos[d], 0.0)
            if keeper.wait_for(d, t) is None and mon.judge(d, 0.9, False, t_s=t).action == "go":
                pos[d] = pos[d] + cmd.v_flu_mps * 0.1
        history.append((pos["a"].round(9).tolist(), pos["b"].round(9).tolist(), sorted(keeper.waiting)))
        if all(f.done for f in fol.values()):
            break
    return history


def test_decisions_do_not_depend_on_which_pilot_runs_first():
    ab, ba = _fly_in_turns(["a", "b"]), _fly_in_turns(["b", "a"])
    assert any(w for *_, w in ab)  # b did wait for a: the neighbours' states were read
    assert ab == ba


def test_a_neighbour_is_seen_as_it_was_before_ones_own_frame_time():
    air = {"a": Box3([0, 0, 0], [10, 10, 10]), "b": Box3([0, 0, 0], [10, 10, 10])}
    mon = SafetyMonitor(air, SafetyConfig(min_separation_m=3.0, uncertainty_sigmas=0.0), ["a", "b"])
    mon.update_position("a", [5.0, 5, 5], t_s=0.0)
    mon.update_position("b", [9.0, 5, 5], t_s=0.0)
    mon.update_position("b", [6.0, 5, 5], t_s=0.2)  # b has already published this tick: 1 m from a
    assert mon.judge("a", 0.9, False, t_s=0.2).action == "go"  # a still sees b's last tick, 4 m away
    mon.update_position("a", [5.0, 5, 5], t_s=0.2)
    assert mon.judge("a", 0.9, False, t_s=0.4).action == "go"  # a is behind (priority): b yields
    assert mon.judge("b", 0.9, False, t_s=0.4).action == "hold"
    mon.retire("b", 0.4)
    assert mon.judge("a", 0.9, False, t_s=0.4).action == "go" and mon.min_separation_m() == np.inf
