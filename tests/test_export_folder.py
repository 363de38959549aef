"""The plan folder: every file written atomically, refused over a foreign folder, read back exactly."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from tests.mission_fixtures import mixed_scenario, synthetic_plan
from tic3_mav.errors import ExportError, ScenarioError
from tic3_mav.evaluate import evaluate
from tic3_mav.export.folder import check_out_dir, load_missions, read_plan_folder, write_plan_folder


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    base = tmp_path_factory.mktemp("folder")
    s = mixed_scenario(base)
    plan = synthetic_plan(s.problem)
    ev = evaluate(s.problem, plan.trajectories)
    out = base / "out"
    return s, plan, ev, write_plan_folder(out, s, plan, ev)


def test_all_files_are_there_and_no_temporaries(written):
    s, _, _, pf = written
    names = sorted(p.name for p in pf.path.iterdir())
    want = sorted([f"{v}.{ext}" for v in ("wing", "quad", "boat") for ext in ("plan", "waypoints")]
                  + ["plan.geojson", "summary.json", "plan.json", "scenario.toml"])
    assert names == want  # no ".part" leftovers
    assert (pf.path / "scenario.toml").read_text(encoding="utf-8") == s.text


def test_summary_content(written):
    _s, plan, ev, pf = written
    doc = json.loads((pf.path / "summary.json").read_text(encoding="utf-8"))
    assert doc["format"] == "tic3-plan-summary" and doc["scenario"] == "mixed"
    assert doc["coverage"]["trajectory"] == pytest.approx(ev.coverage_fraction)
    assert abs(doc["coverage"]["trajectory"] - doc["coverage"]["waypoints"]) < 0.01
    assert {c["name"] for c in doc["checks"]} >= {"no_fly", "separation", "curvature", "entry", "exit"}
    assert doc["planner_settings"]["method"] == plan.settings.method
    for row in doc["vehicles"]:
        assert row["waypoints"] >= 2
        if row["waypoint_style"] == "samples":  # points of the path: every leg within the tolerance
            assert row["max_deviation_m"] <= row["tolerance_m"] + 1e-9
        else:  # the legs at a turn vertex (≤ 90° each) pass at most ρ(1 - cos 45°) from the planned turn
            tr = next(t for t in plan.trajectories if t.vehicle == row["vehicle"])
            k = np.abs(tr.curvature_1_m)
            rho = float(1.0 / k[k > 1e-9].min()) if np.any(k > 1e-9) else 0.0
            # ... and where the plan loiters the mission holds (multirotor) or flies LOITER_TURNS (fixed wing) from
            # one point: the loiter circle lies up to 2ρ from it
            spread = 2.0
            assert row["max_deviation_m"] <= row["tolerance_m"] + spread * rho + 1e-6
        assert row["trajectory_length_m"] > 0 and row["flight_time_s"] > 0
        assert set(row["exit_error"]) >= {"trajectory_distance_m", "trajectory_time_s"}


def test_read_back_plan_and_scenario(written):
    s, plan, _, pf = written
    s2, plan2 = read_plan_folder(pf.path)
    assert s2.name == s.name and [v.name for v in s2.problem.vehicles] == ["wing", "quad", "boat"]
    assert plan2.status == plan.status and plan2.method == plan.method
    for a, b in zip(plan2.trajectories, plan.trajectories, strict=True):
        assert a.vehicle == b.vehicle and np.array_equal(a.x_m, b.x_m) and np.array_equal(a.t_s, b.t_s)


def test_load_missions_equals_what_was_exported(written):
    _, _, _, pf = written
    missions = load_missions(pf.path)
    assert [m.vehicle for m in missions] == ["wing", "quad", "boat"]
    for m, ve in zip(missions, pf.export.vehicles, strict=True):
        assert m.sysid == ve.vehicle.sysid and m.kind == ve.vehicle.kind.value
        assert len(m.items) == len(ve.mission.items)
        assert all(a.same_as(b) for a, b in zip(m.items, ve.mission.items, strict=True))
        assert len(m.fence) == 2


def test_refuses_a_foreign_folder(tmp_path, written):
    s, plan, ev, _ = written
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "holiday.jpg").write_bytes(b"\xff\xd8")
    with pytest.raises(ExportError, match="not a tic3 plan folder"):
        write_plan_folder(foreign, s, plan, ev)
    assert sorted(p.name for p in foreign.iterdir()) == ["holiday.jpg"]
    write_plan_folder(foreign, s, plan, ev, force=True)
    assert (foreign / "summary.json").is_file() and (foreign / "holiday.jpg").is_file()


def test_refreshes_its_own_folder(tmp_path, written):
    s, plan, ev, _ = written
    out = tmp_path / "again"
    write_plan_folder(out, s, plan, ev)
    write_plan_folder(out, s, plan, ev)  # a tic3 plan folder may be refreshed
    empty = tmp_path / "empty"
    empty.mkdir()
    write_plan_folder(empty, s, plan, ev)


def test_read_errors_name_the_file(tmp_path):
    with pytest.raises(ExportError, match="no such plan folder"):
        read_plan_folder(tmp_path / "nope")
    (tmp_path / "plan.json").write_text('{"format": "something-else"}', encoding="utf-8")
    with pytest.raises(ExportError, match=r"plan\.json: not a tic3-plan file"):
        read_plan_folder(tmp_path)


def test_missing_scenario_copy_is_named_once(tmp_path, written):
    s, plan, ev, _ = written
    out = tmp_path / "noscen"
    write_plan_folder(out, s, plan, ev)
    (out / "scenario.toml").unlink()
    with pytest.raises(ExportError) as e:
        read_plan_folder(out)
    assert str(e.value).count("scenario.toml") == 1 and "no such file" in str(e.value)


def test_refresh_removes_the_previous_plans_replay_report_and_dropped_vehicles(tmp_path, written):
    s, plan, ev, _ = written
    out = tmp_path / "refresh"
    write_plan_folder(out, s, plan, ev)
    for name in ("replay.json", "replay.mcap", "report.html", "coverage_map.png", "plan.mcap", "notes.txt"):
        (out / name).write_bytes(b"old")
    # the same folder planned again for two of the three vehicles
    keep = [tr for tr in plan.trajectories if tr.vehicle != "boat"]
    s2 = replace(s, problem=s.problem.with_vehicles([tr.vehicle for tr in keep]))
    plan2 = replace(plan, trajectories=tuple(keep))
    pf = write_plan_folder(out, s2, plan2, evaluate(s2.problem, plan2.trajectories))
    names = sorted(p.name for p in out.iterdir())
    # a replay or report of the old plan would be shown as if it were this plan's; boat.plan would be uploaded
    assert names == sorted([f"{v}.{ext}" for v in ("wing", "quad") for ext in ("plan", "waypoints")]
                           + ["plan.geojson", "summary.json", "plan.json", "scenario.toml", "notes.txt"])
    assert {p.name for p in pf.removed} == {"boat.plan", "boat.waypoints", "replay.json", "replay.mcap",
                                            "report.html", "coverage_map.png", "plan.mcap"}


def test_forced_write_into_a_foreign_folder_removes_nothing(tmp_path, written):
    s, plan, ev, _ = written
    foreign = tmp_path / "site"
    foreign.mkdir()
    (foreign / "report.html").write_text("my own page")
    write_plan_folder(foreign, s, plan, ev, force=True)
    assert (foreign / "report.html").read_text() == "my own page"


def test_an_out_dir_that_cannot_be_written_is_refused_up_front(tmp_path):
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(ExportError, match=r"cannot write the plan folder .*file\.txt"):
        check_out_dir(tmp_path / "file.txt" / "plans" / "a")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]
    check_out_dir(tmp_path / "new" / "deeper")  # creatable: fine, and nothing is left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_an_area_file_named_like_an_output_is_refused(tmp_path, written):
    s, plan, ev, _ = written
    # the area drawn in a GIS and saved as "plan.geojson": the folder copy would overwrite the exported
    # plan.geojson (or be overwritten by `tic3 export --format geojson`, breaking the folder's scenario)
    ring = [list(s.frame.point_to_wgs84(x, y))[::-1] for x, y in [(0, 0), (3000, 0), (3000, 2000), (0, 2000), (0, 0)]]
    (tmp_path / "plan.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    p = tmp_path / "s.toml"
    p.write_text(s.text.replace("polygon = [[0, 0], [3000, 0], [3000, 2000], [0, 2000]]", 'geojson = "plan.geojson"',
                                1), encoding="utf-8")
    from tic3_mav.scenario import load_scenario

    s2 = load_scenario(p)
    with pytest.raises(ScenarioError, match=r"'plan\.geojson' the scenario refers to has the name of a file"):
        write_plan_folder(tmp_path / "out", s2, plan, ev)
    assert not (tmp_path / "out").exists()
