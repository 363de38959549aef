"""The fleet's live state as the ground station sees it: poses, mission progress, mode, lost vehicles.

Built from :class:`tic3_mav.link.telemetry.VehicleRecord` (what arrived over MAVLink); frame: the scenario's
local metres; times: mission seconds (the vehicles' ``time_boot_ms`` when missions start at boot, as on the
test range; :class:`LiveVehicle` ``t_s`` is always mission time).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from tic3_mav.geo import LocalFrame
from tic3_mav.link.telemetry import VehicleRecord

#: A vehicle silent this long (mission seconds, while the others report) is lost.
DEFAULT_LOST_AFTER_S = 10.0


#: Wall seconds of total silence after which a vehicle is lost at any clock rate (a live mock autopilot sends a
#: HEARTBEAT every wall second even while the simulated clock is held, as a real one does).
MIN_SILENCE_WALL_S = 2.5


def lost_vehicles(records: Iterable[VehicleRecord], lost_after_s: float, known: Mapping[str, float], *,
                  now_wall_s: float, sim_rate: float = 1.0, listening_since_wall_s: float = 0.0) -> dict[str, float]:
    """Vehicles newly lost: not complete and nothing heard from them (no HEARTBEAT, no telemetry) for
    ``lost_after_s`` of mission time, i.e. ``lost_after_s / sim_rate`` wall seconds (``sim_rate``: mission
    seconds per wall second, 1 in real flight), and at least :data:`MIN_SILENCE_WALL_S`.
    Silence is counted from ``listening_since_wall_s`` at the earliest: while the ground station was busy (planning)
    and not reading, what was not read yet is not silence. Returns {vehicle: the last mission time it reported}."""
    limit_wall_s = max(MIN_SILENCE_WALL_S, lost_after_s / max(sim_rate, 1e-9))
    out = {}
    for r in records:
        if r.name in known or r.complete or r.last_rx_wall_s <= 0:
            continue
        if now_wall_s - max(r.last_rx_wall_s, listening_since_wall_s) > limit_wall_s:
            out[r.name] = r.last_t_s
    return out


def silent_vehicles(records: Iterable[VehicleRecord], t_s: float, lost_after_s: float,
                    known: Mapping[str, float]) -> dict[str, float]:
    """Vehicles newly lost by mission time alone: not complete, heard from, and last heard more than
    ``lost_after_s`` before mission time ``t_s`` (exact, for a held fleet or the end of a replay). Returns
    {vehicle: the last mission time it reported}."""
    return {r.name: r.last_t_s for r in records
            if not r.complete and r.name not in known and len(r.t_s) and t_s - r.last_t_s > lost_after_s}


@dataclass(frozen=True)
class LiveVehicle:
    """One vehicle's last known state (local metres, radians CCW from east, mission seconds)."""

    name: str
    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    ground_speed_m_s: float
    current_seq: int
    mission_state: int
    mode_auto: bool
    complete: bool


def live_vehicle(rec: VehicleRecord, frame: LocalFrame, *, t0_s: float = 0.0) -> LiveVehicle | None:
    """The latest sample of ``rec`` in ``frame`` (None before any position arrived); ``t0_s`` is the vehicle
    time at which the mission clock started."""
    if not len(rec.t_s):
        return None
    x, y = frame.point_to_local(rec.lat_deg[-1], rec.lon_deg[-1])
    hdg = rec.heading_deg[-1]
    course = math.atan2(rec.vn_m_s, rec.ve_m_s) if math.hypot(rec.ve_m_s, rec.vn_m_s) > 0.1 else (
        math.radians(90.0 - hdg) if math.isfinite(hdg) else 0.0)
    return LiveVehicle(rec.name, rec.t_s[-1] - t0_s, x, y, math.remainder(course, 2 * math.pi),
                       math.hypot(rec.ve_m_s, rec.vn_m_s), rec.current_seq, rec.mission_state,
                       bool(rec.base_mode & 4), rec.complete)
