"""The paper's method as written (``method = "tic3-paper"``, :mod:`tic3_mav.plan.paper`)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import box

from tests.planning_fixtures import fixed_wing
from tic3_mav.evaluate import evaluate
from tic3_mav.geo import LocalFrame
from tic3_mav.plan import plan
from tic3_mav.plan.grid import hex_grid
from tic3_mav.plan.paper import (
    AS_GIVEN,
    PaperChoice,
    _corridor_claims,
    _plan_once,
    _Run,
    _solve_stage,
    _Tree,
    estimate_paper_run_s,
    paper_choices,
    paper_levels,
    paper_step_s,
    paper_vehicle,
    paper_vehicle_step_s,
)
from tic3_mav.plan.rhc.setup import VehicleState
from tic3_mav.problem import NoFlyZone, PlannerSettings, Problem
from tic3_mav.trajectory import PlanStatus


def paper_problem(*, meet: bool = False, **planner) -> Problem:
    """6 x 4 km field with a no-fly box; two same-altitude aircraft (``meet``: flying at each other)."""
    area = box(0, 0, 6000, 4000)
    nf = (NoFlyZone("box", box(2600, 1500, 3400, 2500)),)
    if meet:
        v1 = fixed_wing("a", 1, (500, 3000, 0.0), (5500, 3000), 400.0)
        v2 = fixed_wing("b", 2, (5500, 3200, math.pi), (500, 3200), 400.0)
    else:
        v1 = fixed_wing("a", 1, (1000, 0, math.pi / 2), (1000, 4000), 700.0)
        v2 = fixed_wing("b", 2, (5000, 0, math.pi / 2), (5000, 4000), 700.0)
    planner.setdefault("horizon_steps", 3)
    planner.setdefault("variants", 1)  # the scenario's settings only (the settings search has tests of its own)
    settings = PlannerSettings.of(method="tic3-paper", time_limit_s=60.0, **planner)
    return Problem("paper-small", LocalFrame.at(0.0, 0.0), area, nf, (v1, v2), d_safe_m=300.0, planner=settings)


def test_paper_method_keeps_every_constraint_and_is_deterministic():
    p = paper_problem()
    a = plan(p)
    b = plan(p)
    assert a.method == "tic3-paper"
    ev = evaluate(p, a.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert a.status == PlanStatus.EXACT
    assert ev.coverage_fraction > 0.5
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        np.testing.assert_array_equal(ta.x_m, tb.x_m)
    # common stage times: every vehicle's decisions fall on the same grid t0 + k·δ
    step = a.diagnostics.details["stage_s"]
    assert step == pytest.approx(paper_step_s(p))
    assert a.diagnostics.details["stages"] >= math.floor(600.0 / step)


def test_coupled_vehicles_go_to_the_solver_and_keep_d_safe():
    """Two same-altitude aircraft on a collision course: the stage IPs couple them (solved by PuLP) and
    their separation constraints keep them d_safe apart."""
    for solver in ("cbc", "highs"):
        p = paper_problem(meet=True, solver=solver)
        pl = plan(p)
        ev = evaluate(p, pl.trajectories)
        assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
        assert pl.diagnostics.details["ip_solves"] > 0
        assert ev.min_separation_m >= p.d_safe_m


def test_levels_turn_at_most_90_degrees_per_first_level_step():
    v = fixed_wing("a", 1, (0, 0, 0), (0, 0), 100.0, speed=111.0, rho=2500.0)
    for hold in (20.0, 60.0, 101.0, 400.0):
        m = paper_levels(v, hold, 1)
        assert v.speed_m_s * hold / (m * v.turn_radius_m) <= math.pi / 2 + 1e-9
        if m > 1:  # the smallest such m
            assert v.speed_m_s * hold / ((m - 1) * v.turn_radius_m) > math.pi / 2
    assert paper_levels(v, 1.0, 4) == 4  # planner.curvature_levels is a lower bound


def _brute_force(run, trees, states):
    """Eq. 24 for one stage by enumerating every combination (the reference for the IP)."""
    w = run.grid.weight_m2
    best, arg = -math.inf, None
    for combo in itertools.product(*[range(len(t.cost)) for t in trees]):
        seen = np.zeros(run.grid.n, dtype=bool)
        val = 0.0
        for t, i in zip(trees, combo, strict=True):
            seen |= t.sees[i]
            val -= t.cost[i]
        val += float(w[seen].sum())
        ok = True
        for (a, ta), (b, tb) in itertools.combinations(enumerate(trees), 2):
            d = np.hypot(ta.x[combo[a]] - tb.x[combo[b]], ta.y[combo[a]] - tb.y[combo[b]])
            if d.min() < run.sep_need_m:
                ok = False
        if ok and val > best + 1e-9:
            best, arg = val, combo
    return best, arg


@pytest.mark.parametrize("seed", range(4))
def test_stage_ip_matches_enumeration(seed):
    """The stage's IP (exact parts and PuLP parts) finds the best combination that enumeration finds."""
    rng = np.random.default_rng(seed)
    p = paper_problem()
    grid = hex_grid(p.area, 300.0)
    run = _Run(p, grid)
    step = paper_step_s(p)
    trees, states = [], []
    for k, v in enumerate(p.vehicles):
        n_leaf, q = 6, 4
        t = np.tile(np.linspace(10.0, 40.0, q), (n_leaf, 1))
        # sequences near each other so that cells and separation couple the vehicles
        x = 2500.0 + 150.0 * k + rng.uniform(-200, 200, (n_leaf, 1)) + np.zeros((1, q))
        y = rng.uniform(1000, 3000, (n_leaf, 1)) + np.linspace(0, 300, q)[None, :]
        sees = rng.random((n_leaf, grid.n)) < 0.05
        trees.append(_Tree(np.zeros((n_leaf, 1), dtype=np.int64), t, x, y, sees, rng.uniform(0, 5e4, n_leaf), q, 1))
        states.append(VehicleState(paper_vehicle(p, v, grid, step), 0.0, 0.0, 0.0, 0.0, 1))
    diag = {"ip_solves": 0, "ip_solve_s": 0.0, "ip_max_binaries": 0, "ip_max_conflicts": 0, "ip_fallbacks": 0,
            "separate_parts": 0}
    pick = _solve_stage(run, states, trees, diag, time_limit_s=10.0)
    best, _ = _brute_force(run, trees, states)
    w = grid.weight_m2
    seen = np.zeros(grid.n, dtype=bool)
    val = 0.0
    for t, i in zip(trees, pick, strict=True):
        seen |= t.sees[i]
        val -= t.cost[i]
    val += float(w[seen].sum())
    assert val == pytest.approx(best, rel=1e-6)
    assert diag["ip_solves"] == 1


def test_a_vehicle_with_little_slack_claims_its_corridor_for_the_others():
    """_corridor_claims: a slow vehicle whose travel exceeds its straight entry-exit line by s claims the cells
    within R - s/2 - r of that line (hand-computed on a 6 x 4 km field); one with ample slack claims nothing."""
    area = box(0, 0, 6000, 4000)
    # 'slow': 6,000 m in 330 s at 20 m/s -> 6,600 m of travel, slack 600 m; R 1,000 m: half-width 1000 - 300 - r
    slow = fixed_wing("slow", 1, (0, 2000, 0.0), (6000, 2000), 330.0, r=1000.0)
    free = fixed_wing("free", 2, (3000, 0, math.pi / 2), (3000, 4000), 2000.0, r=400.0)
    p = Problem("claims", LocalFrame.at(0.0, 0.0), area, (), (slow, free), d_safe_m=100.0,
                planner=PlannerSettings(method="tic3-paper"))
    grid = hex_grid(p.area, 100.0)
    step = paper_step_s(p)
    states = [VehicleState(paper_vehicle(p, v, grid, step), v.entry.x_m, v.entry.y_m, v.entry.heading_rad, 0.0, 1)
              for v in p.vehicles]
    claims = _corridor_claims(p, grid, states)
    assert claims[0] is None  # nothing claimed for 'slow' ('free' has 2,000 s x 20 m/s for a 4 km line)
    assert claims[1] is not None
    half_width = 1000.0 - 300.0 - grid.radius_m
    dist = np.abs(grid.xy_m[:, 1] - 2000.0)
    np.testing.assert_array_equal(claims[1], dist <= half_width + 1e-9)
    assert claims[1].sum() > 0


@pytest.mark.parametrize("solver", ["cbc", "highs"])
def test_a_stage_without_a_separated_choice_takes_the_farthest_apart(solver):
    """Two same-altitude vehicles whose every sequence pair is closer than the planned separation: the stage IP
    has no solution, and the stage takes the pair of sequences farthest apart (not each one's best own)."""
    p = paper_problem(solver=solver)
    grid = hex_grid(p.area, 300.0)
    run = _Run(p, grid)
    step = paper_step_s(p)
    q = 3
    t = np.tile(np.linspace(10.0, 30.0, q), (3, 1))
    trees, states = [], []
    for k, v in enumerate(p.vehicles):
        # three parallel sequences, 0, 40 and 80 m north of y0; a's y0 = 2000, b's y0 = 2100: every pair is
        # closer than d_safe (300 m); the farthest apart is a's southernmost with b's northernmost (180 m)
        y = 2000.0 + 100.0 * k + np.array([[0.0], [40.0], [80.0]]) + np.zeros((1, q))
        x = np.tile(np.linspace(3000.0, 3400.0, q), (3, 1))
        sees = np.zeros((3, grid.n), dtype=bool)
        cost = np.array([0.0, -1.0, -2.0]) if k == 0 else np.array([2.0, 1.0, 0.0])  # own best: a 2, b 0
        trees.append(_Tree(np.zeros((3, 1), dtype=np.int64), t, x, y, sees, cost, q, 1))
        states.append(VehicleState(paper_vehicle(p, v, grid, step), 0.0, 0.0, 0.0, 0.0, 1))
    diag = {"ip_solves": 0, "ip_solve_s": 0.0, "ip_max_binaries": 0, "ip_max_conflicts": 0, "ip_fallbacks": 0,
            "separate_parts": 0}
    pick = _solve_stage(run, states, trees, diag, time_limit_s=10.0)
    assert diag["ip_fallbacks"] == 1
    assert pick == [0, 2]


def test_a_slow_vehicle_with_a_large_footprint_steps_whole_stage_periods():
    """Per-vehicle steps: the fast vehicle sets τ = R/v; the slow one (R/v 5 x τ) steps n·τ with n the whole
    periods in its share x R/v, and decides only at every n-th stage time (all on the common grid)."""
    area = box(0, 0, 6000, 4000)
    fast = fixed_wing("fast", 1, (500, 500, 0.0), (5500, 500), 900.0, r=300.0, speed=20.0)  # R/v = 15 s
    slow = fixed_wing("slow", 2, (500, 3500, 0.0), (5500, 3500), 900.0, r=750.0, speed=10.0)  # R/v = 75 s
    p = Problem("steps", LocalFrame.at(0.0, 0.0), area, (), (fast, slow), d_safe_m=100.0,
                planner=PlannerSettings.of(method="tic3-paper", variants=1))
    tau = paper_step_s(p)
    assert tau == pytest.approx(15.0)
    own = PaperChoice("own", vehicle_step_share=0.5)
    assert paper_vehicle_step_s(p, fast, tau, own) == pytest.approx(tau)
    assert paper_vehicle_step_s(p, slow, tau, own) == pytest.approx(2 * tau)  # floor(37.5 / 15) = 2
    assert paper_vehicle_step_s(p, slow, tau, PaperChoice("own 1", vehicle_step_share=1.0)) == pytest.approx(5 * tau)
    assert paper_vehicle_step_s(p, slow, tau, AS_GIVEN) == pytest.approx(tau)
    pl = _plan_once(p, PaperChoice("own 1", vehicle_step_share=1.0), clock=False, budget=1e9, degrade=True,
                    covered=None, progress=None)
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    hold = {name: d["hold_s"] + d["transition_s"] for name, d in pl.diagnostics.details["vehicles"].items()}
    assert hold["fast"] == pytest.approx(tau, abs=1e-3) and hold["slow"] == pytest.approx(5 * tau, abs=1e-3)
    # fewer, longer steps for the slow vehicle: the a priori cost model sees it too
    assert estimate_paper_run_s(p, PaperChoice("own 1", vehicle_step_share=1.0)) < estimate_paper_run_s(p)


def test_the_settings_search_keeps_the_best_candidate_and_is_bit_identical_under_a_work_budget():
    """plan_paper with the search on: candidates run in paper_choices' order while the cost model fits the
    work budget; the plan kept is the best exact coverage among those run (every constraint kept), and the
    same work budget gives the same plan twice."""
    p = paper_problem(variants=2)
    assert [c.label for c in paper_choices(p)][:2] == ["as given", "centre rule, own steps 1.5"]
    a = plan(p, work_s=10.0)
    b = plan(p, work_s=10.0)
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        np.testing.assert_array_equal(ta.x_m, tb.x_m)
    search = a.diagnostics.search
    assert search is not None
    ran = [c for c in search["candidates"] if "coverage" in c]
    assert [c["label"] for c in ran] == ["as given", "centre rule, own steps 1.5"]
    ev = evaluate(p, a.trajectories)
    assert ev.all_ok
    best = max(c["coverage"] for c in ran if c["ok"])
    assert ev.coverage_fraction == pytest.approx(best, abs=1e-5)
    assert search["chosen"] == next(c["label"] for c in ran if c["coverage"] == best)
    # a tiny budget runs the first candidate only
    one = plan(p, work_s=0.01).diagnostics.search
    assert [c["label"] for c in one["candidates"] if "coverage" in c] == ["as given"]


@pytest.mark.parametrize(("inset", "expected"), [(1.0, 1), (0.0, 7)])
def test_the_cell_rule_is_eq_19_unless_the_centre_rule_is_chosen(inset, expected):
    """Hand-computed: cells of radius 100 m, a footprint of radius 250 m centred on a cell. Eq. 19 (cell_inset 1,
    the default) sees the cells whose disk lies inside the footprint, centres within 150 m: the cell itself (its
    six neighbours are √3·100 = 173.2 m away). The centre rule (cell_inset 0) sees centres within 250 m: the
    cell and its six neighbours (the next ring is 300 m away or more)."""
    p = paper_problem(cell_inset=inset)
    grid = hex_grid(p.area, 100.0)
    c = int(np.argmin(np.hypot(grid.xy_m[:, 0] - 3000.0, grid.xy_m[:, 1] - 1000.0)))
    x, y = grid.xy_m[c]
    _, ci = _Run(p, grid).cells_seen(np.array([x]), np.array([y]), 250.0)
    d = np.hypot(grid.xy_m[:, 0] - x, grid.xy_m[:, 1] - y)
    assert sorted(ci.tolist()) == sorted(np.nonzero(d <= 250.0 - inset * 100.0 + 1e-6)[0].tolist())
    assert len(set(ci.tolist())) == expected
    assert PlannerSettings().rhc.cell_inset == 1.0  # the paper's rule is the default


def test_the_settings_search_tries_the_centre_rule_unless_told_not_to_and_says_so():
    """The centre-rule candidates (a deviation from eq. 19, docs/planner.md) come second and fourth, after the
    scenario's own settings; ``centre_rule = false`` leaves the paper's rule only, and a scenario that already
    chose the centre rule gets no duplicates. A centre-rule run keeps every hard constraint and its diagnostics
    name the rule."""
    p = paper_problem(variants=0)  # every candidate
    choices = paper_choices(p)
    centre = [i for i, c in enumerate(choices) if dict(c.settings).get("cell_inset") == 0.0]
    assert centre[:2] == [1, 3] and all(choices[i].label.startswith("centre rule") for i in centre)
    assert choices[0] == AS_GIVEN
    paper_only = paper_choices(paper_problem(variants=0, centre_rule=False))
    assert [c.label for c in paper_only] == [c.label for i, c in enumerate(choices) if i not in centre]
    chose = paper_problem(variants=0, cell_inset=0.0)
    assert not any(dict(c.settings).get("cell_inset") == 0.0 for c in paper_choices(chose))
    pl = _plan_once(p, choices[centre[0]], clock=False, budget=1e9, degrade=False, covered=None, progress=None)
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert pl.diagnostics.details["choice"]["settings"] == {"cell_inset": 0.0}
