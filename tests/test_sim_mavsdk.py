"""The mock autopilot as MAVSDK (a real ground-station library no one here wrote) sees it."""

from __future__ import annotations

import math
import threading
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem as RawItem  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw  # noqa: E402

from sim.autopilot import AutopilotOptions, LinkFaults  # noqa: E402
from sim.testing import running_fleet, sample_mission, spec_for  # noqa: E402
from tic3_mav.mission import MissionItem  # noqa: E402

pytestmark = pytest.mark.sim


def to_raw(it: MissionItem) -> RawItem:
    return RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2, it.param3,
                   it.param4, it.x, it.y, it.z, it.mission_type)


def from_raw(r: RawItem) -> MissionItem:
    return MissionItem(r.seq, r.frame, r.command, r.current, r.autocontinue, r.param1, r.param2, r.param3, r.param4,
                       r.x, r.y, r.z, r.mission_type)


def assert_same(sent: tuple[MissionItem, ...], got: list[MissionItem]) -> None:
    assert len(got) == len(sent)
    for a, b in zip(sent, got, strict=True):
        diff = a.first_difference(b)
        assert diff is None, f"item {a.seq}: {diff}"


@pytest.fixture
def gcs():
    """MAVSDK as a ground station; destroyed after the test (no native thread left behind)."""
    instances = []

    def connect(port: int):
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        instances.append(m)
        m.add_any_connection(f"tcpout://127.0.0.1:{port}")
        system = m.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the mock as an autopilot"
        return system

    yield connect
    for m in instances:
        m.destroy()


def port_of(fleet, name: str) -> int:
    return fleet.autopilot(name).endpoints[0].port


@pytest.mark.parametrize(("firmware", "kind"), [("ardupilot", "fixed_wing"), ("px4", "fixed_wing"),
                                                ("ardupilot", "multirotor"), ("ardupilot", "surface")])
def test_mavsdk_uploads_downloads_identical_starts_and_sees_the_end(gcs, firmware: str, kind: str) -> None:
    mission = sample_mission(firmware=firmware, kind=kind, speed_m_s=20.0 if kind == "fixed_wing" else 8.0)
    with running_fleet([spec_for(mission)]) as fleet:
        system = gcs(port_of(fleet, "uav1"))
        raw = MissionRaw(system)
        raw.upload_mission([to_raw(it) for it in mission.items])
        raw.upload_geofence([to_raw(it) for it in mission.fence_items()])
        raw.upload_rally_points([to_raw(it) for it in mission.rally_items()])
        assert_same(mission.items, [from_raw(r) for r in raw.download_mission()])
        assert_same(mission.fence_items(), [from_raw(r) for r in raw.download_geofence()])
        assert_same(mission.rally_items(), [from_raw(r) for r in raw.download_rallypoints()])

        progress: list[tuple[int, int]] = []
        done = threading.Event()

        def on_progress(p, _ud) -> None:
            progress.append((p.current, p.total))
            if p.total > 0 and p.current == p.total:
                done.set()

        raw.subscribe_mission_progress(on_progress)
        raw.start_mission()
        assert done.wait(30.0), f"MAVSDK never saw the mission finish; progress {progress[-5:]}"
        assert progress[-1] == (len(mission.items), len(mission.items))
        assert fleet.call(lambda: fleet.autopilot("uav1").model.mission_complete)
        # MAVSDK's telemetry reads the mock's GLOBAL_POSITION_INT (clock held so the vehicle stays put)
        from mavsdk.plugins.telemetry import Telemetry

        tel = Telemetry(system)
        time.sleep(0.3)
        fleet.pause()
        time.sleep(0.3)
        end = time.monotonic() + 5.0
        pos = tel.position()
        while not math.isfinite(pos.latitude_deg) and time.monotonic() < end:
            time.sleep(0.1)
            pos = tel.position()
        ap = fleet.autopilot("uav1")
        lat, lon = fleet.call(ap.model.position_wgs84)
        assert abs(pos.latitude_deg - lat) < 1e-3 and abs(pos.longitude_deg - lon) < 1e-3


def _retry(call, attempts: int = 6):
    """What a ground-station application does on a failed transfer: try again (MAVSDK never resends the
    last item, so a lost final MISSION_ACK fails a transfer; at 20 % loss that happens one time in five)."""
    from mavsdk.plugins.mission_raw import MissionRawError

    for k in range(attempts):
        try:
            return call()
        except MissionRawError as e:
            if k == attempts - 1 or e.result.name not in ("TIMEOUT", "PROTOCOL_ERROR"):
                raise
    raise AssertionError("unreachable")


@pytest.mark.slow
def test_mavsdk_upload_survives_20_percent_loss_both_ways(gcs) -> None:
    mission = sample_mission(legs=6)
    faults = LinkFaults(drop_in_fraction=0.2, drop_out_fraction=0.2, seed=7)
    with running_fleet([spec_for(mission)], options=AutopilotOptions(faults=faults), paused=True) as fleet:
        system = gcs(port_of(fleet, "uav1"))
        raw = MissionRaw(system)
        _retry(lambda: raw.upload_mission([to_raw(it) for it in mission.items]))
        got = [from_raw(r) for r in _retry(raw.download_mission)]
        assert_same(mission.items, got)
        ap = fleet.autopilot("uav1")
        counters = fleet.call(lambda: dict(ap.counters))
        assert counters["rx_dropped"] > 0 and counters["tx_dropped"] > 0, counters


def test_mavsdk_listening_on_udp_finds_a_mock_that_sends_to_it() -> None:
    """The QGroundControl set-up: the ground station listens (udpin), the vehicle sends to its port."""
    import socket

    from mavsdk.plugins.mission_raw import MissionRaw as Raw

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mission = sample_mission()
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpin://127.0.0.1:{port}")
        opts = AutopilotOptions(endpoints=(f"udpout:127.0.0.1:{port}",))
        with running_fleet([spec_for(mission)], options=opts, paused=True):
            system = m.first_autopilot(10.0)
            assert system is not None
            raw = Raw(system)
            raw.upload_mission([to_raw(it) for it in mission.items])
            assert_same(mission.items, [from_raw(r) for r in raw.download_mission()])
    finally:
        m.destroy()
