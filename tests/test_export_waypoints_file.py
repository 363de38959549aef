"""Mission Planner .waypoints export, proven with MAVSDK's importer and pymavlink's mavwp.MAVWPLoader."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink import mavwp

from tests.mavsdk_ground import from_mavsdk, mavsdk_ground_station, same_content
from tests.mission_fixtures import mixed_scenario, synthetic_plan
from tic3_mav.errors import ExportError
from tic3_mav.export.bundle import prepare_export
from tic3_mav.export.waypoints_file import read_waypoints, read_waypoints_text, waypoints_text, write_waypoints
from tic3_mav.mission import MissionItem, deg_to_e7


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    s = mixed_scenario(tmp_path_factory.mktemp("wp"))
    plan = synthetic_plan(s.problem)
    return {fw: prepare_export(s.problem, plan, firmware=fw) for fw in ("ardupilot", "px4")}


@pytest.fixture(scope="module")
def ardupilot_gcs():
    with mavsdk_ground_station(autopilot=3) as gs:
        yield gs


def _body(mission) -> list[MissionItem]:
    """The mission's items after line 0 of the file (ArduPilot: without home; PX4: all)."""
    return list(mission.items[1:]) if mission.firmware == "ardupilot" else list(mission.items)


def test_file_format_is_strict_wpl_110(exports):
    for fw in ("ardupilot", "px4"):
        for ve in exports[fw].vehicles:
            text = waypoints_text(ve.mission)
            assert "\r" not in text and text.endswith("\n")
            lines = text.split("\n")[:-1]
            assert lines[0] == "QGC WPL 110"
            for k, ln in enumerate(lines[1:]):
                cols = ln.split("\t")
                assert len(cols) == 12
                assert int(cols[0]) == k
                for c in (cols[0], cols[1], cols[2], cols[3], cols[11]):
                    assert c.isdigit(), (ln, c)  # integer columns are integers, never "1.0"
            home = lines[1].split("\t")
            assert home[2] == "0" and home[3] == "16"  # frame GLOBAL, NAV_WAYPOINT, AMSL altitude
            assert float(home[10]) == pytest.approx(420.0)
            assert len(lines) - 2 == len(_body(ve.mission))


def test_mavwp_loader_reads_every_item(exports, tmp_path: Path):
    for fw in ("ardupilot", "px4"):
        for ve in exports[fw].vehicles:
            m = ve.mission
            f = write_waypoints(tmp_path / f"{fw}-{m.vehicle}.waypoints", m)
            loader = mavwp.MAVWPLoader()
            n = loader.load(str(f))
            body = _body(m)
            assert n == len(body) + 1
            for k, ours in enumerate(body, start=1):
                w = loader.wp(k)
                assert (w.seq, w.frame, w.command, w.autocontinue) == (k, ours.frame, ours.command, ours.autocontinue)
                for a, b in zip((w.param1, w.param2, w.param3, w.param4), ours.params, strict=True):
                    assert (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, abs_tol=1e-6)
                assert deg_to_e7(w.x) == ours.x and deg_to_e7(w.y) == ours.y  # 1e-7 degrees
                assert math.isclose(w.z, ours.z, abs_tol=1e-4)


def test_mavsdk_mission_planner_import(exports, ardupilot_gcs, tmp_path: Path):
    for ve in exports["ardupilot"].vehicles:
        m = ve.mission
        f = write_waypoints(tmp_path / f"{m.vehicle}.waypoints", m)
        data = ardupilot_gcs.mission_raw.import_mission_planner_mission(str(f))
        got = [from_mavsdk(i) for i in data.mission_items]
        # MAVSDK does not take line 0 as home: on ArduPilot it prepends another home, then all lines follow.
        assert len(got) == len(m.items) + 1
        assert got[0].command == 16 and (got[0].x, got[0].y) == (m.items[0].x, m.items[0].y)
        for a, b in zip(got[1:], m.items, strict=True):
            assert same_content(a, b) is None, (m.vehicle, b.seq, same_content(a, b))


def test_round_trip_is_exact(exports, tmp_path: Path):
    for fw in ("ardupilot", "px4"):
        for ve in exports[fw].vehicles:
            m = ve.mission
            back = read_waypoints(write_waypoints(tmp_path / f"{m.vehicle}.waypoints", m), firmware=fw)
            assert len(back.items) == len(m.items)
            for a, b in zip(back.items, m.items, strict=True):
                assert a.same_as(b), (fw, m.vehicle, a.first_difference(b))
            assert sum(i.current for i in back.items) == 1


@pytest.mark.parametrize("text, msg", [
    ("QGC WPL 110\r\n0\t1\t0\t16\t0\t0\t0\t0\t47\t8\t400\t1\r\n", "CRLF"),
    ("QGC WPL 120\n", "line 1"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47\t8\t400\n", "12 TAB"),
    ("QGC WPL 110\n0\t1.0\t0\t16\t0\t0\t0\t0\t47\t8\t400\t1\n", "line 2"),
    ("QGC WPL 110\n1\t1\t0\t16\t0\t0\t0\t0\t47\t8\t400\t1\n", "index 1"),
])
def test_reader_names_the_line(text, msg):
    with pytest.raises(ExportError, match=msg):
        read_waypoints_text(text, vehicle="v", source="f.waypoints")
