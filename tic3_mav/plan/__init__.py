"""Planners: TIC³ (:mod:`.tic3`: the global layout of :mod:`.layout`, then the receding-horizon IP of
:mod:`.rhc`) and the lawnmower baseline (:mod:`.lawnmower`).

:func:`plan` is the single entry point; it dispatches on ``problem.planner.objective`` (``"mapping"``: the
survey planner object of :mod:`.mapping`) and then on ``problem.planner.method``.
"""

from __future__ import annotations

import math

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.plan.lawnmower.search import default_layouts, plan_lawnmower
from tic3_mav.plan.mapping import MappingPlanner
from tic3_mav.plan.paper import plan_paper
from tic3_mav.plan.termination import ProgressFn
from tic3_mav.plan.tic3 import plan_tic3
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan


def plan(problem: Problem, *, time_limit_s: float | None = None, covered: BaseGeometry | None = None,
         progress: ProgressFn | None = None, work_s: float | None = None) -> Plan:
    """Plan trajectories for every vehicle of ``problem`` with the method its planner settings name.

    ``time_limit_s`` overrides ``planner.time_limit_s``; ``covered`` is ground (local metres) already seen
    by other vehicles, counted as seen; ``progress(stage, n_stages, coverage, time_left_s)`` is called after
    each stage (TIC³ only). Deterministic for a given problem (and seed).

    ``work_s`` replaces the time limit by a fixed amount of work: what the planner's cost model sizes for
    ``work_s`` seconds of its reference machine, never stopped by the clock, so the plan is bit-identical on
    any machine under any load (:class:`tic3_mav.plan.termination.Budget`).
    """
    method = problem.planner.method
    limit = time_limit_s if time_limit_s is not None else problem.planner.time_limit_s
    if problem.planner.objective == "mapping":
        return MappingPlanner().plan(problem, time_limit_s=limit, covered=covered)
    if method == "tic3":
        return plan_tic3(problem, time_limit_s=limit, covered=covered, progress=progress, work_s=work_s)
    if method == "tic3-paper":
        return plan_paper(problem, time_limit_s=limit, covered=covered, progress=progress, work_s=work_s)
    if method == "lawnmower":
        if work_s is not None:  # a fixed number of layouts, sized like a time budget of work_s, no clock
            n = default_layouts(max(0.5, 0.85 * work_s - 1.0), len(problem.vehicles))
            return plan_lawnmower(problem, time_limit_s=math.inf, covered=covered, max_layouts=n)
        return plan_lawnmower(problem, time_limit_s=limit, covered=covered)
    raise PlanningError(f"unknown planner method {method!r} (expected 'tic3', 'tic3-paper' or 'lawnmower')")


__all__ = ["ProgressFn", "plan"]
