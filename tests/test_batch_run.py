"""Running one case: the real commands in a child process, with the case's deadline and the scenario's own
messages."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tic3_mav.batch.run import CaseJob, run_case
from tic3_mav.errors import ScenarioError
from tic3_mav.scenario import load_scenario

from .conftest import MISSIONS

FIXTURES = Path(__file__).parent / "fixtures" / "batch"


def _job(path: Path, *, timeout_s: float = 120.0, plan_argv: tuple[str, ...] = ("--no-mcap",),
         simulate_argv: tuple[str, ...] | None = None) -> CaseJob:
    return CaseJob(key="k", folder_name="case", scenario_path=str(path), folder_path="STUDY/cases/case",
                   files=((path.name, path.read_bytes()),), plan_argv=plan_argv, simulate_argv=simulate_argv,
                   timeout_s=timeout_s)


def test_a_broken_scenario_fails_with_its_own_message_and_path(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text((FIXTURES / "tiny.toml").read_text().replace("speed_m_s = 10", "speed_m_s = -10"))
    with pytest.raises(ScenarioError) as e:
        load_scenario(bad)
    out = run_case(_job(bad))
    assert out.status == "error"
    assert e.value.problems[0] in out.error  # the message tic3 plan prints, naming the user's file
    assert out.commands[0].exit_code == 2
    assert out.files == ()


def test_a_case_past_its_deadline_is_killed_and_recorded_as_timeout():
    t0 = time.monotonic()
    out = run_case(_job(FIXTURES / "tiny.toml", timeout_s=0.5))
    assert out.status == "timeout"
    assert "case_timeout_s = 0.5" in out.error and "tic3 plan" in out.error
    assert out.commands[0].exit_code is None
    assert time.monotonic() - t0 < 60  # killed, not waited for (a generous bound: no wall-clock assertion)


def test_the_child_dies_with_its_parent(tmp_path):
    """A worker killed with SIGKILL leaves no tic3 command running (PR_SET_PDEATHSIG in the child)."""
    code = ("import subprocess, sys, time\n"
            "import os\n"
            "p = subprocess.Popen([sys.executable, '-m', 'tic3_mav.batch.child', '--parent-pid', str(os.getpid()),\n"
            "                      'plan', sys.argv[1], '--out', sys.argv[2], '--time-limit', '60', '--quiet'])\n"
            "print(p.pid, flush=True)\n"
            "time.sleep(120)\n")
    # The paper scenario with a 60 s budget: the child would run for a minute if nothing killed it.
    parent = subprocess.Popen([sys.executable, "-c", code, str(MISSIONS / "tic3_paper.toml"), str(tmp_path / "o")],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        time.sleep(1.0)
        os.kill(child, 0)  # running
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        for _ in range(50):
            try:
                os.kill(child, 0)
                with open(f"/proc/{child}/stat") as f:  # a zombie is gone too (reaped by init later)
                    if f.read().split(")")[-1].split()[0] == "Z":
                        break
            except (ProcessLookupError, FileNotFoundError):
                break
            time.sleep(0.1)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail("the child outlived its parent")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
