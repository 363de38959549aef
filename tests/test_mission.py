"""to_mission: the item sequences per vehicle kind, home handling, and the MAVSDK upload preconditions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.mission_fixtures import mixed_scenario
from tic3_mav.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_MISSION,
    ardupilot_loiter_turns_radius_m,
    ardupilot_loiter_turns_stored,
    deg_to_e7,
    fence_for_problem,
    to_mission,
    waypoint_acceptance_m,
)
from tic3_mav.trajectory import Loiter, Trajectory
from tic3_mav.waypoints import to_waypoints


@pytest.fixture(scope="module")
def scen(tmp_path_factory):
    return mixed_scenario(tmp_path_factory.mktemp("m"))


def _straight(v, *, duration_s: float) -> Trajectory:
    """Entry to exit in a straight line taking ``duration_s`` (early when shorter than the task)."""
    t = np.linspace(v.entry.t_s, v.entry.t_s + duration_s, 50)
    u = (t - t[0]) / duration_s
    x = v.entry.x_m + u * (v.exit.x_m - v.entry.x_m)
    y = v.entry.y_m + u * (v.exit.y_m - v.entry.y_m)
    h = np.full(50, math.atan2(v.exit.y_m - v.entry.y_m, v.exit.x_m - v.entry.x_m))
    return Trajectory(v.name, t, x, y, h, np.zeros(50))


def _mission(scen, name, *, fw="ardupilot", on_time=True, **kw):
    p = scen.problem
    v = p.vehicle(name)
    d = math.hypot(v.exit.x_m - v.entry.x_m, v.exit.y_m - v.entry.y_m)
    dur = v.task_s if on_time else d / v.speed_m_s
    wp = to_waypoints(_straight(v, duration_s=dur), tolerance_m=1.0)
    if on_time:  # stretch the speed so the straight leg arrives on time
        v = replace(v, speed_m_s=d / v.task_s)
    return to_mission(wp, v, p.frame, firmware=fw, fence=fence_for_problem(p), **kw), v


def _check_invariants(m):
    assert [it.seq for it in m.items] == list(range(len(m.items)))
    assert sum(it.current for it in m.items) == 1
    assert all(it.autocontinue == 1 for it in m.items)


def test_fixed_wing_sequence(scen):
    m, v = _mission(scen, "wing")
    _check_invariants(m)
    cmds = [it.command for it in m.items]
    assert cmds == [MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT,
                    MAV_CMD_NAV_LOITER_UNLIM]
    home, entry, speed = m.items[:3]
    assert home.frame == MAV_FRAME_GLOBAL and home.current == 0 and home.z == pytest.approx(420.0)
    assert entry.current == 1 and entry.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT and entry.z == 120
    lat, lon = scen.problem.frame.point_to_wgs84(v.entry.x_m, v.entry.y_m)
    assert (entry.x, entry.y) == (deg_to_e7(lat), deg_to_e7(lon))
    assert speed.frame == MAV_FRAME_MISSION and speed.params[:3] == (0.0, pytest.approx(v.speed_m_s), -1.0)
    # Acceptance radius: 2 s of flight, at least 10 % of the turn radius.
    assert entry.param2 == pytest.approx(max(2 * v.speed_m_s, 6.0), abs=0.05)
    assert m.items[-1].param3 == pytest.approx(60.0)  # loiter on the turn radius


def test_fixed_wing_early_arrival_loiters_until_exit_time(scen):
    m, v = _mission(scen, "wing", on_time=False)
    _check_invariants(m)
    loiter = [it for it in m.items if it.command == MAV_CMD_NAV_LOITER_TIME]
    assert len(loiter) == 1
    d = math.hypot(v.exit.x_m - v.entry.x_m, v.exit.y_m - v.entry.y_m)
    wait = v.task_s - d / v.speed_m_s
    lap = 2 * math.pi * v.turn_radius_m / v.speed_m_s
    # whole laps nearest the wait (the vehicle leaves the loiter at the exit point), at most half a lap off
    laps = loiter[0].param1 / lap
    assert loiter[0].param1 == pytest.approx(round(laps) * lap, abs=0.06) and round(laps) >= 1
    assert abs(loiter[0].param1 - wait) <= lap / 2 + 0.1
    assert m.extras["wait_at_exit_s"] == pytest.approx(loiter[0].param1, abs=0.1)
    # the circle (radius ρ) passes through the exit point, tangent to the arrival direction
    cx, cy = scen.problem.frame.point_to_local(loiter[0].lat_deg, loiter[0].lon_deg)
    assert math.hypot(cx - v.exit.x_m, cy - v.exit.y_m) == pytest.approx(v.turn_radius_m, abs=0.5)
    h = math.atan2(v.exit.y_m - v.entry.y_m, v.exit.x_m - v.entry.x_m)
    assert (cx - v.exit.x_m) * math.cos(h) + (cy - v.exit.y_m) * math.sin(h) == pytest.approx(0.0, abs=0.5)
    # straight path (no turn): on the right, clockwise (positive radius)
    assert loiter[0].param3 == pytest.approx(v.turn_radius_m)
    assert (cx - v.exit.x_m) * math.sin(h) - (cy - v.exit.y_m) * math.cos(h) > 0


def test_multirotor_takeoff_waypoints_land(scen):
    m, _ = _mission(scen, "quad")
    _check_invariants(m)
    cmds = [it.command for it in m.items]
    assert cmds[:3] == [MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_CHANGE_SPEED]
    assert cmds[-1] == MAV_CMD_NAV_LAND and m.items[-1].z == 0.0
    assert m.items[2].param1 == 1.0  # groundspeed
    assert m.items[1].z == 60 and m.items[1].current == 1


def test_multirotor_early_holds_at_exit(scen):
    m, _ = _mission(scen, "quad", on_time=False)
    last_wp = [it for it in m.items if it.command == MAV_CMD_NAV_WAYPOINT][-1]
    assert last_wp.param1 > 60  # hold time in seconds
    assert not any(it.command == MAV_CMD_NAV_LOITER_TIME for it in m.items)


def test_surface_altitude_zero_and_rtl(scen):
    m, _ = _mission(scen, "boat")
    _check_invariants(m)
    assert m.items[-1].command == MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert all(it.z == 0.0 for it in m.items[1:])
    assert not any(it.command in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND) for it in m.items)


def test_px4_style_has_no_home_item(scen):
    m, _ = _mission(scen, "quad", fw="px4")
    _check_invariants(m)
    assert m.items[0].command == MAV_CMD_NAV_TAKEOFF and m.items[0].current == 1
    assert m.mav_autopilot == 12
    m2, _ = _mission(scen, "quad", fw="ardupilot", include_home=False)
    assert m2.items[0].command == MAV_CMD_NAV_TAKEOFF


def test_altitude_frames(scen):
    amsl, _ = _mission(scen, "wing", altitude_frame="amsl")
    wp = amsl.items[1]
    assert wp.frame == MAV_FRAME_GLOBAL and wp.z == pytest.approx(420 + 120)
    terr, _ = _mission(scen, "wing", altitude_frame="terrain")
    assert terr.items[1].frame == MAV_FRAME_GLOBAL_TERRAIN_ALT and terr.items[1].z == 120
    with pytest.raises(ValueError, match="altitude frame"):
        _mission(scen, "wing", altitude_frame="agl")
    with pytest.raises(ValueError, match="firmware"):
        _mission(scen, "wing", fw="inav")


def test_fence_is_area_inclusion_plus_no_fly_exclusions(scen):
    fence = fence_for_problem(scen.problem)
    assert [f.inclusion for f in fence] == [True, False]
    assert len(fence[0].vertices_latlon) == 4 and len(fence[1].vertices_latlon) == 4
    lat, lon = scen.problem.frame.point_to_wgs84(1300, 500)
    assert min(math.hypot(a - lat, b - lon) for a, b in fence[1].vertices_latlon) < 1e-9
    items = _mission(scen, "wing")[0].fence_items()
    assert [int(i.param1) for i in items] == [4] * 8


def test_acceptance_never_swallows_the_next_waypoint():
    assert waypoint_acceptance_m(40.0, [100.0, 10.0, 100.0]) == [40.0, 4.5, 4.5, 40.0]


@pytest.mark.parametrize("name", ["wing", "quad", "boat"])
def test_camera_triggers_become_do_set_cam_trigg_dist_after_their_waypoint(scen, name):
    """DO_SET_CAM_TRIGG_DIST (206): param1 the distance in metres, param3 = 1 one photo at once (ArduPilot
    AP_Mission_Commands.cpp: set_trigger_distance(meters); take_picture() when trigger == 1); the item follows the
    navigation item of the waypoint the triggering starts / stops at, so it applies from that waypoint on."""
    from tic3_mav.mission import MAV_CMD_DO_SET_CAM_TRIGG_DIST
    from tic3_mav.trajectory import CameraTrigger

    p = scen.problem
    v = p.vehicle(name)
    wp = to_waypoints(_straight(v, duration_s=v.task_s), tolerance_m=1.0)
    assert wp.count == 2
    wp = wp.with_camera([CameraTrigger(0, 12.5), CameraTrigger(1, 0.0)])
    m = to_mission(wp, v, p.frame)
    _check_invariants(m)
    cams = [(i, it) for i, it in enumerate(m.items) if it.command == MAV_CMD_DO_SET_CAM_TRIGG_DIST]
    assert [(it.param1, it.param3, it.frame) for _, it in cams] == [(12.5, 1.0, MAV_FRAME_MISSION),
                                                                    (0.0, 0.0, MAV_FRAME_MISSION)]
    nav = [i for i, it in enumerate(m.items) if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF)][1:]
    # on: after the entry's navigation item (and the speed change), before the first leg's end
    assert nav[0] < cams[0][0] < nav[1] and m.items[cams[0][0] - 1].command in (MAV_CMD_DO_CHANGE_SPEED,
                                                                                 MAV_CMD_NAV_WAYPOINT)
    # off: right after the exit waypoint
    assert cams[1][0] == nav[1] + 1
    assert m.extras["expected_photos"] == 1 + math.floor(wp.length_m / 12.5 + 1e-9)
    from tic3_mav.mission import camera_plan_figures

    # the same count read back from the items alone (what the report and upload see in a .plan file)
    assert camera_plan_figures(m) == (m.extras["expected_photos"], 12.5)


def test_ardupilot_gets_the_loiter_radius_it_stores_and_px4_the_planned_one(scen):
    """ArduPilot keeps a NAV_LOITER_TURNS radius as whole metres to 255 m and tens of metres above (AP_Mission.cpp):
    tic3 sends the smallest such radius not below the planned one, so a download returns exactly what was sent
    (before: -1752.4 was sent and came back as -1750)."""
    v = scen.problem.vehicle("wing")
    wp = to_waypoints(_straight(v, duration_s=v.task_s), tolerance_m=1.0)
    wp = replace(wp, loiters=(Loiter(1, v.exit.x_m, v.exit.y_m, -1752.4, 2, 100.0),))
    for fw, radius in (("ardupilot", -1760.0), ("px4", -1752.4)):
        m = to_mission(wp, v, scen.problem.frame, firmware=fw)
        (lo,) = [it for it in m.items if it.command == 18]
        assert (lo.param1, lo.param3, lo.param4) == (2.0, radius, 1.0), fw
    assert ardupilot_loiter_turns_stored(2.0, -1760.0, 1.0) == (2.0, -1760.0, 1.0)


@pytest.mark.parametrize(("planned", "sent"), [(-1752.4, -1760.0), (1750.0, 1750.0), (200.4, 201.0), (255.0, 255.0),
                                               (255.2, 260.0), (-0.3, -1.0), (2549.9, 2550.0), (2550.0, 2550.0)])
def test_the_storable_loiter_radius_is_not_below_the_plan_and_reads_back_unchanged(planned, sent):
    r = ardupilot_loiter_turns_radius_m(planned)
    assert r == sent and abs(r) >= abs(planned)
    assert ardupilot_loiter_turns_stored(3.0, r, 1.0)[1] == r


def test_every_storable_radius_reads_back_unchanged_and_a_wider_loiter_gets_the_widest():
    for tenth in range(0, 25501, 7):
        r = ardupilot_loiter_turns_radius_m(tenth / 10.0)
        assert ardupilot_loiter_turns_stored(1.0, r, 0.0)[1] == r
        assert ardupilot_loiter_turns_stored(1.0, -r, 0.0)[1] == -r
    assert ardupilot_loiter_turns_radius_m(-7000.0) == -2550.0 == ardupilot_loiter_turns_stored(1, -7000.0, 1)[1]
    with pytest.raises(ValueError, match="finite"):
        ardupilot_loiter_turns_radius_m(math.nan)
