"""Helpers for tests that need mock vehicles: a sample mission and a fleet that always cleans up.

Used by tic3-mav's own tests (sim, link, upload) so every test builds its mocks the same way::

    with running_fleet([spec_for(mission)], options=AutopilotOptions(...)) as fleet:
        url = fleet.urls()[mission.vehicle]     # tcp:127.0.0.1:<free port>
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from dataclasses import replace

from sim.autopilot import AutopilotOptions
from sim.fleet import Fleet
from sim.vehicle import VehicleSpec, spec_for_mission
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    FencePolygon,
    Mission,
    MissionItem,
    RallyPoint,
    deg_to_e7,
)


def sample_mission(*, vehicle: str = "uav1", sysid: int = 1, kind: str = "fixed_wing", firmware: str = "ardupilot",
                   home_lat_deg: float = 47.397742, home_lon_deg: float = 8.545594, home_alt_amsl_m: float = 488.0,
                   speed_m_s: float = 20.0, altitude_m: float = 100.0, leg_m: float = 600.0, legs: int = 4,
                   spacing_m: float = 150.0, loiter_s: float = 20.0) -> Mission:
    """A small lawnmower mission around home in the shape the missions helper emits for ``kind``.

    fixed_wing: home (ArduPilot), entry waypoint, DO_CHANGE_SPEED, legs, LOITER_TIME at the end;
    multirotor: home, TAKEOFF, legs, LAND; surface: home, legs. Geofence: a box around the legs with one
    exclusion square; one rally point.
    """
    frame = LocalFrame.at(home_lat_deg, home_lon_deg, alt_amsl_m=home_alt_amsl_m)
    alt = 0.0 if kind == "surface" else altitude_m
    pts: list[tuple[float, float]] = []
    for k in range(legs):
        x = k * spacing_m
        ends = (0.0, leg_m) if k % 2 == 0 else (leg_m, 0.0)
        pts += [(x, ends[0]), (x, ends[1])]
    items: list[MissionItem] = []

    def add(frame_id: int, cmd: int, p: tuple[float, float, float, float], xy: tuple[float, float] | None,
            z: float) -> None:
        if xy is None:
            lat_e7 = lon_e7 = 0
        else:
            lat, lon = frame.point_to_wgs84(*xy)
            lat_e7, lon_e7 = deg_to_e7(lat), deg_to_e7(lon)
        items.append(MissionItem(len(items), frame_id, cmd, 0, 1, *p, lat_e7, lon_e7, z))

    if firmware == "ardupilot":
        add(MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), (0.0, 0.0), home_alt_amsl_m)
    if kind == "multirotor":
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan), (0.0, 0.0), alt)
    if kind == "fixed_wing":
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT, (0, 0, 0, math.nan), pts[0], alt)
        add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, (1, speed_m_s, -1, 0), None, 0.0)
    accept = max(2.0 * speed_m_s, 10.0) if kind == "fixed_wing" else 3.0
    for xy in pts[1:] if kind == "fixed_wing" else pts:
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT, (0, accept, 0, math.nan), xy, alt)
    end = (pts[-1][0] + spacing_m, pts[-1][1])
    if kind == "fixed_wing":
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LOITER_TIME, (loiter_s, 0, 0, 0), end, alt)
    elif kind == "multirotor":
        add(MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_LAND, (0, 0, 0, math.nan), end, 0.0)
    items[0] = replace(items[0], current=1)
    xs = [p[0] for p in pts]
    ys = [p[1] for p in pts]
    m = 200.0
    x0, x1, y0, y1 = min(xs) - m, max(xs) + m + spacing_m, min(ys) - m, max(ys) + m
    box = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    hole = [(-150.0, -150.0), (-100.0, -150.0), (-100.0, -100.0), (-150.0, -100.0)]
    fence = (FencePolygon(True, tuple(frame.point_to_wgs84(*p) for p in box)),
             FencePolygon(False, tuple(frame.point_to_wgs84(*p) for p in hole)))
    rlat, rlon = frame.point_to_wgs84(-50.0, -50.0)
    return Mission(vehicle=vehicle, sysid=sysid, kind=kind, firmware=firmware, home_lat_deg=home_lat_deg,
                   home_lon_deg=home_lon_deg, home_alt_amsl_m=home_alt_amsl_m, cruise_speed_m_s=speed_m_s,
                   items=tuple(items), fence=fence, rally=(RallyPoint(rlat, rlon, 50.0),), hover_speed_m_s=speed_m_s,
                   altitude_m=alt)


def spec_for(mission: Mission, *, turn_radius_m: float | None = None, heading_rad: float | None = None,
             sysid: int | None = None) -> VehicleSpec:
    """The vehicle that would fly ``mission`` (:func:`sim.vehicle.spec_for_mission`)."""
    return spec_for_mission(mission, turn_radius_m=turn_radius_m, heading_rad=heading_rad, sysid=sysid)


@contextlib.contextmanager
def running_fleet(specs: Sequence[VehicleSpec], *, options: AutopilotOptions | Sequence[AutopilotOptions] | None = None,
                  step_s: float = 0.1, speedup: float | None = None, paused: bool = False) -> Iterator[Fleet]:
    """A started fleet on free loopback ports that is always closed (thread joined, sockets closed); on
    exit it fails the test if the fleet thread died or a packet handler raised."""
    fleet = Fleet(specs, options=options, step_s=step_s, speedup=speedup, paused=paused)
    try:
        fleet.start()
        yield fleet
    finally:
        fleet.close()
    if fleet.running:
        raise AssertionError("the fleet thread is still running after close()")
    if fleet.error is not None:
        raise AssertionError(f"the fleet thread failed: {fleet.error!r}")
    if fleet.handler_errors:
        raise AssertionError(f"the mock raised while handling packets: {fleet.handler_errors[:5]}")
