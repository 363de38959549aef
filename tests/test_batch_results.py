"""Case rows, case folders (atomic) and results.csv / results.parquet read back by pyarrow and csv."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tic3_mav.batch import expand_cases, load_study
from tic3_mav.batch.results import case_row, read_finished, remove_partial, write_case, write_results
from tic3_mav.batch.run import CaseOutcome, CommandRun

FIXTURES = Path(__file__).parent / "fixtures" / "batch"


def _summary(coverage: float, *, ok: bool = True) -> bytes:
    checks = [{"name": "no_fly", "ok": True, "margin": 5.0, "unit": "m", "detail": ""},
              {"name": "exit", "ok": ok, "margin": 0.5 if ok else -1.0, "unit": "", "detail": ""}]
    return json.dumps({"method": "lawnmower", "status": "exact", "runtime_s": 0.4,
                       "coverage": {"trajectory": coverage, "waypoints": coverage - 1e-4},
                       "checks": checks, "waypoint_checks": checks[:1], "all_ok": ok,
                       "vehicles": [{"exit_error": {"trajectory_distance_m": -3.0, "trajectory_time_s": 2.0}},
                                    {"exit_error": {"trajectory_distance_m": 1.0, "trajectory_time_s": -7.5}}]}
                      ).encode()


def _outcome(key: str, status: str, files: dict[str, bytes], *, error: str = "", code: int | None = 0) -> CaseOutcome:
    return CaseOutcome(key=key, status=status, error=error,
                       commands=(CommandRun(("plan", "x.toml"), code, "", error, 1.5),),
                       files=tuple(files.items()), wall_s=2.0, worker="tcp://127.0.0.1:1", host="h")


@pytest.fixture
def cases():
    return expand_cases(load_study(FIXTURES / "tiny_study.toml"))


def test_a_row_has_the_axes_coverage_checks_and_exit_errors(cases):
    c = cases[1]
    row = case_row(c, _outcome(c.key, "check_failed", {"summary.json": _summary(0.8, ok=False)}, code=1))
    assert row["plan.seed"] == 0 and row["plan.time-limit"] == 3
    assert row["coverage_planned"] == 0.8 and row["coverage_flown"] is None
    assert row["checks_ok"] is False and row["failed_checks"] == "plan:exit"
    assert row["check.no_fly"] is True and row["check.exit"] is False
    assert row["exit_error_max_m"] == 3.0 and row["exit_time_error_max_s"] == 7.5
    assert row["plan_exit"] == 1 and row["simulate_exit"] is None
    assert row["folder"] == f"cases/{c.folder_name}"


def test_results_csv_and_parquet_hold_the_same_rows(cases, tmp_path):
    rows = [case_row(c, _outcome(c.key, "ok", {"summary.json": _summary(0.5 + 0.1 * i)}))
            for i, c in enumerate(cases[:3])]
    rows.append(case_row(cases[3], _outcome(cases[3].key, "error", {}, error="bad.toml: speed_m_s: no", code=2)))
    write_results(tmp_path, rows, ["plan.seed", "plan.time-limit"])
    with open(tmp_path / "results.csv", newline="") as f:
        text_rows = list(csv.DictReader(f))
    table = pq.read_table(tmp_path / "results.parquet")
    assert table.num_rows == 4 and list(table.column_names) == list(text_rows[0])
    back = table.to_pylist()
    assert [r["coverage_planned"] for r in back] == [0.5, 0.6, 0.7, None]
    assert [float(r["coverage_planned"]) for r in text_rows[:3]] == [0.5, 0.6, 0.7]  # full precision
    assert back[3]["error"] == text_rows[3]["error"] == "bad.toml: speed_m_s: no"
    assert back[3]["check.no_fly"] is None and text_rows[3]["check.no_fly"] == ""
    assert str(table.schema.field("plan.seed").type) == "int64"
    assert str(table.schema.field("checks_ok").type) == "bool"
    assert not list(tmp_path.glob(".*"))  # atomic writes leave no temporary files


def test_case_folders_are_written_whole_and_read_back(cases, tmp_path):
    c = cases[0]
    out = _outcome(c.key, "ok", {"summary.json": _summary(0.9), "quad.plan": b"{}"})
    row = case_row(c, out)
    folder = write_case(tmp_path, c, out, row)
    assert sorted(p.name for p in folder.iterdir()) == ["case.json", "quad.plan", "summary.json"]
    assert read_finished(tmp_path) == {c.key: json.loads(json.dumps(row))}
    again = _outcome(c.key, "ok", {"summary.json": _summary(0.95)})  # rewriting replaces it whole
    write_case(tmp_path, c, again, case_row(c, again))
    assert sorted(p.name for p in folder.iterdir()) == ["case.json", "summary.json"]
    (tmp_path / "cases" / f".{c.folder_name}.x.partial").mkdir()  # what an interrupted write leaves
    assert len(remove_partial(tmp_path)) == 1
    assert [p.name for p in (tmp_path / "cases").iterdir()] == [c.folder_name]
