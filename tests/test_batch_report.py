"""`tic3 report DIR` on a study folder: a coverage-vs-axis plot per axis and the worst cases with links."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from tic3_mav.batch import expand_cases, load_study
from tic3_mav.batch.engine import STUDY_FILE, study_document
from tic3_mav.batch.report import worst_cases
from tic3_mav.batch.results import case_row, write_case
from tic3_mav.cli import main

from .test_batch_results import _outcome, _summary

FIXTURES = Path(__file__).parent / "fixtures" / "batch"


@pytest.fixture
def study_dir(tmp_path: Path) -> Path:
    study = load_study(FIXTURES / "tiny_study.toml")
    cases = expand_cases(study)
    (tmp_path / STUDY_FILE).write_text(json.dumps(study_document(study, cases)))
    for i, c in enumerate(cases[:3]):
        out = _outcome(c.key, "ok", {"summary.json": _summary(0.9 - 0.1 * i)})
        write_case(tmp_path, c, out, case_row(c, out))
    c = cases[3]
    out = _outcome(c.key, "timeout", {}, error="the case took longer than case_timeout_s = 1 s", code=None)
    write_case(tmp_path, c, out, case_row(c, out))
    return tmp_path


def test_a_study_report_has_a_plot_per_axis_and_the_worst_cases(study_dir, capsys):
    assert main(["report", str(study_dir)]) == 0
    printed = capsys.readouterr().out
    for axis in ("plan.seed", "plan.time-limit"):
        png = study_dir / f"coverage_vs_{axis}.png"
        with Image.open(png) as im:
            assert im.format == "PNG" and im.size[0] > 300
        assert f"coverage vs {axis}:" in printed
    page = (study_dir / "report.html").read_text()
    assert page.count("<img") == 2
    # the timed-out case first, then coverage 70 %, 80 %, 90 %; each row links to its case folder
    order = [page.index(f"{v}") for v in ("timeout", "70.00 %", "80.00 %", "90.00 %")]
    assert order == sorted(order)
    for p in (study_dir / "cases").iterdir():
        assert f'href="cases/{p.name}/"' in page
    assert "3 ok" in page and "1 timeout" in page
    # spread per value: seed 0 has the 90 % and 80 % cases
    line = next(ln for ln in printed.splitlines() if ln.strip().startswith("0  n"))
    assert "min  80.00 %" in line and "mean  85.00 %" in line and "max  90.00 %" in line


def test_worst_cases_put_failures_first_then_lowest_coverage():
    rows = [{"case": 1, "status": "ok", "coverage_planned": 0.5}, {"case": 2, "status": "error"},
            {"case": 3, "status": "ok", "coverage_planned": 0.4, "coverage_flown": 0.9}]
    assert [r["case"] for r in worst_cases(rows)] == [2, 1, 3]  # flown coverage counts when simulated


def test_an_empty_study_folder_is_a_clear_error(tmp_path, capsys):
    study = load_study(FIXTURES / "tiny_study.toml")
    (tmp_path / STUDY_FILE).write_text(json.dumps(study_document(study, expand_cases(study))))
    assert main(["report", str(tmp_path)]) == 2
    assert "no finished case yet" in capsys.readouterr().err
