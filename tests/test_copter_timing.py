"""ArduCopter's waypoint timing (tic3_mav.copter_timing), the mock copter that flies it, and the open-loop timing
warnings of ``tic3 plan`` (tic3_mav.export.flown_timing)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim.vehicle import VehicleModel, VehicleSpec
from tic3_mav.copter_timing import (
    COPTER_ACCEL_M_S2,
    COPTER_JERK_M_S3,
    corner_speed_m_s,
    deflection_rad,
    leg_time_s,
    route_times_s,
)
from tic3_mav.export.flown_timing import FlownTiming, timing_warnings
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
    deg_to_e7,
)

HOME = (51.979, 5.62)


def test_corner_speed_falls_with_the_turn_from_cruise_to_a_stop() -> None:
    v = 12.0
    speeds = [corner_speed_m_s(math.radians(a), v) for a in (0, 10, 45, 90, 135, 180)]
    assert speeds[0] == v
    assert all(a >= b for a, b in itertools.pairwise(speeds))
    assert speeds[-1] == pytest.approx(0.0, abs=1e-9)
    # the S-curve blend of a 90° corner at ArduCopter's defaults (jerk 1 m/s³, radius 2 m): mid point
    # 2 (j τ³/6) sin 45° = 2 m, speed 2 (j τ²/2) cos 45° = 2.94 m/s (ArduCopter 4.5.6 SITL: 2.9 m/s)
    tau = (6 * 2.0 / (2 * 1.0 * math.sin(math.pi / 4))) ** (1 / 3)
    assert speeds[3] == pytest.approx(2 * 0.5 * tau * tau * math.cos(math.pi / 4), rel=1e-6)
    assert speeds[3] == pytest.approx(2.94, abs=0.01)
    # without the jerk limit, the constant-acceleration blend of before: sqrt(4 a r / sin 45°) cos 45°
    assert corner_speed_m_s(math.pi / 2, v, jerk_m_s3=1e9) == pytest.approx(
        math.sqrt(4 * 2.5 * 2.0 / math.sin(math.pi / 4)) * math.cos(math.pi / 4), rel=1e-3)
    # a wider WPNAV_RADIUS takes corners faster
    assert corner_speed_m_s(math.pi / 2, v, radius_m=10.0) > speeds[3]


def test_a_leg_from_rest_to_rest_costs_v_over_a_plus_a_over_j_more_than_cruising_it() -> None:
    v, a, j, d = 12.0, COPTER_ACCEL_M_S2, COPTER_JERK_M_S3, 1000.0
    # each S-curve speed change of v takes v/a + a/j at its mean speed v/2: two of them cost v/a + a/j
    assert leg_time_s(d, 0.0, 0.0, v, accel_m_s2=a) == pytest.approx(d / v + v / a + a / j, rel=1e-6)
    assert leg_time_s(d, v, v, v) == pytest.approx(d / v)
    # without the jerk limit: the trapezoid of before, and a short leg's triangle 2 sqrt(d / a)
    assert leg_time_s(d, 0.0, 0.0, v, accel_m_s2=a, jerk_m_s3=1e9) == pytest.approx(d / v + v / a, rel=1e-6)
    assert leg_time_s(10.0, 0.0, 0.0, v, accel_m_s2=a, jerk_m_s3=1e9) == pytest.approx(2 * math.sqrt(10.0 / a),
                                                                                      rel=1e-4)
    # a short leg with the jerk limit: two changes to a peak p that cover it, p/2 · 2·2 sqrt(p / j) each = 10 m
    t = leg_time_s(10.0, 0.0, 0.0, v, accel_m_s2=a)
    p = (10.0 / 2 / math.sqrt(1.0 / j)) ** (2 / 3)  # p · sqrt(p / j) = 5 (p < a² / j)
    assert t == pytest.approx(4 * math.sqrt(p / j), rel=1e-4)


def test_the_s_curve_speed_profile_is_continuous_and_covers_its_distance() -> None:
    from tic3_mav.copter_timing import change_distance_m, change_speed_at_m_s, change_time_s

    for v0, v1 in ((0.0, 13.8), (13.8, 2.9), (5.0, 6.0), (3.0, 0.0)):
        T = change_time_s(v1 - v0)
        ts = np.linspace(0.0, T, 20001)
        vs = np.array([change_speed_at_m_s(t, v0, v1) for t in ts])
        assert vs[0] == pytest.approx(v0) and vs[-1] == pytest.approx(v1)
        assert np.max(np.abs(np.diff(vs))) < 1e-2
        assert np.max(np.abs(np.diff(vs))) / (ts[1] - ts[0]) <= COPTER_ACCEL_M_S2 + 1e-6  # the accel limit
        assert float(np.trapezoid(vs, ts)) == pytest.approx(change_distance_m(v0, v1), rel=1e-6)


@given(st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=2, max_size=8),
       st.floats(1.0, 20.0))
def test_a_route_never_takes_less_than_at_constant_speed(pts: list[tuple[float, float]], v: float) -> None:
    t = route_times_s(pts, v)
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(pts))
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(t))
    assert t[-1] >= length / v - 1e-6


def _copter_mission(points: list[tuple[float, float]], *, speed_m_s: float = 12.0, hold_s: float = 0.0
                    ) -> tuple[tuple[MissionItem, ...], LocalFrame]:
    frame = LocalFrame.at(*HOME)
    def wgs(xy: tuple[float, float]) -> tuple[int, int]:
        lat, lon = frame.point_to_wgs84(*xy)
        return deg_to_e7(lat), deg_to_e7(lon)

    items = [MissionItem(0, 0, MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, *wgs((0.0, 0.0)), 0.0)]
    items.append(MissionItem(1, 3, MAV_CMD_NAV_TAKEOFF, 1, 1, 0, 0, 0, math.nan, *wgs(points[0]), 30.0))
    items.append(MissionItem(2, 2, MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, speed_m_s, -1, 0, 0, 0, 0.0))
    for i, p in enumerate(points[1:]):
        h = hold_s if i == 0 and len(points) > 2 else 0.0
        items.append(MissionItem(len(items), 3, MAV_CMD_NAV_WAYPOINT, 0, 1, h, 2.0, 0, math.nan, *wgs(p), 30.0))
    items.append(MissionItem(len(items), 3, MAV_CMD_NAV_LAND, 0, 1, 0, 0, 0, math.nan, *wgs(points[-1]), 0.0))
    return tuple(items), frame


def _flight_s(points: list[tuple[float, float]], **kw: float) -> float:
    """Seconds from the end of the climb to the last waypoint, flown by the mock copter."""
    items, _ = _copter_mission(points, **kw)
    spec = VehicleSpec(name="q", sysid=1, kind="multirotor", home_lat_deg=HOME[0], home_lon_deg=HOME[1],
                       cruise_speed_m_s=12.0, turn_radius_m=10.0, altitude_m=30.0, climb_rate_m_s=2.5)
    model = VehicleModel(spec)
    model.set_mission(items)
    assert model.start_mission()
    last = len(items) - 2
    t_climbed = None
    while model.state.t_s < 1000:
        ev = model.step(0.05)
        if t_climbed is None and 1 in ev.reached:
            t_climbed = model.state.t_s
        if last in ev.reached:
            assert t_climbed is not None
            return model.state.t_s - t_climbed
    raise AssertionError("the copter never reached its last waypoint")


def test_the_mock_copter_slows_for_corners_as_the_model_times_them() -> None:
    straight = [(0.0, 0.0), (0.0, 300.0), (0.0, 600.0)]
    corner = [(0.0, 0.0), (0.0, 300.0), (300.0, 300.0)]
    reverse = [(0.0, 0.0), (0.0, 300.0), (0.0, 0.0)]
    t_straight, t_corner, t_reverse = (_flight_s(p) for p in (straight, corner, reverse))
    # a waypoint straight ahead costs nothing; the mock takes what the model says, within 2 s of 55-70 s
    for pts, t in ((straight, t_straight), (corner, t_corner), (reverse, t_reverse)):
        predicted = route_times_s(pts, 12.0)[-1]
        assert t == pytest.approx(predicted, abs=2.0), (pts, t, predicted)
    assert t_straight < t_corner < t_reverse
    # one more stop and start: v/a + a/j (two S-curve speed changes of v at v/2 instead of cruising)
    assert t_reverse - t_straight == pytest.approx(12.0 / COPTER_ACCEL_M_S2 + COPTER_ACCEL_M_S2 / COPTER_JERK_M_S3,
                                                   abs=1.5)


def test_a_hold_stops_the_copter() -> None:
    pts = [(0.0, 0.0), (0.0, 300.0), (0.0, 600.0)]
    t = _flight_s(pts, hold_s=10.0)
    assert t == pytest.approx(route_times_s(pts, 12.0, stops=[False, True, False])[-1] + 10.0, abs=2.0)
    assert t > _flight_s(pts) + 10.0 + 0.8 * 12.0 / COPTER_ACCEL_M_S2


def _flight(name: str, t: list[float], xy: list[tuple[float, float]]) -> FlownTiming:
    return FlownTiming(name, tuple(t), tuple(p[0] for p in xy), tuple(p[1] for p in xy), (0.0,) * len(t), 0.0,
                       12.0)


def test_timing_warnings_name_a_predicted_exit_miss_and_a_predicted_conflict(small_field_scenario) -> None:
    problem = small_field_scenario.problem
    q1, q2 = problem.vehicles[0], problem.vehicles[1]
    # quad1 crosses quad2's path 100 s late; quad2 is there then: predicted together
    f1 = _flight(q1.name, [0.0, 100.0, 1300.0], [(0.0, 0.0), (500.0, 500.0), (q1.exit.x_m, q1.exit.y_m)])
    f2 = _flight(q2.name, [0.0, 100.0, 1190.0], [(500.0, 0.0), (500.0, 500.0), (q2.exit.x_m, q2.exit.y_m)])
    warns = timing_warnings(problem, [(q1, f1, 1190.0), (q2, f2, 1190.0)])
    assert any(w.startswith(f"{q1.name}:") and "+110 s" in w for w in warns), warns
    assert any(w.startswith(f"{q1.name}/{q2.name}:") and "0 m apart at t = 100 s" in w for w in warns), warns
    # on time and apart: nothing to say
    f2b = _flight(q2.name, [0.0, 100.0, 1190.0], [(900.0, 0.0), (900.0, 300.0), (q2.exit.x_m, q2.exit.y_m)])
    f1b = _flight(q1.name, [0.0, 100.0, 1190.0], [(0.0, 0.0), (300.0, 300.0), (q1.exit.x_m, q1.exit.y_m)])
    assert timing_warnings(problem, [(q1, f1b, 1190.0), (q2, f2b, 1190.0)]) == []


def test_deflection() -> None:
    assert deflection_rad((0, 0), (1, 0), (2, 0)) == 0.0
    assert deflection_rad((0, 0), (1, 0), (1, 1)) == pytest.approx(math.pi / 2)
    assert deflection_rad((0, 0), (1, 0), (0, 0)) == pytest.approx(math.pi)
    assert np.isfinite(deflection_rad((0, 0), (0, 0), (1, 1)))


def test_a_short_leg_peaks_as_an_s_curve_from_rest_to_rest_and_the_mock_flies_it() -> None:
    """ArduCopter plans every leg from rest to rest (SCurve::add_segments: the speed-up within half the leg), so a
    40 m leg tops out at the speed an S-curve reaches in 20 m (8.9 m/s), whatever the corner before it leaves it
    with; the mock flies a zigzag of such legs as the model times it."""
    from tic3_mav.copter_timing import braking_speed_m_s, change_distance_m, leg_peak_m_s

    top = leg_peak_m_s(40.0, 12.0)
    assert top == pytest.approx(braking_speed_m_s(20.0, 0.0)) and top < 12.0
    assert change_distance_m(0.0, top) == pytest.approx(20.0)
    assert leg_peak_m_s(1000.0, 12.0) == 12.0
    zigzag = [(0.0, 0.0), (0.0, 40.0), (40.0, 40.0), (40.0, 80.0), (80.0, 80.0), (80.0, 120.0)]
    assert _flight_s(zigzag) == pytest.approx(route_times_s(zigzag, 12.0)[-1], abs=2.0)
