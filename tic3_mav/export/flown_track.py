"""The flown-track check of fixed-wing missions: where the autopilot's turns take the plane, against the no-fly zones.

``flown_track_check(problem, vehicle, waypoints, mission) -> FlownTrackCheck``: the predicted track
(:func:`tic3_mav.flown_track.predict_corner_track`, the turns a plane flies from the mission's waypoints and
acceptance radii at its commanded speed) near every no-fly zone, and how close it comes to each (negative: inside).
Only the stretches whose legs pass within reach of a zone (2ρ + the look-ahead + :data:`FLOWN_MARGIN_M`) are flown,
each from two waypoints before, and stretches end at a NAV_LOITER_TURNS (the plane orbits there and leaves on the
tangent). Multirotors fly their legs as straight lines (ArduCopter's corner blend stays within WPNAV_RADIUS of the
vertex, 2 m) and surface vessels their path's points, so their legs (the waypoint evaluation) are their track.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString

from tic3_mav.flown_track import lookahead_m, predict_corner_track
from tic3_mav.mission import MAV_CMD_NAV_WAYPOINT, Mission, arduplane_stored_acceptance_m
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Waypoints

#: The least distance (m) the predicted flown track must keep from a no-fly zone: ArduPilot's FENCE_MARGIN default.
FLOWN_MARGIN_M = 2.0
#: Waypoints flown before a stretch near a zone, so the plane arrives there as it would (on track, turning).
LEAD_IN = 2


@dataclass(frozen=True)
class FlownTrackCheck:
    """How close a vehicle's predicted flown track comes to the no-fly zones (m; negative: inside)."""

    vehicle: str
    min_distance_m: float
    """The least signed distance to any zone (inf: no stretch near a zone, or not a fixed wing)."""
    zone: str | None = None
    x_m: float = math.nan
    y_m: float = math.nan
    stretches: int = 0
    """Stretches of the mission flown (those near a zone)."""

    @property
    def ok(self) -> bool:
        return self.min_distance_m >= FLOWN_MARGIN_M

    def detail(self) -> str:
        if math.isinf(self.min_distance_m):
            return f"{self.vehicle}: no leg near a no-fly zone"
        where = "inside" if self.min_distance_m < 0 else "from"
        return (f"{self.vehicle}: the predicted flown track comes {abs(self.min_distance_m):,.1f} m {where} the no-fly "
                f"zone '{self.zone}' at ({self.x_m:,.0f}, {self.y_m:,.0f}) m (at least {FLOWN_MARGIN_M:g} m outside "
                "is required)")


def mission_acceptance_m(mission: Mission, count: int) -> list[float] | None:
    """The acceptance radius the autopilot holds for each of the mission's ``count`` waypoints (its NAV_WAYPOINT
    items after home, in order; ArduPlane keeps param2 in one byte, whole metres up to 255), or None when the
    mission's waypoint items do not match ``count``."""
    home = 1 if mission.firmware == "ardupilot" and bool(mission.extras.get("has_home_item", True)) else 0
    p2 = [float(it.param2) for it in mission.items[home:] if it.command == MAV_CMD_NAV_WAYPOINT]
    if len(p2) != count:
        return None
    if mission.firmware == "ardupilot":
        return [arduplane_stored_acceptance_m(a) if a > 0 else 0.0 for a in p2]
    return p2


def flown_track_check(problem: Problem, vehicle: Vehicle, waypoints: Waypoints, mission: Mission) -> FlownTrackCheck:
    """The predicted flown track of a fixed wing's mission against the no-fly zones (see the module docstring)."""
    if vehicle.kind.value != "fixed_wing" or not problem.no_fly or waypoints.count < 2:
        return FlownTrackCheck(vehicle.name, math.inf)
    acc = mission_acceptance_m(mission, waypoints.count)
    if acc is None:
        return FlownTrackCheck(vehicle.name, math.inf)
    rho, speed = float(vehicle.turn_radius_m), float(mission.cruise_speed_m_s)
    reach = 2 * rho + lookahead_m(rho, speed) + FLOWN_MARGIN_M
    zones = [(z.name, z.polygon) for z in problem.no_fly]
    union = problem.no_fly_union
    shapely.prepare(union)
    x, y = waypoints.x_m, waypoints.y_m
    n = waypoints.count
    near = [bool(union.dwithin(LineString([(x[i], y[i]), (x[i + 1], y[i + 1])]), reach)) for i in range(n - 1)]
    cuts = sorted({lo.index for lo in waypoints.loiters})
    best = FlownTrackCheck(vehicle.name, math.inf)
    i, stretches = 0, 0
    while i < n - 1:
        if not near[i]:
            i += 1
            continue
        j = i
        while j < n - 1 and near[j]:
            j += 1
        a, b = max(0, i - LEAD_IN), min(n - 1, j + 1)
        # a loiter splits the stretch: the plane leaves its circle on the tangent, not from the previous leg
        bounds = [a] + [c for c in cuts if a < c < b] + [b]
        for s, e in itertools.pairwise(bounds):
            px, py = predict_corner_track(x, y, acc, turn_radius_m=rho, speed_m_s=speed, start=s, stop=e)
            stretches += 1
            pts = shapely.points(px, py)
            for name, poly in zones:
                if poly.is_empty:
                    continue
                d = shapely.distance(poly.boundary, pts)
                inside = shapely.contains_xy(poly, px, py)
                signed = np.where(inside, -d, d)
                k = int(np.argmin(signed))
                if float(signed[k]) < best.min_distance_m:
                    best = FlownTrackCheck(vehicle.name, float(signed[k]), name, float(px[k]), float(py[k]))
        i = j
    return FlownTrackCheck(best.vehicle, best.min_distance_m, best.zone, best.x_m, best.y_m, stretches)
