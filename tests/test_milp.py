"""tic3_mav.plan.milp: the stage IPs' solvers through PuLP's current API, and no PuLP 4.0 deprecation left."""

from __future__ import annotations

from pathlib import Path

import pulp
import pytest

from tic3_mav.errors import PlanningError
from tic3_mav.plan import milp

PACKAGE = Path(__file__).resolve().parents[1] / "tic3_mav"


def _knapsack() -> tuple[pulp.LpProblem, list[pulp.LpVariable]]:
    prob = pulp.LpProblem("k", pulp.LpMaximize)
    x = [prob.add_variable(f"x{i}", cat="Binary") for i in range(4)]
    prob += pulp.lpSum(v * w for v, w in zip(x, (5, 4, 3, 2), strict=True))
    prob += pulp.lpSum(v * w for v, w in zip(x, (4, 3, 2, 1), strict=True)) <= 5
    return prob, x


@pytest.mark.parametrize("name", milp.SOLVERS)
def test_each_solver_solves_a_small_ip_to_optimality(name):
    prob, x = _knapsack()
    s = milp.solver(name, time_limit_s=5)
    assert s.available()
    prob.solve(s)
    assert pulp.LpStatus[prob.status] == "Optimal"
    chosen = [round(pulp.value(v)) for v in x]
    assert pulp.value(prob.objective) == pytest.approx(7) and chosen in ([1, 0, 0, 1], [0, 1, 1, 0])


def test_cbc_is_coin_cmd_not_the_deprecated_class():
    s = milp.solver("cbc", time_limit_s=0.2)
    assert type(s) is pulp.COIN_CMD and s.timeLimit == 1 and milp.cbc_path() == s.path


def test_unknown_solver_is_a_planning_error():
    with pytest.raises(PlanningError, match="unknown MILP solver"):
        milp.solver("gurobi-please", time_limit_s=1)


def test_the_suite_turns_pulp_4_deprecations_into_errors():
    """pyproject's filterwarnings: a deprecated call fails any test that makes it."""
    with pytest.raises(DeprecationWarning, match=r"PuLP 4\.0"):
        pulp.PULP_CBC_CMD(msg=False)
    with pytest.raises(DeprecationWarning, match=r"PuLP 4\.0"):
        pulp.LpVariable("x")


def test_no_module_calls_the_deprecated_api():
    bad = [f"{p.relative_to(PACKAGE)}:{k}" for p in PACKAGE.rglob("*.py") if p.name != "milp.py"
           for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
           if "PULP_CBC_CMD" in line or "pulp.LpVariable(" in line]
    assert bad == []
