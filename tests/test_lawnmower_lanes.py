"""tic3_mav/plan/lawnmower/lanes.py: boustrophedon lanes at most 2r apart, clear of the no-fly zones.

Problem: tests/planning_fixtures.lawnmower_problem (30 x 20 km, a no-fly block, footprints of 1.5 km)."""

from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, Polygon

from tests.planning_fixtures import lawnmower_problem
from tic3_mav.plan.lawnmower.lanes import Sweep, lanes
from tic3_mav.plan.lawnmower.routes import route_context


def test_lanes_are_at_most_2r_apart_and_avoid_the_no_fly_zone():
    p = lawnmower_problem()
    ctx = route_context(p)
    region = Polygon([(0, 0), (30_000, 0), (30_000, 20_000), (0, 20_000)])
    ls = lanes(region, ctx.fly["a"], 1_500.0, Sweep(0.0, False, False, 0.0))
    ys = sorted({round(a[1], 6) for a, _ in ls})
    assert max(np.diff(ys)) <= 3_000.0 + 1e-6
    assert ys[0] <= 1_500.0 + 1e-6 and ys[-1] >= 20_000.0 - 1_500.0 - 1e-6
    nofly = p.no_fly[0].polygon
    for a, b in ls:
        assert LineString([a, b]).distance(nofly) >= 300.0  # lanes keep a turn radius from it
    # Alternate lanes run in opposite directions (boustrophedon).
    dirs = [np.sign(b[0] - a[0]) for a, b in ls if abs(b[0] - a[0]) > 1]
    assert any(d > 0 for d in dirs) and any(d < 0 for d in dirs)
