"""``tic3 validate --json``: a verdict on stdout for scripts, also for a scenario with mistakes."""

from __future__ import annotations

import json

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
