"""Engines and the study loop: ``run_study(study, out_dir, *, scheduler, ...) -> StudyRun``.

The cases go to a Dask cluster as independent tasks (:func:`tic3_mav.batch.run.run_case`), one at a time per
worker thread: ``scheduler="local"`` starts a ``distributed.LocalCluster`` sized to this machine (one
single-threaded worker per core; the work itself runs in each case's child processes), and
``scheduler="tcp://HOST:PORT"`` uses a running cluster (``dask scheduler`` + ``dask worker``; the workers need
tic3-mav installed). Results are written by this process only, as each case finishes, so a worker that dies
loses nothing already finished (Dask runs its task again elsewhere) and an interrupted study resumes where
it stopped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tic3_mav.batch.cases import Case, expand_cases
from tic3_mav.batch.results import (
    CASES_DIR,
    case_row,
    read_finished,
    remove_partial,
    write_case,
    write_results,
)
from tic3_mav.batch.run import CaseJob, CaseOutcome, CommandRun, run_case
from tic3_mav.batch.study import Study, show_value
from tic3_mav.errors import ScenarioError, Tic3Error
from tic3_mav.fileio import write_text_atomic

STUDY_FILE = "study.json"
STUDY_FORMAT = "tic3-batch-study"


@dataclass
class StudyRun:
    """What a run of a study did: counts by status, the rows (case order) and the wall time (s)."""

    total: int
    skipped: int
    counts: dict[str, int] = field(default_factory=dict)
    rows: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    interrupted: bool = False
    workers: int = 0


def local_worker_count() -> int:
    """Cores this process may use (one single-threaded worker each)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler(scheduler: str, *, workers: int | None) -> None:
    """Refuse a scheduler that is neither "local" nor an address, and --workers with a running cluster (exit 2)."""
    if workers is not None and workers < 1:
        raise ScenarioError([f"--workers must be at least 1, got {workers}"])
    if scheduler == "local":
        return
    if workers is not None:
        raise ScenarioError([f"--workers {workers}: only with --scheduler local (a running cluster has its own)"])
    if not scheduler.startswith(("tcp://", "tls://", "ws://", "wss://")) or scheduler.endswith("//"):
        raise ScenarioError([f"--scheduler {scheduler!r}: expected 'local' or an address like tcp://HOST:8786"])


def _tic3_version() -> str:
    import tic3_mav

    return str(tic3_mav.__version__)


@contextlib.contextmanager
def open_client(scheduler: str, *, workers: int | None = None, connect_timeout_s: float = 10.0) -> Iterator[Any]:
    """A ``distributed.Client`` on a fresh LocalCluster (``"local"``) or on a running scheduler's address."""
    from distributed import Client, LocalCluster

    if scheduler == "local":
        n = workers or local_worker_count()
        # No dashboard; the HTTP servers Dask starts anyway (health, metrics) listen on loopback only.
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=False,
                          dashboard_address="127.0.0.1:0", worker_dashboard_address="127.0.0.1:0",
                          scheduler_kwargs={"dashboard": False}, silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            yield client
        return
    check_scheduler(scheduler, workers=workers)
    try:
        client = Client(scheduler, timeout=f"{connect_timeout_s}s")
    except (OSError, TimeoutError) as e:
        raise Tic3Error(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    try:
        versions = client.run(_tic3_version)
        ours = _tic3_version()
        wrong = {w: v for w, v in versions.items() if v != ours}
        if wrong:
            raise Tic3Error(f"Dask workers run another tic3-mav ({', '.join(f'{w}: {v}' for w, v in wrong.items())}; "
                            f"this is {ours})")
        yield client
    finally:
        client.close()


def _scenario_files(path: Path) -> tuple[tuple[str, bytes], ...]:
    """The scenario's bytes and the relative area/no-fly files it names (sent to the worker with the case)."""
    from tic3_mav.export.folder import referenced_files

    data = path.read_bytes()
    files = [(path.name, data)]
    try:
        refs = referenced_files(data.decode("utf-8"))
    except UnicodeDecodeError:
        refs = []
    for rel in refs:
        p = path.parent / rel
        if p.is_file():
            files.append((rel, p.read_bytes()))
    return tuple(files)


def study_document(study: Study, cases: tuple[Case, ...]) -> dict[str, Any]:
    return {"format": STUDY_FORMAT, "version": 1, "name": study.name, "description": study.description,
            "study_file": str(study.path), "run": list(study.run), "sweep": study.sweep,
            "axes": [a.name for a in study.axes],
            "cases": [{"case": c.number, "key": c.key, "folder": f"{CASES_DIR}/{c.folder_name}",
                       "scenario": c.scenario_label, "axes": {k: v for k, v in c.axes}} for c in cases]}


def is_study_dir(path: Path) -> bool:
    """Whether ``path`` is a folder ``tic3 batch`` wrote (it has DIR/study.json)."""
    try:
        doc = json.loads((path / STUDY_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("format") == STUDY_FORMAT


def check_out_dir(out_dir: Path, *, resume: bool) -> None:
    """Refuse to write a study into a folder that has other content, or into a previous study without --resume."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise ScenarioError([f"--out {out_dir}: exists and is not a folder"])
    if is_study_dir(out_dir):
        if not resume:
            raise ScenarioError([f"--out {out_dir}: holds a study already; add --resume to run the cases it has "
                                 "not finished (or choose another folder)"])
        return
    if any(out_dir.iterdir()):
        raise ScenarioError([f"--out {out_dir}: exists and is not empty (and is not a tic3 batch study folder); "
                             "choose another folder"])


def _failed_outcome(key: str, message: str) -> CaseOutcome:
    return CaseOutcome(key=key, status="error", error=message, commands=(), files=(), wall_s=math.nan,
                       worker="", host="")


class Progress:
    """A progress bar with an ETA on stderr (a terminal), else one line per finished case (unless quiet)."""

    def __init__(self, total: int, *, tty: bool, quiet: bool) -> None:
        self.total = total
        self.tty = tty
        self.quiet = quiet
        self.t0 = time.monotonic()
        self.done = 0
        self.counts: dict[str, int] = {}
        self.last_draw = 0.0

    @staticmethod
    def _clock(s: float) -> str:
        if not math.isfinite(s):
            return "--:--"
        s = round(s)
        return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:d}:{s % 60:02d}"

    def eta_s(self) -> float:
        if self.done == 0:
            return math.inf
        return (time.monotonic() - self.t0) / self.done * (self.total - self.done)

    def line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        tally = "  ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        return (f"[{bar}] {self.done}/{self.total} cases  {tally}  elapsed "
                f"{self._clock(time.monotonic() - self.t0)}  ETA {self._clock(self.eta_s())}")

    def start(self, workers: int, skipped: int) -> None:
        if self.quiet:
            return
        skip = f" ({skipped} finished before, skipped)" if skipped else ""
        print(f"tic3 batch: {self.total} cases to run on {workers} worker{'s' if workers != 1 else ''}{skip}",
              file=sys.stderr, flush=True)
        if self.tty:
            sys.stderr.write("\r" + self.line())
            sys.stderr.flush()

    def update(self, case: Case, row: dict[str, Any]) -> None:
        self.done += 1
        self.counts[row["status"]] = self.counts.get(row["status"], 0) + 1
        if self.quiet:
            return
        if self.tty:
            sys.stderr.write("\r\x1b[2K" + self.line())
        else:
            axes = " ".join(f"{k}={show_value(v)}" for k, v in case.axes)
            cov = row.get("coverage_flown") if row.get("coverage_flown") is not None else row.get("coverage_planned")
            what = f"coverage {100 * cov:.2f} %" if isinstance(cov, float) else (row.get("error") or "")[:160]
            sys.stderr.write(f"[{self.done}/{self.total}] case {case.number} {row['status']}: {case.scenario_label}"
                             f" {axes}  {what}  (ETA {self._clock(self.eta_s())})\n")
        sys.stderr.flush()

    def tick(self) -> None:
        """Redraw the bar (elapsed time, ETA) about once a second while waiting, on a terminal."""
        if self.tty and not self.quiet and time.monotonic() - self.last_draw >= 1.0:
            self.last_draw = time.monotonic()
            sys.stderr.write("\r\x1b[2K" + self.line())
            sys.stderr.flush()

    def end(self) -> None:
        if self.tty and not self.quiet:
            sys.stderr.write("\n")
            sys.stderr.flush()


def run_study(study: Study, out_dir: Path, *, scheduler: str = "local", workers: int | None = None,
              resume: bool = False, retry_failed: bool = False, quiet: bool = False, tty: bool = False,
              client_factory: Callable[..., Any] = open_client) -> StudyRun:
    """Run every case of ``study`` not yet finished in ``out_dir``; write case folders and results as they come.

    ``retry_failed`` runs failed and timed-out cases again (with ``resume``). Raises KeyboardInterrupt after
    stopping the running cases (finished ones stay written)."""
    t0 = time.perf_counter()
    check_scheduler(scheduler, workers=workers)
    cases = expand_cases(study)
    check_out_dir(out_dir, resume=resume)
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_partial(out_dir)
    write_text_atomic(out_dir / "study.toml", study.text)
    write_text_atomic(out_dir / STUDY_FILE, json.dumps(study_document(study, cases), indent=1) + "\n")
    axis_names = [a.name for a in study.axes]
    again = ("error", "timeout") if retry_failed else ()
    finished = {k: r for k, r in read_finished(out_dir).items()
                if k in {c.key for c in cases} and r.get("status") not in again}
    todo = [c for c in cases if c.key not in finished]
    run = StudyRun(total=len(cases), skipped=len(finished))
    rows = dict(finished)

    def ordered() -> list[dict[str, Any]]:
        return [rows[c.key] for c in cases if c.key in rows]

    if not todo:
        run.rows = ordered()
        write_results(out_dir, run.rows, axis_names)
        run.counts = _counts(run.rows)
        run.wall_s = time.perf_counter() - t0
        return run

    files = {p: _scenario_files(p) for p in {c.scenario for c in todo}}
    stop_name = f"tic3-batch-stop-{uuid.uuid4().hex}"
    jobs = {c.key: CaseJob(key=c.key, folder_name=c.folder_name, scenario_path=str(c.scenario),
                           folder_path=str(out_dir / CASES_DIR / c.folder_name), files=files[c.scenario],
                           plan_argv=c.plan_argv, simulate_argv=c.simulate_argv, timeout_s=c.timeout_s,
                           stop_event=stop_name) for c in todo}
    by_key = {c.key: c for c in todo}
    progress = Progress(len(todo), tty=tty, quiet=quiet)
    with _stop_on_signals() as stopping, client_factory(scheduler, workers=workers) as client:
        from distributed import Event, as_completed

        stop = Event(stop_name, client=client)
        run.workers = len(client.scheduler_info().get("workers", {}))
        progress.start(run.workers, run.skipped)
        token = uuid.uuid4().hex[:8]
        futures = {client.submit(run_case, jobs[c.key], key=f"tic3-case-{c.key}-{token}", pure=False): c.key
                   for c in todo}
        try:
            ready = as_completed(list(futures))
            while not ready.is_empty():
                if stopping.is_set():
                    raise KeyboardInterrupt
                if not ready.has_ready():
                    progress.tick()
                    time.sleep(0.1)
                    continue
                for fut in ready.next_batch(block=False):
                    key = futures[fut]
                    try:
                        outcome = fut.result()
                    except Exception as e:  # the task itself failed (e.g. its worker died again and again)
                        outcome = _failed_outcome(key, f"the case could not run on the cluster: "
                                                       f"{type(e).__name__}: {e}")
                    fut.release()  # the case's files are here now: free the cluster's copy
                    if outcome.status == "interrupted":
                        continue
                    case = by_key[key]
                    row = case_row(case, outcome)
                    write_case(out_dir, case, outcome, row)
                    rows[key] = row
                    write_results(out_dir, ordered(), axis_names)
                    progress.update(case, row)
        except KeyboardInterrupt:
            run.interrupted = True
            with contextlib.suppress(Exception):
                stop.set()
            with contextlib.suppress(Exception):
                client.cancel(list(futures))
            progress.end()
            run.rows = ordered()
            write_results(out_dir, run.rows, axis_names)
            raise
        finally:
            with contextlib.suppress(Exception):
                stop.set()  # nothing may outlive the study (a remote cluster keeps running)
    progress.end()
    run.rows = ordered()
    run.counts = _counts(run.rows)
    run.wall_s = time.perf_counter() - t0
    return run


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[threading.Event]:
    """While the study runs, Ctrl-C (SIGINT) and SIGTERM ask it to stop between two results instead of raising
    wherever the main thread happens to be (inside Dask's machinery the KeyboardInterrupt can be swallowed);
    a second Ctrl-C interrupts at once. Outside the main thread nothing is installed."""
    stopping = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stopping
        return

    def on_signal(signum: int, frame: object) -> None:
        if stopping.is_set():
            raise KeyboardInterrupt
        stopping.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopping
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _counts(rows: list[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in rows:
        out[r["status"]] = out.get(r["status"], 0) + 1
    return out


__all__ = ["CommandRun", "Progress", "StudyRun", "check_out_dir", "is_study_dir", "open_client", "run_study"]
