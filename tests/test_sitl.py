"""Opt-in checks against the real flight code: tic3 missions on ArduPilot SITL (ArduCopter / ArduPlane 4.5).

Skipped unless ``TIC3_SITL_DIR`` names an ArduPilot source folder whose SITL binaries are already built
(``build/sitl/bin/arducopter``, ``build/sitl/bin/arduplane``; the default parameter files are read from its
``Tools/autotest``). CI has no SITL: these tests never replace the mock autopilot's own tests, they check the
assumptions the mock and the exporter make against the firmware (see docs/sitl.md for what was measured).

Each test starts its own SITL instance in a temporary folder on a free ``-I`` instance (MAVLink on
tcp:127.0.0.1:5760+10·I, the shipped SITL binds all interfaces unless patched: run it on a machine you trust) and
stops it. A monitor link on SERIAL0 watches the vehicle while tic3 talks on SERIAL1 (tcp 5762+10·I).
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import MISSIONS, make_plan_folder

SITL_DIR = os.environ.get("TIC3_SITL_DIR", "")
pytestmark = [
    pytest.mark.sitl,
    pytest.mark.slow,
    pytest.mark.timeout(900),  # SITL boots and flies in simulated time; a loaded machine runs it slower
    pytest.mark.skipif(not SITL_DIR, reason="TIC3_SITL_DIR is not set (opt-in: needs ArduPilot SITL binaries)"),
]

#: vehicle -> (binary, --model, defaults file inside the ArduPilot tree)
_VEHICLES = {
    "copter": ("arducopter", "quad", "Tools/autotest/default_params/copter.parm"),
    "plane": ("arduplane", "plane", "Tools/autotest/models/plane.parm"),
}
_COPTER_AUTO, _PLANE_AUTO = 3, 10  # custom_mode of AUTO
_EKF_POS_HORIZ_ABS = 16  # EKF_STATUS_FLAGS bit: the EKF has an absolute horizontal position


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_instance() -> int:
    for i in range(20, 60):  # well above the instances people start by hand (0, 1, ...)
        if all(_port_free(5760 + 10 * i + k) for k in (0, 2, 3)):
            return i
    pytest.skip("no free SITL instance ports on 127.0.0.1")


class Monitor:
    """A pymavlink link that keeps reading in a thread: the latest message of each type, every STATUSTEXT,
    and the autopilot's clock (SYSTEM_TIME.time_boot_ms, seconds)."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        deadline = time.monotonic() + 60
        while True:
            try:
                self.link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250,
                                                       autoreconnect=False)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        self.last: dict[str, Any] = {}
        self.texts: list[str] = []
        self.boot_s = 0.0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.link.wait_heartbeat(timeout=60)
        self.link.mav.request_data_stream_send(1, 1, 0, 5, 1)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.link.recv_match(blocking=True, timeout=0.2)
            except OSError:
                return
            if m is None or m.get_type() == "BAD_DATA":
                continue
            with self._lock:
                self.last[m.get_type()] = m
                if m.get_type() == "STATUSTEXT":
                    self.texts.append(m.text)
                if hasattr(m, "time_boot_ms"):
                    self.boot_s = max(self.boot_s, m.time_boot_ms / 1000.0)

    def get(self, kind: str) -> Any:
        with self._lock:
            return self.last.get(kind)

    def wait_for(self, predicate: Any, *, sim_s: float, wall_s: float = 600.0) -> bool:
        """Wait until ``predicate(self)`` holds, for at most ``sim_s`` autopilot seconds (and ``wall_s``)."""
        t0, w0 = self.boot_s, time.monotonic()
        while self.boot_s - t0 < sim_s and time.monotonic() - w0 < wall_s:
            if predicate(self):
                return True
            time.sleep(0.05)
        return bool(predicate(self))

    def armed(self) -> bool:
        hb = self.get("HEARTBEAT")
        return bool(hb and hb.base_mode & 128)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.link.close()


@contextlib.contextmanager
def sitl(vehicle: str, home: tuple[float, float, float], workdir: Path, *, params: dict[str, float] | None = None,
         speedup: int = 10) -> Iterator[tuple[Monitor, str]]:
    """Run one SITL instance (wiped eeprom) at ``home`` (lat, lon, alt AMSL); yields (monitor on SERIAL0, the
    tcpout URL of SERIAL1 for tic3) once the EKF has a position and home is set."""
    root = Path(SITL_DIR)
    exe, model, parm = _VEHICLES[vehicle]
    binary = root / "build" / "sitl" / "bin" / exe
    if not binary.is_file():
        pytest.skip(f"{binary} is not built")
    defaults = str(root / parm)
    if params:
        extra = workdir / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in params.items()), encoding="utf-8")
        defaults += f",{extra}"
    inst = _free_instance()
    log = open(workdir / f"{vehicle}-sitl.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen([str(binary), "--model", model, "--speedup", str(speedup), "--defaults", defaults,
                             "--home", f"{home[0]},{home[1]},{home[2]},0", f"-I{inst}", "-w"],
                            cwd=workdir, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    mon = None
    try:
        mon = Monitor(5760 + 10 * inst)
        ok = mon.wait_for(lambda m: m.get("HOME_POSITION") is not None or _ekf_has_position(m), sim_s=120)
        ok = ok and mon.wait_for(_ekf_has_position, sim_s=120)
        assert ok, f"SITL never got a position estimate; see {workdir / (vehicle + '-sitl.log')}"
        mon.wait_for(lambda m: False, sim_s=3)  # let the pre-arm checks see it too
        yield mon, f"tcpout://127.0.0.1:{5762 + 10 * inst}"
    finally:
        if mon is not None:
            mon.close()
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        log.close()
        assert proc.poll() is not None


def _ekf_has_position(m: Monitor) -> bool:
    e = m.get("EKF_STATUS_REPORT")
    return bool(e and e.flags & _EKF_POS_HORIZ_ABS and any("using GPS" in t for t in m.texts))


def _upload(mission: Any, url: str, *, start: bool) -> Any:
    from tic3_mav.link.transfer import upload

    # A default SITL is system 1 whatever the scenario's sysid; fence and rally go up as tic3 sends them.
    return upload(mission, url, via="pymavlink", sysid=1, start=start, timeout_s=30)


# --------------------------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("vehicle,kind", [("copter", "multirotor"), ("plane", "fixed_wing")])
def test_the_firmware_holds_exactly_the_capacity_tic3_assumes(vehicle, kind, tmp_path):
    """MISSION_COUNT at tic3's ArduPilot capacity is taken (the first item is requested); one more is refused
    with MAV_MISSION_NO_SPACE before any item is requested (MissionItemProtocol::handle_mission_count)."""
    from pymavlink import mavutil

    from tic3_mav.mission import mission_capacity

    cap = mission_capacity("ardupilot", kind)
    with sitl(vehicle, (-35.363261, 149.165230, 584.0), tmp_path) as (_mon, url):
        port = int(url.rsplit(":", 1)[1])
        link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=251)
        try:
            link.wait_heartbeat(timeout=30)
            answers = []
            for n in (cap, cap + 1):
                link.mav.mission_count_send(1, 1, n, 0)
                answers.append(link.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                                               blocking=True, timeout=10))
        finally:
            link.close()
    first, second = answers
    assert first is not None and first.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and first.seq == 0
    assert second is not None and second.get_type() == "MISSION_ACK"
    assert second.type == mavutil.mavlink.MAV_MISSION_NO_SPACE


def test_small_field_multirotor_missions_are_accepted_verified_and_fly_on_arducopter(tmp_path):
    """Every multirotor mission of missions/small_field.toml uploads to ArduCopter with tic3's own upload code
    and verifies item by item against the firmware's download; the first one, started with tic3, takes off
    from the ground and works through its items in AUTO."""
    from tic3_mav.export.folder import load_missions

    folder = make_plan_folder(MISSIONS / "small_field.toml", tmp_path / "plan", method="lawnmower",
                              time_limit_s=5.0)
    missions = load_missions(folder)
    assert [m.kind for m in missions] == ["multirotor"] * 3
    first = missions[0]
    with sitl("copter", (first.home_lat_deg, first.home_lon_deg, first.home_alt_amsl_m), tmp_path) as (mon, url):
        for m in missions[1:]:
            res = _upload(m, url, start=False)
            assert res.verified, m.vehicle
        res = _upload(first, url, start=True)
        assert res.verified and res.started
        flying = mon.wait_for(lambda m: m.armed() and m.get("GLOBAL_POSITION_INT") is not None
                              and m.get("GLOBAL_POSITION_INT").relative_alt > 10_000, sim_s=90)
        assert flying, mon.texts[-10:]
        hb = mon.get("HEARTBEAT")
        assert hb.custom_mode == _COPTER_AUTO
        assert mon.wait_for(lambda m: m.get("MISSION_CURRENT") is not None and m.get("MISSION_CURRENT").seq >= 3,
                            sim_s=120), mon.texts[-10:]
        assert not any("Missing Takeoff" in t for t in mon.texts)


def _fixed_wing_scenario(tmp_path: Path, *, launch: str, end_action: str) -> Path:
    """missions/tic3_paper.toml's "tactical" fixed wing scaled to the SITL airframe (22 m/s at 100 m, so its
    exit is given 30 min more), alone."""
    text = (MISSIONS / "tic3_paper.toml").read_text(encoding="utf-8")
    old = ('name = "tactical"\ntype = "fixed_wing"\nspeed_m_s = 55\nturn_radius_km = 0.6\naltitude_m = 1500\n')
    assert old in text, "missions/tic3_paper.toml changed: update this test's edit"
    text = text.replace(old, f'name = "tactical"\ntype = "fixed_wing"\nlaunch = "{launch}"\n'
                             f'end_action = "{end_action}"\nspeed_m_s = 22\nturn_radius_km = 0.6\naltitude_m = 100\n')
    text = text.replace('entry = { xy = [-182, -150], heading_deg = 0, t_min = 0 }',
                        'entry = { xy = [-182, -150], heading_deg = 0, t_min = 2 }')
    text = text.replace('exit = { xy = [-114, 150], t_min = 230 }', 'exit = { xy = [-114, 150], t_min = 260 }')
    p = tmp_path / f"tactical-{launch}-{end_action}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def _fixed_wing_mission(tmp_path: Path, *, launch: str, end_action: str = "rtl") -> Any:
    from tests.mission_fixtures import synthetic_plan
    from tic3_mav.export.folder import load_missions, write_plan_folder
    from tic3_mav.scenario import load_scenario

    s = load_scenario(_fixed_wing_scenario(tmp_path, launch=launch, end_action=end_action))
    s = replace(s, problem=s.problem.with_vehicles(["tactical"]))
    out = tmp_path / f"plan-{launch}-{end_action}"
    write_plan_folder(out, s, synthetic_plan(s.problem), None)
    (m,) = load_missions(out)
    return m


def test_a_ground_launched_fixed_wing_mission_takes_off_on_arduplane(tmp_path):
    """launch = "ground" exports NAV_TAKEOFF first; ArduPlane, armed and started by tic3 on the runway, takes
    off and climbs (ArduPlane/commands_logic.cpp do_takeoff)."""
    m = _fixed_wing_mission(tmp_path, launch="ground")
    nav = [it.command for it in m.items[1:] if it.command < 100]
    assert nav[0] == 22, nav[:3]  # MAV_CMD_NAV_TAKEOFF
    with sitl("plane", (m.home_lat_deg, m.home_lon_deg, m.home_alt_amsl_m), tmp_path) as (mon, url):
        res = _upload(m, url, start=True)
        assert res.verified and res.started
        climbed = mon.wait_for(lambda x: x.get("GLOBAL_POSITION_INT") is not None
                               and x.get("GLOBAL_POSITION_INT").relative_alt > 30_000, sim_s=90)
        assert climbed, mon.texts[-10:]
        assert mon.get("HEARTBEAT").custom_mode == _PLANE_AUTO


def test_an_airborne_fixed_wing_mission_does_not_start_from_the_ground_on_arduplane(tmp_path):
    """The rule the mock copies: without a take-off item ArduPlane on the ground keeps its throttle suppressed
    (ArduPlane/servos.cpp suppress_throttle) — armed, in AUTO, and it does not move."""
    m = _fixed_wing_mission(tmp_path, launch="airborne")
    assert 22 not in [it.command for it in m.items]
    with sitl("plane", (m.home_lat_deg, m.home_lon_deg, m.home_alt_amsl_m), tmp_path) as (mon, url):
        res = _upload(m, url, start=True)
        assert res.verified and res.started
        moved = mon.wait_for(lambda x: x.get("GLOBAL_POSITION_INT") is not None
                             and math.hypot(x.get("GLOBAL_POSITION_INT").vx, x.get("GLOBAL_POSITION_INT").vy) > 200,
                             sim_s=45)
        assert not moved
        assert mon.armed() and mon.get("HEARTBEAT").custom_mode == _PLANE_AUTO
        assert mon.get("GLOBAL_POSITION_INT").relative_alt < 3_000


def test_a_fixed_wing_mission_ending_in_a_loiter_is_accepted_by_arduplane(tmp_path):
    """The fixed-wing default end action (loiter at the exit) must be an item ArduPlane stores: ArduPilot allows
    NaN only in param4 of NAV_WAYPOINT/LAND/TAKEOFF (AP_Mission::sanity_check_params) and answered the NaN param4
    tic3 once exported for NAV_LOITER_UNLIM with MAV_MISSION_INVALID_PARAM4."""
    m = _fixed_wing_mission(tmp_path, launch="airborne", end_action="loiter")
    assert m.items[-1].command == 17  # MAV_CMD_NAV_LOITER_UNLIM
    with sitl("plane", (m.home_lat_deg, m.home_lon_deg, m.home_alt_amsl_m), tmp_path) as (_mon, url):
        assert _upload(m, url, start=False).verified
