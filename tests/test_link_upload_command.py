"""``tic3 upload`` end to end: the paper scenario's plan folder onto four sim mock vehicles in one command."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from sim.autopilot import AutopilotOptions
from sim.vehicle import VehicleSpec
from tests.conftest import sim_fleet as fleet_of
from tests.conftest import sim_spec
from tests.link_double import write_paper_folder
from tic3_mav.cli import main
from tic3_mav.mission import Mission

pytestmark = [pytest.mark.sim, pytest.mark.usefixtures("quiet_mavsdk")]


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    """A plan folder for the paper scenario (4 vehicles, area fence + no-fly exclusion), written by the
    missions helper's exporter from a quick synthetic plan (the real planners take minutes here)."""
    return write_paper_folder(tmp_path_factory.mktemp("paper"))


@pytest.fixture(scope="module")
def paper_missions(paper_dir) -> list[Mission]:
    from tic3_mav.export.folder import load_missions
    return load_missions(paper_dir)


def spec(m: Mission, *, sysid: int | None = None) -> VehicleSpec:
    return sim_spec(m, sysid=sysid, turn_radius_m=500.0, altitude_m=None)


def run_cli(argv, monkeypatch, *, stdin: str | None = None):
    out, err = io.StringIO(), io.StringIO()
    if stdin is not None:
        monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def connects(fleet, names=None):
    args = []
    for name, url in fleet.urls().items():
        if names is None or name in names:
            args += ["--connect", f"{name}={url}"]
    return args


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
def test_fleet_upload_of_the_paper_plan_to_four_mock_vehicles(paper_dir, paper_missions, monkeypatch, via):
    assert len(paper_missions) == 4
    with fleet_of([spec(m) for m in paper_missions]) as f:
        code, out, err = run_cli(["upload", str(paper_dir), *connects(f), "--via", via], monkeypatch)
        assert code == 0, err
        lines = out.splitlines()
        assert lines[0].split() == ["vehicle", "endpoint", "items", "fence", "verified", "time"]
        for m in paper_missions:
            row = next(ln for ln in lines if ln.startswith(m.vehicle + " "))
            cols = row.split()
            assert cols[2] == str(len(m.items)) and cols[3] == str(len(m.fence_items())) and cols[4] == "yes"
            held = f.call(lambda m=m: f.autopilot(m.vehicle).mission_items)
            assert len(held) == len(m.items)
            for want, got in zip(m.items[1:], held[1:], strict=True):  # ArduPilot: seq 0 is the vehicle's home
                assert want.first_difference(got, ignore_current=True) is None
        assert "note: seq 0 (home) not compared" in out
        # the four uploads run side by side: the whole (the command's last line) takes less than the vehicles'
        # own times (its "time" column) added up; a ratio of the command's figures, not a number of seconds
        # (loading the plan folder before the uploads start is in neither)
        per_vehicle = [float(ln.split()[-2]) for ln in lines[1:] if ln.split()[:1] and
                       ln.split()[0] in {m.vehicle for m in paper_missions}]
        fleet_line = lines[-1].split()
        assert fleet_line[:2] == ["fleet:", "4"] and fleet_line[-1] == "s", lines[-1]
        wall = float(fleet_line[-2])
        assert len(per_vehicle) == 4 and max(per_vehicle) <= wall + 0.01 < 0.9 * sum(per_vehicle), \
            (wall, per_vehicle)
        assert "mission" in err and "items sent" in err  # progress lines per vehicle (stderr)


def test_fleet_upload_json_and_one_vehicle_failing(paper_dir, paper_missions, monkeypatch):
    opts = [AutopilotOptions(silent=(m.vehicle == "usv")) for m in paper_missions]
    with fleet_of([spec(m) for m in paper_missions], opts) as f:
        code, out, err = run_cli(["upload", str(paper_dir), *connects(f), "--via", "pymavlink", "--json",
                                  "--timeout", "1.5"], monkeypatch)
        assert code == 1
        doc = json.loads(out)
        assert doc["ok"] is False
        rows = {r["vehicle"]: r for r in doc["vehicles"]}
        assert rows["usv"]["error"].endswith("no autopilot heartbeat within 1.5 s; heard nothing")
        assert all(rows[n]["verified"] is True and rows[n]["error"] is None for n in ("uav1", "uav2", "tactical"))
        assert "tic3 upload: usv: tcpout://127.0.0.1:" in err


def test_single_file_upload_takes_sysid_from_scenario_and_sysid_override(paper_dir, paper_missions, monkeypatch):
    m = next(x for x in paper_missions if x.vehicle == "uav2")
    with fleet_of([spec(m, sysid=7)]) as f:
        url = f.urls()["uav2"]
        code, out, err = run_cli(["upload", str(paper_dir / "uav2.plan"), "--connect", url, "-q"], monkeypatch)
        assert code == 1 and out == ""
        assert "system id 7, but the plan names sysid 2" in err and "--sysid 7" in err
        code, out, err = run_cli(["upload", str(paper_dir / "uav2.plan"), "--connect", url, "--sysid", "7"],
                                 monkeypatch)
        assert code == 0, err
        assert "uav2" in out and " yes " in out


def test_start_needs_confirmation_and_refuses_without_a_terminal(paper_dir, paper_missions, monkeypatch):
    m = paper_missions[0]
    with fleet_of([spec(m)]) as f:
        code, _out, err = run_cli(["upload", str(paper_dir), *connects(f), "--start"], monkeypatch, stdin="yes\n")
        assert code == 1
        assert "stdin is not a terminal; nothing was uploaded. Pass --yes" in err
        assert f.call(lambda: f.autopilot(m.vehicle).mission_items) == ()


def test_start_with_yes_arms_and_starts_after_verification(paper_dir, paper_missions, monkeypatch):
    m = paper_missions[0]
    with fleet_of([spec(m)]) as f:
        code, out, err = run_cli(["upload", str(paper_dir), *connects(f), "--start", "--yes", "--via", "pymavlink"],
                                 monkeypatch)
        assert code == 0, err
        assert out.splitlines()[0].split()[-1] == "started" and out.splitlines()[1].split()[-1] == "yes"
        assert f.wait_until(lambda fl: fl.autopilot(m.vehicle).mission_started, timeout_s=3.0)


def test_usage_errors_are_clear(paper_dir, monkeypatch, tmp_path):
    code, _, err = run_cli(["upload", str(paper_dir)], monkeypatch)
    assert code == 2 and "no --connect given" in err and "uav1" in err
    code, _, err = run_cli(["upload", str(paper_dir), "--connect", "udpin://127.0.0.1:14550"], monkeypatch)
    assert code == 2 and "name the vehicle (VEHICLE=URL)" in err
    code, _, err = run_cli(["upload", str(paper_dir), "--connect", "plane9=udpin://127.0.0.1:14550"], monkeypatch)
    assert code == 2 and "no mission for vehicle 'plane9'" in err
    code, _, err = run_cli(["upload", str(paper_dir), "--connect", "uav1=udpin://127.0.0.1:1", "--sysid", "3"],
                           monkeypatch)
    assert code == 2 and "--sysid is for a single-file upload" in err
    code, _, err = run_cli(["upload", str(paper_dir), "--connect", "uav1=bogus://x"], monkeypatch)
    assert code == 2 and "unknown scheme 'bogus'" in err
    key = tmp_path / "k.bin"
    key.write_bytes(bytes(32))
    code, _, err = run_cli(["upload", str(paper_dir / "uav1.plan"), "--connect", "udpin://127.0.0.1:1",
                            "--signing-key", str(key)], monkeypatch)
    assert code == 2 and "MAVSDK 4.x does not implement MAVLink 2 message signing" in err
    code, _, err = run_cli(["upload", str(tmp_path / "nope"), "--connect", "udpin://127.0.0.1:1"], monkeypatch)
    assert code == 2 and "no such file or folder" in err
    assert "Traceback" not in err
    # bad input is exit 2 (link failures are 1): bad URLs, a missing key file, missing plan file / folder
    cases = [
        (["upload", str(paper_dir / "uav1.plan"), "--connect", "foo://x"], "unknown scheme 'foo'"),
        (["upload", str(paper_dir / "uav1.plan"), "--connect", "tcpout://127.0.0.1"], "HOST:PORT"),
        (["upload", str(paper_dir / "uav1.plan"), "--connect", "udpin://127.0.0.1:1", "--via", "pymavlink",
          "--signing-key", "/nope"], "signing key file /nope"),
        (["upload", str(tmp_path / "gone.plan"), "--connect", "udpin://127.0.0.1:1"], "no such file or folder"),
        (["upload", str(paper_dir / "uav1.plan")], "no --connect given"),
    ]
    empty = tmp_path / "empty"
    empty.mkdir()
    cases.append((["upload", str(empty), "--connect", "a=udpin://127.0.0.1:1"], str(empty)))
    for argv, text in cases:
        code, _, err = run_cli(argv, monkeypatch)
        assert code == 2 and text in err and "Traceback" not in err, (argv, code, err)





@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_a_mission_for_other_firmware_is_refused_from_the_heartbeat(paper_dir, paper_missions, monkeypatch, via):
    """An ArduPilot-exported mission and a vehicle whose HEARTBEAT says PX4 (autopilot 12): refused before
    anything is sent, saying how to re-export, exit 2; --force uploads it anyway."""
    from dataclasses import replace as dc_replace

    m = next(x for x in paper_missions if x.vehicle == "uav1")
    assert m.firmware == "ardupilot"
    with fleet_of([dc_replace(spec(m), firmware="px4")]) as f:
        code, _out, err = run_cli(["upload", str(paper_dir / "uav1.plan"), *connects(f), "--via", via,
                                   "-q"], monkeypatch)
        assert code == 2, err
        assert "the vehicle runs PX4 (HEARTBEAT autopilot 12)" in err and "exported for ArduPilot" in err
        assert "tic3 export DIR --format plan --firmware px4" in err and "--force" in err
        assert f.call(lambda: f.autopilot("uav1").mission_items) == ()  # nothing was sent
        code, _out, err = run_cli(["upload", str(paper_dir / "uav1.plan"), *connects(f), "--via", via,
                                   "-q", "--force", "--no-verify"], monkeypatch)
        assert code == 0, err
        assert len(f.call(lambda: f.autopilot("uav1").mission_items)) == len(m.items)


def test_firmware_mismatch_the_other_way_round(paper_missions):
    from dataclasses import replace as dc_replace

    from tic3_mav.link.transfer import firmware_mismatch

    px4 = dc_replace(paper_missions[0], firmware="px4")
    msg = firmware_mismatch(px4, 3)
    assert msg is not None and "runs ArduPilot (HEARTBEAT autopilot 3)" in msg and "--firmware ardupilot" in msg
    assert firmware_mismatch(px4, 12) is None and firmware_mismatch(px4, None) is None
    assert firmware_mismatch(px4, 8) is None  # an autopilot tic3 does not export for: not judged


def test_fleet_sysid_mismatch_suggests_the_scenario_or_a_lone_upload(paper_dir, paper_missions, monkeypatch):
    """--sysid is refused for folders, so the folder upload's hint is the scenario's sysid or the lone .plan."""
    m = next(x for x in paper_missions if x.vehicle == "uav2")
    with fleet_of([spec(m, sysid=7)]) as f:
        url = f.urls()["uav2"]
        code, _out, err = run_cli(["upload", str(paper_dir), "--connect", f"uav2={url}", "--via", "pymavlink",
                                   "-q", "--timeout", "3"], monkeypatch)
        assert code == 1
        assert "has system id 7, but the scenario gives uav2 sysid 2" in err
        assert "set sysid = 7 for vehicle 'uav2' in the scenario" in err
        assert f"tic3 upload {paper_dir / 'uav2.plan'} --connect tcpout://{url.removeprefix('tcp:')} --sysid 7" in err
        assert "pass --sysid" not in err

@pytest.mark.slow
def test_fleet_upload_of_a_lawnmower_plan_of_the_paper_scenario(tmp_path, monkeypatch):
    """The real baseline planner's plan of the paper scenario, exported and uploaded in one command."""
    from tic3_mav.export.folder import load_missions
    d = write_paper_folder(tmp_path / "paper", planner="lawnmower")
    missions = load_missions(d)
    with fleet_of([spec(m) for m in missions]) as f:
        code, out, err = run_cli(["upload", str(d), *connects(f), "--json"], monkeypatch)
        assert code == 0, err
        doc = json.loads(out)
        assert [r["vehicle"] for r in doc["vehicles"]] == [m.vehicle for m in missions]
        assert all(r["verified"] is True for r in doc["vehicles"])
        for m in missions:
            assert len(f.call(lambda m=m: f.autopilot(m.vehicle).mission_items)) == len(m.items)


def test_lone_plan_file_expects_sysid_1(paper_dir, paper_missions, monkeypatch, tmp_path):
    import shutil
    lone = tmp_path / "copy_of_usv.plan"
    shutil.copy(paper_dir / "usv.plan", lone)
    m = next(x for x in paper_missions if x.vehicle == "usv")
    with fleet_of([spec(m, sysid=1)]) as f:
        code, out, err = run_cli(["upload", str(lone), "--connect", f.urls()["usv"], "--via", "pymavlink"],
                                 monkeypatch)
        assert code == 0, err
        assert out.splitlines()[1].split()[0] == "copy_of_usv"
        assert len(f.call(lambda: f.autopilot("usv").mission_items)) == len(m.items)


def test_verify_only_compares_without_uploading(paper_dir, paper_missions, monkeypatch):
    m = paper_missions[0]
    with fleet_of([spec(m)]) as f:
        args = ["upload", str(paper_dir), *connects(f), "--verify-only", "--via", "pymavlink"]
        code, out, err = run_cli(args, monkeypatch)
        assert code == 1 and "differ from the plan: mission: the vehicle holds 0 items" in err
        assert run_cli(["upload", str(paper_dir), *connects(f)], monkeypatch)[0] == 0
        code, out, err = run_cli(args, monkeypatch)
        assert code == 0, err
        assert out.splitlines()[1].split()[4] == "yes"


def test_mavsdk_upload_to_a_closed_tcp_port_says_connection_refused(paper_dir, monkeypatch):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    code, _out, err = run_cli(["upload", str(paper_dir / "uav1.plan"), "--connect", f"tcpout://127.0.0.1:{port}",
                               "--via", "mavsdk", "--timeout", "1", "-q"], monkeypatch)
    assert code == 1
    assert f"connection refused (is the vehicle or simulator listening on 127.0.0.1:{port}?)" in err
    assert "heard nothing" not in err


@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_a_mission_over_the_autopilots_capacity_is_refused_with_no_space_in_one_line(tmp_path, monkeypatch, via):
    """ArduCopter on 16 KiB storage holds 650 items (StorageManager.cpp areas, AP_Mission 15-byte commands);
    MissionItemProtocol::handle_mission_count answers a larger MISSION_COUNT with MISSION_ACK NO_SPACE before
    requesting any item. The mock does the same, and tic3 upload says so in one line naming the count."""
    from sim.testing import sample_mission
    from tic3_mav.export.qgc_plan import write_plan
    from tic3_mav.mission import ARDUPILOT_MAX_ITEMS

    m = sample_mission(kind="multirotor", legs=1000, leg_m=50.0, spacing_m=5.0)
    assert len(m.items) >= 2000 > ARDUPILOT_MAX_ITEMS["multirotor"] == 650
    write_plan(tmp_path / "uav1.plan", m)
    with fleet_of([spec(m)]) as f:
        code, _out, err = run_cli(["upload", str(tmp_path / "uav1.plan"), *connects(f), "--via", via, "-q",
                                   "--timeout", "5"], monkeypatch)
        assert code == 1
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1, err
        assert "NO_SPACE" in lines[0] and f"{len(m.items)} items" in lines[0] and "max_items" in lines[0], lines[0]
        assert f.call(lambda: f.autopilot("uav1").mission_items) == ()  # nothing stored
