"""Mapping (photogrammetric survey) planning: ``[planner] objective = "mapping"``. See :mod:`.planner`."""

from tic3_mav.plan.mapping.planner import METHOD, MappingPlanner, plan_mapping

__all__ = ["METHOD", "MappingPlanner", "plan_mapping"]
