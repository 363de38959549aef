"""`tic3 batch` end to end on Dask: a LocalCluster and a real `dask scheduler` + 2 `dask worker` processes on
loopback give the same rows; a worker killed mid-study loses nothing; a broken scenario is one failed case;
Ctrl-C stops and --resume finishes. Every test plans the tiny scenario (work-bounded lawnmower: its plans do
not depend on the machine's speed), so rows are compared exactly except for the wall-clock columns."""

from __future__ import annotations

import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from tests.conftest import CTRL_C_ABLE
from tic3_mav.batch import WALL_COLUMNS
from tic3_mav.batch.loopback import LoopbackCluster
from tic3_mav.cli import main
from tic3_mav.errors import ScenarioError
from tic3_mav.scenario import load_scenario

pytestmark = pytest.mark.slow

FIXTURES = Path(__file__).parent / "fixtures" / "batch"
REPO = Path(__file__).resolve().parent.parent


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _deterministic(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in rows]


@pytest.fixture
def dask_cluster(tmp_path_factory) -> Iterator[LoopbackCluster]:
    """`dask scheduler` + 2 `dask worker` on 127.0.0.1; the finalizer kills them and all they started."""
    with LoopbackCluster(tmp_path_factory.mktemp("dask"), 2) as cluster:
        yield cluster


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory) -> list[dict[str, str]]:
    """The tiny study (4 cases) run with --scheduler local: the rows every other engine must reproduce."""
    out = tmp_path_factory.mktemp("local") / "study"
    code = main(["batch", str(FIXTURES / "tiny_study.toml"), "--out", str(out), "--quiet"])
    assert code == 0
    rows = _rows(out)
    assert [r["status"] for r in rows] == ["ok"] * 4
    assert len({r["coverage_planned"] for r in rows}) == 2  # two seeds, two different plans
    assert all((out / r["folder"] / "summary.json").is_file() for r in rows)
    return rows


def test_a_two_worker_dask_cluster_gives_the_same_rows_as_local(local_reference, dask_cluster, tmp_path):
    out = tmp_path / "study"
    code = main(["batch", str(FIXTURES / "tiny_study.toml"), "--out", str(out), "--quiet",
                 "--scheduler", dask_cluster.address])
    assert code == 0
    rows = _rows(out)
    assert _deterministic(rows) == _deterministic(local_reference)
    assert {r["worker"] for r in rows} <= {f"tcp://127.0.0.1:{p}" for p in _worker_ports(dask_cluster)}
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["key"] for r in table] == [r["key"] for r in rows]
    assert [r["coverage_planned"] for r in table] == [float(r["coverage_planned"]) for r in rows]


def _worker_ports(cluster: LoopbackCluster) -> set[int]:
    from distributed import Client

    with Client(cluster.address, timeout="30s") as c:
        return {int(a.rsplit(":", 1)[1]) for a in c.scheduler_info()["workers"]}


def test_killing_a_worker_mid_study_loses_no_finished_case(local_reference, dask_cluster, tmp_path):
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "tic3_mav.cli", "batch", str(FIXTURES / "tiny_study.toml"), "--out", str(out),
           "--scheduler", dask_cluster.address]
    batch = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = _wait_for_cases(out, 1, batch)
        victim, running = _busy_worker(dask_cluster)  # a worker in the middle of a case
        finished_before = {p.name: (p / "case.json").read_bytes() for p in first}
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=30)
        _stdout, stderr = batch.communicate(timeout=240)
    finally:
        if batch.poll() is None:
            batch.kill()
            batch.communicate()
    assert batch.returncode == 0, stderr
    rows = _rows(out)
    assert _deterministic(rows) == _deterministic(local_reference)
    for name, data in finished_before.items():  # untouched: not rewritten, not lost
        assert (out / "cases" / name / "case.json").read_bytes() == data
    for pid in running:  # the killed worker's tic3 command died with it
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    assert not list((out / "cases").glob(".*"))


def _busy_worker(cluster: LoopbackCluster, timeout_s: float = 60.0) -> tuple[subprocess.Popen[bytes], list[int]]:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        for w in cluster.workers:
            kids = [c.pid for c in psutil.Process(w.pid).children(recursive=True)]
            if kids:
                return w, kids
        time.sleep(0.05)
    pytest.fail("no worker started a case")


def _wait_for_cases(out: Path, n: int, proc: subprocess.Popen[str], timeout_s: float = 180.0) -> list[Path]:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        done = [p for p in (out / "cases").glob("*") if not p.name.startswith(".") and (p / "case.json").is_file()] \
            if (out / "cases").is_dir() else []
        if len(done) >= n:
            return done
        if proc.poll() is not None:
            pytest.fail(f"tic3 batch ended early: {proc.communicate()}")
        time.sleep(0.1)
    pytest.fail(f"no {n} finished case(s) after {timeout_s:g} s")


def test_a_broken_scenario_is_one_failed_case_and_the_others_finish(tmp_path, capsys):
    shutil.copy(FIXTURES / "tiny.toml", tmp_path / "tiny.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text((FIXTURES / "tiny.toml").read_text().replace("t_min = 3", "t_min = -3"))
    with pytest.raises(ScenarioError) as e:
        load_scenario(bad)
    (tmp_path / "study.toml").write_text(
        'scenarios = ["broken.toml", "tiny.toml"]\n[plan]\nno-mcap = true\n[axes]\nplan.seed = [0]\n')
    out = tmp_path / "study"
    code = main(["batch", str(tmp_path / "study.toml"), "--out", str(out), "--workers", "2"])
    assert code == 1
    rows = {r["scenario"]: r for r in _rows(out)}
    assert rows["tiny.toml"]["status"] == "ok"
    assert rows["broken.toml"]["status"] == "error" and rows["broken.toml"]["plan_exit"] == "2"
    assert e.value.problems[0] in rows["broken.toml"]["error"]
    assert rows["broken.toml"]["coverage_planned"] == ""
    printed = capsys.readouterr().out
    assert "1 error, 1 ok" in printed and e.value.problems[0] in printed
    # --resume --retry-failed runs the failed case again (only it)
    assert main(["batch", str(tmp_path / "study.toml"), "--out", str(out), "--resume", "--retry-failed",
                 "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["skipped"] == 1 and doc["counts"] == {"error": 1, "ok": 1}


def test_ctrl_c_stops_cleanly_and_resume_runs_only_the_rest(tmp_path):
    shutil.copy(FIXTURES / "tiny.toml", tmp_path / "tiny.toml")
    study = tmp_path / "study.toml"
    study.write_text('scenarios = ["tiny.toml"]\n[plan]\nno-mcap = true\n[axes]\nplan.seed = [0, 1, 2]\n')
    out = tmp_path / "study"
    cmd = [sys.executable, *CTRL_C_ABLE, "tic3_mav.cli", "batch", str(study), "--out", str(out), "--workers", "1"]
    batch = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = _wait_for_cases(out, 1, batch)
        kids = [c.pid for c in psutil.Process(batch.pid).children(recursive=True)]
        batch.send_signal(signal.SIGINT)
        _, stderr = batch.communicate(timeout=60)
    finally:
        if batch.poll() is None:
            batch.kill()
            batch.communicate()
    assert batch.returncode == 130
    assert "interrupted" in stderr and "--resume" in stderr and "Traceback" not in stderr
    for pid in kids:
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    done = {p.name for p in (out / "cases").iterdir() if not p.name.startswith(".")}
    assert {p.name for p in first} <= done and len(done) < 3
    assert not list((out / "cases").glob(".*"))
    assert main(["batch", str(study), "--out", str(out), "--quiet"]) == 2  # never silently redone
    resumed = subprocess.run([*cmd, "--resume", "--json"], cwd=REPO, capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stderr
    doc = json.loads(resumed.stdout)
    assert doc["skipped"] == len(done) and doc["counts"] == {"ok": 3}
    assert [r["status"] for r in _rows(out)] == ["ok"] * 3


def test_a_simulator_fault_is_an_axis_like_any_option(tmp_path):
    """plan + simulate per case; `simulate.lose` (a fault option of tic3 simulate) swept: none vs lost at 60 s."""
    shutil.copy(FIXTURES / "tiny.toml", tmp_path / "tiny.toml")
    study = tmp_path / "study.toml"
    study.write_text('scenarios = ["tiny.toml"]\nrun = ["plan", "simulate"]\n[plan]\nno-mcap = true\n'
                     '[simulate]\nno-mcap = true\n[axes]\nsimulate.lose = [[], "quad@60"]\n')
    out = tmp_path / "study"
    assert main(["batch", str(study), "--out", str(out), "--quiet"]) == 0
    healthy, lost = _rows(out)
    assert healthy["simulate.lose"] == "none" and lost["simulate.lose"] == "quad@60"
    assert healthy["coverage_planned"] == lost["coverage_planned"]  # the same plan, flown twice
    assert healthy["flown_lost"] == "0" and lost["flown_lost"] == "1"
    assert float(lost["coverage_flown"]) < 0.5 * float(healthy["coverage_flown"])
    assert healthy["simulate_exit"] == "0" and (out / healthy["folder"] / "replay.json").is_file()


def test_the_local_cluster_listens_on_loopback_only():
    from tic3_mav.batch.engine import open_client

    with open_client("local", workers=2) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        me = psutil.Process()
        conns = me.net_connections(kind="tcp") if hasattr(me, "net_connections") else me.connections(kind="tcp")
        listening = [c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN]
    assert listening and set(listening) == {"127.0.0.1"}
