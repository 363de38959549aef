"""``tic3 plan`` and ``tic3 export`` end to end (the planner replaced by a synthetic one, except in the slow
paper test, which runs the real planner and loads every .plan with MAVSDK)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import tic3_mav.plan as planner_pkg
from tests.conftest import MISSIONS
from tests.mission_fixtures import MIXED_SCENARIO, synthetic_plan
from tic3_mav.cli import main
from tic3_mav.commands.plan import planning_budget_s
from tic3_mav.export.folder import load_missions
from tic3_mav.trajectory import Plan, Trajectory


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    p = tmp_path / "mixed.toml"
    p.write_text(MIXED_SCENARIO, encoding="utf-8")
    return p


@pytest.fixture
def fake_planner(monkeypatch):
    calls: list[dict] = []

    def fake(problem, *, covered=None, progress=None, work_s=None):
        calls.append({"vehicles": [v.name for v in problem.vehicles],
                      "time_limit_s": problem.planner.budget.time_limit_s,
                      "covered": covered, "method": problem.planner.method, "seed": problem.planner.seed,
                      "work_s": work_s})
        return synthetic_plan(problem)

    monkeypatch.setattr(planner_pkg, "plan", fake)
    return calls


def _run(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_plan_writes_the_folder_and_reports(scenario_file, tmp_path, fake_planner, capsys):
    out = tmp_path / "out"
    rc, stdout, stderr = _run(["plan", str(scenario_file), "--out", str(out), "--no-mcap", "--time-limit", "5",
                               "--seed", "3", "--method", "lawnmower"], capsys)
    assert rc == 0, stderr
    # --time-limit is the command's wall time: the planner gets it less the start-up and the writing reserve
    assert planning_budget_s(5, 3, started_s=0.0) == pytest.approx(5 - 0.6 - 0.45)
    # a start-up twice the model's (a loaded machine): twice the writing reserve, and never below 60 % of S
    assert planning_budget_s(20, 4, started_s=2.0) == pytest.approx(20 - 2.0 - 2 * (0.6 + 0.6))
    assert planning_budget_s(10, 4, started_s=6.0) == pytest.approx(6.0)
    assert 0.6 * 5 <= fake_planner[0]["time_limit_s"] <= 5 - 1.05 and fake_planner[0]["seed"] == 3
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["time_limit_s"] == 5 and summary["planning_budget_s"] == round(fake_planner[0]["time_limit_s"], 2)
    assert fake_planner[0]["method"] == "lawnmower"
    for v in ("wing", "quad", "boat"):
        assert (out / f"{v}.plan").is_file() and (out / f"{v}.waypoints").is_file()
        assert v in stdout
    for f in ("plan.geojson", "summary.json", "plan.json", "scenario.toml"):
        assert (out / f).is_file()
    assert "coverage (exact): trajectories" in stdout and "waypoint paths" in stdout
    assert "no_fly (waypoint legs)" in stdout and "FAIL" not in stdout
    assert stderr == ""  # progress only on a TTY
    # the wing's corner mission departs from its straight legs by more than the tolerance at its turns, which
    # its autopilot flies from the acceptance radius: said once, for the wing only (the quad flies its legs)
    rows = {r["vehicle"]: r for r in summary["vehicles"]}
    assert rows["wing"]["max_deviation_m"] > rows["wing"]["tolerance_m"]
    note = next(ln for ln in stdout.splitlines() if ln.startswith("note: max dev of"))
    assert "wing" in note and "quad" not in note


def test_plan_json_and_quiet(scenario_file, tmp_path, fake_planner, capsys):
    rc, stdout, _ = _run(["plan", str(scenario_file), "--out", str(tmp_path / "a"), "--no-mcap", "--json",
                          "--vehicles", "quad,boat", "--firmware", "px4"], capsys)
    assert rc == 0
    doc = json.loads(stdout)
    assert doc["ok"] is True and doc["firmware"] == "px4"
    assert [r["vehicle"] for r in doc["vehicles"]] == ["quad", "boat"]
    assert fake_planner[0]["vehicles"] == ["quad", "boat"]
    assert json.loads((tmp_path / "a" / "quad.plan").read_text())["mission"]["firmwareType"] == 12
    assert not (tmp_path / "a" / "wing.plan").exists()
    rc, stdout, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "b"), "--no-mcap", "--quiet"],
                              capsys)
    assert rc == 0 and stdout == "" and stderr == ""


def test_plan_writes_the_mcap_log(scenario_file, tmp_path, fake_planner, capsys):
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "m"), "--quiet"], capsys)
    assert rc == 0, stderr
    assert (tmp_path / "m" / "plan.mcap").stat().st_size > 0
    start = json.loads((tmp_path / "m" / "plan.json").read_text())["mission_start_unix_ns"]
    from tic3_mav.log import mission_start_unix_ns

    assert mission_start_unix_ns(tmp_path / "m" / "plan.mcap") == start


def test_bad_input_exits_2_with_a_message(scenario_file, tmp_path, fake_planner, capsys):
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "x"), "--vehicles", "quad,heli"],
                         capsys)
    assert rc == 2 and "unknown vehicle(s) heli" in stderr and "Traceback" not in stderr
    rc, _, stderr = _run(["plan", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "x")], capsys)
    assert rc == 2 and "no such file" in stderr
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "x"), "--time-limit", "-1"], capsys)
    assert rc == 2 and "--time-limit" in stderr
    assert not fake_planner


def test_refuses_a_foreign_folder_before_planning(scenario_file, tmp_path, fake_planner, capsys):
    foreign = tmp_path / "docs"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("x")
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(foreign), "--no-mcap"], capsys)
    assert rc == 2 and "not a tic3 plan folder" in stderr and "--force" in stderr
    assert not fake_planner
    rc, _, _ = _run(["plan", str(scenario_file), "--out", str(foreign), "--no-mcap", "--force", "-q"], capsys)
    assert rc == 0


def test_hard_constraint_failure_exits_1(scenario_file, tmp_path, monkeypatch, capsys):
    def through_the_block(problem, **kw):
        plan = synthetic_plan(problem)
        trs = []
        for tr in plan.trajectories:
            if tr.vehicle == "wing":  # straight across the no-fly block, ignoring the exit time
                n = 200
                x = np.linspace(200, 2800, n)
                y = np.linspace(0, 2000, n)
                t = np.linspace(0, 480, n)
                tr = Trajectory("wing", t, x, y, np.full(n, np.arctan2(2000, 2600)), np.zeros(n))
            trs.append(tr)
        return Plan(plan.method, plan.status, tuple(trs), plan.settings, 0.0)

    monkeypatch.setattr(planner_pkg, "plan", through_the_block)
    rc, stdout, _ = _run(["plan", str(scenario_file), "--out", str(tmp_path / "f"), "--no-mcap"], capsys)
    assert rc == 1
    assert "FAIL no_fly" in stdout
    assert (tmp_path / "f" / "summary.json").is_file()  # written anyway, for inspection
    assert json.loads((tmp_path / "f" / "summary.json").read_text())["all_ok"] is False


def test_covered_from_passes_previous_coverage(scenario_file, tmp_path, fake_planner, capsys):
    first = tmp_path / "first"
    assert _run(["plan", str(scenario_file), "--out", str(first), "--no-mcap", "-q", "--vehicles", "boat"],
                capsys)[0] == 0
    rc, stdout, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "second"), "--no-mcap", "--json",
                               "--vehicles", "wing,quad", "--covered-from", str(first)], capsys)
    assert rc == 0
    covered = fake_planner[1]["covered"]
    assert covered is not None and covered.area > 0
    doc = json.loads(stdout)
    assert doc["covered_from"] == str(first)
    assert doc["coverage_with_covered_from"] > doc["coverage"]["trajectory"]
    assert "warning" not in stderr
    # planning the boat again on top of its own earlier plan is almost surely a forgotten --vehicles
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "third"), "--no-mcap", "-q",
                          "--covered-from", str(first)], capsys)
    assert rc == 0 and "warning" in stderr and "already plans boat" in stderr and "--vehicles" in stderr


def test_export_rewrites_one_format(scenario_file, tmp_path, fake_planner, capsys):
    out = tmp_path / "out"
    assert _run(["plan", str(scenario_file), "--out", str(out), "--no-mcap", "-q"], capsys)[0] == 0
    before = (out / "quad.plan").read_text()
    (out / "quad.waypoints").unlink()
    rc, stdout, _ = _run(["export", str(out), "--format", "waypoints"], capsys)
    assert rc == 0 and "quad.waypoints" in stdout
    assert (out / "quad.waypoints").read_text().startswith("QGC WPL 110\n")
    rc, stdout, _ = _run(["export", str(out), "--format", "plan", "--firmware", "px4", "--json"], capsys)
    assert rc == 0 and json.loads(stdout)["firmware"] == "px4"
    after = json.loads((out / "quad.plan").read_text())
    assert after["mission"]["firmwareType"] == 12
    assert len(after["mission"]["items"]) == len(json.loads(before)["mission"]["items"])  # home was never an item
    rc, _, _ = _run(["export", str(out), "--format", "plan", "--firmware", "ardupilot", "-q"], capsys)
    assert rc == 0 and (out / "quad.plan").read_text() == before  # same plan, same file
    rc, _, stderr = _run(["export", str(tmp_path), "--format", "geojson"], capsys)
    assert rc == 2 and "plan.json" in stderr


@pytest.mark.slow
def test_paper_plan_end_to_end_loads_in_mavsdk(tmp_path, capsys):
    """The issue's acceptance: the paper scenario, the real planner, all files, MAVSDK loads every .plan,
    waypoint-path coverage within 1 point of the trajectories', no leg in the no-fly zone."""
    from tests.mavsdk_ground import mavsdk_ground_station

    out = tmp_path / "paper"
    rc, stdout, stderr = _run(["plan", str(MISSIONS / "tic3_paper.toml"), "--out", str(out), "--time-limit", "20",
                               "--json"], capsys)
    assert rc == 0, stderr
    doc = json.loads(stdout)
    names = ["uav1", "uav2", "usv", "tactical"]
    for v in names:
        for ext in ("plan", "waypoints"):
            assert (out / f"{v}.{ext}").is_file()
    for f in ("plan.geojson", "summary.json", "plan.json", "scenario.toml", "plan.mcap"):
        assert (out / f).is_file()
    assert abs(doc["coverage"]["difference_points"]) < 1.0
    assert all(c["ok"] for c in doc["waypoint_checks"] if c["name"] == "no_fly")
    missions = {m.vehicle: m for m in load_missions(out)}
    with mavsdk_ground_station(autopilot=3, mav_type=1) as gs:
        for v in names:
            data = gs.mission_raw.import_qgroundcontrol_mission(str(out / f"{v}.plan"))
            row = next(r for r in doc["vehicles"] if r["vehicle"] == v)
            assert len(data.mission_items) == row["mission_items"]
            # the area (grown where the paths leave it) as inclusion, the no-fly zone (4 vertices) as exclusion
            fence = missions[v].fence_items()
            assert len(data.geofence_items) == len(fence) and 4 + 4 <= len(fence) <= 40 + 4
            assert sum(1 for it in data.geofence_items if it.command == 5002) == 4  # exclusion vertices


def test_flag_mistakes_exit_2_before_planning(scenario_file, tmp_path, fake_planner, capsys):
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "x"), "--covered-from",
                          str(tmp_path / "no-such-plan")], capsys)
    assert rc == 2 and "--covered-from" in stderr and "no such plan folder" in stderr
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "x"), "--vehicles", ","], capsys)
    assert rc == 2 and "no vehicle named" in stderr and "(none)" not in stderr
    assert not fake_planner and not (tmp_path / "x").exists()


def test_an_out_dir_that_cannot_be_created_is_refused_before_planning(scenario_file, tmp_path, fake_planner,
                                                                      capsys):
    (tmp_path / "file.txt").write_text("x")
    rc, _, stderr = _run(["plan", str(scenario_file), "--out", str(tmp_path / "file.txt" / "out")], capsys)
    assert rc == 2 and "cannot write the plan folder" in stderr
    assert not fake_planner  # no planning budget spent on a folder that could not be written


def test_replanning_a_folder_drops_the_old_replay(scenario_file, tmp_path, fake_planner, capsys):
    out = tmp_path / "p"
    assert _run(["plan", str(scenario_file), "--out", str(out), "-q"], capsys)[0] == 0
    (out / "replay.json").write_text("{}")
    rc, stdout, _ = _run(["plan", str(scenario_file), "--out", str(out), "--vehicles", "wing,quad", "--no-mcap"],
                         capsys)
    assert rc == 0 and "removed what belonged to the previous plan" in stdout
    for gone in ("replay.json", "plan.mcap", "boat.plan", "boat.waypoints"):
        assert gone in stdout and not (out / gone).exists()


def test_exit_time_errors_never_print_minus_zero():
    from tic3_mav.commands.plan import signed_s

    assert [signed_s(x) for x in (-0.3, 0.0, -0.0, 0.4, 13.6, -2.5, float("nan"))] == \
        ["+0", "+0", "+0", "+0", "+14", "-2", "n/a"]


def test_an_unchanged_area_fence_is_not_reported_as_grown(tmp_path, fake_planner, capsys):
    p = tmp_path / "inside.toml"
    p.write_text(MIXED_SCENARIO + "\n[planner]\nkeep_inside_area = true\n", encoding="utf-8")
    out = tmp_path / "o"
    _, stdout, _ = _run(["plan", str(p), "--out", str(out), "--no-mcap"], capsys)  # (exit 1 or 0: not the point)
    fs = json.loads((out / "summary.json").read_text())["geofence"]
    assert fs["inclusion_beyond_area_m"] < 0.5 and fs["holes_fenced"] == fs["holes"]
    assert "geofence:" not in stdout  # not "reaches up to 0.0 m beyond the area"


def test_plan_writes_a_foxglove_layout_for_its_scenario_once(scenario_file, tmp_path, fake_planner, capsys):
    out = tmp_path / "fx"
    rc, stdout, _ = _run(["plan", str(scenario_file), "--out", str(out)], capsys)
    assert rc == 0 and "import the layout" in stdout
    text = (out / "foxglove_layout.json").read_text()
    layout = json.loads(text)
    assert "configById" in layout and all(f"/vehicles/{v}/position" in text for v in ("wing", "quad", "boat"))
    (out / "foxglove_layout.json").write_text(text.replace('"layout"', '"layout"', 1) + " ")  # the user's edit
    edited = (out / "foxglove_layout.json").read_text()
    assert _run(["plan", str(scenario_file), "--out", str(out), "-q"], capsys)[0] == 0
    assert (out / "foxglove_layout.json").read_text() == edited  # never overwritten
    assert _run(["plan", str(scenario_file), "--out", str(tmp_path / "nm"), "--no-mcap", "-q"], capsys)[0] == 0
    assert not (tmp_path / "nm" / "foxglove_layout.json").exists()


def test_progress_line_never_shows_negative_budget(capsys):
    from tic3_mav.commands.plan import _progress_printer

    show = _progress_printer(True)
    show(2, 2, 0.793, -0.4)  # the planner may report slightly past its budget
    err = capsys.readouterr().err
    assert "0 s of budget left" in err and "-0 s" not in err


def test_plan_work_budget_reaches_the_planner(scenario_file, tmp_path, fake_planner, capsys):
    out = tmp_path / "out"
    rc, _, _ = _run(["plan", str(scenario_file), "--out", str(out), "--no-mcap", "--work", "7",
                     "--method", "tic3-paper"], capsys)
    assert rc == 0
    assert fake_planner[-1]["work_s"] == 7.0 and fake_planner[-1]["method"] == "tic3-paper"
    rc, _, err = _run(["plan", str(scenario_file), "--out", str(tmp_path / "o2"), "--work", "-1"], capsys)
    assert rc == 2 and "--work" in err
