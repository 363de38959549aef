"""Connection URLs, signing key files and the verification rules (pure parts of tic3_mav.link)."""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.link_double import make_mission
from tic3_mav.errors import LinkError
from tic3_mav.link import key_from_passphrase, load_signing_key, parse_url
from tic3_mav.link.verify import first_difference, verify_note
from tic3_mav.mission import MAV_MISSION_TYPE_FENCE, MissionItem


@pytest.mark.parametrize(("url", "scheme", "mavsdk", "pymavlink"), [
    ("udpin://127.0.0.1:14550", "udpin", "udpin://127.0.0.1:14550", "udpin:127.0.0.1:14550"),
    ("udpin://:14550", "udpin", "udpin://0.0.0.0:14550", "udpin:0.0.0.0:14550"),
    ("udp://0.0.0.0:14540", "udpin", "udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540"),
    ("udpout://192.168.1.10:14550", "udpout", "udpout://192.168.1.10:14550", "udpout:192.168.1.10:14550"),
    ("tcpout://127.0.0.1:5760", "tcpout", "tcpout://127.0.0.1:5760", "tcp:127.0.0.1:5760"),
    ("tcp://localhost:5770", "tcpout", "tcpout://localhost:5770", "tcp:localhost:5770"),
    ("tcpin://0.0.0.0:5760", "tcpin", "tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760"),
    ("tcp:127.0.0.1:5760", "tcpout", "tcpout://127.0.0.1:5760", "tcp:127.0.0.1:5760"),
    ("udpin:0.0.0.0:14550", "udpin", "udpin://0.0.0.0:14550", "udpin:0.0.0.0:14550"),
    ("serial:///dev/ttyUSB0:57600", "serial", "serial:///dev/ttyUSB0:57600", "/dev/ttyUSB0"),
])
def test_urls_map_to_both_transports(url, scheme, mavsdk, pymavlink):
    ep = parse_url(url)
    assert (ep.scheme, ep.mavsdk_url, ep.pymavlink_string) == (scheme, mavsdk, pymavlink)
    if scheme == "serial":
        assert (ep.device, ep.baud) == ("/dev/ttyUSB0", 57600)


@pytest.mark.parametrize(("url", "message"), [
    ("127.0.0.1:14550", "has no scheme"),
    ("bogus://127.0.0.1:1", "unknown scheme 'bogus'"),
    ("udpin://127.0.0.1", "expected udpin://HOST:PORT"),
    ("tcpout://:5760", "needs the vehicle's host address"),
    ("udpout://h:70000", "outside 1..65535"),
    ("serial:///dev/ttyUSB0", "serial://DEVICE:BAUD"),
])
def test_bad_urls_say_what_is_wrong(url, message):
    with pytest.raises(LinkError, match=message):
        parse_url(url)


def test_signing_key_formats(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(raw)
    assert load_signing_key(tmp_path / "raw.key") == raw
    (tmp_path / "pass.txt").write_text("  my secret passphrase \nsecond line ignored\n")
    want = hashlib.sha256(b"my secret passphrase").digest()
    assert load_signing_key(tmp_path / "pass.txt") == want == key_from_passphrase("my secret passphrase")
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(LinkError, match="empty"):
        load_signing_key(tmp_path / "empty.txt")
    (tmp_path / "bin.key").write_bytes(b"\xff\xfe" * 20)
    with pytest.raises(LinkError, match="exactly 32 bytes"):
        load_signing_key(tmp_path / "bin.key")
    with pytest.raises(LinkError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")


def test_verification_rules():
    m = make_mission(firmware="ardupilot")
    items = list(m.items)
    home = MissionItem(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 1, 2, 3.0)
    assert first_difference(m.items, [home, *items[1:]], firmware="ardupilot") is None
    assert first_difference(m.items, [home, *items[1:]], firmware="px4").startswith("mission seq 0 (command 16)")
    assert "seq 0 (home) not compared" in verify_note("ardupilot", 5) and verify_note("px4", 5) == ""
    # current is the vehicle's; frames 3 and 6 are the same frame; float32 rounding on the wire is tolerated
    got = [MissionItem(**{**it.__dict__, "current": 0, "frame": 6 if it.frame == 3 else it.frame,
                          "z": struct.unpack("f", struct.pack("f", it.z))[0]}) for it in items]
    assert first_difference(m.items, got, firmware="ardupilot") is None
    moved = [*items[:5], MissionItem(**{**items[5].__dict__, "x": items[5].x + 1}), *items[6:]]
    assert first_difference(m.items, moved, firmware="px4") == \
        f"mission seq 5 (command 16): x: {items[5].x} != {items[5].x + 1}"
    assert first_difference(m.items, moved, firmware="ardupilot") == \
        f"mission seq 5 (command 16): x, y: {items[5].x}, {items[5].y} != {items[5].x + 1}, {items[5].y}"
    assert first_difference(m.items, items[:-1], firmware="ardupilot") == \
        "mission: the vehicle holds 39 items, 40 were uploaded"
    assert first_difference(m.fence_items(), m.fence_items()[::-1], firmware="ardupilot",
                            mission_type=MAV_MISSION_TYPE_FENCE) == "fence item 0: seq 6 != 0"
    renumbered = [replace(it, seq=i) for i, it in enumerate(m.fence_items()[::-1])]
    assert first_difference(m.fence_items(), renumbered, firmware="ardupilot",
                            mission_type=MAV_MISSION_TYPE_FENCE).startswith("fence seq 0 (command 5001): command")


@given(st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e4, 1e4), st.booleans()), min_size=1, max_size=20))
def test_float32_wire_rounding_never_counts_as_a_difference(values):
    items = [MissionItem(i, 3, 16, 0, 1, p, float("nan") if nan else 1.0, 0.0, 0.0, 10 * i, -10 * i, z)
             for i, (p, z, nan) in enumerate(values)]
    wire = [MissionItem(**{**it.__dict__, **{k: struct.unpack("f", struct.pack("f", getattr(it, k)))[0]
                                             for k in ("param1", "param2", "z")}}) for it in items]
    assert first_difference(items, wire, firmware="px4") is None
    assert all(math.isnan(w.param2) == math.isnan(i.param2) for i, w in zip(items, wire, strict=True))


def _as_ardupilot_returns_it(it: MissionItem, *, plane: bool) -> MissionItem:
    """What ArduPilot's AP_Mission::mission_cmd_to_mavlink_int gives back for an uploaded item."""
    p = [0.0, 0.0, 0.0, 0.0]
    nan0 = [0.0 if math.isnan(v) else v for v in it.params]
    c = it.command
    if c == 16:
        if plane:
            p[1], p[2] = float(int(nan0[1]) & 0xFF), float(int(nan0[2]) & 0xFF)
        else:
            p[0] = float(int(nan0[0]))
    elif c == 17:
        p[2] = float(int(nan0[2]))
    elif c == 19:
        p[0], p[2] = float(int(nan0[0])), (-1.0 if nan0[2] < 0 else 1.0)
    elif c == 178:
        p[0], p[1], p[2] = nan0[0], nan0[1], float(int(nan0[2]))
    located = c in (16, 17, 19, 20, 21, 22)
    return MissionItem(it.seq, (3 if it.frame in (3, 6) else 0) if located else 0, c, 0, 1, *p,
                       it.x if located else 0, it.y if located else 0,
                       round(it.z * 100) / 100 if located else 0.0)


@pytest.mark.parametrize("plane", [True, False])
def test_ardupilot_lossy_storage_verifies_and_real_changes_are_caught(plane):
    items = [MissionItem(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 1, 2, 3.0),
             MissionItem(1, 3, 16, 1, 1, 0.0, 64.2, 0.0, float("nan"), 473977000, 85456000, 120.004),
             MissionItem(2, 2, 178, 0, 1, 0.0, 18.5, -1.0, 0.0, 0, 0, 0.0),
             MissionItem(3, 3, 19, 0, 1, 30.0, 0.0, -80.0, float("nan"), 473978000, 85457000, 120.0),
             MissionItem(4, 3, 17, 0, 1, 0.0, 0.0, 150.0, float("nan"), 473979000, 85458000, 120.0)]
    kind = "fixed_wing" if plane else "multirotor"
    back = [_as_ardupilot_returns_it(it, plane=plane) for it in items]
    assert first_difference(items, back, firmware="ardupilot", kind=kind) is None
    assert first_difference(items, back, firmware="px4", kind=kind) is not None  # strict elsewhere
    moved = [*back[:3], replace(back[3], x=back[3].x + 10), back[4]]
    assert "seq 3 (command 19): x, y" in first_difference(items, moved, firmware="ardupilot", kind=kind)
    flipped = [*back[:3], replace(back[3], param3=1.0), back[4]]
    assert "loiter direction" in first_difference(items, flipped, firmware="ardupilot", kind=kind)
    if plane:  # ArduPlane keeps the acceptance radius in one byte: 300 m comes back as 44 m
        big = [*items[:1], replace(items[1], param2=300.0), *items[2:]]
        back_big = [_as_ardupilot_returns_it(it, plane=True) for it in big]
        assert "param2: 300.0 != 44.0" in first_difference(big, back_big, firmware="ardupilot", kind=kind)
