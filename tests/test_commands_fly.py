"""``tic3 fly`` driving ``tic3 simulate --serve`` (a separate process, real sockets): it uploads and starts the
missions, re-plans in flight when a no-fly zone appears in the watched file, and afterwards MAVSDK's MissionRaw
download from the vehicle returns the new mission while the vehicle is still in AUTO."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tic3_mav.cli import main

pytestmark = pytest.mark.sim
REPO = Path(__file__).resolve().parent.parent


def _serve(folder: Path, speedup: float) -> tuple[subprocess.Popen, dict[str, str]]:
    proc = subprocess.Popen([sys.executable, "-m", "tic3_mav.cli", "simulate", str(folder), "--serve", "--base-port",
                             "0", "--speedup", str(speedup), "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=REPO)
    text = ""
    end = time.monotonic() + 30
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        text += line
        if line.startswith("}"):
            break
    rows = json.loads(text)["serving"]
    return proc, {r["vehicle"]: r["connect"].split("=", 1)[1] for r in rows}


def test_bad_fly_options_exit_2(mini_plan: Path, capsys) -> None:
    for args, msg in ((["--connect", "zz=tcpout://127.0.0.1:1"], "VEHICLE one of"),
                      (["--connect", "a=udpin://0.0.0.0:14550"], "not built yet"),
                      (["--connect", "a=tcpout://127.0.0.1:1"], "no --connect for b"),
                      (["--no-fly-watch", "nope.geojson", "--connect", "a=tcpout://127.0.0.1:1", "--connect",
                        "b=tcpout://127.0.0.1:2"], "no such file")):
        rc = main(["fly", str(mini_plan), *args])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err and "Traceback" not in err, err


@pytest.mark.slow
def test_fly_replans_in_flight_and_mavsdk_downloads_the_new_mission_in_auto(mini_plan: Path, tmp_path: Path,
                                                                           capsys) -> None:
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw
    from pymavlink import mavutil

    from tic3_mav.export.folder import read_plan_folder

    scenario, _ = read_plan_folder(mini_plan)
    ring = [scenario.frame.point_to_wgs84(x, y) for x, y in [(0, 300), (1400, 300), (1400, 700), (0, 700)]]
    zone = tmp_path / "zones.geojson"
    zone.write_text(json.dumps({"type": "Feature", "properties": {"name": "storm"}, "geometry": {
        "type": "Polygon", "coordinates": [[[lon, lat] for lat, lon in [*ring, ring[0]]]]}}))
    # --speedup 2, not more: the mock fleet flies on while tic3 fly re-plans (real time), so every wall second of
    # the re-plan is `speedup` mission seconds. At --speedup 10 and load ~12 the first re-plan took 6.6 s wall
    # against the 3.6 s its take-over point was predicted for: vehicle 'a' was 600 m further along its old path
    # when the new mission came, the controller rightly refused it ("predicted +78 s at its exit"), and after a
    # few such tries the 600 s mission had no time left ("cannot reach its exit by t = 600 s")
    proc, urls = _serve(mini_plan, 2.0)
    try:
        # load-robust: a fixed amount of planning work, and budget and timeouts as hang guards (a re-plan stopped
        # by its budget, or a late upload, would keep the missions and fail the assertions below)
        rc = main(["fly", str(mini_plan), "--connect", f"a={urls['a']}", "--connect", f"b={urls['b']}", "--replan",
                   "--no-fly-watch", str(zone), "--control-period", "5", "--replan-work", "0.3", "--replan-budget",
                   "120", "--timeout", "60", "--duration", "40", "--json"])
        capsys.readouterr()
        doc = json.loads((mini_plan / "flight.json").read_text())
        sent = [r for r in doc["replans"] if r["sent"]]
        assert sent, [(r['triggers'], r['kept']) for r in doc['replans']]
        assert sent[0]["triggers"][0].startswith("no_fly: zones ") and " across a" in sent[0]["triggers"][0]
        assert all(r["within_budget"] and r["planner_budget"] == {"mode": "work", "sizing_s": 0.3} for r in sent)
        up = next((u for n, u in sent[-1]["uploads"].items() if n == "a" and u["ok"]), None)
        assert up is not None and up["verified"], sent[-1]["uploads"]
        assert rc in (0, 1)
        # MAVSDK (a ground station no one here wrote) downloads what the vehicle now holds
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            m.add_any_connection(urls["a"])
            system = m.first_autopilot(10.0)
            assert system is not None
            got = MissionRaw(system).download_mission()
            assert [[r.seq, r.command, r.x, r.y] for r in got][1:] == up["mission"][1:]
        finally:
            m.destroy()
        c = mavutil.mavlink_connection(urls["a"].replace("tcpout://", "tcp:"), source_system=250)
        try:
            hb = c.wait_heartbeat(timeout=5)
            assert hb is not None and hb.custom_mode == 10 and hb.base_mode & 4, hb  # ArduPlane AUTO
        finally:
            c.close()
        assert mavsdk is not None
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
