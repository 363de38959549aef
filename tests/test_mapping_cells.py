"""Boustrophedon cells (plan/mapping/cells.py) and lane grids (plan/mapping/lanes.py)."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Polygon, box
from shapely.ops import unary_union

from tic3_mav.plan.mapping.cells import candidate_headings, decompose, polygons_of, to_lane_frame
from tic3_mav.plan.mapping.lanes import lane_grid, make_region
from tic3_mav.plan.mapping.survey import SurveyGeometry

L_FIELD = Polygon([(0, 0), (1500, 0), (1500, 600), (700, 600), (700, 1400), (0, 1400)],
                  [[(300, 900), (450, 900), (450, 1050), (300, 1050)]])
BIG_HOLE = Polygon([(0, 0), (1000, 0), (1000, 800), (0, 800)], [[(300, 250), (700, 250), (700, 550), (300, 550)]])


def geometry(**kw: float) -> SurveyGeometry:
    base = dict(vehicle="a", width_m=120.0, height_m=80.0, side_overlap=0.7, front_overlap=0.75,
                spacing_m=120 * 0.3 * 0.97, trigger_m=80 * 0.25 * 0.95, turnaround_m=10.0, turn_radius_m=10.0,
                speed_m_s=12.0, gsd_cm_px=2.2)
    base.update(kw)
    return SurveyGeometry(**base)  # type: ignore[arg-type]


@settings(max_examples=20, deadline=None)
@given(st.floats(0, math.pi))
def test_cells_partition_the_ground_and_are_monotone_across_the_lanes(heading: float) -> None:
    cells = decompose(L_FIELD, heading)
    assert unary_union([c.polygon for c in cells]).symmetric_difference(L_FIELD).area < 1e-3 * L_FIELD.area
    assert sum(c.polygon.area for c in cells) == pytest.approx(L_FIELD.area, rel=1e-6)
    for c in cells:
        rot = to_lane_frame(c.polygon, heading)
        minx, miny, maxx, maxy = rot.bounds
        for k in range(1, 10):
            w = miny + (maxy - miny) * k / 10
            cut = LineString([(minx - 1, w), (maxx + 1, w)]).intersection(rot)
            assert len(getattr(cut, "geoms", [cut])) <= 1, "a lane would cross a gap inside one cell"


def test_a_hole_splits_the_l_field_into_cells() -> None:
    cells = decompose(L_FIELD, 0.0)
    assert len(cells) == 4  # below the pond, its two sides, above it
    assert candidate_headings(L_FIELD) == [0.0, math.pi / 2]


def test_lanes_are_parallel_spaced_and_photograph_past_the_edges() -> None:
    g = geometry()
    grid = lane_grid(make_region(0, box(0, 0, 600, 400), 0.0), g)
    lanes = [ln for row in grid.lanes for ln in row]
    assert {ln.heading_rad for ln in lanes} == {0.0} and grid.cells == 1
    ws = sorted(ln.w_m for ln in lanes)
    assert all(b - a == pytest.approx(g.spacing_m) for a, b in itertools.pairwise(ws))
    assert ws[0] <= -g.cross_extension_m + 1e-6 and ws[-1] >= 400 + g.cross_extension_m - 1e-6
    for ln in lanes:
        assert ln.u_first_m <= -g.along_extension_m + 1e-6 and ln.u_last_m >= 600 + g.along_extension_m - 1e-6
        assert (ln.u_last_m - ln.u_first_m) / ln.trigger_m == pytest.approx(round((ln.u_last_m - ln.u_first_m)
                                                                                  / ln.trigger_m))


def test_lanes_split_at_a_hole_wider_than_the_footprint_and_never_fly_its_gap() -> None:
    g = geometry()
    grid = lane_grid(make_region(0, BIG_HOLE, 0.0), g)
    assert grid.cells == 4
    hole = Polygon(BIG_HOLE.interiors[0])
    split = [row for row in grid.lanes if len(row) == 2]
    assert split, "lanes over the middle of the hole come in two pieces"
    for row in split:
        for ln in row:
            _a, b, c, _d = ln.stations(forward=True)
            inside = LineString([b, c]).intersection(hole.buffer(-1)).length
            assert inside <= g.along_extension_m + g.trigger_m + 1e-6


def test_lanes_keep_off_an_obstacle() -> None:
    g = geometry()
    zone = box(250, 150, 350, 250)
    ground = box(0, 0, 600, 400).difference(zone.buffer(60, join_style="mitre"))
    grid = lane_grid(make_region(0, ground, 0.0), g, obstacles=zone.buffer(5, join_style="mitre"))
    for row in grid.lanes:
        for ln in row:
            for fwd in (True, False):
                a, _, _, d = ln.stations(forward=fwd)
                assert LineString([a, d]).distance(zone) >= 5 + g.turn_radius_m - 1e-6
    assert polygons_of(ground)


def test_each_arm_of_an_l_gets_its_own_heading_when_that_is_cheaper() -> None:
    from tic3_mav.plan.mapping.regions import choose_regions, flight_cost_m

    g = geometry()
    arm_l = Polygon([(0, 0), (2000, 0), (2000, 300), (300, 300), (300, 2000), (0, 2000)])
    regions = choose_regions(arm_l, g)
    assert sorted(round(math.degrees(r.heading_rad)) for r in regions) == [0, 90]  # east-west below, north-south up
    split = sum(flight_cost_m(r.ground, r.heading_rad, g) for r in regions)
    assert split < min(flight_cost_m(arm_l, h, g) for h in (0.0, math.pi / 2))
    assert sum(r.ground.area for r in regions) == pytest.approx(arm_l.area)
