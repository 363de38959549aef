"""The tic3 command line: help for every subcommand, validate's exit codes and output."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import MISSIONS
from tic3_mav.cli import COMMANDS, main

SUBCOMMANDS = ["validate", "plan", "export", "simulate", "upload", "fly", "report", "batch"]


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["--help"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_each_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as ei:
        main([name, "--help"])
    assert ei.value.code == 0
    assert "usage: tic3 " + name in capsys.readouterr().out


def test_validate_paper_prints_vehicles_with_sweep_capacity(capsys):
    assert main(["validate", str(MISSIONS / "tic3_paper.toml")]) == 0
    out = capsys.readouterr().out
    for name in ("uav1", "uav2", "usv", "tactical"):
        assert name in out
    assert "25,774 km²" in out and "41,118 km²" in out  # 2·r·v·T of uav1 and the USV
    assert "95.9 %" in out


def test_validate_json(capsys):
    assert main(["validate", str(MISSIONS / "tic3_paper.toml"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is True and len(doc["vehicles"]) == 4


def test_validate_bad_file_exits_2_without_traceback(write_scenario):
    path = write_scenario(replace=[("speed_m_s = 20", "speed_m_s = -1"), ('name = "b"', 'name = "a"')])
    r = subprocess.run([sys.executable, "-m", "tic3_mav.cli", "validate", str(path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "'speed_m_s' must be positive" in r.stderr and "duplicate vehicle name" in r.stderr
    assert "problems found" in r.stderr


def test_commands_registry_matches():
    assert [m.__name__.rsplit(".", 1)[1] for m in COMMANDS] == SUBCOMMANDS


def test_json_failure_prints_a_verdict_on_stdout(write_scenario, capsys):
    path = write_scenario(replace=[("speed_m_s = 20", "speed_m_s = -1")])
    assert main(["validate", str(path), "--json"]) == 2
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["ok"] is False and doc["exit_code"] == 2 and doc["scenario"] == str(path)
    assert any("'speed_m_s' must be positive" in p for p in doc["problems"])
    assert "'speed_m_s' must be positive" in cap.err


def test_json_failure_of_another_command(tmp_path, capsys):
    assert main(["export", str(tmp_path / "nope"), "--format", "plan", "--json"]) == 2
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False and doc["command"] == "export" and doc["problems"]

