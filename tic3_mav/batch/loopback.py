"""A real Dask cluster on this machine's loopback: ``dask scheduler`` + N ``dask worker`` processes.

For the tests and tools/bench_batch.py: the same programs an operator starts by hand (``python -m
distributed.cli.dask_scheduler`` is ``dask scheduler``), bound to 127.0.0.1 on free ports, single-threaded
workers without a nanny (so killing one kills it for good). :meth:`LoopbackCluster.stop` kills every process
it started and what they started.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import IO


class LoopbackCluster:
    """Start with :meth:`start` (or use as a context manager); ``address`` is the scheduler's tcp:// URL."""

    def __init__(self, work_dir: Path, n_workers: int, *, start_timeout_s: float = 120.0) -> None:
        self.work_dir = work_dir
        self.n_workers = n_workers
        self.start_timeout_s = start_timeout_s
        self.address = ""
        self.scheduler: subprocess.Popen[bytes] | None = None
        self.workers: list[subprocess.Popen[bytes]] = []
        self._log: IO[bytes] | None = None

    def __enter__(self) -> LoopbackCluster:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> LoopbackCluster:
        self.work_dir.mkdir(parents=True, exist_ok=True)
        sched_file = self.work_dir / "scheduler.json"
        env = {**os.environ, "TMPDIR": str(self.work_dir)}  # a killed worker's temporary files stay in here
        self._log = open(self.work_dir / "dask.log", "wb")  # noqa: SIM115 - closed in stop()
        try:
            self.scheduler = subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                 "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
                stdout=self._log, stderr=self._log, env=env, stdin=subprocess.DEVNULL)
            t_end = time.monotonic() + self.start_timeout_s
            while not self.address:
                if time.monotonic() > t_end or self.scheduler.poll() is not None:
                    raise RuntimeError(f"the Dask scheduler did not start (see {self.work_dir / 'dask.log'})")
                with contextlib.suppress(OSError, ValueError, KeyError):
                    self.address = json.loads(sched_file.read_text())["address"]
                time.sleep(0.1)
            for i in range(self.n_workers):
                self.workers.append(subprocess.Popen(
                    [sys.executable, "-m", "distributed.cli.dask_worker", self.address, "--nthreads", "1",
                     "--no-nanny", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--host", "127.0.0.1",
                     "--name", f"w{i}"],
                    stdout=self._log, stderr=self._log, env=env, stdin=subprocess.DEVNULL))
            from distributed import Client

            with Client(self.address, timeout=f"{self.start_timeout_s}s") as c:
                c.wait_for_workers(self.n_workers, timeout=self.start_timeout_s)
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """Kill the workers, then the scheduler, and anything they started; wait for all of them."""
        import psutil

        for p in [*self.workers, *([self.scheduler] if self.scheduler else [])]:
            if p.poll() is None:
                with contextlib.suppress(psutil.Error):
                    for child in psutil.Process(p.pid).children(recursive=True):
                        child.kill()
                p.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=30)
        if self._log is not None:
            self._log.close()
            self._log = None
