"""Planners: TIC³ (:mod:`.tic3`: the global layout of :mod:`.layout`, then the receding-horizon IP of
:mod:`.rhc`) and the lawnmower baseline (:mod:`.lawnmower`).

:func:`plan` is the single entry point; it dispatches on ``problem.planner.objective`` (``"mapping"``: the
survey planner object of :mod:`.mapping`) and then on ``problem.planner.method``.
"""

from __future__ import annotations

from collections.abc import Callable

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.plan.types import Plan, PlanStatus, Trajectory
from tic3_mav.problem import Problem

ProgressFn = Callable[[int, int, float, float], None]


def plan(problem: Problem, *, time_limit_s: float | None = None, covered: BaseGeometry | None = None,
         progress: ProgressFn | None = None) -> Plan:
    """Plan trajectories for every vehicle of ``problem`` with the method its planner settings name.

    ``time_limit_s`` overrides ``planner.time_limit_s``; ``covered`` is ground (local metres) already seen
    by other vehicles, counted as seen; ``progress(stage, n_stages, coverage, time_left_s)`` is called after
    each stage (TIC³ only). Deterministic for a given problem (and seed).
    """
    method = problem.planner.method
    limit = time_limit_s if time_limit_s is not None else problem.planner.time_limit_s
    if problem.planner.objective == "mapping":
        from tic3_mav.plan.mapping import MappingPlanner

        return MappingPlanner().plan(problem, time_limit_s=limit, covered=covered)
    if method == "tic3":
        from tic3_mav.plan.tic3 import plan_tic3

        return plan_tic3(problem, time_limit_s=limit, covered=covered, progress=progress)
    if method == "lawnmower":
        from tic3_mav.plan.lawnmower import plan_lawnmower

        return plan_lawnmower(problem, time_limit_s=limit, covered=covered)
    raise PlanningError(f"unknown planner method {method!r} (expected 'tic3' or 'lawnmower')")


__all__ = ["Plan", "PlanStatus", "Trajectory", "plan"]
