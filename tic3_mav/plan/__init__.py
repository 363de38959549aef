"""Planners: the TIC³ receding-horizon IP (:mod:`.rhc`) and the lawnmower baseline (:mod:`.lawnmower`)."""

from tic3_mav.plan.types import Plan, PlanStatus, Trajectory

__all__ = ["Plan", "PlanStatus", "Trajectory"]
