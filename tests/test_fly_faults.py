"""Faults of a simulated flight (tic3_mav.fly.faults): option syntax, checks against the plan folder, and what
each does to an open-loop replay (lost vehicle, speed error, wind, pop-up no-fly zone)."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest

from tic3_mav.cli import main
from tic3_mav.fly import faults as F

pytestmark = pytest.mark.sim


@pytest.mark.parametrize(("parser", "text", "message"), [
    (F.wind_arg, "20", "SPEED@FROM_DEG"), (F.wind_arg, "x@270", "not a number"), (F.wind_arg, "-3@10", "[0, 150]"),
    (F.wind_arg, "10@400", "[0, 360]"), (F.lose_arg, "uav2", "NAME@T"), (F.lose_arg, "uav2@-5", "[0, 2.592e"),
    (F.lose_arg, "uav2@nan", "finite"), (F.speed_arg, "a@0", "[0.2, 3]"), (F.speed_arg, "@1.1", "NAME@FACTOR"),
    (F.no_fly_at_arg, "z.geojson", "FILE.geojson@T"), (F.gust_arg, "-1", "[0, 150]"),
    (F.wind_arg, "1e300@270", "[0, 150]"), (F.gust_arg, "151", "[0, 150]"),
    (F.no_fly_at_arg, "z.geojson@1e9", "[0, 2.592e"),
])
def test_bad_option_values_say_what_is_expected(parser, text: str, message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parser(text)


def test_good_option_values_parse() -> None:
    assert F.wind_arg("20@270") == (20.0, 270.0)
    assert F.lose_arg("uav2@3000") == ("uav2", 3000.0)
    assert F.speed_arg("tactical@1.036") == ("tactical", 1.036)
    assert F.no_fly_at_arg("a@b.geojson@2400") == ("a@b.geojson", 2400.0)


@pytest.mark.parametrize(("args", "message"), [
    (["--lose", "zz@10"], "no vehicle 'zz'"), (["--speed", "a@1.1", "--speed", "a@0.9"], "given twice"),
    (["--no-fly-at", "missing.geojson@10"], "--no-fly-at missing.geojson"), (["--lose", "a"], "NAME@T"),
    (["--lost-after", "0"], "--lost-after"), (["--serve", "--wind", "5@0"], "not to --serve"),
])
def test_bad_fault_options_exit_2_with_a_message_and_no_traceback(mini_plan: Path, capsys, args, message) -> None:
    rc = 0
    try:
        rc = main(["simulate", str(mini_plan), "--no-mcap", *args])
    except SystemExit as e:  # argparse's own errors
        rc = int(e.code or 0)
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err, err


def test_a_lost_vehicle_is_reported_lost_not_as_a_missed_exit(mini_plan: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "p"
    shutil.copytree(mini_plan, folder)
    rc = main(["simulate", str(folder), "--no-mcap", "--json", "--lose", "b@200"])
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    b = next(v for v in doc["vehicles"] if v["vehicle"] == "b")
    assert 190.0 <= b["lost_t_s"] <= 200.0 + 1e-6 and not b["completed"]
    assert b["track"]["t_s"][-1] <= 200.0 + 1e-6
    exit_check = next(c for c in doc["checks"] if c["name"] == "exit")
    assert "b lost at" in exit_check["detail"] and exit_check["ok"], exit_check
    assert doc["faults"]["lost"] == [{"vehicle": "b", "t_s": 200.0}]
    assert doc["all_complete"] is True and rc == 0


def test_a_fast_vehicle_reaches_its_exit_early_open_loop(mini_plan: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "p"
    shutil.copytree(mini_plan, folder)
    main(["simulate", str(folder), "--no-mcap", "--json"])
    base = {v["vehicle"]: v for v in json.loads((folder / "replay.json").read_text())["vehicles"]}
    main(["simulate", str(folder), "--no-mcap", "--json", "--speed", "a@1.3", "--wind", "5@90", "--gust", "1"])
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    fast = {v["vehicle"]: v for v in doc["vehicles"]}
    assert fast["a"]["exit_arrival_t_s"] < base["a"]["exit_arrival_t_s"] - 30.0
    assert fast["b"]["exit_arrival_t_s"] == pytest.approx(base["b"]["exit_arrival_t_s"], abs=1.0)  # a boat
    assert doc["faults"]["wind"]["speed_m_s"] == 5.0 and doc["faults"]["speed_factor"][0]["factor"] == 1.3


def test_a_pop_up_zone_across_the_path_is_an_intrusion_open_loop(mini_plan: Path, tmp_path: Path, capsys) -> None:
    from tic3_mav.export.folder import read_plan_folder

    folder = tmp_path / "p"
    shutil.copytree(mini_plan, folder)
    scenario, _ = read_plan_folder(folder)
    ring = [scenario.frame.point_to_wgs84(x, y) for x, y in [(0, 300), (2000, 300), (2000, 700), (0, 700)]]
    zone = {"type": "Feature", "properties": {"name": "storm"},
            "geometry": {"type": "Polygon", "coordinates": [[[lon, lat] for lat, lon in [*ring, ring[0]]]]}}
    (tmp_path / "storm.geojson").write_text(json.dumps(zone))
    rc = main(["simulate", str(folder), "--no-mcap", "--json", "--no-fly-at", f"{tmp_path / 'storm.geojson'}@60"])
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    check = next(c for c in doc["checks"] if c["name"] == "no_fly_new")
    assert not check["ok"] and check["margin"] < -10.0 and "inside storm after t = 60 s" in check["detail"]
    assert rc == 1 and doc["faults"]["no_fly_at"][0]["t_s"] == 60.0
