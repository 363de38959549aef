"""Planners: TIC³ (:mod:`.tic3`: the global layout of :mod:`.layout`, then the receding-horizon IP of
:mod:`.rhc`) and the lawnmower baseline (:mod:`.lawnmower`).

:func:`plan` is the single entry point; it dispatches on ``problem.planner.objective`` (``"mapping"``: the
survey planner object of :mod:`.mapping`) and then on ``problem.planner.method``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.plan.lawnmower.search import plan_lawnmower
from tic3_mav.plan.termination import Budget, ProgressFn
from tic3_mav.plan.tic3 import plan_tic3
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan


def plan(problem: Problem, *, time_limit_s: float | None = None, covered: BaseGeometry | None = None,
         progress: ProgressFn | None = None, work_s: float | None = None, budget: Budget | None = None,
         start_routes: Mapping[str, Sequence[tuple[float, float]]] | None = None) -> Plan:
    """Plan trajectories for every vehicle of ``problem`` with the method its planner settings name.

    The budget is one :class:`~tic3_mav.plan.termination.Budget`, created here once (or given as ``budget``)
    and passed down to every stage: ``time_limit_s`` (default ``planner.time_limit_s``) is a time budget;
    ``work_s`` replaces it by a fixed amount of work, what the planner's cost model sizes for ``work_s``
    seconds of its reference machine, never stopped by the clock, so the plan is bit-identical on any
    machine under any load. ``covered`` is ground (local metres) already seen by other vehicles, counted as
    seen; ``progress(stage, n_stages, coverage, time_left_s)`` is called as the planner goes.
    ``start_routes``: per vehicle, interior waypoints (local metres) a TIC³ layout search may start from (a
    flying fleet's current plans, for a re-plan in flight); the other methods do not use them.
    """
    if budget is not None and (time_limit_s is not None or work_s is not None):
        raise ValueError("plan(): give budget, or time_limit_s / work_s, not both")
    method = problem.planner.method
    if budget is None:
        limit = time_limit_s if time_limit_s is not None else problem.planner.budget.time_limit_s
        budget = Budget.from_limits(time_limit_s=float(limit), work_s=work_s)
    # the mapping planner and the paper's method are imported when used (the paper's pulls in the IP solver's
    # modules): `tic3 plan --time-limit 10` pays for its start-up out of its 10 s
    if problem.planner.objective == "mapping":
        from tic3_mav.plan.mapping import MappingPlanner

        return MappingPlanner().plan(problem, time_limit_s=budget.sizing_s, covered=covered)
    if method == "tic3":
        return plan_tic3(problem, budget, covered=covered, progress=progress, start_routes=start_routes)
    if method == "tic3-paper":
        from tic3_mav.plan.paper import plan_paper

        return plan_paper(problem, budget, covered=covered, progress=progress)
    if method == "lawnmower":
        return plan_lawnmower(problem, budget, covered=covered)
    raise PlanningError(f"unknown planner method {method!r} (expected 'tic3', 'tic3-paper' or 'lawnmower')")


__all__ = ["Budget", "ProgressFn", "plan"]
