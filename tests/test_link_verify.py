"""tic3_mav.link.verify: the item comparison after an upload, for ArduPilot's way of storing items."""

from __future__ import annotations

import math
from dataclasses import replace

from tic3_mav.link.verify import first_difference
from tic3_mav.mission import MissionItem


def _item(seq: int, frame: int, command: int, p: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
          x: int = 0, y: int = 0, z: float = 0.0) -> MissionItem:
    return MissionItem(seq, frame, command, 0, 1, *p, x, y, z, 0)


HOME_UP = _item(0, 0, 16, x=269000000, y=-911000000, z=9.0)
HOME_DOWN = _item(0, 0, 16, x=-353632611, y=1491652300, z=584.09)  # ArduPilot reports its own home
WP_UP = _item(1, 6, 16, (0.0, 60.0, 0.0, math.nan), 268493972, -911469434, 100.0)
WP_DOWN = _item(1, 3, 16, (0.0, 60.0, 0.0, 0.0), 268493972, -911469434, 100.0)


def test_return_to_launch_is_compared_without_frame_or_position_on_ardupilot():
    """ArduPlane 4.5.6 SITL returned the RTL that tic3 sent in frame 2 as frame 0 (AP_Mission::stored_in_location
    has no NAV_RETURN_TO_LAUNCH): that is the same mission, not a failed verification."""
    sent = [HOME_UP, WP_UP, _item(2, 2, 20)]
    held = [HOME_DOWN, WP_DOWN, _item(2, 0, 20)]
    assert first_difference(sent, held, firmware="ardupilot", kind="fixed_wing") is None
    assert first_difference(sent, held, firmware="ardupilot", kind="multirotor") is None


def test_a_changed_waypoint_is_still_a_difference_on_ardupilot():
    held = [HOME_DOWN, replace(WP_DOWN, z=101.0), _item(2, 0, 20)]
    diff = first_difference([HOME_UP, WP_UP, _item(2, 2, 20)], held, firmware="ardupilot", kind="fixed_wing")
    assert diff is not None and "seq 1" in diff and "z" in diff
    moved = [HOME_DOWN, replace(WP_DOWN, y=WP_DOWN.y + 1), _item(2, 0, 20)]
    diff = first_difference([HOME_UP, WP_UP, _item(2, 2, 20)], moved, firmware="ardupilot", kind="fixed_wing")
    assert diff is not None and "x, y" in diff


def test_a_waypoint_whose_altitude_reference_changed_is_a_difference():
    absolute = replace(WP_DOWN, frame=0)
    diff = first_difference([HOME_UP, WP_UP], [HOME_DOWN, absolute], firmware="ardupilot", kind="fixed_wing")
    assert diff is not None and "frame" in diff


def test_a_wide_loiter_radius_comes_back_to_ten_metres_on_ardupilot():
    """ArduPlane 4.5.6 SITL returned NAV_LOITER_TURNS param3 -1752.4 as -1750 (radii over 255 m are stored / 10 in
    one byte): the same mission. A radius 10 m or more off, or a small radius off by 1 m, is still a difference."""
    def loiter(r: float) -> MissionItem:
        return _item(2, 3, 18, (35.0, 0.0, r, 1.0), 268493972, -911469434, 100.0)

    sent = [HOME_UP, WP_UP, loiter(-1752.4)]
    assert first_difference(sent, [HOME_DOWN, WP_DOWN, loiter(-1750.0)], firmware="ardupilot",
                            kind="fixed_wing") is None
    diff = first_difference(sent, [HOME_DOWN, WP_DOWN, loiter(-1740.0)], firmware="ardupilot", kind="fixed_wing")
    assert diff is not None and "param3" in diff
    diff = first_difference([HOME_UP, WP_UP, loiter(-200.4)], [HOME_DOWN, WP_DOWN, loiter(-199.0)],
                            firmware="ardupilot", kind="fixed_wing")
    assert diff is not None and "param3" in diff


def test_a_loiter_turns_item_is_compared_with_what_ardupilot_stores_of_it_exactly():
    """NAV_LOITER_TURNS is compared with ArduPilot's stored value of what was sent (AP_Mission.cpp packing), exactly:
    1750 m read back as 1741 m is a real change (a 10 m tolerance let it pass), 300 turns come back as 255."""
    def loiter(turns: float, r: float, xtrack: float = 1.0) -> MissionItem:
        return _item(2, 3, 18, (turns, 0.0, r, xtrack), 268493972, -911469434, 100.0)

    def diff(sent: MissionItem, got: MissionItem) -> str | None:
        return first_difference([HOME_UP, WP_UP, sent], [HOME_DOWN, WP_DOWN, got], firmware="ardupilot",
                                kind="fixed_wing")

    assert diff(loiter(2, 1750.0), loiter(2, 1750.0)) is None
    assert "param3" in (diff(loiter(2, 1750.0), loiter(2, 1741.0)) or "")
    assert diff(loiter(2, -1759.9), loiter(2, -1750.0)) is None
    assert diff(loiter(300, 80.0), loiter(255, 80.0)) is None
    assert diff(loiter(0.5, 80.0), loiter(0.5, 80.0)) is None
    assert "param1" in (diff(loiter(0.5, 80.0), loiter(0.0, 80.0)) or "")
    assert diff(loiter(2, 80.0, 0.7), loiter(2, 80.0, 1.0)) is None
    assert "param4" in (diff(loiter(2, 80.0, 1.0), loiter(2, 80.0, 0.0)) or "")
    assert "param3" in (diff(loiter(2, 80.0), loiter(2, -80.0)) or "")  # the direction
    # PX4 keeps the float: compared as sent
    assert first_difference([WP_UP, loiter(2, 1752.4)], [WP_UP, loiter(2, 1750.0)], firmware="px4") is not None
