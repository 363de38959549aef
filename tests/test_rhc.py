"""End-to-end tests of the TIC³ receding-horizon planner on small scenarios (seconds, not minutes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from tests.planning_fixtures import fixed_wing, small_problem
from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import evaluate
from tic3_mav.geo import LocalFrame
from tic3_mav.plan import plan
from tic3_mav.plan.grid import hex_grid
from tic3_mav.plan.rhc.allocate import allocate_regions, detour_m
from tic3_mav.plan.safety import timed_exit_route
from tic3_mav.problem import (
    ExitState,
    NoFlyZone,
    PlannerSettings,
    Pose,
    Problem,
    Vehicle,
)
from tic3_mav.trajectory import PlanStatus


@pytest.mark.parametrize("solver", ["cbc", "highs"])
def test_small_scenario_end_to_end(solver):
    p = small_problem(solver=solver)
    pl = plan(p)
    assert pl.method == "tic3"
    assert pl.status == PlanStatus.EXACT
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    # two vehicles sweep 2·400·20·700 m² each over a 24 km² field: they should see most of it
    assert ev.coverage_fraction > 0.6
    assert pl.diagnostics.details["stages"] > 0
    # the plan's own cell bookkeeping is reported next to the exact figure, not instead of it
    assert 0 < pl.coverage_fraction[-1] <= 1.0


def test_variant_search_keeps_the_best():
    p = small_problem(variants=3)
    pl = plan(p)
    tried = pl.diagnostics.search["tried"]
    assert len(tried) == 3 and tried[0]["settings"] == {}
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok
    assert ev.coverage_fraction == pytest.approx(max(t["coverage"] for t in tried if t["ok"]), abs=1e-4)


def test_refinement_only_improves():
    # work budgets (the same sizing as the time limit, no clock): a loaded machine must not cut the refinement
    b = small_problem()
    base = plan(b, work_s=b.planner.budget.time_limit_s)
    p = small_problem(refine_rounds=2, refine_top=1, refine_tries=2)
    pl = plan(p, work_s=p.planner.budget.time_limit_s)
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.coverage_fraction >= evaluate(p, base.trajectories).coverage_fraction - 1e-9
    steps = pl.diagnostics.search["refined"][0]["steps"]
    assert steps and {s["vehicle"] for s in steps} <= {"a", "b"}


# determinism of the receding horizon alone: tests/test_tic3.py::test_deterministic[False]


def test_keep_inside_area_and_covered():
    p = small_problem(keep_inside_area=True)
    pl = plan(p)
    ev = evaluate(p, pl.trajectories)
    assert ev.check("inside_area").ok and ev.all_ok
    # ground already seen by others counts as seen: the planner's own coverage starts above zero
    pl2 = plan(p, covered=box(0, 0, 3000, 4000))
    assert pl2.coverage_fraction[0] > 0.3


def test_same_altitude_separation_is_kept():
    # two vehicles entering close together at the same altitude and heading the same way
    area = box(0, 0, 4000, 4000)
    v1 = fixed_wing("a", 1, (1800, 0, math.pi / 2), (1000, 4000), 500.0)
    v2 = fixed_wing("b", 2, (2200, 0, math.pi / 2), (3000, 4000), 500.0)
    p = Problem("sep", LocalFrame.at(0.0, 0.0), area, (), (v1, v2), d_safe_m=350.0,
                planner=PlannerSettings.of(time_limit_s=20.0, variants=1, refine_rounds=0, layout=False))
    pl = plan(p)
    ev = evaluate(p, pl.trajectories)
    assert ev.check("separation").ok, ev.check("separation").line()
    assert ev.all_ok


def test_timed_exit_route_arrives_on_time():
    p = small_problem()
    v = p.vehicles[0]
    for t0, pose in [(300.0, (1000.0, 1000.0, 0.0)), (650.0, (1000.0, 3200.0, math.pi / 2)),
                     (100.0, (2000.0, 1000.0, -math.pi / 2))]:
        route = timed_exit_route(p, v, pose, t0)
        arrive = t0 + route.length_m / v.speed_m_s
        assert abs(arrive - v.exit.t_s) <= 0.5 * v.exit.time_tolerance_s + 1e-6
    with pytest.raises(PlanningError):
        timed_exit_route(p, v, (1000.0, 0.0, -math.pi / 2), 690.0)  # too far to make it


def test_allocation_covers_and_respects_reach():
    p = small_problem()
    g = hex_grid(p.area, 200.0)
    for method in ("power", "lp"):
        region, bends = allocate_regions(p.with_planner(allocation=method), g, np.zeros(g.n, dtype=bool))
        assert bends == {}
        assert set(np.unique(region)) <= {-1, 0, 1}
        # each vehicle gets the side of the field it flies through
        # (edge cells a footprint pass would see little of may be left free: -1)
        left, right = region[g.xy_m[:, 0] < 1500], region[g.xy_m[:, 0] > 4500]
        assert np.mean(left == 0) > 0.8 and not np.any(left == 1)
        assert np.mean(right == 1) > 0.8 and not np.any(right == 0)
    d = detour_m(p.vehicles[0], np.array([[1000.0, 2000.0], [5000.0, 2000.0]]))
    assert d[0] == 0.0 and d[1] > 0.0


def test_entry_inside_no_fly_is_a_planning_error():
    p = small_problem()
    bad = Vehicle(**{**p.vehicles[0].__dict__, "entry": Pose(3000.0, 2000.0, 0.0, 0.0)})
    with pytest.raises(PlanningError, match="no-fly"):
        plan(Problem("bad", p.frame, p.area, p.no_fly, (bad,), p.d_safe_m, planner=p.planner))


def test_exit_behind_a_no_fly_zone():
    # entry straight below the box, exit straight above it: every way to the exit goes around the box
    area = box(0, 0, 6000, 6000)
    nf = (NoFlyZone("wall", box(1000, 2500, 5000, 3500)),)
    v = fixed_wing("a", 1, (3000, 0, math.pi / 2), (3000, 6000), 700.0)
    p = Problem("wall", LocalFrame.at(0.0, 0.0), area, nf, (v,), d_safe_m=300.0,
                planner=PlannerSettings.of(time_limit_s=20.0, variants=1, refine_rounds=0, layout=False))
    pl = plan(p)
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.check("no_fly").margin >= 0


@pytest.mark.parametrize("seed", [0, 1])
def test_random_boxes_never_entered(seed):
    rng = np.random.default_rng(seed)
    area = box(0, 0, 8000, 6000)
    zones = []
    for k in range(3):
        x0, y0 = rng.uniform(1500, 6000), rng.uniform(1000, 4500)
        zones.append(NoFlyZone(f"z{k}", box(x0, y0, x0 + rng.uniform(300, 1200), y0 + rng.uniform(300, 1200))))
    v1 = fixed_wing("a", 1, (500, 0, math.pi / 2), (7500, 6000), 800.0)
    v2 = fixed_wing("b", 2, (7500, 0, math.pi / 2), (500, 6000), 800.0, alt=200.0)
    p = Problem("boxes", LocalFrame.at(0.0, 0.0), area, tuple(zones), (v1, v2), d_safe_m=300.0,
                planner=PlannerSettings.of(time_limit_s=20.0, variants=1, refine_rounds=0, layout=False))
    pl = plan(p)
    ev = evaluate(p, pl.trajectories)
    assert ev.check("no_fly").ok, ev.check("no_fly").line()
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]


def test_progress_and_diagnostics():
    calls = []
    p = small_problem()
    pl = plan(p, progress=lambda k, n, cov, left: calls.append((k, n, cov, left)))
    assert calls and calls[-1][0] == pl.diagnostics.details["stages"]
    assert all(0.0 <= c[2] <= 1.0 for c in calls)
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    d = pl.diagnostics.details
    assert set(d["margins"]) >= {"no_fly", "separation", "curvature", "entry", "exit"}
    assert all(m["ok"] for m in d["margins"].values())
    assert pl.diagnostics.exact_coverage == pytest.approx(evaluate(p, pl.trajectories).coverage_fraction, abs=1e-5)
    assert set(d["vehicles"]) == {"a", "b"} and all(v["step_s"] > 0 for v in d["vehicles"].values())


@pytest.mark.parametrize("solver", ["cbc", "highs"])
def test_solver_and_enumeration_agree(monkeypatch, solver):
    """Every coupled stage IP is solved both by the MILP solver and by enumeration: same optimum value."""
    from dataclasses import replace

    from tic3_mav.plan.rhc import run, setup

    gaps = []
    real = run.solve_stage

    def objective(trees, values, pick):
        # the stage model: own cells at the vehicle's values, contested cells once at the best value
        sets = [np.unique(np.concatenate(t.leaf_cells)) for t in trees]
        uc, cnt = np.unique(np.concatenate(sets), return_counts=True)
        contested = uc[cnt > 1] if len(trees) > 1 else uc[:0]
        total, seen_contested = 0.0, set()
        for t, wv, k in zip(trees, values, pick, strict=True):
            cells = t.leaf_cells[k]
            own = cells[~np.isin(cells, contested)]
            total += wv[own].sum() - t.leaf_cost[k]
            seen_contested |= set(cells[np.isin(cells, contested)].tolist())
        wmax = np.max(np.array(values), axis=0)
        return total + sum(wmax[c] for c in seen_contested)

    def both(ctx, trees, states, values, *, time_limit_s, diag):
        pick_enum = real(ctx, trees, states, values, time_limit_s=time_limit_s, diag=diag)
        ctx_ip = setup.RunState(replace(ctx.problem, planner=ctx.problem.planner.changed(ip_enumerate_max=0)),
                          ctx.grid, ctx.region)
        pick_ip = real(ctx_ip, trees, states, values, time_limit_s=time_limit_s, diag=diag)
        a, b = objective(trees, values, pick_enum), objective(trees, values, pick_ip)
        gaps.append(abs(a - b) / max(abs(a), abs(b), 1.0))
        return pick_enum

    monkeypatch.setattr(run, "solve_stage", both)
    pl = plan(small_problem(solver=solver))
    assert pl.diagnostics.details["ip_solves"] > 0
    assert gaps and max(gaps) < 1e-4


def test_unreachable_exit_and_bad_settings_are_planning_errors():
    p = small_problem()
    late = Vehicle(**{**p.vehicles[0].__dict__,
                      "exit": ExitState(1000.0, 4000.0, 60.0, None, 100.0, 30.0)})  # 4 km in 60 s at 20 m/s
    with pytest.raises(PlanningError, match="cannot reach its exit"):
        plan(Problem("late", p.frame, p.area, p.no_fly, (late,), p.d_safe_m, planner=p.planner))
    with pytest.raises(PlanningError, match="allocation"):
        plan(small_problem(allocation="voronoi"))


def _small_field(**planner):
    from pathlib import Path

    from tic3_mav.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    p = load_scenario(root / "missions" / "small_field.toml").problem
    planner.setdefault("variants", 1)
    planner.setdefault("refine_rounds", 0)
    planner.setdefault("layout", False)
    return p.with_planner(**planner)


def test_planned_safety_margins_small_field():
    """Flown paths deviate from planned ones: the plan keeps d_safe + a margin and a no-fly clearance."""
    from tic3_mav.evaluate import min_separation
    from tic3_mav.plan.safety import no_fly_margin_m, separation_margin_m

    p = _small_field(time_limit_s=20.0)
    sep_m = separation_margin_m(p)
    # three quads at 12 m/s, 0.8 m waypoint tolerance: 2 x (0.8 + 6) m beyond d_safe 20 m
    assert sep_m == pytest.approx(13.6)
    nf_m = no_fly_margin_m(p, p.vehicles[0])
    assert nf_m == pytest.approx(2 * 0.8 + 2.0)
    pl = plan(p, work_s=p.planner.budget.time_limit_s)  # no clock: a loaded machine must not shorten the horizon
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert min_separation(p, pl.trajectories)[0] >= p.d_safe_m + sep_m - 0.5
    assert ev.check("no_fly").margin >= nf_m - 0.5


def test_explicit_no_fly_margin_is_kept():
    # every way to the exit goes around the wall: the route keeps the margin (also the final approach)
    area = box(0, 0, 6000, 6000)
    nf = (NoFlyZone("wall", box(1000, 2500, 5000, 3500)),)
    v = fixed_wing("a", 1, (3000, 0, math.pi / 2), (3000, 6000), 700.0)
    p = Problem("wall", LocalFrame.at(0.0, 0.0), area, nf, (v,), d_safe_m=300.0,
                planner=PlannerSettings.of(time_limit_s=20.0, variants=1, refine_rounds=0, no_fly_margin_m=400.0,
                                        layout=False))
    pl = plan(p)
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.check("no_fly").margin >= 400.0 - 1.0


@pytest.mark.parametrize("seed", [0, 1])
def test_small_field_never_traps_a_vehicle(seed):
    """Regression: with the budget spent (one-step horizon from the first stage) a quad was driven within a
    few metres of the farmyard facing it and the plan failed with "no route to its exit avoiding the no-fly
    zones". Step ends now keep a clear turning circle and the final approach may turn first."""
    p = _small_field(time_limit_s=0.01, seed=seed)
    pl = plan(p)
    assert pl.status == PlanStatus.TIMEOUT and pl.diagnostics.details["degraded_at_stage"] == 0
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.coverage_fraction > 0.7


def _patch_clock(monkeypatch, clock) -> None:
    """Every clock read of the receding-horizon planner goes to ``clock`` (a stand-in for ``time``)."""
    from tic3_mav.plan.rhc import refine, run, search, stage_ip

    for mod in (refine, run, search, stage_ip):
        monkeypatch.setattr(mod, "time", clock)


class _Clock:
    """A stand-in for the ``time`` module inside the planner: the clocks run ``rate`` / ``wall_rate`` times fast."""

    def __init__(self, rate: float, wall_rate: float = 1.0) -> None:
        import time as real

        self._real, self._p0, self._w0 = real, real.perf_counter(), real.time()
        self.rate, self.wall_rate = rate, wall_rate

    def perf_counter(self) -> float:
        return self._p0 + self.rate * (self._real.perf_counter() - self._p0)

    def time(self) -> float:
        return self._w0 + self.wall_rate * (self._real.time() - self._w0)

    def monotonic(self) -> float:
        return self.perf_counter()


def _search_problem():
    return small_problem(variants=0, refine_rounds=1, refine_top=1, refine_tries=1, refine_each_s=0.5,
                         refine_share=0.3).with_planner(time_limit_s=3.0)


def test_same_seed_same_plan_on_a_slower_machine(monkeypatch):
    """The amount of search and refinement work is decided from the budget, not the clock: a run whose
    clock runs three times as fast (a slower machine) gives the identical plan. The clock cut (the safety
    net past CLOCK_CUT_FACTOR x the budget, tested below) is moved out of the way: a loaded test machine is
    slower still, and the cut is not what this test is about."""
    from tic3_mav.plan.rhc import search

    monkeypatch.setattr(search, "SEARCH_MIN_BUDGET_S", 2.0)  # a search on a small problem in test time
    monkeypatch.setattr(search, "CLOCK_CUT_FACTOR", 1e6)
    p = _search_problem()
    a = plan(p)
    _patch_clock(monkeypatch, _Clock(3.0))
    b = plan(p)
    for pl in (a, b):
        assert pl.status == PlanStatus.EXACT and not pl.diagnostics.clock_cut
    sa, sb = a.diagnostics.search, b.diagnostics.search
    assert sa["variants_tried"] == sb["variants_tried"] >= 2
    assert [len(r["steps"]) for r in sa["refined"]] == [len(r["steps"]) for r in sb["refined"]]
    assert sum(len(r["steps"]) for r in sa["refined"]) >= 2
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        assert np.array_equal(ta.t_s, tb.t_s) and np.array_equal(ta.x_m, tb.x_m) and np.array_equal(ta.y_m, tb.y_m)


def test_much_slower_machine_is_cut_and_says_so(monkeypatch):
    from tic3_mav.plan.rhc import search

    monkeypatch.setattr(search, "SEARCH_MIN_BUDGET_S", 2.0)
    _patch_clock(monkeypatch, _Clock(40.0, 40.0))  # the work takes 40 x as long as estimated
    pl = plan(_search_problem())
    assert pl.status == PlanStatus.TIMEOUT
    assert pl.diagnostics.clock_cut
    ev = evaluate(_search_problem(), pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]


def test_progress_during_search_and_refinement():
    """Short budgets: progress from the first stage on (not only once a whole run is done) and after each
    re-plan of the refinement; stage counts never run backwards and never pass n_stages."""
    import time

    calls = []
    t0 = time.perf_counter()
    p = small_problem(refine_rounds=2, refine_top=1, refine_tries=2).with_planner(time_limit_s=6.0)
    # a work budget: the same search and refinement on any machine and load (a clock would do less when busy)
    pl = plan(p, work_s=6.0,
              progress=lambda k, n, cov, left: calls.append((time.perf_counter() - t0, k, n, cov, left)))
    wall = time.perf_counter() - t0
    assert calls[0][0] < 0.25 * wall
    assert any(k == 0 for _, k, _, _, _ in calls)  # inside the first run
    n_runs = pl.diagnostics.search["variants_tried"]
    during_refinement = [c for c in calls if c[1] > n_runs]
    assert len(during_refinement) >= 2
    assert [c[1] for c in calls] == sorted(c[1] for c in calls)
    assert all(k <= n and 0.0 <= cov <= 1.0 for _, k, n, cov, _ in calls)
    assert calls[-1][1] == calls[-1][2] and calls[-1][4] <= calls[0][4]


class _TickClock:
    """A clock that advances ``tick_s`` at every perf_counter() read: the budget runs out at a fixed stage."""

    def __init__(self, tick_s: float) -> None:
        import time as real

        self._real, self.tick_s, self.now = real, tick_s, 0.0

    def perf_counter(self) -> float:
        self.now += self.tick_s
        return self.now

    def time(self) -> float:
        return self._real.time()

    def monotonic(self) -> float:
        return self.perf_counter()


@pytest.mark.slow
@pytest.mark.parametrize("budget_s", [0.5, 1.0, 2.0])
def test_small_field_budget_spent_mid_run_keeps_every_constraint(monkeypatch, budget_s):
    """Once a run's budget is spent its horizon shrinks; the quads must still keep d_safe (final approaches
    converging on pads 50 m apart used to take the first timed route whatever its separation) and the
    no-fly zone (a one-step horizon could not undo a turn toward it)."""
    _patch_clock(monkeypatch, _TickClock(0.005))
    p = _small_field(time_limit_s=budget_s)
    pl = plan(p)
    assert pl.diagnostics.details["degraded"] and pl.diagnostics.details["degraded_at_stage"] > 0
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]


def test_cell_inset_is_applied_once():
    """The receding horizon sees a cell when its centre is within R - cell_inset·r of the path, the inset
    applied once: the default 1 is the paper's rule (the cell's disk inside the footprint), 0 the cell's centre
    inside it. Before the fix the documented "paper" value 1 counted cells within R - 2r."""
    from tic3_mav.plan.grid import default_cell_radius_m
    from tic3_mav.plan.rhc.setup import vehicle_setup

    p = small_problem()
    r = default_cell_radius_m(p)
    grid = hex_grid(p.area, r)
    v = p.vehicles[0]
    x, y = np.array([3000.0]), np.array([2000.0])
    for inset in (0.0, 0.5, 1.0):
        su = vehicle_setup(p.with_planner(cell_inset=inset), v, grid)
        _, seen = grid.seen_by_disk(x, y, su.seen_radius_m)  # what the run marks (expand, commit, final approach)
        _, want = grid.cells_within(x, y, v.footprint_radius_m - inset * r)
        assert set(seen.tolist()) == set(want.tolist())
    assert PlannerSettings().rhc.cell_inset == 1.0
