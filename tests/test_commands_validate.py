"""``tic3 validate --json``: a verdict on stdout for scripts, also for a scenario with mistakes."""

from __future__ import annotations

import json

import pytest

from tests.conftest import MISSIONS
from tic3_mav.cli import main


def test_json_verdict_for_a_bad_scenario(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((MISSIONS / "small_field.toml").read_text().replace("speed_m_s = 12", "sped_m_s = 12"))
    assert main(["validate", str(bad), "--json"]) == 2
    out = capsys.readouterr()
    doc = json.loads(out.out)  # stdout is JSON, not empty
    assert doc["ok"] is False and doc["scenario"] == str(bad)
    assert any("unknown key 'sped_m_s'" in p for p in doc["problems"])
    assert "sped_m_s" in out.err  # and the person at the terminal still reads the problems


def test_json_verdict_for_a_good_scenario(capsys):
    assert main(["validate", str(MISSIONS / "small_field.toml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "method"), [("small_field.toml", "tic3"), ("small_field.toml", "tic3-paper"),
                                                  ("small_field_mapping.toml", "tic3"), ("tic3_paper.toml", "tic3")])
def test_the_expected_mission_items_are_at_least_what_tic3_plan_makes(scenario, method):
    """validate's estimate against the missions of real plans (work 2): never below the real count (before: 84-86
    expected for small_field's multirotors, whose tic3-paper missions hold 210-273 items, tic3 at work 10 98-249;
    and 49-154 for the paper fleet, whose missions hold 25-183)."""
    from dataclasses import replace

    from tic3_mav.commands.validate import mission_rows
    from tic3_mav.export.bundle import prepare_export
    from tic3_mav.plan import plan
    from tic3_mav.plan.mapping.capacity import mapping_capacity
    from tic3_mav.scenario import load_scenario

    s = load_scenario(MISSIONS / scenario)
    s = replace(s, problem=s.problem.with_planner(method=method))
    p = s.problem
    expected = {r["vehicle"]: r["expected_items"] for r in mission_rows(
        s, mapping_capacity(p) if p.planner.objective == "mapping" else None)}
    export = prepare_export(p, plan(p, work_s=2.0))
    for ve in export.vehicles:
        real = len(ve.mission.items)
        assert real <= expected[ve.name], (ve.name, real, expected[ve.name])


SHIPPED = sorted(p.name for p in MISSIONS.glob("*.toml") if p.name != "study_paper_seeds.toml")


@pytest.mark.parametrize("scenario", SHIPPED)
def test_no_shipped_scenario_is_expected_over_its_mission_capacity(scenario):
    """The estimate is on the high side, but not so high that validate warns of missions over capacity for the
    shipped scenarios (their real missions hold at most 457 of 650-655 items, tic3-paper on bench_bay)."""
    from tic3_mav.commands.validate import mission_rows
    from tic3_mav.plan.mapping.capacity import mapping_capacity
    from tic3_mav.scenario import load_scenario

    s = load_scenario(MISSIONS / scenario)
    cap = mapping_capacity(s.problem) if s.problem.planner.objective == "mapping" else None
    for r in mission_rows(s, cap):
        assert 0 < int(str(r["expected_items"])) <= int(str(r["capacity_items"])), r
