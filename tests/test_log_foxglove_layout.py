"""The shipped Foxglove layout: generated from the paper scenario, wired to topics the logs really have."""

from __future__ import annotations

import json

from tests.log_support import REPO, read_back, synthetic_missions, synthetic_plan
from tic3_mav.log.foxglove_layout import PANEL_IDS, foxglove_layout, layout_json, map_zoom, write_foxglove_layout
from tic3_mav.log.plan_log import write_plan_mcap
from tic3_mav.scenario import load_scenario


def _leaves(node) -> list[str]:
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def test_shipped_layout_is_the_generated_one() -> None:
    sc = load_scenario(REPO / "missions" / "tic3_paper.toml")
    assert (REPO / "missions" / "foxglove_layout.json").read_text(encoding="utf-8") == layout_json(sc.problem)


def test_layout_structure_and_topics(tmp_path) -> None:
    sc = load_scenario(REPO / "missions" / "small_field.toml")
    lay = foxglove_layout(sc.problem)
    assert sorted(_leaves(lay["layout"])) == sorted(PANEL_IDS) == sorted(lay["configById"])
    assert {i.split("!")[0] for i in PANEL_IDS} == {"map", "3D", "Plot", "RawMessages"}
    plan = synthetic_plan(sc.problem, dt_s=10.0)
    path = tmp_path / "plan.mcap"
    write_plan_mcap(path, scenario=sc, plan=plan, missions=synthetic_missions(sc, plan))
    rb = read_back(path)
    cfg = lay["configById"]
    assert set(cfg["map!tic3map"]["topicColors"]) <= set(rb.topics)
    assert set(cfg["3D!tic3scene"]["topics"]) <= set(rb.topics)
    assert cfg["RawMessages!tic3items"]["topicPath"] in rb.topics
    last = rb.messages["/coverage"][-1][1]
    for p in cfg["Plot!tic3coverage"]["paths"]:
        topic, _, field = p["value"].partition(".")
        assert topic == "/coverage"
        if field == "fleet_fraction":
            assert 0 < last["fleet_fraction"] <= 1
        else:  # vehicles[i].fraction, labelled with the vehicle's name
            i = int(field.split("[")[1].split("]")[0])
            assert last["vehicles"][i]["name"] == p["label"]
            assert last["vehicles"][i]["fraction"] == last["per_vehicle_fraction"][p["label"]]
    assert 12 <= map_zoom(sc.problem) <= 16  # a ~1.5 km² field


def test_write_layout(tmp_path) -> None:
    sc = load_scenario(REPO / "missions" / "tic3_paper.toml")
    p = write_foxglove_layout(tmp_path / "layout.json", sc.problem)
    assert json.loads(p.read_text()) == foxglove_layout(sc.problem)
