"""The lawnmower baseline: every hard constraint holds (checked by the independent evaluator), coverage is
decent, the allocation follows the sweep capacities, and the search is deterministic."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from tests.planning_fixtures import lawnmower_problem, vehicle
from tic3_mav.evaluate import evaluate
from tic3_mav.geo import LocalFrame
from tic3_mav.plan.lawnmower.routes import planned_margins
from tic3_mav.plan.lawnmower.search import allocate_regions, plan_lawnmower
from tic3_mav.plan.termination import Budget
from tic3_mav.problem import NoFlyZone, PlannerSettings, Problem
from tic3_mav.trajectory import PlanStatus

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small_plan():
    p = lawnmower_problem()
    return p, plan_lawnmower(p, Budget.from_limits(time_limit_s=4.0), max_layouts=12)


def test_every_constraint_holds(small_plan):
    p, plan = small_plan
    assert plan.status == PlanStatus.EXACT
    ev = evaluate(p, plan.trajectories)
    bad = [c.line() for c in ev.checks if not c.ok]
    assert not bad, bad
    assert {t.vehicle for t in plan.trajectories} == {"a", "b", "boat"}
    for tr in plan.trajectories:
        v = p.vehicle(tr.vehicle)
        assert tr.t_s[0] == v.entry.t_s and (tr.x_m[0], tr.y_m[0]) == (v.entry.x_m, v.entry.y_m)
        assert abs(tr.end_t_s - v.exit.t_s) <= v.exit.time_tolerance_s
        assert tr.line().intersection(p.no_fly[0].polygon).length == 0.0


def test_coverage_is_decent(small_plan):
    p, plan = small_plan
    ev = evaluate(p, plan.trajectories)
    ceiling = p.sweep_ceiling_fraction
    # A lawnmower sweeps lanes 2r apart: it should see a large part of what its capacity allows.
    assert ev.coverage_fraction >= 0.7 * ceiling, (ev.coverage_fraction, ceiling)
    assert plan.diagnostics.exact_coverage == pytest.approx(ev.coverage_fraction)
    # The planner's raster estimate agrees with the exact figure to a few points.
    assert abs(plan.diagnostics.details["raster_score"] - ev.coverage_fraction) < 0.05
    assert plan.coverage_fraction[-1] == pytest.approx(plan.diagnostics.details["raster_score"], abs=0.02)
    assert np.all(np.diff(plan.coverage_fraction) >= -1e-12)


def test_deterministic_for_a_seed():
    p = lawnmower_problem()
    a = plan_lawnmower(p, Budget.from_limits(time_limit_s=30.0), max_layouts=5, seed=3)
    b = plan_lawnmower(p, Budget.from_limits(time_limit_s=30.0), max_layouts=5, seed=3)
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        assert ta.vehicle == tb.vehicle
        assert np.array_equal(ta.x_m, tb.x_m) and np.array_equal(ta.t_s, tb.t_s)


def test_regions_follow_the_capacity_shares():
    """Every region's area is proportional to 2·r·v·T (the cuts: tests/test_lawnmower_partition.py)."""
    p = lawnmower_problem()
    regs = allocate_regions(p, time_limit_s=2.0, max_layouts=1)
    total = sum(v.sweep_capacity_m2 for v in p.vehicles)
    for v in p.vehicles:
        assert regs[v.name].area / p.area_m2 == pytest.approx(v.sweep_capacity_m2 / total, rel=1e-3)


def test_covered_area_is_left_out_and_counted():
    p = lawnmower_problem()
    covered = box(0, 0, 15_000, 20_000)
    regs = allocate_regions(p, covered=covered, time_limit_s=2.0, max_layouts=1)
    for r in regs.values():
        assert r.intersection(covered).area < 1e-3 * r.area + 1.0
    plan = plan_lawnmower(p, Budget.from_limits(time_limit_s=5.0), covered=covered, max_layouts=4)
    assert plan.diagnostics.details["raster_score"] > 0.5  # the covered half counts as seen


@pytest.mark.slow
def test_paper_scenario_baseline():
    from tic3_mav.scenario import load_scenario

    p = load_scenario(ROOT / "missions" / "tic3_paper.toml").problem
    plan = plan_lawnmower(p, Budget.from_limits(time_limit_s=20.0), max_layouts=30)
    ev = evaluate(p, plan.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.coverage_fraction >= 0.72


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(8_000, 20_000), st.floats(6_000, 15_000), st.floats(0.2, 0.6), st.floats(0.2, 0.6),
       st.floats(0.1, 0.9), st.floats(0.1, 0.9), st.floats(1.2, 3.0), st.integers(0, 3))
def test_random_fields_keep_every_constraint(w, h, nfx, nfy, ex, xx, slack, seed):
    """Random rectangles with a no-fly block: each plan keeps out of it, flies its turns, ends on time."""
    area = box(0, 0, w, h)
    cx, cy = nfx * w + 0.2 * w, nfy * h + 0.2 * h
    nofly = NoFlyZone("nf", box(cx - 0.1 * w, cy - 0.1 * h, cx + 0.1 * w, cy + 0.1 * h))
    speed, rho = 20.0, 60.0
    entry = (ex * w, 0.0, math.pi / 2)
    exit_xy = (xx * w, h)
    t_exit = slack * math.hypot(exit_xy[0] - entry[0], h) / speed + 600.0
    v1 = vehicle("p", 1, speed=speed, rho=rho, alt=100.0, r=600.0, entry=entry, exit_xy=exit_xy, t_exit=t_exit)
    v2 = vehicle("q", 2, speed=15.0, rho=30.0, alt=200.0, r=400.0, entry=(w, 0.5 * h, math.pi),
                  exit_xy=(0.0, 0.5 * h), t_exit=slack * w / 15.0 + 600.0)
    p = Problem("rnd", LocalFrame.at(45.0, 7.0), area, (nofly,), (v1, v2), d_safe_m=50.0,
                planner=PlannerSettings.of(method="lawnmower"))
    plan = plan_lawnmower(p, Budget.from_limits(time_limit_s=20.0), max_layouts=3, seed=seed)
    ev = evaluate(p, plan.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    for tr in plan.trajectories:
        assert tr.line().intersection(nofly.polygon).length == 0.0


def test_no_vehicles_is_a_planning_error():
    from tic3_mav.errors import PlanningError

    p = lawnmower_problem()
    with pytest.raises(PlanningError, match="no vehicles"):
        plan_lawnmower(p.with_vehicles([]), Budget.from_limits(time_limit_s=1.0))


def test_prescribed_exit_heading_is_flown():
    from dataclasses import replace

    p = lawnmower_problem()
    a = p.vehicle("a")
    a2 = replace(a, exit=replace(a.exit, heading_rad=0.0))  # leave heading east
    p2 = replace(p, vehicles=(a2, p.vehicle("boat")))
    plan = plan_lawnmower(p2, Budget.from_limits(time_limit_s=5.0), max_layouts=4)
    ev = evaluate(p2, plan.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    tr = plan.trajectory("a")
    assert abs(math.remainder(float(tr.heading_rad[-1]) - 0.0, 2 * math.pi)) < 1e-6


def test_plans_keep_the_planners_safety_margins(small_plan):

    p, plan = small_plan
    sep_margin, nofly = planned_margins(p)
    assert sep_margin > 0 and all(m > 0 for m in nofly.values())
    ev = evaluate(p, plan.trajectories)
    assert ev.min_separation_m is not None and ev.min_separation_m >= p.d_safe_m + sep_margin - 1.0
    for tr in plan.trajectories:
        assert tr.line().distance(p.no_fly[0].polygon) >= nofly[tr.vehicle] - 0.5
