"""Every mission tic3 writes fits its autopilot: the shipped scenarios and the issue-14 pond field (a hole, a
no-fly corner, 5 m turn radii) planned, each mission within the firmware's capacity, and MAVSDK's MissionRaw
uploads every one into ``tic3 simulate --serve`` (the mock enforces the same capacity) and reads it back."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import CTRL_C_ABLE, make_plan_folder
from tic3_mav.cli import main
from tic3_mav.errors import ScenarioError
from tic3_mav.export.folder import load_missions
from tic3_mav.mission import mission_capacity
from tic3_mav.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]


def _scenarios() -> list[Path]:
    out = [REPO / "tests" / "fixtures" / "pond_field_5m.toml"]
    for p in sorted((REPO / "missions").glob("*.toml")):
        try:
            load_scenario(p)
        except ScenarioError:  # not a scenario (e.g. a batch study)
            continue
        out.append(p)
    return out


@contextlib.contextmanager
def serving(folder: Path):
    """``tic3 simulate DIR --serve --base-port 0 --json`` in a subprocess: yields {vehicle: tcp URL}."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, *CTRL_C_ABLE, "tic3_mav.cli", "simulate", str(folder), "--serve",
                             "--base-port", "0", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=REPO)
    try:
        text = ""
        end = time.monotonic() + 60
        doc = None
        while time.monotonic() < end and doc is None:
            line = proc.stdout.readline()
            if not line:
                break
            text += line
            with contextlib.suppress(ValueError):
                doc = json.loads(text)
        assert doc is not None, (text, proc.stderr.read() if proc.poll() is not None else "")
        yield {r["vehicle"]: r["endpoints"][0] for r in doc["serving"]}
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=180) == 0  # a hang guard, not a measurement (a loaded machine took > 20 s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.parametrize("scenario", _scenarios(), ids=lambda p: p.stem)
def test_every_mission_fits_and_mavsdk_uploads_it_into_the_served_mock(scenario: Path, tmp_path: Path) -> None:
    folder = make_plan_folder(scenario, tmp_path / "plan", method="lawnmower")
    problem = load_scenario(folder / "scenario.toml").problem
    missions = load_missions(folder)
    assert missions
    for m in missions:
        cap = mission_capacity(m.firmware, m.kind, max_items=problem.mission.max_items)
        assert len(m.items) <= cap, f"{m.vehicle}: {len(m.items)} items > {cap}"
    with serving(folder) as urls:
        args = ["upload", str(folder), "--via", "mavsdk", "--json"]
        for name, url in urls.items():
            args += ["--connect", f"{name}=tcpout://{url.removeprefix('tcp:')}"]
        out = io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            code = main(args)
        doc = json.loads(out.getvalue())
        assert code == 0, doc
        rows = {r["vehicle"]: r for r in doc["vehicles"]}
        for m in missions:
            assert rows[m.vehicle]["verified"] is True and rows[m.vehicle]["error"] is None, rows[m.vehicle]
