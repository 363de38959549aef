"""tic3_mav/plan/lawnmower/routes.py: a vehicle's sweep route through its region, timed to its exit.

Problem: tests/planning_fixtures.lawnmower_problem (30 x 20 km, a no-fly block; planes at 40 m/s)."""

from __future__ import annotations

import math

from shapely.geometry import box

from tests.planning_fixtures import lawnmower_problem
from tic3_mav.plan.lawnmower.lanes import Sweep
from tic3_mav.plan.lawnmower.routes import route_context, sweep_route
from tic3_mav.plan.transit import route_clear


def test_sweep_route_is_cut_to_reach_the_exit_on_time():
    p = lawnmower_problem()
    ctx = route_context(p)
    v = p.vehicle("a")
    vr = sweep_route(v, p.area, Sweep(math.pi / 2, False, False, 0.2), ctx)
    assert vr is not None and vr.on_time
    assert vr.lanes_flown < vr.lanes_total  # the whole area is far too big for one plane
    assert route_clear(vr.route, ctx.obstacles["a"])
    end = vr.route.end_pose()
    assert math.hypot(end[0] - v.exit.x_m, end[1] - v.exit.y_m) < 1e-3


def test_early_vehicle_loiters_until_due():
    p = lawnmower_problem()
    ctx = route_context(p)
    v = p.vehicle("a")
    tiny = box(0, 0, 4_000, 4_000)
    vr = sweep_route(v, tiny, Sweep(0.0, False, False, 0.2), ctx)
    assert vr is not None and vr.on_time and vr.loiter_s > 600
    assert abs(vr.route.length_m / v.speed_m_s - v.task_s) <= v.exit.time_tolerance_s
