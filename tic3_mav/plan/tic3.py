"""The TIC³ planner: a global layout for the whole fleet, then the receding-horizon IP against it.

Stage 1 (:mod:`.layout`, ``planner.layout_share`` of the budget): guide routes for every vehicle chosen
together (which vehicle sweeps which ground, in an order that ends at its exit) by seeded simulated-annealing
runs in worker processes, each flown as Dubins legs plus the timed final approach and measured exactly
(:func:`tic3_mav.evaluate.evaluate`); the best run that keeps every hard constraint is the layout plan.

Stage 2 (:mod:`.rhc`, the rest of the budget): the receding-horizon IP of the paper re-plans one vehicle at a
time with every other trajectory fixed (best-response refinement, :func:`.rhc.refine.refine`); a re-plan is kept
only when the fleet's exact coverage grows and every constraint still holds.

With ``planner.layout = false`` (or when no layout run gives a plan keeping every constraint) the planner is
the receding-horizon search alone (:func:`.rhc.search.plan_rhc`).

Deterministic: the runs and their iteration counts are decided from the budget by a cost model, never by
the clock (a work budget never looks at it); with a time budget the clock stops each stage at its share of the
budget and the plan says how much of the planned work was done (``diagnostics.work``). The worker processes
start before the lawnmower start and load the compiled annealing loop meanwhile; each run is flown and
measured in its worker.

Frame: local metres (x east, y north); times in seconds from mission start.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import Evaluation, covered_geometry, evaluate, remember
from tic3_mav.lifetime import die_with_parent
from tic3_mav.plan.layout import kernel
from tic3_mav.plan.layout.anneal import XY, GuideRoutes, optimise_layout
from tic3_mav.plan.layout.fly import fly_guides
from tic3_mav.plan.layout.rounds import (
    EVALUATE_S,
    REHEAT_ITERATIONS,
    LayoutRun,
    lawnmower_start,
    lawnmower_start_s,
    layout_rounds,
    run_layout,
)
from tic3_mav.plan.raster import raster_timeline
from tic3_mav.plan.rhc.cost import PLANNED_PARALLELISM
from tic3_mav.plan.termination import Budget, ProgressFn
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus, Trajectory, WorkReport

METHOD = "tic3"
#: the layout stage is sized for this share of its budget: what the cost model leaves out (process start-up,
#: the receding-horizon stage's own overheads, a loaded machine) comes out of the rest
LAYOUT_MODEL_SHARE = 0.9
#: with a time budget the clock stops the stages by this share of it (what follows: the winner's coverage
#: timeline, the caller's exact evaluation and export)
CLOCK_STOP_SHARE = 0.95
#: a time budget with at least this many seconds left compiles the annealing loop first when numba's cache does
#: not hold it yet (the first run after installing: about 20 s on the 2-core reference machine), then plans with
#: what is left; a shorter one runs the Python reference loop, about 15x slower, rather than wait
COMPILE_IN_RUN_MIN_S = 45.0


@dataclass(frozen=True)
class _Candidate:
    """A plan the layout stage measured: ``run`` indexes the diagnostics' run list; ``score`` is what
    candidates compete on (the exact coverage, or with ground already covered the union's)."""

    ok: bool
    score: float
    run: int
    trajectories: tuple[Trajectory, ...]
    guides: GuideRoutes | None  # None: the lawnmower start plan
    kept: dict[str, int]
    coverage: float
    evaluation: Evaluation | None = None  # the exact evaluation of ``trajectories`` (None: not kept)

    def rank(self) -> tuple[bool, float, int]:
        """Sort key: every constraint kept first, then the score, ties to the earlier run (deterministic)."""
        return self.ok, self.score, -self.run


def _score(problem: Problem, trajectories: tuple[Trajectory, ...], coverage: float,
           covered: BaseGeometry | None) -> float:
    """The plan's exact ``coverage``; with ground already covered by others, the union's."""
    if covered is None:
        return coverage
    return float(covered_geometry(problem, trajectories, already_covered=covered).area) / problem.area_m2


def _measured(problem: Problem, ev: Evaluation, run: int, trajectories: tuple[Trajectory, ...],
              guides: GuideRoutes | None, kept: dict[str, int], covered: BaseGeometry | None) -> _Candidate:
    return _Candidate(ev.all_ok, _score(problem, trajectories, ev.coverage_fraction, covered), run, trajectories,
                      guides, kept, ev.coverage_fraction, ev)


def plan_tic3(problem: Problem, budget_obj: Budget, *, covered: BaseGeometry | None = None,
              progress: ProgressFn | None = None, start_routes: Mapping[str, Sequence[XY]] | None = None) -> Plan:
    """Plan every vehicle of ``problem`` with TIC³ (see the module docstring) within ``budget_obj``.

    A work budget is exactly the work the cost model sizes for ``sizing_s`` seconds of the reference machine,
    never stopped by the clock (:class:`~tic3_mav.plan.termination.Budget`): bit-identical plans on any
    machine. With a time budget on a machine slower than the model (measured on the serial
    lawnmower start) the search is sized down by that factor and each stage is stopped by the clock at its
    share of the budget; ``diagnostics.work`` says how much of the planned work was done.

    ``start_routes`` (local metres, per vehicle the interior waypoints of a route from its entry to its exit,
    e.g. :func:`~tic3_mav.plan.layout.rounds.guide_points` of a flying fleet's current plans): every other
    fresh layout run starts from them instead of the lawnmower start (a re-plan in flight then keeps what
    the current plans got right and anneals from there); vehicles they leave out go straight to their exit.
    """
    t_start = time.perf_counter()
    s = problem.planner
    budget = budget_obj.sizing_s
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    if not s.layout.enabled:
        from tic3_mav.plan.rhc.search import plan_rhc

        return plan_rhc(problem, budget_obj, covered=covered, progress=progress)
    compiled_s = None
    if budget_obj.clock and budget_obj.left_s() >= COMPILE_IN_RUN_MIN_S and not kernel.ready():
        # Without this, a fresh install never built the compiled loop under a time budget (every such run took
        # the reference loop, which does not compile): the README's 60 s plan then got ~1/15 of the proposals and
        # every later 10 s plan the same (87.6 % vs 89.9 % with the loop compiled, measured 2026-12-25)
        t_c = time.time()
        optimise_layout(problem, iterations=0, seed=0, engine="compiled")  # compiles, writes numba's cache
        compiled_s = round(time.time() - t_c, 2)
        budget_obj = budget_obj.remaining(spent_s=compiled_s, floor_s=1.0)
        budget = budget_obj.sizing_s
    n_veh = len(problem.vehicles)
    workers = s.budget.workers if s.budget.workers > 0 else min(2, os.cpu_count() or 1)
    share = s.layout.share if s.search.refine_rounds > 0 and n_veh > 1 else 1.0
    layout_s = LAYOUT_MODEL_SHARE * share * budget
    first, second = layout_rounds(layout_s, workers=PLANNED_PARALLELISM, seed=s.seed, n_vehicles=n_veh)
    planned_its = sum(r.iterations * max(1, r.reheats) for r in first + second)
    slow = 1.0  # how much slower than the cost model this machine is (time budgets only)
    # the clock (time budgets only) stops the layout's annealing early enough to measure its runs after
    # (each worker flies and measures its own run right after it, in parallel: twice one run's model cost)
    measure_s = 2.0 * EVALUATE_S * n_veh
    layout_deadline = budget_obj.deadline(CLOCK_STOP_SHARE * share, reserve_s=measure_s)
    deadline = budget_obj.deadline(CLOCK_STOP_SHARE)
    n_total = len(first) + len(second) + 1
    if progress is not None:
        progress(0, n_total, 0.0, budget)
    candidates: list[_Candidate] = []
    tried: list[dict[str, object]] = []
    errors: list[str] = []

    def measure(runs: list[LayoutRun], results: list[_Flown | PlanningError]) -> None:
        for run, got in zip(runs, results, strict=True):
            k = len(tried)
            info: dict[str, object] = {"seed": run.seed, "init": run.init}
            if run.init == "continue":
                info.update({"continues": run.parent, "reheats": run.reheats})
            tried.append(info)
            if isinstance(got, PlanningError):
                errors.append(str(got))
                info["error"] = str(got)
                continue
            g, ev = got.guides, got.evaluation
            candidates.append(_measured(problem, ev, k, got.trajectories, g, got.kept, covered))
            info.update({"iterations": g.iterations, "planned_iterations": run.iterations * max(1, run.reheats),
                         "raster": round(g.raster_coverage, 4), "coverage": round(ev.coverage_fraction, 4),
                         "ok": ev.all_ok, "failed": [c.name for c in ev.checks if not c.ok]})
            if progress is not None:
                good = [c.score for c in candidates if c.ok]
                progress(len(tried), n_total, max(good, default=0.0), budget - (time.perf_counter() - t_start))

    # the workers start first and load the compiled loop while this process computes the lawnmower start
    pool = _start_pool(problem, workers)
    try:
        t_lawn = time.time()
        try:
            # sized by its number of layouts alone (its own clock would make the start depend on the load)
            # (a time budget also stops it by the clock at twice its model cost, at least a quarter of the budget)
            start_limit = (max(2.0 * lawnmower_start_s(n_veh, layout_s), 0.25 * budget) if budget_obj.clock
                           else None)
            init, lawn = lawnmower_start(problem, covered=covered, seed=s.seed, budget_s=layout_s,
                                         time_limit_s=start_limit)
        except PlanningError as e:  # the layout search then starts from the direct routes
            errors.append(f"lawnmower start: {e}")
            init, lawn = None, None
            first = [LayoutRun(r.seed, "direct", r.iterations) for r in first]
        lawn_s = time.time() - t_lawn
        lawn_model_s = lawnmower_start_s(n_veh, layout_s)
        if budget_obj.clock and lawn_s > 1.1 * lawn_model_s:
            # a machine (or a load) slower than the cost model: size what is left for it, so that every annealing
            # run completes its schedule inside the budget instead of being cut at high temperature
            slow = lawn_s / lawn_model_s
            left_model = lawn_model_s + max(0.0, layout_s - lawn_s) / slow
            first2, second2 = layout_rounds(left_model, workers=PLANNED_PARALLELISM, seed=s.seed, n_vehicles=n_veh)
            first = [LayoutRun(r.seed, first[0].init if first else r.init, r.iterations) for r in first2]
            second = second2
            n_total = len(first) + len(second) + 1
            # flying and measuring the runs after the annealing is slower by as much: stop the annealing earlier
            # (a 10 s budget at load ~14 took 11.5 s, its runs measured past the budget), at most by half the stage
            reserve_s = min(measure_s * slow, 0.5 * CLOCK_STOP_SHARE * share * budget)
            layout_deadline = budget_obj.deadline(CLOCK_STOP_SHARE * share, reserve_s=reserve_s)
        if lawn is not None and lawn.trajectories:
            # the start itself competes: annealing that cannot beat the lawnmower plan does not replace it (its
            # search measured it exactly already: its status says whether every check passed)
            lawn_checks = lawn.diagnostics.details.get("checks")
            if lawn.diagnostics.exact_coverage is not None and isinstance(lawn_checks, dict):
                lawn_ok = lawn.status == PlanStatus.EXACT
                lawn_cov = float(lawn.diagnostics.exact_coverage)
                failed = [str(n) for n, c_ok in lawn_checks.items() if not c_ok]
                lawn_ev = None
            else:
                lawn_ev = evaluate(problem, lawn.trajectories)
                lawn_ok, lawn_cov = lawn_ev.all_ok, lawn_ev.coverage_fraction
                failed = [c.name for c in lawn_ev.checks if not c.ok]
            tried.append({"seed": s.seed, "init": "lawnmower plan (the start, unchanged)",
                          "coverage": round(lawn_cov, 4), "ok": lawn_ok, "failed": failed})
            candidates.append(_Candidate(lawn_ok, _score(problem, lawn.trajectories, lawn_cov, covered),
                                         len(tried) - 1, lawn.trajectories, None, {}, lawn_cov, lawn_ev))
        warm: dict[str, list[XY]] | None = None
        if start_routes is not None:
            warm = {v.name: [(float(p[0]), float(p[1])) for p in start_routes.get(v.name, ())]
                    for v in problem.vehicles}
            first = [LayoutRun(r.seed, "warm", r.iterations) if k % 2 == 0 else r for k, r in enumerate(first)]
        t_round1 = time.time()
        # a time budget with one round: its runs follow the clock to the end of the stage (cooled down, not cut).
        # With two rounds round one's runs keep their sizes: following the clock for a share of the time made its
        # fresh runs 12,000-14,000 proposals (60 s command 89.6 %), or longer ones made round two's pace estimate
        # plan 86 reheats that then filled ~10,000 proposals each, mostly set-up (88.7 %), against 90.1 % without
        results1 = _run_all(problem, first, covered, layout_deadline, pool, init=init, warm=warm,
                            fill=budget_obj.clock and not second, workers=workers)
        round1_s = time.time() - t_round1
        measure(first, results1)
        if budget_obj.clock:
            # a time budget: round two gets the reheats that fit in what is left of the stage at the pace round
            # one had on this machine (the model sized it before the start; a faster or less loaded machine
            # would otherwise leave budget unused, a slower one is stopped by the clock anyway)
            second = _fit_round_two(first, results1, second, round1_s, layout_deadline - time.time(),
                                    workers=workers, seed=s.seed)
            planned_its = sum(r.iterations * max(1, r.reheats) for r in first + second)
            n_total = len(first) + len(second) + 1
        if second:
            # round two goes with the winners: the best layouts of round one (every constraint kept first)
            ranked = sorted((c for c in candidates if c.guides is not None), key=_Candidate.rank, reverse=True)
            starts = [ranked[r.parent].guides if r.parent < len(ranked) else None for r in second]
            runs2 = [r for r, st in zip(second, starts, strict=True) if st is not None]
            parents = [ranked[r.parent].run for r in runs2]
            runs2 = [LayoutRun(r.seed, r.init, r.iterations, r.reheats, p) for r, p in zip(runs2, parents, strict=True)]
            # a time budget: the reheats (as many as fit at round one's pace, each at least REHEAT_ITERATIONS
            # long there) follow the clock to the end of the stage: round one's pace counts its flying and
            # measuring, so sized reheats alone left 2.3 s of a 10 s command's 8.2 s unused at load ~1.9
            measure(runs2, _run_all(problem, runs2, covered, layout_deadline, pool,
                                    starts=[st for st in starts if st is not None], fill=budget_obj.clock,
                                    workers=workers))
    finally:
        if pool is not None:
            pool.shutdown()
    ok = [c for c in candidates if c.ok]
    layout_diag: dict[str, object] = {"runs": tried, "workers": workers, "budget_s": round(layout_s, 2),
                                      "wall_s": round(time.perf_counter() - t_start, 2)}
    if not ok:
        repaired = _repair_separation(problem, candidates, tried, covered, deadline)
        if repaired is not None:
            ok = [repaired[0]]
            layout_diag["separation_repair"] = repaired[1]
    if not ok:
        # no layout keeps every constraint: the receding-horizon search alone, with what is left
        from tic3_mav.plan.rhc.search import plan_rhc

        rest = budget_obj.remaining(spent_s=layout_s, floor_s=1.0)
        pl = plan_rhc(problem, rest, covered=covered, progress=progress)
        return replace(pl, diagnostics=replace(pl.diagnostics, layout={
            **layout_diag, "used": False, "reason": "no layout run kept every hard constraint"}))
    win = max(ok, key=_Candidate.rank)
    trajs, guides, kept, cov = win.trajectories, win.guides, win.kept, win.coverage
    if win.evaluation is not None:  # the caller's exact evaluation of the plan gets this one back
        remember(problem, trajs, win.evaluation)
    layout_diag.update({"used": True, "best_run": win.run, "coverage": round(cov, 4)})
    if compiled_s is not None:
        layout_diag["compiled_loop_built_s"] = compiled_s
    if guides is not None:
        layout_diag.update({"raster_coverage": round(guides.raster_coverage, 4), "waypoints_kept": kept,
                            "guides_m": {n: [[round(x, 1), round(y, 1)] for x, y in pts]
                                         for n, pts in guides.points_m.items()}})
    else:
        layout_diag["best_is_the_lawnmower_start"] = True
    t_cov, f_cov = raster_timeline(problem, trajs, covered)
    clock_cut = [f"layout run seed {r['seed']}: stopped at {r['iterations']} of {r['planned_iterations']} "
                 "iterations (the clock reached the stage's share of the budget)" for r in tried
                 if "iterations" in r and r["iterations"] != r["planned_iterations"]]
    done_its = sum(n for n in (r.get("iterations") for r in tried) if isinstance(n, int))
    base = Plan(METHOD, PlanStatus.EXACT, trajs, s, time.perf_counter() - t_start, t_cov, f_cov,
                PlanDiagnostics(exact_coverage=cov, layout=dict(layout_diag), stage="layout"))
    best = base
    refine_s = budget * (1.0 - s.layout.share) / slow
    refine_log: list[dict[str, object]] = []
    if s.search.refine_rounds > 0 and len(problem.vehicles) > 1 and refine_s > 0:
        from tic3_mav.plan.rhc.refine import refine
        # stage 2: the receding-horizon IP re-plans one vehicle at a time against the others' layout paths
        def step(n_done: int, c: float) -> None:
            if progress is not None:
                progress(len(tried), n_total, c, budget - (time.perf_counter() - t_start))

        got, log = refine(problem, base, {}, work_s=refine_s, covered=covered, rounds=s.search.refine_rounds,
                          n_tries=s.search.refine_tries, tails=False, deadline=deadline, on_step=step)
        refine_log = log
        clock_cut.extend(str(e["clock_cut"]) for e in log if "clock_cut" in e)
        kept_rhc = sorted({str(e["vehicle"]) for e in log if e.get("kept")})
        layout_diag["rhc_refinement"] = {"replans": sum(1 for e in log if "vehicle" in e),
                                         "kept_for": kept_rhc, "coverage": round(float(
                                             got.diagnostics.exact_coverage or 0.0), 4), "steps": log}
        if got is not base:
            best = got
    if progress is not None:
        progress(n_total, n_total, float(best.diagnostics.exact_coverage or 0.0),
                 budget - (time.perf_counter() - t_start))
    status = best.status
    # how much of the work planned for this budget (on the reference machine) was done; when the clock
    # stopped some work at its share of the budget, the plan is the best found within it and keeps every
    # constraint it reports (status from the checks, not "timeout")
    work = WorkReport(budget_obj.mode, round(budget_obj.sizing_s, 3), slower_than_model=round(slow, 2),
                      layout_iterations_planned=planned_its, layout_iterations_done=done_its,
                      done_share=round(done_its / max(1, planned_its), 3),
                      replans=sum(1 for e in refine_log if "vehicle" in e),
                      wall_s=round(time.perf_counter() - t_start, 2), stopped_by_clock=bool(clock_cut))
    d = best.diagnostics
    diag = replace(d, layout=layout_diag, work=work,
                   stage="layout + receding-horizon refinement" if best is not base else "layout",
                   details={**d.details, "layout_errors": errors} if errors else d.details,
                   clock_cut=tuple(clock_cut) if clock_cut else d.clock_cut)
    return Plan(METHOD, status, best.trajectories, s, time.perf_counter() - t_start,
                best.coverage_t_s if best is not base else t_cov,
                best.coverage_fraction if best is not base else f_cov, diag)


def _fit_round_two(first: list[LayoutRun], results: list[_Flown | PlanningError], second: list[LayoutRun],
                   round1_s: float, left_s: float, *, workers: int, seed: int) -> list[LayoutRun]:
    """Round two for a time budget: as many reheats of :data:`REHEAT_ITERATIONS` as fit in ``left_s`` wall
    seconds at round one's measured pace per worker (none when round one was stopped by the clock or nothing
    fits; a round two where the model planned none when at least one reheat fits)."""
    done = [r.guides.iterations for r in results if isinstance(r, _Flown)]
    if round1_s <= 0 or not done or any(r.guides.iterations < run.iterations for run, r in zip(
            first, results, strict=True) if isinstance(r, _Flown)):
        return second
    pace = sum(done) / max(1, workers) / round1_s  # proposals per wall second per worker, flying included
    fit = int(left_s * pace / REHEAT_ITERATIONS)
    if fit < 1:
        return second
    if second:
        return [replace(r, reheats=fit) for r in second]
    w = max(1, min(workers, len(done)))
    return [LayoutRun(seed + len(first) + k, "continue", REHEAT_ITERATIONS, fit, k) for k in range(w)]


def _repair_separation(problem: Problem, candidates: list[_Candidate], tried: list[dict[str, object]],
                       covered: BaseGeometry | None, deadline: float) -> tuple[_Candidate, dict[str, object]] | None:
    """The best layout that failed only same-altitude separation, with one vehicle re-planned by the
    receding-horizon IP against the others' fixed trajectories (its conflict constraints keep d_safe from
    them); the first re-plan that keeps every constraint is taken. None when there is no such layout or no
    re-plan keeps every constraint."""
    near = [c for c in candidates if not c.ok and tried[c.run].get("failed") == ["separation"]]
    if not near:
        return None
    from tic3_mav.plan.rhc.refine import run_variant
    cand = max(near, key=_Candidate.rank)
    trajs = {tr.vehicle: tr for tr in cand.trajectories}
    shared = [v for v in problem.vehicles if any(
        o is not v and abs(o.altitude_m - v.altitude_m) < 1e-6 for o in problem.vehicles)]
    # the vehicle that sweeps least is re-planned first (least to lose)
    def capacity(u: Vehicle) -> float:
        return 2 * u.footprint_radius_m * u.speed_m_s * (u.exit.t_s - u.entry.t_s)

    for v in sorted(shared, key=lambda u: (capacity(u), u.name)):
        fixed = {n: t for n, t in trajs.items() if n != v.name}
        got = run_variant(problem, {}, min(max(deadline - time.time(), 1.0), 3600.0), covered, fixed)
        if isinstance(got, Plan) and got.status == PlanStatus.EXACT:
            cov = float(got.diagnostics.exact_coverage or 0.0)
            info: dict[str, object] = {"from_run": cand.run, "replanned": v.name, "coverage": round(cov, 4)}
            return _Candidate(True, _score(problem, got.trajectories, cov, covered), cand.run, got.trajectories,
                              cand.guides, cand.kept, cov), info
    return None


def _warm_worker(problem: Problem) -> None:
    """A worker's start: load the compiled annealing loop from numba's cache (a fraction of a second) while the
    parent computes the lawnmower start, so the runs do not pay for it; nothing when the cache is not ready
    (then the compile or the reference loop happens in the run, as without the warm-up). The worker dies with
    the planning process: a plan killed outright (a batch case's child, Ctrl-C'd twice) left its idle workers
    sleeping as orphans."""
    die_with_parent()
    if kernel.ready():
        optimise_layout(problem, iterations=0, seed=0)


def _start_pool(problem: Problem, workers: int) -> ProcessPoolExecutor | None:
    """The worker processes of the layout runs (None for one worker), started now and warmed
    (:func:`_warm_worker`); both rounds use them."""
    if workers <= 1:
        return None
    ctx_name = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    if ctx_name == "fork" and kernel.ready():
        # load the compiled loop here, once, before forking: the workers inherit it. Loaded in each worker, the
        # loads queue behind one another on the compile lock: at load ~12 one worker of a 10 s plan was still
        # loading when the stage ended and made no proposal (2026-12-25)
        optimise_layout(problem, iterations=0, seed=0)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(ctx_name),
                               initializer=_warm_worker, initargs=(problem,))
    for _ in range(workers):
        pool.submit(int)  # the workers start (and warm up) now, not at the first run
    return pool


@dataclass(frozen=True)
class _Flown:
    """One layout run's guides, flown (:func:`fly_guides`) and measured exactly, in the worker that ran it."""

    guides: GuideRoutes
    trajectories: tuple[Trajectory, ...]
    kept: dict[str, int]
    evaluation: Evaluation


def _run_and_fly(problem: Problem, run: LayoutRun, covered: BaseGeometry | None, deadline: float,
                 start: GuideRoutes | None, init: dict[str, list[XY]] | None, fill_until: float | None = None
                 ) -> _Flown | PlanningError:
    """:func:`run_layout`, then its guides flown and measured (top level, for the worker processes: the
    measuring runs in parallel too); planning errors are returned, not raised."""
    got = run_layout(problem, run, covered, deadline, start, init, fill_until=fill_until)
    if isinstance(got, PlanningError):
        return got
    try:
        trajs, kept = fly_guides(problem, got)
    except PlanningError as e:
        return e
    return _Flown(got, trajs, kept, evaluate(problem, trajs))


def _run_all(problem: Problem, runs: list[LayoutRun], covered: BaseGeometry | None, deadline: float,
             pool: ProcessPoolExecutor | None, *, starts: list[GuideRoutes] | None = None,
             init: dict[str, list[XY]] | None = None, warm: dict[str, list[XY]] | None = None,
             fill: bool = False, workers: int = 1) -> list[_Flown | PlanningError]:
    """The runs, flown and measured, in the worker processes of ``pool`` (in this process without one); a
    "warm" run starts from ``warm``, the others from ``init``. ``fill`` (time budgets, a single round): the
    runs' schedules follow the clock to end at ``deadline`` (with a pool of at least as many ``workers`` as
    runs each fills it; without a pool each run gets an equal share of the time left when it starts)."""
    st: list[GuideRoutes | None] = list(starts) if starts is not None else [None] * len(runs)
    inits = [warm if r.init == "warm" else init for r in runs]
    if pool is None:
        out: list[_Flown | PlanningError] = []
        for k, (r, s, i) in enumerate(zip(runs, st, inits, strict=True)):
            now = time.time()
            until = now + max(0.0, deadline - now) / (len(runs) - k) if fill else None
            out.append(_run_and_fly(problem, r, covered, min(deadline, until) if until else deadline, s, i, until))
        return out
    fill_until = deadline if fill and len(runs) <= workers else None
    futs = [pool.submit(_run_and_fly, problem, r, covered, deadline, s, i, fill_until)
            for r, s, i in zip(runs, st, inits, strict=True)]
    return [f.result() for f in futs]


__all__ = ["METHOD", "plan_tic3"]
