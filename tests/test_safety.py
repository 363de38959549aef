"""tic3_mav/plan/safety.py: the margins every planner plans with and the timed exit route they share.

Problem: tests/planning_fixtures.small_problem (6 x 4 km, a 800 x 1000 m no-fly box in the middle, two fixed
wings at 100 m altitude, 20 m/s, ρ 100 m, footprint 400 m, due at their exits at t = 700 s ± 30 s).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.planning_fixtures import small_problem
from tic3_mav.errors import PlanningError
from tic3_mav.plan import dubins, transit
from tic3_mav.plan.safety import (
    ALONG_TRACK_ERROR_S,
    FENCE_MARGIN_M,
    final_approach,
    no_fly_margin_m,
    route_obstacles,
    separation_margin_m,
    timed_exit_route,
)

P = small_problem()
A, B = P.vehicles


def test_separation_margin_default_and_setting():
    tol = P.mission.tolerance_m(A)  # 2 % of the 400 m footprint
    assert separation_margin_m(P) == pytest.approx(max(0.1 * P.d_safe_m, 2 * (tol + ALONG_TRACK_ERROR_S * 20.0)))
    apart = dataclasses.replace(P, vehicles=(A, dataclasses.replace(B, altitude_m=200.0)))
    assert separation_margin_m(apart) == pytest.approx(0.1 * P.d_safe_m)  # nobody shares an altitude
    assert separation_margin_m(P.with_planner(separation_margin_m=5.0)) == 5.0


def test_no_fly_margin_default_and_setting():
    tol = P.mission.tolerance_m(A)
    assert no_fly_margin_m(P, A) == pytest.approx(max(0.1 * A.turn_radius_m, 2 * tol) + FENCE_MARGIN_M)
    assert no_fly_margin_m(P.with_planner(no_fly_margin_m=50.0), A) == 50.0


def test_route_obstacles_grow_the_zones_but_not_over_a_near_point():
    m = no_fly_margin_m(P, A)
    (grown,) = route_obstacles(P, A, [(0.0, 0.0)])
    box = P.no_fly_union
    assert grown.contains(shapely.Point(2600 - 0.9 * m, 2000))
    assert not grown.contains(shapely.Point(2600 - 1.1 * m, 2000))
    # a point 10 m from the zone: the margin shrinks to 9 m so that the point stays outside
    (near,) = route_obstacles(P, A, [(2590.0, 2000.0)])
    assert not near.contains(shapely.Point(2590.0, 2000.0)) and near.contains(shapely.Point(2592.0, 2000.0))
    assert near.buffer(-1e-6).within(grown) and box.within(near)
    inside = route_obstacles(P.with_planner(keep_inside_area=True), A, [(0.0, 0.0)])
    assert len(inside) == 2 and inside[1].contains(shapely.Point(-10.0, 2000.0))


def _arrival_s(route: dubins.Route, t0_s: float) -> float:
    return t0_s + route.length_m / A.speed_m_s


@settings(max_examples=12, deadline=None)
@given(st.floats(200, 5800), st.floats(200, 3800), st.floats(-math.pi, math.pi), st.floats(0, 300))
def test_timed_exit_route_is_clear_and_on_time(x, y, heading, t0):
    """From anywhere outside the grown zone, at any time that leaves room: clear of the zone grown by the
    margin, at the exit, within half of α_t of the exit time."""
    margin = no_fly_margin_m(P, A)
    if P.no_fly_union.distance(shapely.Point(x, y)) < 2 * margin:
        return
    route = timed_exit_route(P, A, (x, y, heading), t0)
    end = route.end_pose()
    assert math.hypot(end[0] - A.exit.x_m, end[1] - A.exit.y_m) < 1.0
    assert abs(_arrival_s(route, t0) - A.exit.t_s) <= 0.5 * A.exit.time_tolerance_s + 1e-6
    assert transit.route_clear(route, route_obstacles(P, A, [(x, y), (A.exit.x_m, A.exit.y_m)]))


def test_timed_exit_route_refuses_an_exit_out_of_reach():
    with pytest.raises(PlanningError, match="cannot reach its exit"):
        timed_exit_route(P, A, (5800.0, 200.0, 0.0), 600.0)  # 6 km to go in 100 s at 20 m/s


def test_final_approach_keeps_separation_from_a_committed_path():
    """Another same-altitude vehicle flies east along y = 2 km, over a's way home (x = 1 km) at t = 350 s, where
    a's shortest timed approach would meet it: a's approach is timed to keep clear of it."""
    t0, pose = 300.0, (1000.0, 1000.0, math.pi / 2)
    t = np.arange(0.0, 900.0, 1.0)
    other = (t, -6000.0 + 20.0 * t, np.full_like(t, 2000.0))
    sep = P.d_safe_m
    tr = final_approach(P, A, pose, t0, margin_m=no_fly_margin_m(P, A), others=[other], separation_m=sep)
    assert tr.t_s[0] == t0 and (tr.x_m[0], tr.y_m[0]) == pytest.approx(pose[:2])
    assert abs(tr.end_t_s - A.exit.t_s) <= 0.5 * A.exit.time_tolerance_s + 1e-6
    d = np.hypot(tr.x_m - np.interp(tr.t_s, other[0], other[1]), tr.y_m - np.interp(tr.t_s, other[0], other[2]))
    assert d.min() >= sep
    straight = final_approach(P, A, pose, t0, margin_m=no_fly_margin_m(P, A), others=[], separation_m=sep)
    d0 = np.hypot(straight.x_m - np.interp(straight.t_s, other[0], other[1]),
                  straight.y_m - np.interp(straight.t_s, other[0], other[2]))
    assert d0.min() < sep  # without the others the same approach would pass too close: the test can fail
