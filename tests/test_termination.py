"""The planner's budget (:mod:`tic3_mav.plan.termination`): time budgets and clock-free work budgets."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from tests.planning_fixtures import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan import plan
from tic3_mav.plan.termination import Budget
from tic3_mav.trajectory import PlanStatus


def test_budget_modes():
    w = Budget.from_limits(time_limit_s=10.0, work_s=3.0, started_s=100.0)
    assert (w.mode, w.sizing_s, w.clock) == ("work", 3.0, False)
    assert w.deadline(0.5) == math.inf and w.left_s() == math.inf
    t = Budget.from_limits(time_limit_s=10.0, started_s=100.0)
    assert (t.mode, t.sizing_s, t.clock) == ("time", 10.0, True)
    assert t.deadline(0.5, reserve_s=1.0) == pytest.approx(104.0)
    assert t.deadline(0.1, reserve_s=5.0) == pytest.approx(100.0)  # never before the start
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            Budget.from_limits(time_limit_s=10.0, work_s=bad)
        with pytest.raises(ValueError):
            Budget.from_limits(time_limit_s=bad)


def _problem():
    return small_problem(layout=True, refine_rounds=1).with_planner(time_limit_s=3.0)


def test_work_budget_never_looks_at_the_clock(monkeypatch):
    """A work budget gives the identical plan when the clock runs a thousand times too fast (a machine far
    slower than the cost model, or a heavy load): nothing is cut, the plan is the same, every constraint
    holds and the plan says how much work it did."""
    p = _problem()
    ref = plan(p, work_s=3.0)
    real = time.time
    t0 = real()
    monkeypatch.setattr(time, "time", lambda: t0 + 1000.0 * (real() - t0))
    slow = plan(p, work_s=3.0)
    for a, b in zip(ref.trajectories, slow.trajectories, strict=True):
        assert np.array_equal(a.x_m, b.x_m) and np.array_equal(a.t_s, b.t_s)
    assert slow.status == PlanStatus.EXACT
    w = slow.diagnostics.work
    assert w is not None and w.mode == "work" and w.done_share == 1.0 and not w.stopped_by_clock
    assert "stopped_by_clock" not in w.as_dict()
    assert evaluate(p, slow.trajectories).all_ok


def test_time_budget_on_a_slow_machine_degrades_gracefully(monkeypatch):
    """With a time budget on a machine the clock says is far slower than the model, the planner does less
    work, still returns a plan keeping every constraint (status exact, not timeout) and says how much it did."""
    p = _problem()
    real = time.time
    t0 = real()
    monkeypatch.setattr(time, "time", lambda: t0 + 20.0 * (real() - t0))
    pl = plan(p, time_limit_s=3.0)
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert pl.status == PlanStatus.EXACT
    w = pl.diagnostics.work
    assert w is not None and w.mode == "time" and w.done_share < 1.0


@pytest.mark.parametrize("layout", [True, False])
def test_the_worker_count_does_not_change_the_plan(layout):
    """``workers`` (the budget group) only says how many processes share the work: the work itself is sized
    for a fixed parallelism, so one worker and two give the identical plan (the layout runs, and the
    receding-horizon search's variants and refinement)."""
    p = small_problem(layout=layout, refine_rounds=1 if layout else 0, variants=1 if layout else 3)
    work_s = 3.0 if layout else 20.0  # work enough for three variants
    one = plan(p.with_planner(workers=1), work_s=work_s)
    two = plan(p.with_planner(workers=2), work_s=work_s)
    for ta, tb in zip(one.trajectories, two.trajectories, strict=True):
        assert np.array_equal(ta.x_m, tb.x_m) and np.array_equal(ta.t_s, tb.t_s)
    if not layout:
        assert one.diagnostics.search is not None and one.diagnostics.search["variants_tried"] > 1
