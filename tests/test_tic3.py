"""The TIC³ pipeline: global layout, then the receding-horizon IP re-planning against it."""

from __future__ import annotations

import numpy as np
import pytest

from tests.planning_fixtures import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan import plan
from tic3_mav.trajectory import PlanStatus


def _layout_problem(**planner):
    planner.setdefault("layout", True)
    planner.setdefault("refine_rounds", 1)
    planner.setdefault("layout_share", 0.8)  # these tests exercise the refinement stage too (default: off)
    limit = planner.pop("time_limit_s", 3.0)
    return small_problem(**planner).with_planner(time_limit_s=limit)


def test_layout_plan_keeps_every_constraint_and_records_its_stages():
    p = _layout_problem()
    pl = plan(p, work_s=3.0)  # a work budget: the same plan under any load (a time budget may do less)
    assert pl.method == "tic3" and pl.status == PlanStatus.EXACT
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    lay = pl.diagnostics.layout
    assert lay["used"] and lay["runs"] and all(r["ok"] for r in lay["runs"])
    # the plan kept is the best run measured exactly (or better, if the receding-horizon re-plans won)
    assert ev.coverage_fraction >= max(r["coverage"] for r in lay["runs"]) - 1e-4
    assert ev.coverage_fraction == pl.diagnostics.exact_coverage or abs(
        ev.coverage_fraction - pl.diagnostics.exact_coverage) < 1e-4
    assert lay["rhc_refinement"]["replans"] >= 1
    assert 0 < pl.coverage_fraction[-1] <= 1.0 and np.all(np.diff(pl.coverage_fraction) >= 0)


def test_layout_beats_the_receding_horizon_alone_here():
    """Two aircraft over a field with a no-fly box: the fleet-wide layout sees more than the paper's
    receding-horizon IP on its own with the same budget."""
    with_layout = plan(_layout_problem())
    alone = plan(_layout_problem(layout=False, refine_rounds=0))
    p = _layout_problem()
    assert alone.diagnostics.layout is None
    a = evaluate(p, with_layout.trajectories).coverage_fraction
    b = evaluate(p, alone.trajectories).coverage_fraction
    assert a > b


@pytest.mark.parametrize("layout", [True, False])
def test_deterministic(layout):
    """The same problem and seed give the identical plan, with the layout stage and with the receding
    horizon alone."""
    p = _layout_problem(layout=layout, refine_rounds=1 if layout else 0)
    a, b = plan(p, work_s=3.0), plan(p, work_s=3.0)
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        assert np.array_equal(ta.x_m, tb.x_m) and np.array_equal(ta.t_s, tb.t_s)


def test_covered_and_keep_inside_area():
    from shapely.geometry import box

    p = _layout_problem(keep_inside_area=True)
    pl = plan(p, covered=box(0, 0, 3000, 4000))
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok and ev.check("inside_area").ok
    assert pl.coverage_fraction[0] > 0.3  # the covered half counts as seen from the start


def test_progress_is_reported_and_ends_complete():
    calls = []
    plan(_layout_problem(), progress=lambda k, n, cov, left: calls.append((k, n, cov, left)))
    assert calls[0][0] == 0
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    assert calls[-1][0] == calls[-1][1] and all(0.0 <= c[2] <= 1.0 for c in calls)


def test_much_slower_machine_is_cut_and_says_so(monkeypatch):
    import time as real_time

    from tic3_mav.plan.layout import anneal

    class Clock:
        @staticmethod
        def time() -> float:
            return real_time.time() + 1e6  # past every deadline

        perf_counter = staticmethod(real_time.perf_counter)

    monkeypatch.setattr(anneal, "time", Clock)
    p = _layout_problem()
    pl = plan(p)
    # the clock stopped the annealing: the plan is the best found within the budget, says so, and keeps
    # every constraint (exact, not timeout)
    assert pl.status == PlanStatus.EXACT and pl.diagnostics.clock_cut
    assert pl.diagnostics.work.stopped_by_clock and pl.diagnostics.work.done_share < 1.0
    assert evaluate(p, pl.trajectories).all_ok


def test_layout_that_breaks_separation_is_repaired_by_the_receding_horizon():
    """Two aircraft at one altitude flying mirror-image direct routes meet in the middle at the same moment.
    The repair re-plans one of them with the receding-horizon IP against the other (its conflict
    constraints keep d_safe), and the result keeps every constraint."""
    import math
    import time

    from shapely.geometry import box

    from tests.planning_fixtures import fixed_wing
    from tic3_mav.geo import LocalFrame
    from tic3_mav.plan.dubins import route_to_trajectory
    from tic3_mav.plan.layout.fly import guide_route
    from tic3_mav.plan.tic3 import _Candidate, _repair_separation
    from tic3_mav.problem import PlannerSettings, Problem

    a = fixed_wing("a", 1, (1000, 0, math.pi / 2), (5000, 4000), 330.0)
    b = fixed_wing("b", 2, (5000, 0, math.pi / 2), (1000, 4000), 330.0)
    p = Problem("cross", LocalFrame.at(0.0, 0.0), box(0, 0, 6000, 4000), (), (a, b), d_safe_m=300.0,
                planner=PlannerSettings.of(time_limit_s=3.0, workers=1, refine_rounds=1))
    trajs = tuple(route_to_trajectory(v.name, guide_route(p, v, [])[0], speed_m_s=v.speed_m_s, t0_s=0.0, dt_s=2.0)
                  for v in (a, b))
    ev = evaluate(p, trajs)
    assert [c.name for c in ev.checks if not c.ok] == ["separation"]  # the setup collides
    tried = [{"seed": 0, "init": "lawnmower", "failed": ["separation"]}]
    cand = _Candidate(False, ev.coverage_fraction, 0, trajs, None, {}, ev.coverage_fraction)
    got = _repair_separation(p, [cand], tried, None, time.time() + 30.0)
    assert got is not None
    fixed, info = got
    assert info["replanned"] in {"a", "b"} and fixed.ok is True
    ev2 = evaluate(p, fixed.trajectories)
    assert ev2.all_ok, [c.line() for c in ev2.checks if not c.ok]
    # the vehicle not re-planned keeps its trajectory
    other = "b" if info["replanned"] == "a" else "a"
    kept = next(t for t in fixed.trajectories if t.vehicle == other)
    orig = next(t for t in trajs if t.vehicle == other)
    assert np.array_equal(kept.x_m, orig.x_m)
    # nothing to repair when the failure is not separation alone
    assert _repair_separation(p, [cand], [{"failed": ["separation", "exit"]}], None, time.time() + 30.0) is None


def test_round_two_is_fitted_to_the_time_left_at_round_ones_pace():
    """_fit_round_two (time budgets): as many reheats as fit in the time left at the pace round one had; none
    added when round one was stopped short (a slow machine) or nothing fits; a round two where none was planned."""
    from tic3_mav.plan.layout.anneal import GuideRoutes
    from tic3_mav.plan.layout.rounds import REHEAT_ITERATIONS, LayoutRun
    from tic3_mav.plan.tic3 import _fit_round_two, _Flown

    def flown(its: int) -> _Flown:
        return _Flown(GuideRoutes({}, 0.5, its), (), {}, None)  # type: ignore[arg-type]

    first = [LayoutRun(k, "lawnmower", 20_000) for k in range(4)]
    done = [flown(20_000) for _ in first]
    second = [LayoutRun(4 + k, "continue", REHEAT_ITERATIONS, 1, k) for k in range(2)]
    # 80,000 proposals on 2 workers in 4 s: 10,000 per worker-second; 10 s left -> 100,000 -> 4 reheats each
    got = _fit_round_two(first, done, second, 4.0, 10.0, workers=2, seed=0)
    assert [r.reheats for r in got] == [100_000 // REHEAT_ITERATIONS] * 2
    assert [r.parent for r in got] == [0, 1]
    # round one stopped by the clock: the model's round two stands
    cut = [flown(20_000), flown(20_000), flown(20_000), flown(5_000)]
    assert _fit_round_two(first, cut, second, 4.0, 10.0, workers=2, seed=0) == second
    # nothing fits: unchanged
    assert _fit_round_two(first, done, second, 4.0, 0.5, workers=2, seed=0) == second
    # none planned (a short budget) but time left: one continuing run per worker
    extra = _fit_round_two(first[:2], done[:2], [], 2.0, 10.0, workers=2, seed=7)
    assert [(r.init, r.parent) for r in extra] == [("continue", 0), ("continue", 1)]
    assert all(r.reheats == 100_000 // REHEAT_ITERATIONS for r in extra)


def test_start_routes_warm_start_half_the_fresh_runs_and_a_plan_from_them_keeps_every_constraint():
    """A re-plan in flight passes the current plans' remaining routes: every other fresh layout run starts
    from them (init "warm"), the others from the lawnmower start, and the best exact plan wins."""
    from tic3_mav.plan.layout.rounds import guide_points

    p = small_problem(layout=True, refine_rounds=0)
    first = plan(p, work_s=3.0)
    warm = guide_points(p, first.trajectories)
    assert set(warm) == {v.name for v in p.vehicles} and all(len(w) >= 1 for w in warm.values())
    again = plan(p, work_s=3.0, start_routes=warm)
    inits = [r["init"] for r in again.diagnostics.layout["runs"]]
    assert "warm" in inits and any(i == "lawnmower" for i in inits), inits
    ev = evaluate(p, again.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    # the warm start is measured beside the cold runs: the result is never worse than the best of those
    cold = [r["coverage"] for r in again.diagnostics.layout["runs"] if r.get("init") != "warm" and "coverage" in r]
    assert ev.coverage_fraction >= max(cold) - 1e-4


def test_guide_points_are_turn_points_without_the_final_loiter():
    from tic3_mav.plan.layout.rounds import guide_points
    from tic3_mav.trajectory import Trajectory

    p = small_problem()
    v = p.vehicles[0]
    # an L-shaped path, then a loiter circle at the end (radius 200 m, 60 s)
    t1 = np.linspace(0.0, 100.0, 101)
    x = np.concatenate([t1 * 20.0, np.full(100, 2000.0)])
    y = np.concatenate([np.zeros(101), np.linspace(20.0, 2000.0, 100)])
    ang = np.linspace(0.0, 2 * np.pi, 60)
    x = np.concatenate([x, 2000.0 + 200.0 * np.cos(ang) - 200.0])
    y = np.concatenate([y, 2000.0 + 200.0 * np.sin(ang)])
    t = np.arange(len(x), dtype=float)
    tr = Trajectory(v.name, t, x, y, np.zeros_like(t), np.zeros_like(t))
    got = guide_points(p, [tr], loiter_s={v.name: 59.0})[v.name]
    assert got == [(2000.0, 0.0)]  # the corner alone: the straight runs simplify away, the circle is cut off
    with_circle = guide_points(p, [tr])[v.name]
    assert len(with_circle) > 1


@pytest.mark.parametrize("limit_s, builds", [(3.0, True), (1.5, False)])
def test_a_long_enough_time_budget_builds_the_compiled_loop_when_the_cache_lacks_it(monkeypatch, limit_s, builds):
    """A fresh install has no compiled annealing loop in numba's cache, and a time budget cannot wait for the
    compile in a run, so it takes the reference loop; before, no time-budgeted run ever compiled it, so every
    such run stayed on the slow loop. Now a budget of COMPILE_IN_RUN_MIN_S or more builds it first (and plans
    with the time left, saying so); a shorter one does not wait."""
    from tic3_mav.plan import tic3

    calls: list[dict[str, object]] = []
    real = tic3.optimise_layout

    def recording(problem, **kw):
        calls.append(kw)
        return real(problem, **kw)

    monkeypatch.setattr(tic3.kernel, "ready", lambda: False)  # as on a fresh install (forked workers inherit it)
    monkeypatch.setattr(tic3, "optimise_layout", recording)
    monkeypatch.setattr(tic3, "COMPILE_IN_RUN_MIN_S", 2.0)
    p = _layout_problem(time_limit_s=limit_s, layout_share=1.0, refine_rounds=0)
    pl = plan(p)
    built = [c for c in calls if c.get("engine") == "compiled" and c.get("iterations") == 0]
    assert bool(built) is builds
    assert ("compiled_loop_built_s" in pl.diagnostics.layout) is builds
    assert pl.status == PlanStatus.EXACT and evaluate(p, pl.trajectories).all_ok
