"""Routes around obstacles and on-time arrival (plan/transit.py): transits that never enter an obstacle,
loiters that arrive within tolerance, the distance field against the visibility graph."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, box

from tic3_mav.plan.dubins import (
    dubins_shortest,
    dubins_to_point,
    route_to_trajectory,
)
from tic3_mav.plan.transit import distance_field, loiter_until, route_clear, shortest_polyline, transit_route

RHO = 2500.0

coord = st.floats(-30_000, 30_000, allow_nan=False)
heading = st.floats(-math.pi, math.pi, allow_nan=False)

OBST = box(-17_000, -89_500, 17_000, 89_500)


def test_transit_around_the_paper_no_fly_zone():
    start, goal = (-60_000.0, 0.0, 0.0), (60_000.0, 0.0)
    direct = dubins_to_point(start, goal, RHO)
    assert not route_clear(direct, [OBST])
    r = transit_route(start, goal, RHO, [OBST])
    assert r is not None and route_clear(r, [OBST])
    e = r.end_pose()
    assert math.hypot(e[0] - goal[0], e[1] - goal[1]) < 1e-6
    # Not a wild detour: within a few turn radii of the shortest polyline around the box.
    poly = shortest_polyline(start[:2], goal, [OBST], margin_m=1.0)
    ref = LineString(poly).length
    assert ref < r.length_m < ref + 20 * RHO
    tr = route_to_trajectory("v", r, speed_m_s=111.0, t0_s=0.0, dt_s=5.0)
    assert tr.line().intersection(OBST).length == 0.0


def test_transit_direct_when_clear_and_none_when_trapped():
    r = transit_route((-60_000.0, -100_000.0, 0.0), (60_000.0, -100_000.0), RHO, [OBST])
    assert r is not None and r.length_m == pytest.approx(120_000.0)
    # Heading straight at the wall from 1 km away with a 2.5 km turn radius: no way out.
    assert transit_route((-18_000.0, 0.0, 0.0), (18_000.0, 0.0), RHO, [OBST]) is None


@settings(max_examples=40, deadline=None)
@given(st.floats(-80_000, 80_000), st.floats(-120_000, 120_000), heading,
       st.floats(-80_000, 80_000), st.floats(-120_000, 120_000))
def test_transit_never_enters_obstacle(x0, y0, h0, x1, y1):
    clear_start = OBST.distance(Point(x0, y0)) > 3 * RHO
    clear_goal = OBST.distance(Point(x1, y1)) > 0
    if not (clear_start and clear_goal):
        return
    r = transit_route((x0, y0, h0), (x1, y1), RHO, [OBST])
    assert r is not None, "with 3ρ of room at the start a clear route always exists"
    assert route_clear(r, [OBST])
    tr = route_to_trajectory("v", r, speed_m_s=111.0, t0_s=0.0, dt_s=10.0)
    assert tr.line().intersection(OBST).length <= 1e-6


@pytest.mark.parametrize("wait_s", [0.0, 30.0, 70.0, 100.0, 141.0, 400.0, 3_000.0, 20_000.0])
def test_loiter_until_arrives_within_tolerance(wait_s):
    base = dubins_to_point((0.0, 0.0, 0.3), (100_000.0, 20_000.0), RHO)
    due = base.length_m / 111.0 + wait_s
    r = loiter_until(base, speed_m_s=111.0, t0_s=0.0, due_t_s=due, tolerance_s=60.0, radius_m=RHO)
    arrive = r.length_m / 111.0
    assert abs(arrive - due) <= 60.0
    e = r.end_pose()
    assert math.hypot(e[0] - 100_000.0, e[1] - 20_000.0) < 1e-6
    assert r.max_abs_curvature_1_m <= 1 / RHO * (1 + 1e-12)
    assert r.length_m >= base.length_m


def test_loiter_avoids_obstacles():
    # Arriving early right next to the no-fly box: the circle must be on the free side.
    base = dubins_to_point((30_000.0, -60_000.0, math.pi / 2), (20_000.0, 0.0), RHO)
    due = base.length_m / 111.0 + 2_000.0
    r = loiter_until(base, speed_m_s=111.0, t0_s=0.0, due_t_s=due, tolerance_s=60.0, radius_m=RHO,
                     obstacles=[OBST])
    assert abs(r.length_m / 111.0 - due) <= 60.0
    assert route_clear(r, [OBST])


def test_loiter_at_a_point_along_the_route():
    base = dubins_to_point((0.0, 0.0, 0.0), (100_000.0, 0.0), RHO)
    r = loiter_until(base, speed_m_s=111.0, t0_s=0.0, due_t_s=base.length_m / 111.0 + 1_000.0,
                     tolerance_s=60.0, radius_m=RHO, at_m=30_000.0)
    assert abs(r.length_m / 111.0 - (base.length_m / 111.0 + 1_000.0)) <= 60.0
    assert r.end_pose()[:2] == pytest.approx((100_000.0, 0.0), abs=1e-6)
    # Before the loiter the route is unchanged.
    assert r.pose_at(29_000.0) == pytest.approx(base.pose_at(29_000.0))


def test_distance_field_matches_visibility_graph():
    goal = (60_000.0, 10_000.0)
    field = distance_field(goal, [OBST], margin_m=3 * RHO)
    for start in [(-60_000.0, 0.0), (-30_000.0, 80_000.0), (0.0, -120_000.0), (40_000.0, 40_000.0)]:
        poly = shortest_polyline(start, goal, [OBST], margin_m=3 * RHO)
        ref = LineString(poly).length if len(poly) > 1 else 0.0
        # The field tests visibility against the obstacle itself, the polyline against a half-margin
        # inflation: it is a lower bound, and close.
        assert field.distance_m(start) <= ref + 1e-6
        assert field.distance_m(start) >= ref - 4 * RHO
    assert field.distance_m((60_000.0, -100_000.0)) == pytest.approx(math.dist((60_000.0, -100_000.0), goal))


@pytest.mark.parametrize("wait_s", [70.0, 100.0, 130.0])
def test_short_wait_keeps_a_prescribed_end_heading(wait_s):
    base = dubins_shortest((0.0, 0.0, 0.3), (100_000.0, 20_000.0, -1.0), RHO)
    due = base.length_m / 111.0 + wait_s
    r = loiter_until(base, speed_m_s=111.0, t0_s=0.0, due_t_s=due, tolerance_s=30.0, radius_m=RHO,
                     keep_end_heading=True)
    assert abs(r.length_m / 111.0 - due) <= 30.0
    e = r.end_pose()
    assert math.hypot(e[0] - 100_000.0, e[1] - 20_000.0) < 1e-6
    assert abs(math.remainder(e[2] - -1.0, 2 * math.pi)) < 1e-6
