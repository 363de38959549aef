"""Run one case: ``run_case(job) -> CaseOutcome`` (on a Dask worker, or anywhere).

The case runs the real commands — ``tic3 plan SCENARIO --out FOLDER OPTIONS`` and, when the study asks,
``tic3 simulate FOLDER OPTIONS`` — each in a child process (:mod:`tic3_mav.batch.child`) in a private
temporary folder. A child process gives each case its own planner budget, memory and output, lets the
case's deadline be enforced (the child is killed, the case recorded as ``timeout``), and lets a stopped
study end its running cases. The folder's files come back as bytes, so the worker needs no filesystem shared
with the machine that writes the study (the scenario, and any area file it names, travel in the job).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: Statuses of a finished case (``interrupted`` cases are not recorded, so ``--resume`` runs them again).
STATUSES = ("ok", "check_failed", "error", "timeout")

_POLL_S = 0.25
_KILL_GRACE_S = 3.0


@dataclass(frozen=True)
class CaseJob:
    """What a worker needs to run one case: the scenario's files as bytes and the commands' options.

    ``files`` are (name relative to the scenario's folder, content); the first is the scenario itself.
    ``scenario_path`` and ``folder_path`` are how the user sees the scenario and the case folder, for
    messages. ``stop_event`` names a ``distributed.Event`` that, once set, ends the case (Ctrl-C).
    """

    key: str
    folder_name: str
    scenario_path: str
    folder_path: str
    files: tuple[tuple[str, bytes], ...]
    plan_argv: tuple[str, ...]
    simulate_argv: tuple[str, ...] | None
    timeout_s: float
    stop_event: str | None = None


@dataclass(frozen=True)
class CommandRun:
    """One command of a case: its words, exit code (None: killed), output and wall time (s)."""

    argv: tuple[str, ...]
    exit_code: int | None
    stdout: str
    stderr: str
    wall_s: float


@dataclass(frozen=True)
class CaseOutcome:
    """What a case produced: status, the first error message, the commands run, the case folder's files."""

    key: str
    status: str
    error: str
    commands: tuple[CommandRun, ...]
    files: tuple[tuple[str, bytes], ...]
    wall_s: float
    worker: str
    host: str


class _Stop:
    """Polls the study's stop event (cheaply: at most every second); any trouble reaching it counts as not set."""

    def __init__(self, name: str | None) -> None:
        self.event = None
        self.last = 0.0
        if name:
            with contextlib.suppress(Exception):
                from distributed import Event

                self.event = Event(name)

    def __call__(self) -> bool:
        if self.event is None or time.monotonic() - self.last < 1.0:
            return False
        self.last = time.monotonic()
        try:
            return bool(self.event.is_set())
        except Exception:
            return False


def _kill(proc: subprocess.Popen[str]) -> None:
    for sig, wait_s in ((signal.SIGTERM, _KILL_GRACE_S), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def run_command(argv: list[str], *, cwd: Path, deadline: float, stop: _Stop) -> tuple[CommandRun, str]:
    """Run ``tic3 ARGV`` in a child process until it exits, the monotonic ``deadline`` passes or ``stop()``;
    returns the run and why it ended ("exit", "timeout" or "stopped")."""
    cmd = [sys.executable, "-m", "tic3_mav.batch.child", "--parent-pid", str(os.getpid()), *argv]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    out: list[str] = []
    err: list[str] = []
    why = "exit"
    try:
        while True:
            try:
                o, e = proc.communicate(timeout=_POLL_S)
                out.append(o or "")
                err.append(e or "")
                break
            except subprocess.TimeoutExpired:
                if time.monotonic() > deadline:
                    why = "timeout"
                elif stop():
                    why = "stopped"
                else:
                    continue
                _kill(proc)
                o, e = proc.communicate()
                out.append(o or "")
                err.append(e or "")
                break
    finally:
        if proc.poll() is None:
            _kill(proc)
    code = proc.returncode if why == "exit" else None
    return CommandRun(tuple(argv), code, "".join(out), "".join(err), time.perf_counter() - t0), why


def _message(run: CommandRun, command: str) -> str:
    """The command's own error message (its stderr, without the "N problems found" tally)."""
    lines = [ln.strip() for ln in run.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    lines = [ln for ln in lines if not (ln.endswith(("problem found", "problems found")) and ln[0].isdigit())]
    if not lines:
        return f"tic3 {command} exited {run.exit_code} without a message"
    return "; ".join(lines[-20:])


def _read_files(folder: Path) -> tuple[tuple[str, bytes], ...]:
    if not folder.is_dir():
        return ()
    return tuple((p.relative_to(folder).as_posix(), p.read_bytes())
                 for p in sorted(folder.rglob("*")) if p.is_file() and not p.name.startswith("."))


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return ""


def run_case(job: CaseJob) -> CaseOutcome:
    """Run one case (see the module docstring). Never raises for a failing case: the outcome says why."""
    t0 = time.perf_counter()
    deadline = time.monotonic() + job.timeout_s
    stop = _Stop(job.stop_event)
    runs: list[CommandRun] = []
    status, error = "ok", ""
    with tempfile.TemporaryDirectory(prefix="tic3-case-") as tmp_s:
        tmp = Path(tmp_s)
        src = tmp / "in"
        for rel, data in job.files:
            p = src / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        scenario = src / job.files[0][0]
        folder = tmp / job.folder_name

        user_dir = str(Path(job.scenario_path).parent)

        def fix(text: str) -> str:
            """Messages name the user's files and folders, not the worker's temporary copies."""
            text = text.replace(str(scenario), job.scenario_path).replace(str(folder), job.folder_path)
            return text.replace(str(src), user_dir)

        steps: list[tuple[str, list[str]]] = [
            ("plan", ["plan", str(scenario), "--out", job.folder_name, "--quiet", *job.plan_argv])]
        if job.simulate_argv is not None:
            steps.append(("simulate", ["simulate", job.folder_name, "--quiet", *job.simulate_argv]))
        for command, argv in steps:
            run, why = run_command(argv, cwd=tmp, deadline=deadline, stop=stop)
            run = CommandRun(tuple(fix(a) for a in run.argv), run.exit_code, fix(run.stdout), fix(run.stderr),
                             run.wall_s)
            runs.append(run)
            if why == "stopped":
                status, error = "interrupted", f"the study was stopped during tic3 {command}"
                break
            if why == "timeout":
                status = "timeout"
                error = f"the case took longer than case_timeout_s = {job.timeout_s:g} s (killed in tic3 {command})"
                break
            wrote = (folder / ("summary.json" if command == "plan" else "replay.json")).is_file()
            if run.exit_code == 0:
                continue
            if run.exit_code == 1 and wrote:  # files written, a hard constraint (or flown check) failed
                status = "check_failed"
                error = error or _message(run, command)
                continue
            status, error = "error", _message(run, command)
            break
        files = _read_files(folder)
    return CaseOutcome(key=job.key, status=status, error=error, commands=tuple(runs), files=files,
                       wall_s=time.perf_counter() - t0, worker=_worker_name(), host=socket.gethostname())
