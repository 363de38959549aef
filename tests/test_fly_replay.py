"""tic3_mav.fly.replay without a plan folder: missions flown, recorded and measured; incomplete runs reported."""

from __future__ import annotations

import pytest

from sim.testing import sample_mission, spec_for
from tic3_mav.fly.document import replay_document
from tic3_mav.fly.measure import exit_arrival_t_s
from tic3_mav.fly.replay import run_replay
from tic3_mav.fly.specs import choose_step_s

pytestmark = pytest.mark.sim


def test_two_vehicles_recorded_to_completion_without_a_scenario() -> None:
    ms = [sample_mission(vehicle="p", sysid=1), sample_mission(vehicle="q", sysid=2, kind="surface",
                                                                  speed_m_s=6.0)]
    r = run_replay(None, None, ms, sim_time_limit_s=3000.0, wall_time_limit_s=60.0)
    assert r.all_complete
    doc = replay_document(r)
    assert [v["vehicle"] for v in doc["vehicles"]] == ["p", "q"]
    for v, m in zip(r.vehicles, ms, strict=True):
        assert v.track is not None and v.track.t_s[0] < 1.0
        assert v.completion_t_s is not None and v.track.end_t_s <= v.completion_t_s + 1e-6
        assert v.upload["verified"] is True and v.mission_items == len(m.items)
        assert v.exit_arrival_t_s is not None and v.exit_arrival_t_s <= v.completion_t_s


def test_a_run_cut_short_is_reported_incomplete() -> None:
    m = sample_mission(legs=6)
    r = run_replay(None, None, [m], sim_time_limit_s=30.0, wall_time_limit_s=30.0)
    assert not r.all_complete
    v = r.vehicles[0]
    assert not v.completed and v.completion_t_s is None and v.reached_items < len(m.items) - 1
    assert replay_document(r)["all_complete"] is False


def test_step_is_fine_enough_for_the_tightest_vehicle() -> None:
    slow = sample_mission(kind="multirotor", speed_m_s=5.0)
    fast = sample_mission(kind="fixed_wing", speed_m_s=30.0)
    dt = choose_step_s([spec_for(slow), spec_for(fast, turn_radius_m=60.0)], [slow, fast])
    assert dt <= 0.1 * 60.0 / 30.0 + 1e-9 and dt >= 0.02
    assert exit_arrival_t_s(slow, type("R", (), {"reached_t_s": {}})()) is None


def _problem(write_scenario):
    from tic3_mav.scenario import load_scenario

    return load_scenario(write_scenario(replace=[("exit = { xy = [1900, 900], t_min = 30 }",
                                                  "exit = { xy = [1900, 900], t_min = 30, distance_tolerance_m = 50, "
                                                  "time_tolerance_s = 30 }")])).problem


def _waypoint_mission(problem, name: str, pts: list[tuple[float, float]]):
    from tic3_mav.mission import MissionItem, deg_to_e7

    items = []
    for i, (x, y) in enumerate(pts):
        lat, lon = problem.frame.point_to_wgs84(x, y)
        items.append(MissionItem(i, 3, 16, int(i == 0), 1, 0.0, 1.0, 0.0, 0.0, deg_to_e7(lat), deg_to_e7(lon), 0.0))
    from tic3_mav.mission import Mission

    return Mission(vehicle=name, sysid=2, kind="surface", firmware="px4", home_lat_deg=0.0, home_lon_deg=0.0,
                   home_alt_amsl_m=0.0, cruise_speed_m_s=3.0, items=tuple(items))


def test_flown_exit_time_is_the_arrival_within_alpha_d_not_the_end_of_the_track(write_scenario) -> None:
    """The vehicle starts at its exit point, flies away and back, reaches the exit (within α_d = 50 m) at
    t = 1800 s and then holds there for 300 s until its mission completes: the exit time error is 0 s (the
    arrival), neither the start at the exit (t = 0) nor the end of the track (+300 s)."""
    import math

    import numpy as np

    from tic3_mav.fly.measure import exit_reached_t_s
    from tic3_mav.trajectory import Trajectory

    p = _problem(write_scenario)
    v = p.vehicle("b")
    m = _waypoint_mission(p, "b", [(1900, 900), (1900, 0), (1900, 900)])
    t = np.arange(0.0, 2101.0, 1.0)
    # out 0 -> 900 s (900 m south... at 1 m/s), back 900 -> 1800 s, then still at the exit until 2100 s
    y = np.where(t <= 900, 900 - t, np.where(t <= 1800, t - 900, 900.0))
    tr = Trajectory("b", t, np.full_like(t, 1900.0), y, np.zeros_like(t), np.zeros_like(t))
    rec = type("R", (), {"reached_t_s": {0: 0.0, 1: 900.0, 2: 1800.0}})()
    assert exit_reached_t_s(m, rec, tr, v, p) == pytest.approx(1800.0)  # within α_d from 1750 s on
    # late: back at 0.75 m/s, within α_d of the exit only from 900 + 850 / 0.75 s on: timed at that arrival
    late = np.where(t <= 900, 900 - t, np.minimum(0.75 * (t - 900), 900.0))
    tr_late = Trajectory("b", t, np.full_like(t, 1900.0), late, np.zeros_like(t), np.zeros_like(t))
    assert exit_reached_t_s(m, rec, tr_late, v, p) == pytest.approx(math.ceil(900 + 850 / 0.75))
    # never within α_d after the far waypoint: timed at its closest approach
    y2 = np.where(t <= 900, 900 - t, np.minimum(t - 900, 800.0))
    tr2 = Trajectory("b", t, np.full_like(t, 1900.0), y2, np.zeros_like(t), np.zeros_like(t))
    assert exit_reached_t_s(m, rec, tr2, v, p) == pytest.approx(1700.0)
    # early (exit at 1800 s): back at the exit at 1500 s and waiting there, so at the exit at 1800 s: 0 s
    y3 = np.where(t <= 600, 900 - 1.5 * t, np.where(t <= 1200, 1.5 * (t - 600), 900.0))
    tr3 = Trajectory("b", t, np.full_like(t, 1900.0), y3, np.zeros_like(t), np.zeros_like(t))
    rec3 = type("R", (), {"reached_t_s": {0: 0.0, 1: 600.0, 2: 1200.0}})()
    assert exit_reached_t_s(m, rec3, tr3, v, p) == pytest.approx(1800.0)


def test_flown_exit_check_fails_for_a_late_or_distant_vehicle(write_scenario) -> None:
    from tic3_mav.fly.measure import exit_check
    from tic3_mav.fly.result import VehicleReplay

    p = _problem(write_scenario)

    def vr(err_m: float, err_t: float, ok: bool) -> VehicleReplay:
        return VehicleReplay("b", 2, "", None, True, 0.0, 0.0, err_m, err_t, ok, 0.0, 3, 3)

    assert exit_check([vr(10.0, 5.0, True)], p).ok
    bad = exit_check([vr(10.0, 45.0, False)], p)
    assert not bad.ok and bad.margin < 0 and "b 10 m / +45 s" in bad.detail


def test_an_early_plane_loiters_through_its_exit_and_ends_within_alpha_d(write_scenario) -> None:
    """Plane a flies straight to its exit ~1400 s early; its α_d (100 m) is smaller than its turn radius
    (200 m). to_mission's exit loiter passes through the exit point and lasts whole laps, so the simulated
    plane ends its mission at the exit, within α_d and α_t (a circle centred on the exit ended 200 m away)."""
    import math

    import numpy as np

    from tic3_mav.mission import to_mission
    from tic3_mav.scenario import load_scenario
    from tic3_mav.trajectory import Trajectory
    from tic3_mav.waypoints import to_waypoints

    s = load_scenario(write_scenario(replace=[
        ("turn_radius_m = 50", "turn_radius_m = 200"),
        ("exit = { xy = [1900, 1000], t_min = 10 }",
         "exit = { xy = [1900, 1000], t_min = 25, distance_tolerance_m = 100, time_tolerance_s = 60 }")]))
    v = s.problem.vehicle("a")
    d = math.hypot(v.exit.x_m - v.entry.x_m, v.exit.y_m - v.entry.y_m)
    t = np.linspace(0.0, d / v.speed_m_s, 40)
    u = t / t[-1]
    h = np.full(40, math.atan2(v.exit.y_m - v.entry.y_m, v.exit.x_m - v.entry.x_m))
    tr = Trajectory("a", t, v.entry.x_m + u * (v.exit.x_m - v.entry.x_m), v.entry.y_m + u * (v.exit.y_m - v.entry.y_m),
                    h, np.zeros(40))
    m = to_mission(to_waypoints(tr, tolerance_m=1.0), v, s.problem.frame)
    assert any(it.command == 19 for it in m.items)
    r = run_replay(s, None, [m], wall_time_limit_s=60.0)
    a = r.vehicles[0]
    assert a.completed and a.track is not None
    end_d = math.hypot(a.track.x_m[-1] - v.exit.x_m, a.track.y_m[-1] - v.exit.y_m)
    assert end_d <= v.exit.distance_tolerance_m, end_d
    assert a.within_exit_tolerance, (a.exit_error_m, a.exit_time_error_s)


def test_the_wall_limit_counts_the_upload(monkeypatch) -> None:
    """An upload that takes 1 s of the replay's clock and a 1.2 s wall limit: the flight gets what is left
    (it used to get the whole 1.2 s after the upload). The second is added to the clock the replay reads
    (no sleep), and the flight is measured in simulated time against the budget the code reports, so a
    loaded machine cannot fail this (it only flies less)."""
    import time
    import types

    import tic3_mav.fly.replay as replay_mod

    shift = [0.0]
    monkeypatch.setattr(replay_mod, "time", types.SimpleNamespace(monotonic=lambda: time.monotonic() + shift[0]))
    real = replay_mod._upload_all

    def slow_upload(*a, **kw):
        shift[0] += 1.0
        return real(*a, **kw)

    monkeypatch.setattr(replay_mod, "_upload_all", slow_upload)
    m = sample_mission(legs=8)
    speedup, limit_s = 10.0, 1.2
    r = run_replay(None, None, [m], speedup=speedup, sim_time_limit_s=3000.0, wall_time_limit_s=limit_s)
    assert not r.all_complete
    assert r.upload_wall_s >= 1.0  # the code's own account of the upload
    # at most the 0.2 s left after the upload was flown (counting it after the upload would fly 1.2 s, 12 s of
    # simulated time); half the whole budget is the bound, a margin for a slow last poll
    assert r.sim_s <= 0.5 * speedup * limit_s, (r.sim_s, r.wall_s, r.upload_wall_s)
