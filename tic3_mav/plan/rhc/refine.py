"""Best-response refinement (:func:`refine`): one vehicle, or its tail, re-planned with every other trajectory
fixed, kept when the fleet's exact coverage grows; :func:`run_variant` is one run with changed settings
(top level, so that worker processes can run it).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import coverage_fraction
from tic3_mav.plan.rhc.cost import estimate_run_s
from tic3_mav.plan.rhc.run import plan_once
from tic3_mav.plan.rhc.variants import LOCAL_SPACE, variants
from tic3_mav.plan.termination import ProgressFn
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan, PlanStatus, Trajectory


def run_variant(problem: Problem, changes: dict[str, object], wall_s: float,
                 covered: BaseGeometry | None, fixed: dict[str, Trajectory] | None = None,
                 resume: dict[str, tuple[Trajectory, list]] | None = None, *, quick_work_s: float = 0.0,
                 rounds: int = 0, deadline: float | None = None,
                 progress: ProgressFn | None = None) -> Plan | PlanningError:
    """One search variant (top level so that worker processes can run it); planning errors are returned.

    ``wall_s``: wall seconds after which the run shortens its horizon (the time left before the clock cut,
    a safety cut only; inf: never); with ``quick_work_s`` > 0 the variant's plan is refined (:func:`refine`)
    with that many seconds of estimated work; ``deadline`` (time.time(), inf/None: never) cuts the refinement.
    """
    sub = problem.with_planner(**changes) if changes else problem
    try:
        pl = plan_once(sub, wall_s=wall_s, covered=covered, progress=progress, fixed=fixed,
                        resume=resume)
    except PlanningError as e:
        return e
    if quick_work_s > 0 and rounds > 0 and len(problem.vehicles) > 1:
        before = float(pl.diagnostics.exact_coverage or 0.0)
        pl, log = refine(problem, pl, changes, work_s=quick_work_s, covered=covered, rounds=rounds,
                         tails=False, deadline=deadline)
        cut = tuple(str(e["clock_cut"]) for e in log if "clock_cut" in e)
        d = pl.diagnostics
        pl = replace(pl, diagnostics=replace(d, details={**d.details, "unrefined_coverage": before},
                                             clock_cut=d.clock_cut + cut))
    return pl


def refine(problem: Problem, plan: Plan, changes: dict[str, object], *, work_s: float,
           covered: BaseGeometry | None, rounds: int, n_tries: int = 1, tails: bool = True,
           deadline: float | None = None, on_step: Callable[[int, float], None] | None = None
           ) -> tuple[Plan, list[dict[str, object]]]:
    """Best-response refinement: re-plan one vehicle at a time with every other trajectory fixed.

    The re-planned vehicle knows the others' whole coverage (not only what they have seen so far), so it
    stops sweeping ground another vehicle sweeps later and goes for the real holes; a re-plan is kept when
    the fleet's exact coverage grows and every hard constraint still holds. Vehicles are taken in order of
    their marginal contribution (smallest first), ``rounds`` times over or until ``work_s`` of
    *estimated* work (:func:`estimate_run_s` of each re-plan, not the clock: deterministic) is spent; each
    re-plan is tried with the plan's settings and ``n_tries`` - 1 local perturbations of them; with ``tails``
    a vehicle's tail is re-planned first (its beginning kept) from three of its decision states.
    ``deadline`` (time.time()) cuts the work short on a much slower machine (logged as ``clock_cut``);
    ``on_step(n_replans, coverage)`` is called after each re-plan.
    """
    def accept(got: Plan, name: str) -> Plan:
        """``got`` with the decision states of the vehicles it kept fixed carried over from ``best``."""
        dec = dict(best.diagnostics.decision_states or {})
        dec[name] = (got.diagnostics.decision_states or {}).get(name, [])
        return replace(got, diagnostics=replace(got.diagnostics, decision_states=dec))

    spent = 0.0
    n_done = 0
    best = plan
    best_cov = float(plan.diagnostics.exact_coverage or 0.0)
    log: list[dict[str, object]] = []
    # the plan's own settings first, then a few local perturbations (seeded) for each re-planned vehicle
    sub = problem.with_planner(**changes) if changes else problem
    local = [v for v in variants(sub.planner, 3 * max(1, n_tries))[1:] if set(v) <= set(LOCAL_SPACE)]
    tries: list[dict[str, object]] = [{}, *local[: max(0, n_tries - 1)]]
    tail_fracs = (0.75, 0.5, 0.25) if tails else ()

    def affordable(cost_s: float) -> bool:
        """Whether a re-plan of this estimated cost fits what is left (clock: safety cut only)."""
        if spent + cost_s > work_s:
            return False
        if deadline is not None and time.time() > deadline:
            log.append({"clock_cut": f"stopped after {n_done} re-plans ({spent:.1f} of {work_s:.1f} s "
                                     "estimated): the clock passed the safety deadline"})
            return False
        return True

    def replan(entry: dict[str, object], name: str, cost: float, ch: dict[str, object],
               fixed: dict[str, Trajectory], resume: dict[str, tuple[Trajectory, list]] | None) -> bool:
        """One re-plan of ``name`` (logged in ``entry``); True when it was kept as the new best plan."""
        nonlocal best, best_cov, n_done
        t0 = time.perf_counter()
        left_s = max((deadline - time.time()) if deadline is not None else 10.0 * cost, 0.5)
        got = run_variant(problem, ch, left_s, covered, fixed, resume)
        n_done += 1
        entry["wall_s"] = round(time.perf_counter() - t0, 2)
        kept = False
        if isinstance(got, PlanningError):
            entry["error"] = str(got)
        else:
            cov = float(got.diagnostics.exact_coverage or 0.0)
            entry["coverage"] = round(cov, 4)
            if got.status == PlanStatus.EXACT and cov > best_cov + 1e-4:
                best, best_cov, kept = accept(got, name), cov, True
                entry["kept"] = True
        log.append(entry)
        if on_step is not None:
            on_step(n_done, best_cov)
        return kept

    for rnd in range(rounds):
        trajs = {tr.vehicle: tr for tr in best.trajectories}
        marginal = {name: best_cov - coverage_fraction(problem, [t for n, t in trajs.items() if n != name])
                    for name in trajs}
        improved = False
        for name in sorted(trajs, key=lambda n: (marginal[n], n)):
            # tail re-plans first: keep the vehicle's beginning, re-plan from a later decision on
            dec = (best.diagnostics.decision_states or {}).get(name, [])
            for frac in tail_fracs if len(dec) >= 4 else ():
                cost = estimate_run_s(sub, vehicles=frozenset([name]), share=1.0 - frac)
                if not affordable(cost):
                    return best, log
                spent += cost
                cut = list(dec[: max(1, int(frac * len(dec)))])
                fixed = {n: t for n, t in trajs.items() if n != name}
                if replan({"round": rnd, "vehicle": name, "from_t_s": round(cut[-1][0], 1)}, name, cost, changes,
                          fixed, {name: (trajs[name], cut)}):
                    improved = True
                    trajs = {tr.vehicle: tr for tr in best.trajectories}
                    dec = (best.diagnostics.decision_states or {}).get(name, [])
            fixed = {n: t for n, t in trajs.items() if n != name}
            for j, ch in enumerate(tries):
                cost = estimate_run_s(sub.with_planner(**ch) if ch else sub, vehicles=frozenset([name]))
                if not affordable(cost):
                    return best, log
                spent += cost
                if replan({"round": rnd, "vehicle": name, "try": j}, name, cost, {**changes, **ch}, fixed, None):
                    improved = True
                    trajs = {tr.vehicle: tr for tr in best.trajectories}
                    fixed = {n: t for n, t in trajs.items() if n != name}
        if not improved:
            break
    return best, log
