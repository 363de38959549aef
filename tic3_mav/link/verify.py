"""Compare what a vehicle holds with what was uploaded, item by item (pure; no I/O).

Rules, chosen so that a mission the vehicle will fly as planned compares equal and any real change
is reported:

* ``seq``, ``command``, ``autocontinue``, ``mission_type``, ``x``/``y`` (1e-7 deg) exactly; params and
  ``z`` within float32 rounding (:meth:`MissionItem.first_difference`); NaN equals NaN.
* ``current`` is not compared: the vehicle reports its own current item.
* Frames are compared modulo MAVLink's ``_INT`` aliases (0≡5, 3≡6, 10≡11): PX4 may report the alias.
* ArduPilot, mission type only: seq 0 is the home position, which the vehicle overwrites with its own
  home (and reports in frame GLOBAL, AMSL). Only its existence is checked, not its position; the
  verification note says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from tic3_mav.link.types import MISSION_TYPE_NAMES
from tic3_mav.mission import MAV_MISSION_TYPE_MISSION, MissionItem

_FRAME_ALIAS = {5: 0, 6: 3, 11: 10}

ARDUPILOT_HOME_NOTE = ("seq 0 (home) not compared: ArduPilot replaces the uploaded home with its own "
                       "home position")


def _normal(item: MissionItem) -> MissionItem:
    return replace(item, frame=_FRAME_ALIAS.get(item.frame, item.frame), current=0)


def first_difference(expected: Sequence[MissionItem], actual: Sequence[MissionItem], *,
                     firmware: str, mission_type: int = MAV_MISSION_TYPE_MISSION) -> str | None:
    """The first difference between the uploaded ``expected`` and the downloaded ``actual`` items, as a
    sentence naming the mission type, seq, command and field; None when they agree."""
    kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
    if len(expected) != len(actual):
        return f"{kind}: the vehicle holds {len(actual)} items, {len(expected)} were uploaded"
    skip_home = firmware == "ardupilot" and mission_type == MAV_MISSION_TYPE_MISSION
    for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
        if skip_home and i == 0:
            if a.seq != 0:
                return f"{kind} seq 0 (home): vehicle reports seq {a.seq}"
            continue
        diff = _normal(e).first_difference(_normal(a), ignore_current=True)
        if diff is not None:
            return f"{kind} seq {e.seq} (command {e.command}): {diff}"
    return None


def verify_note(firmware: str, n_mission_items: int) -> str:
    """What :func:`first_difference` left out for this firmware (empty when everything was compared)."""
    return ARDUPILOT_HOME_NOTE if firmware == "ardupilot" and n_mission_items > 0 else ""
