"""`tic3 batch` refuses bad options and output folders before it runs or writes anything."""

from __future__ import annotations

import pytest

from tic3_mav.batch.engine import Progress
from tic3_mav.cli import main


@pytest.mark.parametrize(("extra", "needle"), [
    (["--scheduler", "localhost:8786"], "expected 'local' or an address like tcp://HOST:8786"),
    (["--workers", "0"], "--workers must be at least 1"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], "only with --scheduler local"),
])
def test_bad_engine_options_exit_2_and_write_nothing(write_study, tmp_path, capsys, extra, needle):
    study = write_study('scenarios = ["tiny.toml"]\n[axes]\nplan.seed = [0]\n')
    out = tmp_path / "out"
    assert main(["batch", str(study), "--out", str(out), *extra]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_an_output_folder_with_other_content_is_refused(write_study, tmp_path, capsys):
    study = write_study('scenarios = ["tiny.toml"]\n[axes]\nplan.seed = [0]\n')
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["batch", str(study), "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_dry_run_lists_each_case_and_its_commands(write_study, tmp_path, capsys):
    study = write_study('scenarios = ["tiny.toml"]\nrun = ["plan", "simulate"]\n'
                        '[axes]\nplan.seed = [0, 1]\nsimulate.packet-loss = [0.1]\n')
    assert main(["batch", str(study), "--out", str(tmp_path / "o"), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    assert "tic3 plan" in lines[1] and "--seed 1" in lines[1] and "tic3 simulate DIR --packet-loss 0.1" in lines[1]
    assert not (tmp_path / "o").exists()


def test_the_progress_line_counts_statuses_and_gives_an_eta():
    p = Progress(4, tty=True, quiet=True)
    assert "ETA --:--" in p.line() and "0/4 cases" in p.line()
    p.done, p.counts = 2, {"ok": 1, "error": 1}
    line = p.line()
    assert "2/4 cases" in line and "error 1  ok 1" in line and "ETA --:--" not in line
    assert "#" * 12 + "-" * 12 in line
