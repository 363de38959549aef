"""tic3_mav/plan/raster.py: the raster coverage estimates the layout stage and the lawnmower score with, checked
against the exact coverage (shapely, tic3_mav.evaluate) they stand in for.

Problem: tests/planning_fixtures.small_problem (6 x 4 km, footprints of 400 m); routes are straight north-south
passes flown at the vehicles' speed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.planning_fixtures import small_problem
from tic3_mav.evaluate import coverage_fraction
from tic3_mav.plan import dubins
from tic3_mav.plan.raster import (
    MAX_PIXELS,
    cell_raster,
    cell_raster_coverage,
    cell_raster_timeline,
    pixel_raster,
    raster_timeline,
    route_cells,
)

P = small_problem()
A, B = P.vehicles


def _pass(x_m: float, length_m: float = 3600.0) -> dubins.Route:
    """A straight pass north from (x, 200) m."""
    return dubins.Route((x_m, 200.0, math.pi / 2), (dubins.Segment(0.0, length_m),), "pass")


def _trajectory(name: str, route: dubins.Route):
    v = P.vehicle(name)
    return dubins.route_to_trajectory(name, route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=5.0)


def test_pixel_raster_weights_are_the_area_left_to_see():
    ras = pixel_raster(P, None)
    assert ras.weight.size <= MAX_PIXELS + max(ras.weight.shape) + 1
    assert ras.px_m == pytest.approx(A.footprint_radius_m / 5.0)
    assert ras.weight.sum() == pytest.approx(P.area_m2, rel=1e-9)  # the field is pixel-aligned
    seen = shapely.box(0, 0, 3200, 4000)  # 40 pixels of 80 m
    assert pixel_raster(P, seen).weight.sum() == pytest.approx(P.area_m2 - seen.area, rel=1e-9)


@settings(max_examples=8, deadline=None)
@given(st.floats(300, 2700), st.floats(3300, 5700))
def test_raster_timeline_rises_to_the_exact_coverage(xa, xb):
    trs = [_trajectory("a", _pass(xa)), _trajectory("b", _pass(xb))]
    t, f = raster_timeline(P, trs, None)
    assert np.all(np.diff(t) > 0) and np.all(np.diff(f) >= 0) and f[0] <= f[-1]
    exact = coverage_fraction(P, trs)
    assert f[-1] == pytest.approx(exact, abs=0.02)  # pixel centres within r of a sample, vs the exact union


def test_raster_timeline_counts_covered_ground_from_the_start():
    covered = shapely.box(0, 0, 6000, 1200)  # 15 rows of 80 m pixels; the pass starts inside it
    _, f = raster_timeline(P, [_trajectory("a", _pass(1000.0))], covered)
    assert f[0] == pytest.approx(1200 * 6000 / P.area_m2, abs=1e-9)


def test_cell_raster_templates_are_footprint_disks():
    ras = cell_raster(P, None)
    assert ras.n_inside * ras.cell_m**2 == pytest.approx(P.area_m2, rel=0.01)
    for v in P.vehicles:
        assert len(ras.templates[v.name]) * ras.cell_m**2 == pytest.approx(math.pi * v.footprint_radius_m**2,
                                                                            rel=0.05)


@settings(max_examples=8, deadline=None)
@given(st.floats(300, 2700), st.floats(3300, 5700), st.floats(1000, 3600))
def test_cell_raster_coverage_is_close_to_exact_and_equals_its_timeline_end(xa, xb, length):
    routes = {"a": _pass(xa, length), "b": _pass(xb, length)}
    ras = cell_raster(P, None)
    cov = cell_raster_coverage([route_cells(r, P.vehicle(n), ras) for n, r in routes.items()], ras)
    exact = coverage_fraction(P, [_trajectory(n, r) for n, r in routes.items()])
    assert cov == pytest.approx(exact, abs=0.03)
    _, f = cell_raster_timeline(P, routes, None)
    assert np.all(np.diff(f) >= 0)
    assert f[-1] == pytest.approx(cov, abs=1e-12)


def test_cell_raster_with_covered_ground():
    covered = shapely.box(0, 0, 6000, 2000)
    ras = cell_raster(P, covered)
    assert ras.seen0.sum() / ras.n_inside == pytest.approx(0.5, abs=0.01)
    assert cell_raster_coverage([], ras) == pytest.approx(0.5, abs=0.01)
    # a pass over the covered half (it sees y = 600..1400 m) adds nothing; one over the open half does
    low = dubins.Route((0.0, 1000.0, 0.0), (dubins.Segment(0.0, 6000.0),), "low")
    high = dubins.Route((0.0, 3000.0, 0.0), (dubins.Segment(0.0, 6000.0),), "high")
    assert cell_raster_coverage([route_cells(low, A, ras)], ras) == cell_raster_coverage([], ras)
    # an 800 m swath over the open half; cells count by their centre, so a little more
    assert cell_raster_coverage([route_cells(high, A, ras)], ras) == pytest.approx(0.5 + 0.2, abs=0.02)
