"""Launch from the ground: a fixed wing's mission takes off (NAV_TAKEOFF in the fixed-wing form) and climbs out to
its entry, timed to be over it at the entry time; the mock starts it on the ground and flies the take-off."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import MINIMAL_SCENARIO, make_plan_folder
from tic3_mav.cli import main
from tic3_mav.errors import ScenarioError
from tic3_mav.mission import (
    FIXED_WING_CLIMB_RATE_M_S,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    launch_point_m,
    launch_t_s,
)
from tic3_mav.scenario import load_scenario

ENTRY = "entry = { xy = [100, 0], heading_deg = 0, t_s = 0 }"


def _wing_scenario(tmp_path: Path, *, entry_t_s: float, launch: str = "ground") -> Path:
    text = MINIMAL_SCENARIO
    assert ENTRY in text
    text = text.replace(ENTRY, f'{ENTRY.replace("t_s = 0", f"t_s = {entry_t_s:g}")}\nlaunch = "{launch}"')
    p = tmp_path / "wing.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_ground_launch_needs_time_before_the_entry(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(_wing_scenario(tmp_path, entry_t_s=0))
    msg = str(e.value)
    assert "vehicles[0] 'a'" in msg and 'launch = "ground"' in msg and "20 s" in msg and "at least 20 s" in msg
    v = load_scenario(_wing_scenario(tmp_path, entry_t_s=60)).problem.vehicle("a")
    assert v.launch_mode == "ground"
    assert launch_t_s(v) == pytest.approx(60 - 100 / FIXED_WING_CLIMB_RATE_M_S)
    # 20 s of climb at 20 m/s: the take-off starts 400 m behind the entry, on the entry heading (north)
    assert launch_point_m(v) == pytest.approx((100.0, -400.0), abs=1e-6)


@pytest.mark.sim
def test_ground_launched_fixed_wing_exports_takeoff_first_and_is_over_its_entry_on_time(tmp_path: Path, capsys):
    folder = make_plan_folder(_wing_scenario(tmp_path, entry_t_s=60), tmp_path / "plan")
    plan = json.loads((folder / "a.plan").read_text())
    items = plan["mission"]["items"]
    # ArduPilot: seq 0 (home, plannedHomePosition) is the launch point; the mission begins with NAV_TAKEOFF
    assert items[0]["command"] == MAV_CMD_NAV_TAKEOFF and items[0]["params"][0] == 15.0
    assert items[0]["params"][6] == 100  # climb to the mission altitude
    assert items[1]["command"] == MAV_CMD_NAV_WAYPOINT
    s = load_scenario(folder / "scenario.toml")
    home = plan["mission"]["plannedHomePosition"]
    assert s.problem.frame.point_to_local(home[0], home[1]) == pytest.approx((100.0, -400.0), abs=0.5)
    summary = json.loads((folder / "summary.json").read_text())
    row = next(r for r in summary["vehicles"] if r["vehicle"] == "a")
    assert row["launch"] == "ground" and row["launch_t_s"] == pytest.approx(40.0)

    assert main(["simulate", str(folder), "--no-mcap", "--json"]) in (0, 1)
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    a = next(v for v in doc["vehicles"] if v["vehicle"] == "a")
    t, x, y = (np.array(a["track"][k]) for k in ("t_s", "x_m", "y_m"))
    assert t[0] == pytest.approx(40.0, abs=1.0)  # started its take-off at the launch time
    # from the launch point: the first report comes at most one telemetry period after the start, so it is at
    # most what the vehicle rolls in the time since the launch (cruise speed bounds it) from the launch point
    speed_m_s = s.problem.vehicle("a").speed_m_s
    assert math.hypot(x[0] - 100.0, y[0] + 400.0) <= 1.0 + speed_m_s * max(t[0] - 40.0, 0.0)
    assert t[0] - 40.0 <= 0.5  # ...and that period is short (the replay samples positions at 5 Hz or faster)
    d = np.hypot(x - 100.0, y - 0.0)
    k = int(np.argmin(d))
    assert d[k] < 10.0 and t[k] == pytest.approx(60.0, abs=3.0)  # over its entry at the entry time
