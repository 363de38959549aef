"""Whatever a ground station sends, the mock answers and keeps flying (no sockets: in-memory channel)."""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.autopilot import AutopilotOptions, MockAutopilot
from sim.testing import sample_mission, spec_for
from sim.transport import Channel
from tic3_mav.mission import MissionItem

pytestmark = pytest.mark.sim

GCS = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)


class MemoryChannel(Channel):
    def __init__(self) -> None:
        super().__init__("memory", 1)
        self.sent: list[bytes] = []

    def send_bytes(self, data: bytes, *, droppable: bool = False) -> None:
        self.sent.append(data)


def wire(msg):
    return mavlink2.MAVLink(None).parse_char(bytearray(msg.pack(GCS)))


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32), st.sampled_from([0.0, 1.0, 4.0, 10.0]))
commands = st.one_of(st.sampled_from([16, 17, 20, 21, 22, 176, 178, 193, 224, 246, 300, 400, 410, 510, 511, 512,
                                      519, 520, 31337]), st.integers(0, 65535))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["fixed_wing", "multirotor", "surface"]), fw=st.sampled_from(["ardupilot", "px4"]),
       cmds=st.lists(st.tuples(commands, st.lists(floats, min_size=7, max_size=7)), min_size=1, max_size=8))
def test_every_command_gets_one_ack_and_the_vehicle_keeps_flying(kind, fw, cmds) -> None:
    m = sample_mission(kind=kind, firmware=fw)
    ap = MockAutopilot(spec_for(m), AutopilotOptions(endpoints=(), reboot_s=0.0))
    ch = MemoryChannel()
    ap.missions.plans[0] = m.items
    ap.model.set_mission(m.items)
    t = 0.0
    for cmd, p in cmds:
        ch.sent.clear()
        ap.on_message(ch, wire(GCS.command_long_encode(ap.spec.sysid, 1, cmd, 0, *p)), b"")
        acks = [x for x in (mavlink2.MAVLink(None).parse_char(bytearray(b)) for b in ch.sent)
                if x is not None and x.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        for _ in range(20):
            t += 0.2
            ap.step(0.2, t)
            ap.poll_wall(time.monotonic())
        st_ = ap.model.state
        assert all(math.isfinite(v) for v in (st_.x_m, st_.y_m, st_.alt_m, st_.heading_rad, st_.speed_m_s))


item_st = st.builds(lambda cmd, p, z, dx, dy: (cmd, p, z, dx, dy),
                    st.sampled_from([16, 17, 18, 19, 20, 21, 22, 31, 82, 93, 177, 178, 189, 206, 5000]),
                    st.lists(floats, min_size=4, max_size=4), floats, st.integers(-20000, 20000),
                    st.integers(-20000, 20000))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["fixed_wing", "multirotor", "surface"]), raw=st.lists(item_st, min_size=1, max_size=12))
def test_any_mission_is_flown_without_an_error_or_a_non_finite_state(kind, raw) -> None:
    m = sample_mission(kind=kind)
    home = m.items[0]
    items = [home]
    for cmd, p, z, dx, dy in raw:
        x, y = (0, 0) if cmd in (20, 177, 178, 189, 206) else (home.x + dx, home.y + dy)
        items.append(MissionItem(len(items), 3, cmd, 0, 1, *p, x, y, z))
    ap = MockAutopilot(spec_for(m), AutopilotOptions(endpoints=()))
    ap.model.set_mission(tuple(items))
    ap.mission_started = ap.model.start_mission()
    t = 0.0
    for _ in range(800):
        t += 0.5
        ap.step(0.5, t)
    st_ = ap.model.state
    assert all(math.isfinite(v) for v in (st_.x_m, st_.y_m, st_.alt_m, st_.heading_rad, st_.speed_m_s))
