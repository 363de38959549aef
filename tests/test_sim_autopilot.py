"""Mock-autopilot behaviours other helpers' tests rely on: identities, modes, streams and faults on purpose."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest
from pymavlink import mavutil

from sim.autopilot import AutopilotOptions
from sim.testing import running_fleet, sample_mission, spec_for
from tests.sim_gcs import Gcs

pytestmark = pytest.mark.sim

KEY = bytes(range(32))


def test_other_sysid_and_px4_identity_and_mode_numbers() -> None:
    m = sample_mission(firmware="px4", kind="multirotor", sysid=7)
    with running_fleet([spec_for(m)], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.hb.get_srcSystem() == 7 and g.hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
            assert g.hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
            assert g.upload(m.items) == 0
            # MAVSDK's PX4 start_mission: DO_SET_MODE(base CUSTOM, main 4 AUTO, sub 4 MISSION)
            assert g.command(176, 1, 4, 4).result == 0
            hb = None
            end = time.monotonic() + 3
            while time.monotonic() < end:
                hb = g.recv(["HEARTBEAT"], 1)
                if hb is not None and hb.custom_mode == (4 << 16) | (4 << 24):
                    break
            assert hb is not None and hb.custom_mode == (4 << 16) | (4 << 24)
            assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert g.command(176, 1, 99, 0).result == mavutil.mavlink.MAV_RESULT_DENIED
        finally:
            g.close()


def test_signing_required_ignores_unsigned_and_answers_signed() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], options=AutopilotOptions(signing_key=KEY), paused=True) as fleet:
        url = fleet.urls()["uav1"]
        plain = Gcs(url)
        try:
            assert plain.hb.get_msgbuf()[2] & 0x01, "the mock's packets must be signed"
            assert plain.command(512, 148, timeout_s=1.0) is None  # unsigned: ignored
        finally:
            plain.close()
        signed = Gcs(url)
        try:
            signed.c.setup_signing(KEY, sign_outgoing=True)
            assert signed.command(512, 148).result == 0
            wrong = Gcs(url)
            try:
                wrong.c.setup_signing(bytes(32), sign_outgoing=True)
                assert wrong.command(512, 148, timeout_s=1.0) is None  # badly signed: ignored
            finally:
                wrong.close()
        finally:
            signed.close()


def test_silent_vehicle_sends_nothing() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], options=AutopilotOptions(silent=True)) as fleet:
        c = mavutil.mavlink_connection(fleet.urls()["uav1"], source_system=255, autoreconnect=False)
        try:
            assert c.wait_heartbeat(timeout=1.5) is None
        finally:
            c.close()


def test_go_silent_at_runtime_and_commands_left_unanswered() -> None:
    m = sample_mission()
    opts = AutopilotOptions(no_ack_commands=frozenset({400}))
    with running_fleet([spec_for(m)], options=opts, paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.command(400, 1, timeout_s=1.0) is None
            assert g.command(512, 148).result == 0
            ap = fleet.autopilot(1)
            fleet.call(lambda: setattr(ap, "silent", True))
            time.sleep(0.1)
            while g.recv(["HEARTBEAT"], 0.05) is not None:
                pass
            assert g.recv(["HEARTBEAT"], 1.5) is None
        finally:
            g.close()


def test_reboot_forgets_the_mission_and_drop_link_closes_clients() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], options=AutopilotOptions(reboot_s=0.3), paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.upload(m.items) == 0 and g.upload(m.fence_items(), 1) == 0
            assert g.command(246, 1).result == 0
            time.sleep(0.5)
            assert g.download(0) == [] and g.download(1) == []
            ap = fleet.autopilot(1)
            fleet.call(ap.drop_link)
            host, port = fleet.urls()["uav1"].split(":")[1:]
            g.c.port.settimeout(2.0)
            data = b"x"
            end = time.monotonic() + 3
            while data and time.monotonic() < end:
                try:
                    data = g.c.port.recv(4096)
                except (TimeoutError, ConnectionResetError, BlockingIOError):
                    data = b""
            assert data == b"", "the TCP link should have been closed by the vehicle"
            g2 = Gcs(f"tcp:{host}:{port}")  # the vehicle still serves new clients
            g2.close()
        finally:
            g.close()


def test_set_message_interval_changes_the_stream_rate() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], speedup=1.0) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.command(511, 33, 1e6 / 10).result == 0
            assert g.command(511, 30, -1).result == 0
            t0 = time.monotonic()
            n_pos = n_att = 0
            while time.monotonic() - t0 < 2.0:
                msg = g.recv(["GLOBAL_POSITION_INT", "ATTITUDE"], 0.2)
                if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
                    n_pos += 1
                elif msg is not None:
                    n_att += 1
            wall = time.monotonic() - t0
            # 10 Hz asked: never more (+ one in flight), and it keeps coming while the clock is held (a starved
            # machine sends fewer, so only a ratio far below the rate is asked of it)
            assert 0.2 * 10 * wall <= n_pos <= 10 * wall * 1.3 + 1 and n_att <= 1
            assert g.command(511, 9999, 1000).result == mavutil.mavlink.MAV_RESULT_DENIED
        finally:
            g.close()


def test_drop_link_after_k_items_and_delayed_packets() -> None:
    from sim.autopilot import LinkFaults

    m = sample_mission()
    opts = AutopilotOptions(drop_link_after_items=3, faults=LinkFaults(delay_out_s=0.3, delay_fraction=1.0))
    with running_fleet([spec_for(m)], options=opts, paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            t0 = time.monotonic()
            ack = g.command(512, 148)
            assert ack is not None and time.monotonic() - t0 >= 0.3  # every outgoing packet delayed 0.3 s
            with pytest.raises(AssertionError, match="timed out"):
                g.upload(m.items, timeout_s=0.5, retries=2)
            ap = fleet.autopilot(1)
            assert fleet.call(lambda: ap.missions.plans[0]) == ()  # nothing half-stored
        finally:
            g.close()


def test_parameters_list_read_and_set_change_the_model() -> None:
    m = sample_mission(kind="multirotor")
    with running_fleet([spec_for(m)], paused=True) as fleet:
        c = mavutil.mavlink_connection(fleet.urls()["uav1"], source_system=255, autoreconnect=False)
        try:
            assert c.wait_heartbeat(timeout=5) is not None
            c.mav.param_request_list_send(1, 1)
            got = {}
            while True:
                p = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
                if p is None:
                    break
                got[p.param_id] = p
                if len(got) == p.param_count:
                    break
            assert {"SYSID_THISMAV", "WP_RADIUS", "WPNAV_SPEED"} <= set(got)
            assert got["SYSID_THISMAV"].param_value == 1
            c.mav.param_set_send(1, 1, b"WPNAV_SPEED", 750.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            echo = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
            assert echo.param_id == "WPNAV_SPEED" and echo.param_value == 750.0
            ap = fleet.autopilot(1)
            assert fleet.call(lambda: ap.model.speed_setpoint_m_s) == pytest.approx(7.5)
            c.mav.param_request_read_send(1, 1, b"WP_RADIUS", -1)
            assert c.recv_match(type="PARAM_VALUE", blocking=True, timeout=2).param_id == "WP_RADIUS"
        finally:
            c.close()


def test_home_position_and_autopilot_version_can_be_streamed() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], speedup=5.0) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.command(511, 242, 1e6).result == 0  # HOME_POSITION at 1 Hz of simulated time
            assert g.command(511, 148, 1e6).result == 0
            assert g.recv(["HOME_POSITION"], 2.0) is not None and g.recv(["AUTOPILOT_VERSION"], 2.0) is not None
        finally:
            g.close()


def test_command_table_is_keyed_by_mavlink_constants_and_unknown_commands_are_unsupported() -> None:
    """Every handler answers a MAV_CMD named in pymavlink's dialect; a command without a handler is answered
    MAV_RESULT_UNSUPPORTED (ArduPilot 4.5 GCS_Common.cpp: the command switch ends in that return)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from sim.autopilot import MockAutopilot

    names = {v: k for k, v in vars(mavlink2).items() if k.startswith("MAV_CMD_") and isinstance(v, int)}
    assert MockAutopilot.COMMAND_HANDLERS, "the table is empty"
    for cmd, handler in MockAutopilot.COMMAND_HANDLERS.items():
        assert cmd in names, f"{cmd} is not a MAV_CMD of the dialect"
        assert callable(handler) and handler.__name__.startswith("_cmd_")
    m = sample_mission()
    with running_fleet([spec_for(m)], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert mavlink2.MAV_CMD_DO_FLIGHTTERMINATION not in MockAutopilot.COMMAND_HANDLERS
            assert g.command(mavlink2.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == mavlink2.MAV_RESULT_UNSUPPORTED
            assert g.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, 148).result == mavlink2.MAV_RESULT_ACCEPTED
        finally:
            g.close()


@pytest.mark.parametrize(("firmware", "kind", "capacity"), [
    ("ardupilot", "multirotor", 650), ("ardupilot", "fixed_wing", 655), ("px4", "multirotor", 500)])
def test_mission_count_over_the_firmwares_capacity_is_answered_no_space_before_any_request(firmware, kind, capacity):
    """ArduPilot 4.5 MissionItemProtocol::handle_mission_count: `if (packet.count > max_items())` ->
    MISSION_ACK MAV_MISSION_NO_SPACE and STATUSTEXT "Only %u items are supported"; max_items() is
    AP_Mission::num_commands_max(), (storage bytes - 4) / 15 = 650 on Copter, 655 on Plane/Rover with 16 KiB
    (StorageManager.cpp). PX4 (navigation.h, v1.14): NUM_MISSIONS_SUPPORTED 500. A mission at capacity fits."""
    from sim.testing import sample_mission, spec_for

    m = sample_mission(kind=kind, firmware=firmware)
    with running_fleet([spec_for(m)], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            g.c.mav.mission_count_send(g.target, 1, capacity + 1, 0)
            first = g.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
            assert first is not None and first.get_type() == "MISSION_ACK"
            assert first.type == mavutil.mavlink.MAV_MISSION_NO_SPACE
            text = g.recv(["STATUSTEXT"])
            assert text is not None and f"Only {capacity} items are supported" in text.text
            assert fleet.call(lambda: fleet.autopilot("uav1").mission_items) == ()
            full = tuple(replace(m.items[-1], seq=k, current=0) for k in range(capacity))
            assert g.upload(full) == mavutil.mavlink.MAV_MISSION_ACCEPTED
        finally:
            g.close()


def test_ardupilot_reports_its_own_home_at_seq_0_in_the_global_frame() -> None:
    """ArduPilot 4.5 AP_Mission::read_cmd_from_storage(0) returns NAV_WAYPOINT at AP::ahrs().get_home() whatever
    was uploaded there, and mission_cmd_to_mavlink_int writes a location without relative_alt as MAV_FRAME_GLOBAL
    (AMSL metres): a download gives home at seq 0 in frame 0 with the vehicle's home altitude."""
    from sim.testing import sample_mission, spec_for

    m = sample_mission(kind="multirotor")
    s = spec_for(m)
    bogus = replace(m.items[0], frame=mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=m.items[0].x + 1000, z=5.0)
    with running_fleet([s], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.upload((bogus, *m.items[1:])) == 0
            got = g.download()
            home = got[0]
            assert home.seq == 0 and home.command == mavutil.mavlink.MAV_CMD_NAV_WAYPOINT
            assert home.frame == mavutil.mavlink.MAV_FRAME_GLOBAL
            assert (home.x, home.y) == (round(s.home_lat_deg * 1e7), round(s.home_lon_deg * 1e7))
            assert home.z == pytest.approx(s.home_alt_amsl_m)
            assert [it.command for it in got[1:]] == [it.command for it in m.items[1:]]
        finally:
            g.close()


def test_ardupilot_refuses_nan_params_where_sanity_check_params_does_and_tic3_missions_pass() -> None:
    """ArduPilot 4.5 AP_Mission::sanity_check_params: NaN only in param4 of NAV_WAYPOINT / NAV_LAND / NAV_TAKEOFF
    (and VTOL), an infinite param nowhere -> MAV_MISSION_INVALID_PARAMn. ArduPlane 4.5.6 SITL refused a tic3
    mission's final NAV_LOITER_UNLIM with param4 NaN (INVALID_PARAM4); tic3 now writes 0 there."""
    import math as _math

    from sim.testing import sample_mission, spec_for
    from tic3_mav.mission import MAV_CMD_NAV_LOITER_UNLIM

    m = sample_mission(kind="fixed_wing")
    loiter = replace(m.items[-1], seq=len(m.items), command=MAV_CMD_NAV_LOITER_UNLIM, param4=_math.nan, current=0)
    with running_fleet([spec_for(m)], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.upload((*m.items, loiter)) == mavutil.mavlink.MAV_MISSION_INVALID_PARAM4
            wp_nan = replace(m.items[1], param4=_math.nan)
            assert g.upload((m.items[0], wp_nan, *m.items[2:])) == mavutil.mavlink.MAV_MISSION_ACCEPTED
            inf = replace(m.items[1], param2=_math.inf)
            assert g.upload((m.items[0], inf, *m.items[2:])) == mavutil.mavlink.MAV_MISSION_INVALID_PARAM2
        finally:
            g.close()


def test_every_item_tic3_writes_passes_ardupilots_param_check() -> None:
    """No NaN where ArduPilot refuses one in any mission of the mixed scenario (every kind and end action)."""
    from pathlib import Path
    from tempfile import TemporaryDirectory

    from sim.mission_protocol import _ardupilot_param_error
    from tests.mission_fixtures import mixed_scenario, synthetic_plan
    from tic3_mav.export.bundle import prepare_export

    with TemporaryDirectory() as d:
        s = mixed_scenario(Path(d))
    ex = prepare_export(s.problem, synthetic_plan(s.problem))
    for m in ex.missions:
        assert [it.seq for it in m.items if _ardupilot_param_error(it) is not None] == [], m.vehicle
