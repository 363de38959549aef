"""A MAVSDK ground station connected to a tiny pymavlink heartbeat sender, for MAVSDK's file importers.

MAVSDK's ``MissionRaw.import_*`` functions need a connected System, and their result depends on its
autopilot type (ArduPilot prepends home). The sender plays an autopilot (component id 1) on a free
127.0.0.1 UDP port; everything is stopped and destroyed on exit.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from dataclasses import dataclass

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw import MissionRaw
from pymavlink import mavutil

from tests.link_double import free_port
from tic3_mav.mission import MissionItem


@dataclass
class GroundStation:
    mission_raw: MissionRaw
    autopilot: int


@contextlib.contextmanager
def mavsdk_ground_station(*, autopilot: int, mav_type: int = 2, timeout_s: float = 10.0) -> Iterator[GroundStation]:
    """A MAVSDK ground station that sees one autopilot of the given MAV_AUTOPILOT (3 ArduPilot, 12 PX4)."""
    port = free_port()
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    stop = threading.Event()
    conn = None
    thread = None
    try:
        mav.add_any_connection(f"udpin://127.0.0.1:{port}")
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)

        def beat() -> None:
            while not stop.is_set():
                conn.mav.heartbeat_send(mav_type, autopilot, 0, 0, 4)
                stop.wait(0.2)

        thread = threading.Thread(target=beat, name="test-heartbeat", daemon=True)
        thread.start()
        system = mav.first_autopilot(timeout_s)
        assert system is not None, "MAVSDK did not discover the heartbeat sender"
        yield GroundStation(MissionRaw(system), autopilot)
    finally:
        stop.set()
        if thread is not None:
            thread.join(timeout=2.0)
        if conn is not None:
            conn.close()
        mav.destroy()


def from_mavsdk(it: object) -> MissionItem:
    """A MAVSDK MissionRaw.MissionItem as our MissionItem."""
    g = it.__getattribute__
    return MissionItem(g("seq"), g("frame"), g("command"), g("current"), g("autocontinue"), g("param1"),
                       g("param2"), g("param3"), g("param4"), g("x"), g("y"), g("z"), g("mission_type"))


def same_content(a: MissionItem, b: MissionItem) -> str | None:
    """First difference of command, frame, params, coordinates (1e-7°), altitude and autocontinue."""
    from dataclasses import replace

    return replace(a, seq=b.seq, current=b.current, mission_type=b.mission_type).first_difference(b)
