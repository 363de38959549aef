"""The TIC³ pipeline: global layout, then the receding-horizon IP re-planning against it."""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_rhc import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan import plan
from tic3_mav.plan.types import PlanStatus


def _layout_problem(**planner):
    planner.setdefault("layout", True)
    planner.setdefault("refine_rounds", 1)
    limit = planner.pop("time_limit_s", 3.0)
    return small_problem(**planner).with_planner(time_limit_s=limit)


def test_layout_plan_keeps_every_constraint_and_records_its_stages():
    p = _layout_problem()
    pl = plan(p)
    assert pl.method == "tic3" and pl.status == PlanStatus.EXACT
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    lay = pl.diagnostics["layout"]
    assert lay["used"] and lay["runs"] and all(r["ok"] for r in lay["runs"])
    # the plan kept is the best run measured exactly (or better, if the receding-horizon re-plans won)
    assert ev.coverage_fraction >= max(r["coverage"] for r in lay["runs"]) - 1e-4
    assert ev.coverage_fraction == pl.diagnostics["exact_coverage"] or abs(
        ev.coverage_fraction - pl.diagnostics["exact_coverage"]) < 1e-4
    assert lay["rhc_refinement"]["replans"] >= 1
    assert 0 < pl.coverage_fraction[-1] <= 1.0 and np.all(np.diff(pl.coverage_fraction) >= 0)


def test_layout_beats_the_receding_horizon_alone_here():
    """Two aircraft over a field with a no-fly box: the fleet-wide layout sees more than the paper's
    receding-horizon IP on its own with the same budget."""
    with_layout = plan(_layout_problem())
    alone = plan(_layout_problem(layout=False, refine_rounds=0))
    p = _layout_problem()
    assert "layout" not in alone.diagnostics
    a = evaluate(p, with_layout.trajectories).coverage_fraction
    b = evaluate(p, alone.trajectories).coverage_fraction
    assert a > b


@pytest.mark.parametrize("layout", [True, False])
def test_deterministic(layout):
    """The same problem and seed give the identical plan, with the layout stage and with the receding
    horizon alone."""
    p = _layout_problem(layout=layout, refine_rounds=1 if layout else 0)
    a, b = plan(p), plan(p)
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        assert np.array_equal(ta.x_m, tb.x_m) and np.array_equal(ta.t_s, tb.t_s)


def test_covered_and_keep_inside_area():
    from shapely.geometry import box

    p = _layout_problem(keep_inside_area=True)
    pl = plan(p, covered=box(0, 0, 3000, 4000))
    ev = evaluate(p, pl.trajectories)
    assert ev.all_ok and ev.check("inside_area").ok
    assert pl.coverage_fraction[0] > 0.3  # the covered half counts as seen from the start


def test_progress_is_reported_and_ends_complete():
    calls = []
    plan(_layout_problem(), progress=lambda k, n, cov, left: calls.append((k, n, cov, left)))
    assert calls[0][0] == 0
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    assert calls[-1][0] == calls[-1][1] and all(0.0 <= c[2] <= 1.0 for c in calls)


def test_much_slower_machine_is_cut_and_says_so(monkeypatch):
    import time as real_time

    from tic3_mav.plan import layout

    class Clock:
        @staticmethod
        def time() -> float:
            return real_time.time() + 1e6  # past every deadline

        perf_counter = staticmethod(real_time.perf_counter)

    monkeypatch.setattr(layout, "time", Clock)
    p = _layout_problem()
    pl = plan(p)
    assert pl.status == PlanStatus.TIMEOUT and pl.diagnostics["clock_cut"]
    assert evaluate(p, pl.trajectories).all_ok
