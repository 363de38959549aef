"""Study files: loading, validation against the commands' own parsers, and case expansion."""

from __future__ import annotations

from pathlib import Path

import pytest

from tic3_mav.batch import StudyError, expand_cases, load_study
from tic3_mav.cli import main

from .conftest import MISSIONS

FIXTURES = Path(__file__).parent / "fixtures" / "batch"


def _problems(path: Path) -> list[str]:
    with pytest.raises(StudyError) as e:
        load_study(path)
    return e.value.problems


def test_the_example_study_is_the_paper_scenario_times_4_seeds_times_2_budgets():
    study = load_study(MISSIONS / "study_paper_seeds.toml")
    cases = expand_cases(study)
    assert len(cases) == 8
    assert [a.name for a in study.axes] == ["plan.seed", "plan.work"]
    assert {c.scenario.name for c in cases} == {"tic3_paper.toml"}
    assert all(c.simulate_argv is None for c in cases)
    assert {(dict(c.axes)["plan.seed"], dict(c.axes)["plan.work"]) for c in cases} == {
        (s, b) for s in range(4) for b in (5, 10)}
    first = cases[0]
    assert first.plan_argv == ("--no-mcap", "--seed", "0", "--work", "5")
    assert len({c.key for c in cases}) == 8 and len({c.folder_name for c in cases}) == 8


def test_unknown_option_names_file_key_and_the_close_match(write_study):
    p = write_study("""\
        scenarios = ["tiny.toml"]
        [axes]
        plan.time-limt = [1, 2]
        """)
    (msg,) = _problems(p)
    assert msg.startswith(f"{p}: axes.plan.time-limt:") and "did you mean 'time-limit'" in msg


@pytest.mark.parametrize(("body", "needle"), [
    ('[axes]\nplan.seed = ["zero"]\n', "axes.plan.seed[0]: 'tic3 plan --seed' takes an integer"),
    ('[axes]\nplan.method = ["tic3", "spiral"]\n', "'spiral' is not a choice of 'tic3 plan --method'"),
    ('[axes]\nplan.no-mcap = [1]\n', "on/off flag"),
    ('[axes]\nplan.out = ["x"]\n', "set by tic3 batch itself"),
    ('[axes]\nplan.seed = []\n', "non-empty list"),
    ('[axes]\nplan.seed = [1, 1]\n', "listed twice"),
    ('[axes]\nsimulate.packet-loss = [0.1]\n', "simulate axes need run"),
    ('[axes]\nfly.wind = [1]\n', "an axis is 'plan.OPTION' or 'simulate.OPTION'"),
    ('[axes]\nplan.seed = {integers = [0, 9]}\n', "needs sweep = \"random\""),
    ('sweep = "random"\n[axes]\nplan.seed = [0]\n', "draws = N"),
    ('[plan]\nseed = 1\n[axes]\nplan.seed = [0]\n', "also fixed in [plan]"),
    ('case_timeout_s = 0\n', "case_timeout_s: must be a positive number"),
    ('runs = ["plan"]\n', "unknown key 'runs' (did you mean 'run'?)"),
])
def test_bad_study_values_are_refused_with_file_and_key(write_study, body, needle):
    p = write_study('scenarios = ["tiny.toml"]\n' + body)
    problems = _problems(p)
    assert any(needle in m for m in problems), problems
    assert all(m.startswith(f"{p}: ") for m in problems)


def test_scenario_files_and_globs_must_match(write_study, tmp_path):
    p = write_study('scenarios = ["missing.toml", "nothing/*.toml"]\n')
    problems = _problems(p)
    assert any("scenarios[0]: no such file" in m for m in problems)
    assert any("scenarios[1]: the glob 'nothing/*.toml' matches no file" in m for m in problems)
    (tmp_path / "more").mkdir()
    for n in ("b.toml", "a.toml"):
        (tmp_path / "more" / n).write_text((FIXTURES / "tiny.toml").read_text())
    p = write_study('scenarios = ["more/*.toml", "more/a.toml"]\n')
    assert [s.name for s in load_study(p).scenarios] == ["a.toml", "b.toml"]  # sorted, each once


def test_bad_study_exits_2_without_a_traceback(write_study, capsys, tmp_path):
    p = write_study('scenarios = ["tiny.toml"]\n[axes]\nplan.speed = [1]\n')
    assert main(["batch", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "axes.plan.speed" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
