"""tic3_mav/trajectory.py: the plan's typed diagnostics and their plan.json form."""

from __future__ import annotations

import dataclasses
import json

import pytest

from tic3_mav.trajectory import PlanDiagnostics, WorkReport


def _work(**changes) -> WorkReport:
    w = WorkReport("time", 10.0, slower_than_model=1.5, layout_iterations_planned=100, layout_iterations_done=60,
                   done_share=0.6, replans=2, wall_s=9.5)
    return dataclasses.replace(w, **changes)


def test_as_dict_is_the_old_dict_and_from_dict_reads_it_back():
    old = {"stages": 12, "exact_coverage": 0.8123, "layout": {"used": True, "runs": [{"seed": 0}]},
           "stage": "layout", "clock_cut": ["layout run seed 1: stopped"], "reason": "",
           "work": {"mode": "time", "sizing_s": 10.0, "slower_than_model": 1.5, "layout_iterations_planned": 100,
                    "layout_iterations_done": 60, "done_share": 0.6, "replans": 2, "wall_s": 9.5,
                    "stopped_by_clock": True},
           "decision_states": {"a": [[0.0, 1.0, 2.0, 0.5, 1]]}, "search": {"tried": []},
           "mapping": {"vehicles": {}}}
    d = PlanDiagnostics.from_dict(old)
    assert d.exact_coverage == 0.8123 and d.stage == "layout" and d.reason == ""
    assert d.clock_cut == ("layout run seed 1: stopped",) and d.work == _work(stopped_by_clock=True)
    assert d.details == {"stages": 12}
    assert d.as_dict() == old
    assert json.loads(json.dumps(d.as_dict())) == old


def test_unset_fields_are_left_out_of_the_json():
    assert PlanDiagnostics().as_dict() == {}
    assert "stopped_by_clock" not in _work().as_dict()
    d = PlanDiagnostics(exact_coverage=0.5, work=_work())
    assert set(d.as_dict()) == {"exact_coverage", "work"}
    assert PlanDiagnostics.from_dict(d.as_dict()) == d


def test_diagnostics_are_frozen():
    d = PlanDiagnostics(exact_coverage=0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.exact_coverage = 0.6  # type: ignore[misc]
    e = dataclasses.replace(d, clock_cut=("x",))
    assert d.clock_cut == () and e.clock_cut == ("x",)


def test_a_work_record_of_another_version_still_reads():
    d = PlanDiagnostics.from_dict({"work": {"mode": "work", "sizing_s": 3.0, "slower_than_model": 1.0,
                                            "layout_iterations_planned": 1, "layout_iterations_done": 1,
                                            "done_share": 1.0, "replans": 0, "wall_s": 1.0, "extra": 5}})
    assert d.work is not None and d.work.mode == "work" and not d.work.stopped_by_clock
    older = {"work": {"mode": "work", "sizing_s": 3.0}}  # fewer keys: kept untyped, written back unchanged
    e = PlanDiagnostics.from_dict(older)
    assert e.work is None and e.as_dict() == older
