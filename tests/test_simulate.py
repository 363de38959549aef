"""``tic3 simulate``: a plan folder flown on the mock fleet over real MAVLink, measured, written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.conftest import CTRL_C_ABLE, MINIMAL_SCENARIO, make_plan_folder
from tic3_mav.cli import main

pytestmark = pytest.mark.sim
REPO = Path(__file__).resolve().parent.parent


def test_simulate_writes_replay_json_that_matches_the_plan(mini_plan: Path, capsys) -> None:
    rc = main(["simulate", str(mini_plan), "--json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    brief = json.loads(out)
    assert brief["all_complete"] is True
    doc = json.loads((mini_plan / "replay.json").read_text())
    summary = json.loads((mini_plan / "summary.json").read_text())
    flown = doc["fleet"]["coverage_fraction"]
    assert abs(flown - summary["coverage"]["waypoints"]) <= 0.02
    assert doc["difference"]["coverage_points_vs_waypoints"] == pytest.approx(
        100 * (flown - summary["coverage"]["waypoints"]))
    for v in doc["vehicles"]:
        assert v["completed"] and v["within_exit_tolerance"], v["vehicle"]
        assert v["no_fly_intrusion_m"] == 0.0
        assert len(v["track"]["t_s"]) > 10 and v["track"]["t_s"][0] < 2.0
        assert v["upload"]["verified"] is True
    # replay.mcap read back with the mcap library: flown positions of every vehicle and the upload traffic
    from mcap.reader import make_reader

    with open(mini_plan / "replay.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        n = sum(1 for _ in reader.iter_messages(topics=["/vehicles/a/position"]))
    assert n > 100
    assert {"/vehicles/b/position", "/mavlink/a/MISSION_ITEM_INT", "/mavlink/b/MISSION_ITEM_REACHED"} <= topics
    # the report helper's reader takes the flown tracks back
    from tic3_mav.export.folder import read_plan_folder
    from tic3_mav.report.flown import flown_tracks

    scenario, _ = read_plan_folder(mini_plan)
    tracks = flown_tracks(doc, scenario.problem)
    assert {t.vehicle for t in tracks} == {v["vehicle"] for v in doc["vehicles"]}


def test_simulate_refuses_a_missing_folder_without_a_traceback(tmp_path: Path, capsys) -> None:
    rc = main(["simulate", str(tmp_path / "nope")])
    err = capsys.readouterr().err
    assert rc != 0 and "no such plan folder" in err and "Traceback" not in err


def test_simulate_serve_preloads_and_stops_on_ctrl_c(mini_plan: Path) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, *CTRL_C_ABLE, "tic3_mav.cli", "simulate", str(mini_plan), "--serve",
                             "--preload", "--base-port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=REPO)
    try:
        lines = []
        end = time.monotonic() + 30
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("serving"):
                break
        assert lines and lines[-1].startswith("serving"), (lines, proc.stderr.read() if proc.poll() else "")
        first = lines[0].split()
        assert first[0] == "a" and first[1:3] == ["sysid", "1"] and first[3].startswith("tcp:127.0.0.1:")
        assert lines[0].rstrip().endswith(f"--connect a=tcpout://{first[3].removeprefix('tcp:')}")
        assert any(line.startswith(f"upload with: tic3 upload {mini_plan} --connect a=") for line in lines)
        c = mavutil.mavlink_connection(first[3], source_system=255, autoreconnect=False)
        try:
            assert c.wait_heartbeat(timeout=5).get_srcSystem() == 1
            c.mav.mission_request_list_send(1, 1, 0)
            cnt = c.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
            assert cnt is not None and cnt.count > 3  # --preload uploaded the mission
        finally:
            c.close()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=180)  # a guard against a hang, not a measurement (a loaded machine took > 15 s)
        assert rc == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


@pytest.mark.slow
@pytest.mark.timeout(1500)  # planning + a 600 s flight budget on a loaded machine; idle: about 1 min
def test_simulate_the_paper_plan_within_its_wall_budget(tmp_path: Path, capsys) -> None:
    """The issue's acceptance run: ``tic3 plan`` on the paper scenario, then ``tic3 simulate`` on its folder
    within the wall budget it is given (MCAP included; the budget is the code's own ``--wall-limit``, which
    stops the flight and leaves vehicles incomplete when it runs out, so no fixed number of seconds is
    asserted here: how fast it runs is a benchmark, docs/simulate.md), flown coverage within 2 points of the
    waypoint-path coverage, every vehicle ends within α_d of its exit."""
    folder = tmp_path / "paper"
    assert main(["plan", str(REPO / "missions" / "tic3_paper.toml"), "--out", str(folder), "--quiet",
                 "--work", "15"]) == 0  # the plan is not what is measured here (a work budget: any load)
    capsys.readouterr()
    rc = main(["simulate", str(folder), "--quiet", "--wall-limit", "600"])
    doc = json.loads((folder / "replay.json").read_text())
    summary = json.loads((folder / "summary.json").read_text())
    assert rc == 0 and doc["all_complete"], f"not complete within the 600 s wall budget (wall {doc['wall_s']:.0f} s)"
    assert abs(doc["fleet"]["coverage_fraction"] - summary["coverage"]["waypoints"]) <= 0.02
    from tic3_mav.scenario import load_scenario

    problem = load_scenario(folder / "scenario.toml").problem
    for v in doc["vehicles"]:
        assert v["exit_error_m"] <= problem.vehicle(v["vehicle"]).exit.distance_tolerance_m, v["vehicle"]


def test_simulate_with_a_speedup_takes_about_sim_time_over_n(mini_plan: Path, capsys) -> None:
    rc = main(["simulate", str(mini_plan), "--speedup", "900", "--no-mcap", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["all_complete"] and doc["speedup"] == 900
    flight_wall = doc["wall_s"] - doc["upload_wall_s"]
    assert flight_wall >= 0.9 * doc["sim_s"] / 900


def test_progress_bar_line(capsys) -> None:
    from tic3_mav.commands.simulate import _Bar

    bar = _Bar(True)
    bar(600.0, 1200.0, {"a": (3, 10, False), "b": (9, 9, True)})
    bar.end()
    err = capsys.readouterr().err
    assert "[##########----------]" in err and "a 3/10" in err and "b done" in err and err.endswith("\n")


def test_a_vehicle_entering_later_starts_at_its_entry_time(tmp_path: Path, capsys) -> None:
    old = 'entry = { xy = [1900, 0], heading_deg = 0, t_s = 0 }'
    assert old in MINIMAL_SCENARIO
    (tmp_path / "late.toml").write_text(MINIMAL_SCENARIO.replace(old, old.replace("t_s = 0", "t_s = 240")))
    folder = make_plan_folder(tmp_path / "late.toml", tmp_path / "plan")
    assert main(["simulate", str(folder), "--no-mcap", "--json"]) == 0
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    late = next(v for v in doc["vehicles"] if v["vehicle"] == "b")
    early = next(v for v in doc["vehicles"] if v["vehicle"] == "a")
    assert late["track"]["t_s"][0] == pytest.approx(240.0, abs=1.0)
    assert early["track"]["t_s"][0] < 1.0
    assert late["within_exit_tolerance"] and early["within_exit_tolerance"]


@pytest.mark.slow
def test_simulate_over_a_lossy_link_still_uploads_verifies_and_flies(mini_plan: Path, capsys) -> None:
    """20 % of the packets lost both ways on every link: tic3_mav.link still uploads and verifies, the
    recorder still sees every mission to its end."""
    rc = main(["simulate", str(mini_plan), "--packet-loss", "0.2", "--seed", "5", "--no-mcap", "--json"])
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert rc == 0 and doc["all_complete"], (doc.get("problems"), err[-3000:])
    full = json.loads((mini_plan / "replay.json").read_text())
    assert all(v["upload"]["verified"] for v in full["vehicles"])
    summary = json.loads((mini_plan / "summary.json").read_text())
    assert abs(full["fleet"]["coverage_fraction"] - summary["coverage"]["waypoints"]) <= 0.02


@pytest.mark.parametrize("bad", [["--speedup", "0"], ["--step", "-1"], ["--packet-loss", "1.5"],
                                 ["--serve", "--udp-gcs", "localhost"], ["--preload"]])
def test_bad_options_are_refused_with_a_message(mini_plan: Path, capsys, bad: list[str]) -> None:
    rc = main(["simulate", str(mini_plan), *bad])
    err = capsys.readouterr().err
    assert rc != 0 and err.startswith("tic3 simulate: ") and "Traceback" not in err


def test_px4_plan_folder_from_tic3_plan_flown_through_mavsdk(tmp_path: Path, capsys) -> None:
    (tmp_path / "mini.toml").write_text(MINIMAL_SCENARIO, encoding="utf-8")
    folder = tmp_path / "px4"
    assert main(["plan", str(tmp_path / "mini.toml"), "--out", str(folder), "--method", "lawnmower",
                 "--time-limit", "3", "--firmware", "px4", "--quiet"]) == 0
    assert main(["simulate", str(folder), "--via", "mavsdk", "--no-mcap", "--json"]) == 0
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    assert doc["all_complete"] and doc["via"] == "mavsdk"
    assert all(v["upload"]["verified"] and v["within_exit_tolerance"] for v in doc["vehicles"])


def test_a_failed_flown_constraint_is_printed_and_exits_1(mini_plan: Path, tmp_path: Path, capsys) -> None:
    """The plan folder's scenario now wants b at its exit 30 min later than the plan flies it: the flown exit
    check fails, the flown checks are printed as ``tic3 plan`` prints its own, exit 1, replay.json written."""
    import shutil

    folder = tmp_path / "late_exit"
    shutil.copytree(mini_plan, folder)
    sc = folder / "scenario.toml"
    text = sc.read_text(encoding="utf-8")
    assert "t_min = 30" in text
    sc.write_text(text.replace("t_min = 30", "t_min = 60"), encoding="utf-8")
    rc = main(["simulate", str(folder), "--no-mcap"])
    out = capsys.readouterr().out
    assert rc == 1, out
    assert "constraints (flown tracks):" in out
    assert "FAIL exit" in out and "ok   no_fly" in out
    doc = json.loads((folder / "replay.json").read_text())
    assert doc["all_complete"] is True
    assert {c["name"]: c["ok"] for c in doc["fleet"]["checks"]}["exit"] is False
    assert main(["simulate", str(folder), "--no-mcap", "-q"]) == 1
    assert "flown check failed: exit" in capsys.readouterr().err


def test_report_shows_the_replays_flown_exit_error(mini_plan: Path, tmp_path: Path, capsys) -> None:
    """tic3 report's flown exit error is replay.json's (arrival within α_d), not the track's end."""
    import shutil

    from tic3_mav.commands.report import load_report_input
    from tic3_mav.report.model import summarise

    folder = tmp_path / "rep"
    shutil.copytree(mini_plan, folder)
    main(["simulate", str(folder), "--no-mcap", "-q"])
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    inp, _ = load_report_input(folder)
    rows = {r.vehicle: r for r in summarise(inp, timeline_points=4).rows}
    for v in doc["vehicles"]:
        print(v["vehicle"], v["exit_time_error_s"], v["track"]["t_s"][-1])
        assert rows[v["vehicle"]].flown_exit_time_error_s == pytest.approx(v["exit_time_error_s"])
        assert rows[v["vehicle"]].flown_exit_error_m == pytest.approx(v["exit_error_m"])


def test_serve_prints_the_ready_to_paste_connect_form() -> None:
    from tic3_mav.commands.simulate import connect_arg, serve_lines

    rows = [{"vehicle": "quad1", "sysid": 1, "endpoints": ("tcp:127.0.0.1:5760", "udpout:127.0.0.1:14550"),
             "connect": connect_arg("quad1", ("tcp:127.0.0.1:5760", "udpout:127.0.0.1:14550"))},
            {"vehicle": "quad2", "sysid": 2, "endpoints": ("tcp:127.0.0.1:5770",),
             "connect": connect_arg("quad2", ("tcp:127.0.0.1:5770",))}]
    lines = serve_lines(rows, "out/f")
    assert lines[0].split()[:4] == ["quad1", "sysid", "1", "tcp:127.0.0.1:5760"]
    assert lines[0].endswith("--connect quad1=tcpout://127.0.0.1:5760")
    assert lines[-1] == ("upload with: tic3 upload out/f --connect quad1=tcpout://127.0.0.1:5760 "
                         "--connect quad2=tcpout://127.0.0.1:5770")
    assert connect_arg("x", ("udpout:1.2.3.4:5",)) is None


def test_quiet_run_without_mcap(mini_plan: Path, tmp_path: Path, capsys) -> None:
    """QA: `tic3 simulate DIR --no-mcap -q` died with 'min() arg is an empty sequence' when the last vehicle
    completed inside the recorder's poll (fixed in d4a9f21: the stop test takes min(..., default=0.0))."""
    import shutil

    folder = tmp_path / "q"
    shutil.copytree(mini_plan, folder)
    for _ in range(2):
        rc = main(["simulate", str(folder), "--no-mcap", "-q"])
        out, err = capsys.readouterr()
        assert rc == 0 and out == "" and err == "", err
    assert json.loads((folder / "replay.json").read_text())["all_complete"] is True


def test_the_stop_test_survives_every_vehicle_finishing_in_one_poll() -> None:
    from tic3_mav.fly.replay import unfinished_seen_t_s

    rec = type("R", (), {})
    done, busy = rec(), rec()
    done.complete, done.last_t_s = True, 50.0
    busy.complete, busy.last_t_s = False, 20.0
    assert unfinished_seen_t_s([done, busy]) == 20.0
    assert unfinished_seen_t_s([done, done]) == 0.0  # was: ValueError: min() arg is an empty sequence
