"""The receding-horizon planner's entry (:func:`plan_rhc`): a seeded settings search in worker processes, sized
up front from the budget by the cost model, then the best-response refinement of the best plans.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import replace

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.lifetime import die_with_parent
from tic3_mav.plan.rhc.cost import CLOCK_CUT_FACTOR, PLANNED_PARALLELISM, estimate_run_s
from tic3_mav.plan.rhc.refine import refine, run_variant
from tic3_mav.plan.rhc.run import plan_once
from tic3_mav.plan.rhc.setup import check_settings
from tic3_mav.plan.rhc.variants import variants
from tic3_mav.plan.termination import Budget, ProgressFn
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan, PlanStatus

#: Below this time budget (s) the search is skipped in favour of refining the given settings' plan.
SEARCH_MIN_BUDGET_S = 20.0


def plan_rhc(problem: Problem, budget_obj: Budget, *, covered: BaseGeometry | None = None,
             progress: ProgressFn | None = None) -> Plan:
    """Run the TIC³ receding-horizon planner on ``problem`` (see the module docstring).

    With ``planner.variants`` = 1 and no refinement: one receding-horizon run with the given settings.
    Otherwise a seeded search: the given settings first, then variants of the discretisation and objective
    settings (:func:`variants`), each a full run (refined once, ``refine_each_s``), ``planner.workers`` at a
    time in worker processes (0 = up to two); the plan that keeps every hard constraint and sees the most of Ω
    (exactly, :func:`tic3_mav.evaluate.evaluate`) wins, ties going to the earlier variant; then the
    best-response refinement of the best ``refine_top`` plans. Below :data:`SEARCH_MIN_BUDGET_S` of budget
    the search is skipped and the time goes to the refinement of the given settings' plan.

    Deterministic: how many variants are run and how many re-plans the refinements try is decided from
    ``budget_obj.sizing_s`` and :func:`estimate_run_s` (a conservative cost model), never from the clock, so
    the same scenario and seed give the same plan on any machine. With a time budget the clock only cuts the
    work short on a machine much slower than the model (past :data:`CLOCK_CUT_FACTOR` x the budget): the plan
    is then TIMEOUT and ``diagnostics.clock_cut`` records it; a work budget is never cut.
    """
    t_start = time.perf_counter()
    s = problem.planner
    check_settings(s)
    budget = budget_obj.sizing_s
    do_refine = s.search.refine_rounds > 0 and len(problem.vehicles) > 1
    if s.search.variants == 1 and not do_refine:
        # one run: it shortens its horizon once the (time) budget is spent
        return plan_once(problem, wall_s=budget if budget_obj.clock else math.inf, covered=covered,
                         progress=progress)
    deadline = budget_obj.deadline(CLOCK_CUT_FACTOR)  # safety only (cross-process clock); inf for work
    search_budget = budget * (1.0 - s.search.refine_share) if do_refine else budget
    # each variant's plan gets a short refinement of its own inside the search (local optima differ a lot)
    quick = s.search.refine_each_s if do_refine else 0.0
    n_max = s.search.variants if s.search.variants > 0 else 10_000
    cands = variants(s, min(n_max, 400))
    if s.search.variants == 1 or (do_refine and budget < SEARCH_MIN_BUDGET_S):
        cands = [{}]  # a short budget is better spent refining the plan of the given settings
    # size the search up front: variants while their estimated cost fits the search budget
    capacity = PLANNED_PARALLELISM * search_budget
    todo: list[dict[str, object]] = []
    est: list[float] = []
    for ch in cands:
        sub = problem.with_planner(**ch) if ch else problem
        e = estimate_run_s(sub) + quick
        if todo and sum(est) + e > capacity:
            break
        todo.append(ch)
        est.append(e)
    search_est_s = sum(est) / PLANNED_PARALLELISM
    workers = s.budget.workers if s.budget.workers > 0 else min(2, os.cpu_count() or 1)
    results: dict[int, Plan] = {}
    walls: dict[int, float] = {}
    errors: dict[int, str] = {}
    first_error: PlanningError | None = None
    clock_cut: list[str] = []
    n_refine_est = [0]  # estimated number of re-plans of the final refinement (for progress)
    refine_budget = max(0.0, budget - search_est_s) if do_refine else 0.0

    def n_total() -> int:
        return len(todo) + n_refine_est[0]

    def best_cov() -> float:
        return max((float(p.diagnostics.exact_coverage or 0.0) for p in results.values()), default=0.0)

    def record(k: int, outcome: Plan | PlanningError, wall_s: float) -> None:
        nonlocal first_error
        if isinstance(outcome, PlanningError):
            errors[k] = str(outcome)
            if k == 0:
                first_error = outcome
            return
        results[k] = outcome
        walls[k] = wall_s
        if progress is not None:
            progress(len(results) + len(errors), n_total(), best_cov(), budget - (time.perf_counter() - t_start))

    if do_refine:
        top_n = min(max(1, s.search.refine_top), len(todo))
        per_top = refine_budget / top_n
        n_refine_est[0] = top_n * max(0, int(per_top / max(estimate_run_s(problem) / len(problem.vehicles), 1e-3)))

    def inner(k: int) -> ProgressFn | None:
        if progress is None:
            return None

        def show(stage: int, n_stages: int, frac: float, _left: float) -> None:
            # one in-process run: its share of the work so far, the best exact coverage (or its own so far)
            progress(k + 1 if stage >= n_stages else k, n_total(), max(best_cov(), frac),
                     budget - (time.perf_counter() - t_start))
        return show

    if workers <= 1 or len(todo) == 1:
        for k, ch in enumerate(todo):
            if k > 0 and time.time() > deadline:
                clock_cut.append(f"search: {k} of {len(todo)} variants run")
                break
            t0 = time.perf_counter()
            record(k, run_variant(problem, ch, max(deadline - time.time(), 0.5), covered, quick_work_s=quick,
                                   rounds=1, deadline=deadline, progress=inner(k)), time.perf_counter() - t0)
            if first_error is not None:
                raise first_error
    else:
        ctx_name = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        # die_with_parent: a search killed outright leaves no idle worker behind
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(ctx_name),
                                 initializer=die_with_parent) as pool:
            running: dict[Future, tuple[int, float]] = {}
            nxt = 0
            while nxt < len(todo) or running:
                while nxt < len(todo) and len(running) < workers:
                    if nxt > 0 and time.time() > deadline:
                        clock_cut.append(f"search: {nxt} of {len(todo)} variants started")
                        nxt = len(todo)
                        break
                    fut = pool.submit(run_variant, problem, todo[nxt], max(deadline - time.time(), 0.5), covered,
                                      None, None, quick_work_s=quick, rounds=1, deadline=deadline)
                    running[fut] = (nxt, time.perf_counter())
                    nxt += 1
                if not running:
                    break
                done, _ = wait(list(running), timeout=1.0, return_when=FIRST_COMPLETED)
                for fut in done:
                    k, t0 = running.pop(fut)
                    record(k, fut.result(), time.perf_counter() - t0)
                if not done and progress is not None:
                    progress(len(results) + len(errors), n_total(), best_cov(),
                             budget - (time.perf_counter() - t_start))
                if first_error is not None:
                    for fut in running:
                        fut.cancel()
                    raise first_error
    if not results:
        raise PlanningError("the TIC³ search produced no plan: " + "; ".join(errors.values()))
    order = sorted(results)
    tried = [{"settings": {kk: (round(vv, 4) if isinstance(vv, float) else vv) for kk, vv in todo[k].items()},
              "coverage": round(float(results[k].diagnostics.exact_coverage or 0.0), 4),
              "unrefined": round(float(results[k].diagnostics.details.get(
                  "unrefined_coverage", results[k].diagnostics.exact_coverage)), 4),
              "ok": results[k].status == PlanStatus.EXACT, "wall_s": round(walls[k], 2)} for k in order]
    for k in order:
        if results[k].diagnostics.clock_cut:
            clock_cut.append(f"variant {k}: " + "; ".join(results[k].diagnostics.clock_cut))

    def score(pl: Plan, k: int) -> tuple[bool, float, int]:
        return pl.status == PlanStatus.EXACT, float(pl.diagnostics.exact_coverage or 0.0), -k

    # best: every constraint kept, then coverage; ties go to the earlier variant (deterministic)
    ranked = sorted(order, key=lambda k: score(results[k], k), reverse=True)
    k_best = ranked[0]
    pl = results[k_best]
    refined_log: list[dict[str, object]] = []
    if do_refine:
        # best-response refinement of the best few joint plans, sharing the rest of the (estimated) budget
        top = ranked[: max(1, s.search.refine_top)]
        done_before = len(order) + len(errors)
        for j, k in enumerate(top):
            if time.time() > deadline:
                clock_cut.append(f"refinement: {j} of {len(top)} plans refined")
                break

            def step(n_done: int, cov: float, _j: int = j, _best: float = float(pl.diagnostics.exact_coverage or 0.0)
                     ) -> None:
                if progress is not None:
                    progress(min(done_before + _j * (n_refine_est[0] // max(1, len(top))) + n_done, n_total()),
                             n_total(), max(cov, _best),
                             budget - (time.perf_counter() - t_start))

            got, log = refine(problem, results[k], todo[k], work_s=refine_budget / len(top), covered=covered,
                              rounds=s.search.refine_rounds, n_tries=s.search.refine_tries, deadline=deadline,
                              on_step=step)
            refined_log.append({"variant": k, "coverage": float(got.diagnostics.exact_coverage or 0.0), "steps": log})
            clock_cut.extend(f"refinement of variant {k}: {e['clock_cut']}" for e in log if "clock_cut" in e)
            if score(got, k) > score(pl, k_best):
                pl, k_best = got, k
        if progress is not None:
            progress(n_total(), n_total(), float(pl.diagnostics.exact_coverage or 0.0),
                     budget - (time.perf_counter() - t_start))
    search = {"variants_tried": len(order), "variants_planned": len(todo), "workers": workers,
              "planned_parallelism": PLANNED_PARALLELISM, "estimated_s": round(search_est_s, 2),
              "refine_budget_s": round(refine_budget, 2),
              "best_index": k_best, "best": tried[order.index(k_best)]["settings"], "tried": tried,
              "complete": len(order) + len(errors) == len(todo), "refined": refined_log}
    diag = replace(pl.diagnostics, search=search)
    status = pl.status
    if clock_cut:
        diag = replace(diag, clock_cut=tuple(clock_cut))
        if status == PlanStatus.EXACT:
            status = PlanStatus.TIMEOUT
    return Plan(method=pl.method, status=status, trajectories=pl.trajectories, settings=pl.settings,
                runtime_s=time.perf_counter() - t_start, coverage_t_s=pl.coverage_t_s,
                coverage_fraction=pl.coverage_fraction, diagnostics=diag)
