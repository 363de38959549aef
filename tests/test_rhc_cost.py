"""tic3_mav/plan/rhc/cost.py: the receding horizon's step length and work model, functions of the problem and
its settings only, never of the clock.

Problem: tests/planning_fixtures.small_problem (fixed wings at 20 m/s, ρ 100 m, footprint 400 m, 700 s tasks).
"""

from __future__ import annotations

import math

import pytest

from tests.planning_fixtures import small_problem
from tic3_mav.plan.rhc.cost import RUN_COST_S, RUN_OVERHEAD_S, estimate_run_s, step_length_s
from tic3_mav.problem import PlannerSettings

P = small_problem()
A = P.vehicles[0]


def test_step_length_turns_a_quarter_circle_at_the_planning_radius():
    s = PlannerSettings()
    rho_p = max(A.turn_radius_m, A.footprint_radius_m)  # planning_radius_factor 1: the footprint radius
    assert step_length_s(s, A) == pytest.approx(min(math.pi / 2 * rho_p / A.speed_m_s, A.task_s / 24))
    assert step_length_s(s.changed(step_s=12.5), A) == 12.5
    assert step_length_s(s.changed(min_steps=700), A) == pytest.approx(math.pi / 2 * A.turn_radius_m / A.speed_m_s)
    assert step_length_s(s.changed(planning_radius_factor=0.5), A) < step_length_s(s, A)


def test_run_estimate_grows_with_the_work_and_is_deterministic():
    one = estimate_run_s(P)
    assert one == estimate_run_s(small_problem())  # a function of the problem only
    assert one > RUN_OVERHEAD_S
    work = one - RUN_OVERHEAD_S
    half = estimate_run_s(P, vehicles=frozenset({"a"})) - RUN_OVERHEAD_S
    assert half == pytest.approx(work / 2, rel=1e-9)  # the two vehicles are alike
    assert estimate_run_s(P, share=0.5) - RUN_OVERHEAD_S == pytest.approx(work / 2, rel=0.05)
    deeper = estimate_run_s(P.with_planner(horizon_steps=4)) - RUN_OVERHEAD_S
    assert deeper / work == pytest.approx((3 + 9 + 27 + 81) / (3 + 9 + 27), rel=1e-9)
    beam = estimate_run_s(P.with_planner(horizon_steps=4, beam_width=2)) - RUN_OVERHEAD_S
    assert beam / work == pytest.approx(3 * 2 * 4 / (3 + 9 + 27), rel=1e-9)
    assert RUN_COST_S > 0
