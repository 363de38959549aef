"""Running one case: the real commands in a child process, with the case's deadline and the scenario's own
messages."""

from __future__ import annotations

import contextlib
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
    out = run_case(_job(FIXTURES / "tiny.toml", timeout_s=0.5))
    assert out.status == "timeout"
    assert "case_timeout_s = 0.5" in out.error and "tic3 plan" in out.error
    assert out.commands[0].exit_code is None  # killed, not waited for


def _processes_naming(text: str) -> list[int]:
    """PIDs of live (not zombie) processes whose command line contains ``text``."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
            with open(f"/proc/{d}/stat") as f:
                state = f.read().split(")")[-1].split()[0]
        except OSError:
            continue
        if text in cmd and state != "Z":
            out.append(int(d))
    return out


def test_the_child_dies_with_its_parent(tmp_path):
    """A worker killed with SIGKILL leaves no tic3 command running (PR_SET_PDEATHSIG in the child).

    The child plans the paper scenario with a 10-minute budget: left alone it would write its plan folder after
    ten minutes. It must be gone long before (a hang guard of 3 minutes, not a measurement: a loaded machine
    may take many seconds just to start the child's interpreter) and must have written nothing."""
    code = ("import subprocess, sys, time\n"
            "import os\n"
            "p = subprocess.Popen([sys.executable, '-m', 'tic3_mav.batch.child', '--parent-pid', str(os.getpid()),\n"
            "                      'plan', sys.argv[1], '--out', sys.argv[2], '--time-limit', '600', '--quiet'])\n"
            "print(p.pid, flush=True)\n"
            "time.sleep(1200)\n")
    out = tmp_path / "o"
    parent = subprocess.Popen([sys.executable, "-c", code, str(MISSIONS / "tic3_paper.toml"), str(out)],
                              stdout=subprocess.PIPE, text=True)
    child = None
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        time.sleep(1.0)
        os.kill(child, 0)  # running
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=60)
        deadline = time.monotonic() + 180  # hang guard only
        while time.monotonic() < deadline:
            try:
                with open(f"/proc/{child}/stat") as f:  # a zombie is gone too (reaped by init later)
                    if f.read().split(")")[-1].split()[0] == "Z":
                        break
            except (ProcessLookupError, FileNotFoundError):
                break
            time.sleep(0.1)
        else:
            pytest.fail("the child outlived its parent by 3 minutes")
        child = None
        assert not (out / "plan.json").exists(), "the child ran its command to the end instead of dying"
        # ...and nothing the child started (the planner's pool workers, forked with its command line) lives on
        deadline = time.monotonic() + 60  # hang guard only: SIGKILL from the kernel is immediate
        while (left := _processes_naming(str(out))) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"orphans of the killed child still run: {left}"
    finally:
        if child is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(child, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
            parent.wait()
