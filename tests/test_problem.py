"""tic3_mav/problem.py: the planner settings' groups and their flat names (scenario keys, plan.json)."""

from __future__ import annotations

import dataclasses
import re

import pytest

from tests.conftest import REPO
from tic3_mav.errors import ScenarioError
from tic3_mav.problem import (
    PLANNER_GROUPS,
    PLANNER_KEYS,
    PLANNER_SETTINGS,
    MissionSettings,
    PlannerSettings,
    default_tolerance_m,
)
from tic3_mav.scenario import load_scenario, planner_scenario_key, settings_dict


def test_every_flat_name_is_one_field_and_every_field_has_a_flat_name():
    own = {f.name for f in dataclasses.fields(PlannerSettings)} - set(PLANNER_GROUPS)
    targets = {(g, n) for g, n in PLANNER_KEYS.values()}
    assert len(targets) == len(PLANNER_KEYS)  # no two flat names share a field
    expected = {(None, n) for n in own} | {(g, f.name) for g, t in PLANNER_GROUPS.items()
                                          for f in dataclasses.fields(t)}
    assert targets == expected
    for g, t in PLANNER_GROUPS.items():
        assert isinstance(getattr(PlannerSettings(), g), t)
        assert t.__dataclass_params__.frozen  # type: ignore[attr-defined]


def test_flat_names_round_trip_and_reach_their_group():
    s = PlannerSettings.of(layout=False, layout_share=0.8, refine_rounds=1, time_limit_s=5.0, solver="highs",
                           beam_width=7, no_fly_margin_m=3.0, turnaround_m=12.0, seed=9)
    assert not s.layout.enabled and s.layout.share == 0.8 and s.search.refine_rounds == 1
    assert s.budget.time_limit_s == 5.0 and s.horizon.solver == "highs" and s.rhc.beam_width == 7
    assert s.safety.no_fly_margin_m == 3.0 and s.mapping.turnaround_m == 12.0 and s.seed == 9
    flat = s.flat()
    assert list(flat) == list(PLANNER_KEYS)
    assert PlannerSettings.of(**flat) == s
    assert settings_dict(s) == flat
    assert PlannerSettings().changed() == PlannerSettings()


def test_changing_one_group_keeps_the_others_and_the_input():
    base = PlannerSettings()
    s = base.changed(refine_top=2)
    assert s.search.refine_top == 2 and base.search.refine_top == 4
    assert s.rhc is base.rhc and s.layout is base.layout and s.horizon is base.horizon


def test_an_unknown_name_is_refused():
    with pytest.raises(TypeError, match="sweep_order"):
        PlannerSettings.of(sweep_order=True)
    with pytest.raises(TypeError):
        PlannerSettings().changed(enabled=False)  # a group's own field name is not a flat name


def test_key_fields_give_each_flat_name_its_type():
    f = PlannerSettings.key_fields()
    assert list(f) == list(PLANNER_KEYS)
    assert str(f["layout"].type) == "bool" and str(f["refine_each_s"].type) == "float"
    assert "None" in str(f["step_s"].type) and str(f["method"].type) == "str"


def test_with_planner_takes_flat_names(paper_scenario):
    p = paper_scenario.problem.with_planner(layout=False, variants=1)
    assert not p.planner.layout.enabled and p.planner.search.variants == 1
    assert paper_scenario.problem.planner.layout.enabled  # the input is unchanged


def test_the_scenario_planner_table_maps_to_the_groups(write_scenario):
    path = write_scenario(replace=[("[fleet]", "[planner]\nlayout = false\nlayout_share = 0.5\nrefine_each_min = 1\n"
                                               "horizon_steps = 4\nturnaround_m = 8\n\n[fleet]")])
    s = load_scenario(path).problem.planner
    assert not s.layout.enabled and s.layout.share == 0.5 and s.search.refine_each_s == 60.0
    assert s.horizon.horizon_steps == 4 and s.mapping.turnaround_m == 8.0


def test_mission_tolerance_defaults_to_two_percent_of_the_footprint(paper_scenario):
    v = paper_scenario.problem.vehicles[0]
    assert MissionSettings().tolerance_m(v) == pytest.approx(default_tolerance_m(v.footprint_radius_m))
    assert MissionSettings(waypoint_tolerance_m=3.0).tolerance_m(v) == 3.0


#: Settings with no [planner] key (set from code: docs/scenario.md says so).
CODE_ONLY = {"turn_per_step_rad", "ip_enumerate_max"}


def test_the_code_only_settings_are_the_rows_without_a_kind():
    assert {k for k, s in PLANNER_SETTINGS.items() if s.kind is None} == CODE_ONLY
    assert planner_scenario_key("time_limit_s") == "time_limit" and planner_scenario_key("turnaround_m") == "turnaround"
    assert planner_scenario_key("lane_heading_deg") == "lane_heading_deg" and planner_scenario_key("seed") == "seed"
    assert planner_scenario_key("ip_enumerate_max") is None


def test_the_scenario_reads_planner_keys_from_the_one_table(write_scenario, monkeypatch):
    """[planner] is checked from PLANNER_SETTINGS alone: a row's kind and limits are the scenario's rules (before
    the single table, scenario.py had its own copy of every key and a change here did not reach it)."""
    good = write_scenario(replace=[("[fleet]", "[planner]\nlayout_share = 0.8\nturn_per_step_rad = 1.0\n\n[fleet]")])
    with pytest.raises(ScenarioError, match="turn_per_step_rad"):
        load_scenario(good)
    row = PLANNER_SETTINGS["layout_share"]
    monkeypatch.setitem(PLANNER_SETTINGS, "layout_share", row._replace(hi=0.5))
    monkeypatch.setitem(PLANNER_SETTINGS, "turn_per_step_rad", PLANNER_SETTINGS["turn_per_step_rad"]._replace(
        kind="float", lo=0.1, hi=3.2))
    with pytest.raises(ScenarioError, match=r"'layout_share' must be between 0.05 and 0.5, got 0.8"):
        load_scenario(good)
    monkeypatch.setitem(PLANNER_SETTINGS, "layout_share", row)
    s = load_scenario(good).problem.planner
    assert s.layout.share == 0.8 and s.rhc.turn_per_step_rad == 1.0
#: A valid value for every setting whose default is None (choose per vehicle / not set).
_SAMPLE = {"step_s": 30.0, "transition_s": 5.0, "cell_radius_m": 100.0, "terminal_weight": 2.0,
           "separation_margin_m": 5.0, "no_fly_margin_m": 5.0, "lane_heading_deg": 45.0, "turnaround_m": 12.0}


def _toml(v) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else f'"{v}"' if isinstance(v, str) else repr(v)


def test_every_setting_but_the_code_only_ones_is_a_scenario_key(write_scenario):
    defaults = PlannerSettings().flat()
    for key in PLANNER_KEYS:
        value = _SAMPLE.get(key, defaults[key])
        assert value is not None, key
        path = write_scenario(replace=[("[fleet]", f"[planner]\n{key} = {_toml(value)}\n\n[fleet]")])
        if key in CODE_ONLY:
            with pytest.raises(ScenarioError, match=key):
                load_scenario(path)
        else:
            assert load_scenario(path).problem.planner.value(key) == value, key


def test_every_setting_is_in_the_scenario_docs_with_its_group():
    """docs/scenario.md's [planner] table lists each key with the group it lands in (code-only ones below it)."""
    text = (REPO / "docs" / "scenario.md").read_text(encoding="utf-8")
    for key, (group, name) in PLANNER_KEYS.items():
        where = "—" if group is None else f"`{group}.{name}`"
        stem = key.removesuffix("_s").removesuffix("_m")
        if key in CODE_ONLY:
            assert f"`{key}`" in text and where in text, key
        else:
            assert re.search(rf"^\| `{re.escape(stem)}(_s|_m)?` [^|]*\| {re.escape(where)} \|", text, re.M), key
