"""tic3's MCAP files read by Foxglove's own TypeScript MCAP reader (@mcap/core), when it is set up.

Set up once with ``cd tests/js && npm ci`` (needs Node.js >= 18); without it these tests are skipped.
"""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.log_support import REPO, read_back, synthetic_missions, synthetic_plan
from tic3_mav.log import ReplayLogger, write_plan_mcap
from tic3_mav.scenario import load_scenario

JS = REPO / "tests" / "js"
pytestmark = pytest.mark.skipif(shutil.which("node") is None or not (JS / "node_modules" / "@mcap" / "core").is_dir(),
                                reason="Node.js or tests/js/node_modules missing (cd tests/js && npm ci)")


def _node_read(path) -> dict:
    out = subprocess.run(["node", str(JS / "check_mcap.mjs"), str(path)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_plan_and_replay_read_by_mcap_core(tmp_path) -> None:
    sc = load_scenario(REPO / "missions" / "small_field.toml")
    plan = synthetic_plan(sc.problem, dt_s=5.0)
    missions = synthetic_missions(sc, plan)
    write_plan_mcap(tmp_path / "plan.mcap", scenario=sc, plan=plan, missions=missions)
    with ReplayLogger.open(tmp_path / "replay.mcap", scenario=sc, missions=missions) as log:
        for tr in plan.trajectories:
            for t, x, y in zip(tr.t_s[::4], tr.x_m[::4], tr.y_m[::4], strict=True):
                lat, lon = sc.problem.frame.point_to_wgs84(float(x), float(y))
                log.log_position(tr.vehicle, float(t), lat, lon, 100.0, 90.0)
                log.log_mavlink(tr.vehicle, "in", mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3), float(t))
    for name in ("plan.mcap", "replay.mcap"):
        js = _node_read(tmp_path / name)
        py = read_back(tmp_path / name, keep=False)
        assert js["counts"] == dict(py.counts)
        assert js["messages"] == js["stats"] == sum(py.counts.values())
        assert js["metadata"] == len(py.metadata)
