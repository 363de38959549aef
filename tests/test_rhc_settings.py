"""Every knob of the receding horizon's settings groups (``horizon``, ``rhc``: tic3_mav/problem.py) is read:
changed from its default it changes the plan, and the plan's status still tells the truth about it.

The search, layout, safety, mapping and budget groups are tested where they act (test_rhc.py's search and
refinement tests, test_tic3.py, test_scenario.py / test_rhc.py's margins, test_plan_mapping.py, test_termination.py).
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from tests.planning_fixtures import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan import plan
from tic3_mav.problem import PLANNER_KEYS, Problem
from tic3_mav.trajectory import PlanStatus

#: A work budget (clock-free): the same plans on any machine, so "changed" is never load noise.
WORK_S = 2.0

#: (flat name, a value other than the default) for every knob of the two groups, plus the allocation choices.
KNOBS = [
    ("horizon_steps", 2), ("step_s", 40.0), ("transition_s", 5.0), ("curvature_levels", 2),
    ("cell_radius_m", 100.0), ("resolution", 0.3), ("t_safe_s", 2000.0), ("epsilon_s", 20.0),
    ("execute_steps", 2), ("planning_radius_factor", 1.5), ("turn_per_step_rad", 1.0), ("min_steps", 200),
    ("cell_inset", 0.5), ("cost_to_go", 0.0), ("terminal_weight", 100.0), ("heading_value", 0.0),
    ("thin_target", 0.0), ("intent_weight", 1.0), ("beam_width", 3), ("allocation", "power"), ("allocation", "lp"),
]


def _long_task(**planner) -> Problem:
    """tests/planning_fixtures.small_problem with 1400 s tasks: time to spare, so the cost-to-go, its targets
    and the other vehicles' intents matter (in 700 s every vehicle sweeps what is in front of it)."""
    p = small_problem(**planner)
    return dataclasses.replace(p, vehicles=tuple(
        dataclasses.replace(v, exit=dataclasses.replace(v.exit, t_s=1400.0)) for v in p.vehicles))


def _paths(problem: Problem) -> tuple[str, PlanStatus, bool]:
    pl = plan(problem, work_s=WORK_S)
    return json.dumps([tr.to_dict() for tr in pl.trajectories]), pl.status, evaluate(problem, pl.trajectories).all_ok


@pytest.fixture(scope="module")
def default_paths() -> str:
    return _paths(_long_task())[0]


def test_the_knobs_cover_both_groups():
    groups = {k for k, (g, _) in PLANNER_KEYS.items() if g in ("horizon", "rhc")}
    assert groups - {k for k, _ in KNOBS} == {"solver", "regions", "foreign_cell_weight", "ip_enumerate_max"}
    # solver and ip_enumerate_max must NOT change the optimum (test_rhc.py::test_solver_and_enumeration_agree);
    # regions and foreign_cell_weight only act on allotted regions: test_regions_and_foreign_cells_act below


@pytest.mark.parametrize(("key", "value"), KNOBS, ids=[f"{k}={v}" for k, v in KNOBS])
def test_each_knob_changes_the_plan(default_paths, key, value):
    paths, status, all_ok = _paths(_long_task(**{key: value}))
    assert paths != default_paths, f"{key} = {value!r} planned the default plan: the setting is not read"
    # the status says whether every hard constraint holds (a knob may make the plan worse, never a lie)
    assert (status == PlanStatus.EXACT) == all_ok


def test_regions_and_foreign_cells_act_when_regions_are_allotted():
    """With the corridor allocation and time to spare no region is reserved (the knobs then do nothing); with
    the power diagram every vehicle gets one: turning regions off or valuing foreign cells fully changes the plan."""
    power = _paths(_long_task(allocation="power"))[0]
    assert _paths(_long_task(allocation="power", regions=False))[0] != power
    assert _paths(_long_task(allocation="power", foreign_cell_weight=1.0))[0] != power
