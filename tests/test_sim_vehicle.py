"""The kinematic model alone (no sockets): it flies the item types the missions stage emits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.testing import sample_mission, spec_for
from sim.vehicle import FlightPhase, VehicleModel, VehicleSpec
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import MissionItem, deg_to_e7

pytestmark = pytest.mark.sim


def fly(model: VehicleModel, *, dt_s: float = 0.1, limit_s: float = 3600.0):
    """Run to mission completion; returns (reached seqs, xy track, turn rates)."""
    reached, xy, rates = [], [], []
    while not model.mission_complete and model.state.t_s < limit_s:
        ev = model.step(dt_s)
        reached += ev.reached
        xy.append((model.state.x_m, model.state.y_m))
        rates.append(model.state.turn_rate_rad_s)
    return reached, np.array(xy), np.array(rates)


@pytest.mark.parametrize("kind", ["fixed_wing", "multirotor", "surface"])
def test_each_kind_flies_its_sample_mission_to_completion(kind: str) -> None:
    m = sample_mission(kind=kind, speed_m_s=12.0 if kind != "fixed_wing" else 20.0)
    model = VehicleModel(spec_for(m))
    model.set_mission(m.items)
    assert model.start_mission()
    reached, _xy, _ = fly(model)
    assert model.mission_complete
    nav = [it.seq for it in m.items[1:] if it.command != 178]
    assert reached == nav, f"{kind}: reached {reached}, expected every navigation item in order {nav}"
    if kind == "multirotor":
        assert model.phase == FlightPhase.LANDED and model.state.alt_m == pytest.approx(0.0, abs=0.05)


def test_turn_rate_never_exceeds_v_over_rho_and_waypoints_are_passed_close() -> None:
    m = sample_mission(kind="fixed_wing", speed_m_s=25.0, spacing_m=400.0, leg_m=1500.0)
    spec = spec_for(m, turn_radius_m=150.0)
    model = VehicleModel(spec)
    model.set_mission(m.items)
    model.start_mission()
    _, xy, rates = fly(model)
    assert np.max(np.abs(rates)) <= 25.0 / 150.0 + 1e-9
    frame = LocalFrame.at(m.home_lat_deg, m.home_lon_deg)
    for it in m.items[1:]:
        if it.command == 16:
            p = np.array(frame.point_to_local(it.lat_deg, it.lon_deg))
            d = np.min(np.hypot(*(xy - p).T))
            assert d <= (it.param2 or spec.acceptance_radius_m) + 1.0, f"waypoint {it.seq} missed by {d:.0f} m"


def test_speed_change_item_is_honoured() -> None:
    m = sample_mission(kind="fixed_wing", speed_m_s=33.0)
    model = VehicleModel(spec_for(m))
    model.set_mission(m.items)
    model.start_mission()
    for _ in range(50):
        model.step(0.1)
    assert model.state.speed_m_s == pytest.approx(33.0)


def test_loiter_time_holds_for_its_duration() -> None:
    m = sample_mission(kind="fixed_wing", loiter_s=45.0)
    model = VehicleModel(spec_for(m))
    model.set_mission(m.items)
    model.start_mission()
    t_loiter = None
    last = len(m.items) - 1
    while not model.mission_complete:
        model.step(0.1)
        if model.current_seq == last and t_loiter is None and model._loiter_started_s is not None:
            t_loiter = model.state.t_s
    assert model.state.t_s - t_loiter == pytest.approx(45.0, abs=0.25)


def test_model_is_deterministic() -> None:
    m = sample_mission()
    runs = []
    for _ in range(2):
        model = VehicleModel(spec_for(m))
        model.set_mission(m.items)
        model.start_mission()
        runs.append(fly(model)[1])
    assert np.array_equal(runs[0], runs[1])


def test_rtl_brings_a_boat_home_and_stops() -> None:
    m = sample_mission(kind="surface", speed_m_s=5.0)
    model = VehicleModel(spec_for(m))
    model.set_mission(m.items)
    model.start_mission()
    for _ in range(600):
        model.step(0.1)
    model.rtl()
    for _ in range(5000):
        model.step(0.1)
    assert math.hypot(model.state.x_m, model.state.y_m) < 1.0 and model.state.speed_m_s == 0.0


@settings(max_examples=25, deadline=None)
@given(x=st.floats(-3000, 3000), y=st.floats(-3000, 3000), heading=st.floats(-math.pi, math.pi),
       rho=st.floats(20.0, 400.0))
def test_any_single_waypoint_is_reached_with_bounded_turn_rate(x: float, y: float, heading: float, rho: float) -> None:
    spec = VehicleSpec("v", 1, "fixed_wing", 10.0, 10.0, cruise_speed_m_s=20.0, turn_radius_m=rho, altitude_m=50.0,
                       initial_heading_rad=heading)
    model = VehicleModel(spec)
    lat, lon = model.frame.point_to_wgs84(x, y)
    home = MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, deg_to_e7(10.0), deg_to_e7(10.0), 0.0)
    wp = MissionItem(1, 3, 16, 0, 1, 0, 30.0, 0, 0, deg_to_e7(lat), deg_to_e7(lon), 50.0)
    model.set_mission((home, wp))
    model.start_mission()
    _, _, rates = fly(model, dt_s=0.2, limit_s=2000.0)
    assert model.mission_complete
    assert np.max(np.abs(rates), initial=0.0) <= 20.0 / rho + 1e-9


@pytest.mark.parametrize(("radius_param", "clockwise"), [(200.0, True), (-200.0, False), (0.0, True)])
def test_loiter_direction_follows_the_sign_of_the_radius(radius_param: float, clockwise: bool) -> None:
    m = sample_mission(kind="fixed_wing", loiter_s=120.0)
    last = m.items[-1]
    items = (*m.items[:-1], MissionItem(last.seq, last.frame, last.command, 0, 1, 120.0, 0.0, radius_param, 0.0,
                                        last.x, last.y, last.z))
    model = VehicleModel(spec_for(m, turn_radius_m=100.0))
    model.set_mission(items)
    model.start_mission()
    rates = []
    while not model.mission_complete:
        model.step(0.1)
        if model._loiter_started_s is not None:
            rates.append(model.state.turn_rate_rad_s)
    assert (np.mean(rates) < 0) == clockwise  # negative turn rate = clockwise in the x-east/y-north frame


def test_a_plane_waiting_for_its_start_circles_through_its_entry_point() -> None:
    from dataclasses import replace

    m = sample_mission(kind="fixed_wing")
    spec = replace(spec_for(m, turn_radius_m=80.0), circle_before_start=True)
    model = VehicleModel(spec)
    model.set_mission(m.items)
    xy = []
    for _ in range(600):
        model.step(0.1)
        xy.append((model.state.x_m, model.state.y_m))
    xy = np.array(xy)
    assert model.phase == FlightPhase.IDLE and model.state.speed_m_s == pytest.approx(spec.cruise_speed_m_s)
    assert np.min(np.hypot(*xy.T)) < 5.0  # passes over the start point each turn
    assert np.max(np.hypot(*xy.T)) == pytest.approx(2 * spec.loiter_radius_m, rel=0.1)


@pytest.mark.parametrize(("kind", "end_cmd"), [("fixed_wing", 21), ("multirotor", 20), ("surface", 20)])
def test_missions_ending_in_land_or_rtl_complete_on_the_ground_or_at_home(kind: str, end_cmd: int) -> None:
    m = sample_mission(kind=kind, speed_m_s=15.0 if kind == "fixed_wing" else 6.0, altitude_m=60.0)
    body = [it for it in m.items if it.command not in (19, 21)]
    last = body[-1]
    if end_cmd == 21:
        end = MissionItem(len(body), 3, 21, 0, 1, 0, 0, 0, math.nan, last.x, last.y, 0.0)
    else:
        end = MissionItem(len(body), 2, 20, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
    model = VehicleModel(spec_for(m, turn_radius_m=60.0 if kind == "fixed_wing" else 1.0))
    model.set_mission((*body, end))
    model.start_mission()
    reached, _, _ = fly(model, dt_s=0.1, limit_s=4000.0)
    assert model.mission_complete and reached[-1] == end.seq
    for _ in range(2000):  # what follows the end: landed, or home
        model.step(0.1)
    if kind == "surface":
        assert math.hypot(model.state.x_m, model.state.y_m) < 2.0 and model.state.speed_m_s == 0.0
    else:
        assert model.phase == FlightPhase.LANDED and model.state.alt_m == pytest.approx(0.0, abs=0.05)


def test_a_fixed_wing_on_the_ground_does_not_start_a_mission_without_a_takeoff_item() -> None:
    """ArduPlane 4.5 (servos.cpp Plane::suppress_throttle): in AUTO, outside a take-off, the throttle stays
    suppressed until the plane is 10 m above home or moves at 5 m/s, so a plane standing on the runway with a
    mission that begins with NAV_WAYPOINT never moves (measured on SITL, issue 14). With NAV_TAKEOFF first it
    runs straight ahead, climbs to the take-off altitude and goes on with the mission."""
    from dataclasses import replace

    from tic3_mav.mission import MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT

    m = sample_mission(kind="fixed_wing")
    spec = replace(spec_for(m), airborne_start=False, climb_rate_m_s=5.0)
    model = VehicleModel(spec)
    assert model.on_ground
    model.set_mission(m.items)
    assert model.start_mission()  # AUTO is accepted ...
    x0, y0 = model.state.x_m, model.state.y_m
    for _ in range(600):
        model.step(0.1)
    # ... but the plane stays where it stands, on the ground
    assert (model.state.x_m, model.state.y_m) == (x0, y0) and model.state.alt_m == 0.0
    assert model.current_seq == 1 and not model.mission_complete

    home = m.items[0]
    takeoff = MissionItem(1, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF, 1, 1, 15.0, 0.0, 0.0, math.nan,
                          home.x, home.y, 50.0)
    rest = tuple(replace(it, seq=it.seq + 1, current=0) for it in m.items[1:])
    model = VehicleModel(spec)
    model.set_mission((home, takeoff, *rest))
    assert model.start_mission()
    h0 = model.state.heading_rad
    t = 0.0
    while model.current_seq == 1 and t < 60:
        model.step(0.1)
        t += 0.1
        if model.state.alt_m < 49:
            assert model.state.heading_rad == pytest.approx(h0)  # straight ahead during the climb
    assert model.current_seq > 1 and model.state.alt_m >= 49.5
    assert t == pytest.approx(50.0 / 5.0, abs=0.3)  # 50 m at 5 m/s
    fly(model)
    assert model.mission_complete
