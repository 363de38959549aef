"""The global layout stage: guide routes by simulated annealing, flown as Dubins legs with a timed exit."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, box
from shapely.ops import unary_union

from tests.planning_fixtures import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan.layout import rounds
from tic3_mav.plan.layout.anneal import INSET_PX, AnnealingState, GuideRoutes, forbidden_zones, optimise_layout
from tic3_mav.plan.layout.fly import fly_guides, guide_route
from tic3_mav.plan.layout.rounds import LayoutRun, layout_rounds, run_layout
from tic3_mav.plan.raster import pixel_raster, raster_timeline


def _legs(pts):
    return list(itertools.pairwise(pts))


def test_guides_start_at_entry_end_at_exit_fit_the_budget_and_avoid_no_fly():
    p = small_problem()
    g = optimise_layout(p, iterations=6000, seed=3)
    forbidden = forbidden_zones(p)
    for v in p.vehicles:
        pts = g.points_m[v.name]
        assert pts[0] == (v.entry.x_m, v.entry.y_m) and pts[-1] == (v.exit.x_m, v.exit.y_m)
        assert len(pts) > 2, "the annealing should bend a route that has travel to spare"
        search = AnnealingState(p, pixel_raster(p, None), forbidden, 0.005, list(p.vehicles))
        k = [u.name for u in p.vehicles].index(v.name)
        assert search.length_m(k, list(pts)) <= search.budget[k] + 1e-6
        for a, b in _legs(pts):
            assert not forbidden[v.name].intersects(LineString([a, b]))


def test_incremental_score_equals_a_recount_from_scratch():
    """The annealing keeps per-pixel counts incrementally; rebuilding them from the final routes must give
    the same raster coverage (every accepted move's delta was right)."""
    p = small_problem()
    g = optimise_layout(p, iterations=5000, seed=1)
    ras = pixel_raster(p, None)
    fresh = AnnealingState(p, ras, forbidden_zones(p), 0.005, list(p.vehicles))
    for k, v in enumerate(p.vehicles):
        fresh.set_route(k, list(g.points_m[v.name]))
    assert fresh.score / ras.weight.sum() == pytest.approx(g.raster_coverage, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-500, 6500), st.floats(-500, 4500)), min_size=0, max_size=6),
       st.lists(st.tuples(st.floats(-500, 6500), st.floats(-500, 4500)), min_size=0, max_size=6))
def test_raster_delta_matches_the_shapely_union(pts_a, pts_b):
    """For any two polylines the raster score is the pixel-sampled area of the union of their buffers, and
    the delta of replacing one route is the difference of the two scores."""
    p = small_problem()
    ras = pixel_raster(p, None)
    s = AnnealingState(p, ras, forbidden_zones(p), 0.005, list(p.vehicles))
    a, b = p.vehicles
    ra = [(a.entry.x_m, a.entry.y_m), *pts_a, (a.exit.x_m, a.exit.y_m)]
    rb = [(b.entry.x_m, b.entry.y_m), *pts_b, (b.exit.x_m, b.exit.y_m)]
    s.set_route(0, ra)
    s.set_route(1, rb)
    inset = INSET_PX * ras.px_m  # pixels count INSET_PX pixels inside the footprint
    union = unary_union([LineString(ra).buffer(a.footprint_radius_m - inset, quad_segs=64),
                         LineString(rb).buffer(b.footprint_radius_m - inset, quad_segs=64)]).intersection(p.area)
    # pixels are 80 m: the sampled area is within a pixel ring of the true one
    perimeter_m = union.length
    assert abs(s.score - union.area) <= ras.px_m * perimeter_m + 4 * ras.px_m**2
    # replacing route b by a straight one changes the score by exactly its delta
    before = s.score
    d, box_, sub = s.delta(1, _legs(rb), _legs([rb[0], rb[-1]]))
    s.apply(1, box_, sub, d)
    again = AnnealingState(p, ras, forbidden_zones(p), 0.005, list(p.vehicles))
    again.set_route(0, ra)
    again.set_route(1, [rb[0], rb[-1]])
    assert s.score == pytest.approx(again.score, abs=1e-6) and s.score == pytest.approx(before + d, abs=1e-6)


def test_deterministic_per_seed_and_seeds_differ():
    p = small_problem()
    a = optimise_layout(p, iterations=3000, seed=5)
    b = optimise_layout(p, iterations=3000, seed=5)
    c = optimise_layout(p, iterations=3000, seed=6)
    assert a.points_m == b.points_m and a.raster_coverage == b.raster_coverage
    assert a.points_m != c.points_m


def test_flown_guides_keep_every_constraint_and_see_what_the_raster_says():
    p = small_problem()
    g = optimise_layout(p, iterations=6000, seed=2)
    trajs, kept = fly_guides(p, g)
    ev = evaluate(p, trajs)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert kept == {n: len(g.interior(n)) for n in g.points_m}
    # the raster counts a pixel when its centre is half a pixel inside a footprint: a lower estimate
    assert g.raster_coverage - 0.01 <= ev.coverage_fraction <= g.raster_coverage + 0.1
    _t, f = raster_timeline(p, trajs, None)
    assert np.all(np.diff(f) >= 0) and f[-1] == pytest.approx(ev.coverage_fraction, abs=0.04)


def test_guide_route_drops_what_it_cannot_fly_on_time():
    """A guide whose last waypoint is far out of reach is cut back (part way along its leg first); the route
    still arrives on time at the exit and avoids the no-fly box."""
    p = small_problem()
    v = p.vehicles[0]
    far = [(1000.0, 1000.0), (1500.0, 3000.0), (5500.0, 500.0), (5500.0, 3500.0), (200.0, 3900.0)]
    route, n = guide_route(p, v, far)
    assert n < len(far)
    from tic3_mav.plan.dubins import route_to_trajectory

    tr = route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=5.0)
    ev = evaluate(p, [tr])
    assert ev.check("exit").ok and ev.check("no_fly").ok
    assert abs(tr.end_t_s - v.exit.t_s) <= v.exit.time_tolerance_s


def test_layout_rounds_are_sized_from_the_budget():
    short, none = layout_rounds(3.0, workers=2, seed=0)
    assert none == [] and len(short) == 2 and all(r.init == "lawnmower" for r in short)
    first, second = layout_rounds(48.0, workers=2, seed=7)
    assert len(first) == 4 and len(second) == 2 and second[0].reheats >= 1
    assert {r.seed for r in first} | {r.seed for r in second} == set(range(7, 13))
    per_worker = (sum(r.model_s for r in first) + sum(r.model_s for r in second)) / 2
    serial = rounds.LAWNMOWER_INIT_S + 7 * 4 * rounds.EVALUATE_S
    assert per_worker <= 48.0 - serial and per_worker >= 0.8 * (48.0 - serial)
    # the lawnmower start: at most START_LAYOUTS layouts, no more than START_SHARE of the budget, at least one
    # (more gave better starts, not better layouts); one layout of 16 vehicles costs 8x one of four
    assert rounds.lawnmower_layouts(4) == rounds.START_LAYOUTS == rounds.lawnmower_layouts(4, 1000.0)
    assert rounds.lawnmower_layouts(4, 6.0) == 1 and rounds.lawnmower_layouts(16, 10.0) == 1
    assert rounds.lawnmower_layouts(4, 10.0) == int(rounds.START_SHARE * 10.0 / rounds.LAWNMOWER_INIT_S)
    assert rounds.lawnmower_start_s(4, 3.0) == rounds.LAWNMOWER_INIT_S
    assert math.isclose(rounds.lawnmower_layout_s(16), 8 * rounds.LAWNMOWER_INIT_S)


def test_continue_run_needs_its_start_and_improves_on_it():
    p = small_problem()
    assert run_layout(p, LayoutRun(0, "continue", 500, 1), None, None).__class__.__name__ == "PlanningError"
    g = optimise_layout(p, iterations=1500, seed=0)
    got = run_layout(p, LayoutRun(1, "continue", 1500, 2), None, None, start=g)
    assert isinstance(got, GuideRoutes) and got.iterations == 3000
    assert got.raster_coverage >= g.raster_coverage - 0.02  # annealing may give a little back, not much


def test_slow_machine_stops_at_the_deadline():
    import time

    p = small_problem()
    g = optimise_layout(p, iterations=10**7, seed=0, deadline=time.time() - 1.0)
    assert g.iterations == 0  # the clock check is the very first thing the loop does


class _StepClock:
    """A fake ``time`` module: every ``time()`` call advances 10 ms (the loop reads it once per chunk of
    :data:`~tic3_mav.plan.layout.kernel.CHUNK` proposals, so the measured pace is 100,000 proposals/s)."""

    def __init__(self) -> None:
        self.t = 1000.0

    def time(self) -> float:
        self.t += 0.01
        return self.t


def test_a_run_filling_a_time_budget_follows_the_clock_not_its_iteration_count(monkeypatch):
    from tic3_mav.plan.layout import anneal, kernel

    p = small_problem()
    optimise_layout(p, iterations=0, seed=0)  # compiled before the fake clock
    clock = _StepClock()
    monkeypatch.setattr(anneal, "time", clock)
    monkeypatch.setattr(rounds, "time", clock)
    # slower than planned: 20,000 proposals planned, about 5 chunks of time left -> the schedule shrinks to fit
    # (the run ends by its re-sized schedule, cooled, rather than being cut by a deadline part way)
    g = optimise_layout(p, iterations=20_000, seed=0, fill_until=clock.t + 0.055)
    assert 3 * kernel.CHUNK <= g.iterations <= 8 * kernel.CHUNK
    # faster than planned: it uses the time, up to FILL_MAX_FACTOR x the planned proposals
    g = optimise_layout(p, iterations=2_000, seed=0, fill_until=clock.t + 1.0)
    assert g.iterations == anneal.FILL_MAX_FACTOR * 2_000
    # a work budget (no fill_until) makes exactly its proposals whatever the clock says
    assert optimise_layout(p, iterations=2_000, seed=0).iterations == 2_000
    # a continued run's reheats share the time: each one fills its part, none is skipped
    got = run_layout(p, LayoutRun(1, "continue", 20_000, 2), None, None, start=g, fill_until=clock.t + 0.11)
    assert isinstance(got, GuideRoutes) and 2 * 2 * kernel.CHUNK <= got.iterations <= 2 * 8 * kernel.CHUNK


def test_covered_ground_is_not_worth_sweeping_again():
    p = small_problem()
    covered = box(0, 0, 3000, 4000)
    g = optimise_layout(p, iterations=6000, seed=0, covered=covered)
    # most of the waypoints go where the ground is still open
    east = [x for n in g.points_m for x, _ in g.interior(n) if x > 3000]
    west = [x for n in g.points_m for x, _ in g.interior(n) if x <= 3000]
    assert len(east) > len(west)
    assert math.isfinite(g.raster_coverage) and 0 < g.raster_coverage <= 1
