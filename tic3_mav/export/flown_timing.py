"""When a multirotor's mission is flown open loop, where is it when? The firmware's timing, not the plan's.

The planner times a multirotor at constant speed along its Dubins path from its entry at the entry time. Its
mission is flown by ArduCopter otherwise (:mod:`tic3_mav.copter_timing`): it first climbs to altitude at
``WPNAV_SPEED_UP``, flies straight legs between the turn vertices (longer than the planned arcs), accelerates and
brakes at ``WPNAV_ACCEL`` and slows for every corner. On the small field's plan that is 127–288 s late over a
20-minute task, and *differently* late per vehicle, so two same-altitude vehicles the plan keeps apart in time
can meet. This module predicts the flown timing of the missions, lets a mission command the speed (inside the
vehicle's band) that keeps its planned arrival, and says when the missions flown open loop are predicted to miss
their exits or to come closer than d_safe — warnings of ``tic3 plan`` (:meth:`PlanExport.warnings`).

Pure functions; the scenario's local metres, mission seconds.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from tic3_mav.copter_timing import (
    COPTER_ACCEL_M_S2,
    COPTER_CORNER_RADIUS_M,
    COPTER_DESCENT_RATE_M_S,
    route_times_s,
)
from tic3_mav.mission import MAV_CMD_DO_CHANGE_SPEED, Mission, climb_out_s
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Waypoints


@dataclass(frozen=True)
class FlownTiming:
    """A multirotor mission's predicted flight: the time (s) it is at each waypoint (arrival), its holds (s)."""

    vehicle: str
    t_s: tuple[float, ...]
    x_m: tuple[float, ...]
    y_m: tuple[float, ...]
    holds_s: tuple[float, ...]
    climb_s: float
    speed_m_s: float

    @property
    def arrival_t_s(self) -> float:
        """Predicted arrival at the last waypoint (the exit), before any wait there."""
        return self.t_s[-1]

    def position_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where it is at times ``t`` (at its first point before, at its last after; hovering through holds)."""
        times: list[float] = []
        xs: list[float] = []
        ys: list[float] = []
        for i, ti in enumerate(self.t_s):
            times.append(ti)
            xs.append(self.x_m[i])
            ys.append(self.y_m[i])
            if self.holds_s[i] > 0 and i < len(self.t_s) - 1:
                times.append(ti + self.holds_s[i])
                xs.append(self.x_m[i])
                ys.append(self.y_m[i])
        tt = np.asarray(times)
        return np.interp(t, tt, np.asarray(xs)), np.interp(t, tt, np.asarray(ys))


def predict_flown(vehicle: Vehicle, waypoints: Waypoints, speed_m_s: float, *,
                  accel_m_s2: float = COPTER_ACCEL_M_S2,
                  radius_m: float = COPTER_CORNER_RADIUS_M) -> FlownTiming:
    """The predicted open-loop flight of a multirotor's mission through ``waypoints`` at ``speed_m_s``: take-off
    at its entry time, the climb, then the legs as ArduCopter flies them, stopping for each hold."""
    pts = list(zip(waypoints.x_m.tolist(), waypoints.y_m.tolist(), strict=True))
    holds = [0.0] * len(pts) if waypoints.hold_s is None else [float(h) for h in waypoints.hold_s]
    climb = climb_out_s(vehicle)
    # a hold is a stop (route_times_s brakes to rest there and starts again from rest); the holds before each
    # point (not the one at the first point) are added to its arrival
    moving = route_times_s(pts, speed_m_s, stops=[h > 0 for h in holds], accel_m_s2=accel_m_s2, radius_m=radius_m)
    t0 = float(vehicle.entry.t_s) + climb
    held = list(itertools.accumulate((holds[k] if k > 0 else 0.0 for k in range(len(pts) - 1)), initial=0.0))
    times = [t0 + m + h for m, h in zip(moving, held, strict=True)]
    return FlownTiming(vehicle.name, tuple(times), tuple(p[0] for p in pts), tuple(p[1] for p in pts),
                       tuple(holds), climb, speed_m_s)


def timing_speed_m_s(vehicle: Vehicle, waypoints: Waypoints, planned_arrival_t_s: float) -> float:
    """The speed a multirotor's mission commands so that ArduCopter's flight arrives when the plan does: the
    planned speed when that is not late, else the lowest speed of its band (``speed_band_m_s``) that is on time,
    else the band's top."""
    v0 = float(vehicle.speed_m_s)
    top = float(vehicle.speed_band_m_s[1])
    if predict_flown(vehicle, waypoints, v0).arrival_t_s <= planned_arrival_t_s + 0.5 or top <= v0:
        return v0
    if predict_flown(vehicle, waypoints, top).arrival_t_s > planned_arrival_t_s:
        return round(top, 2)
    lo, hi = v0, top
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if predict_flown(vehicle, waypoints, mid).arrival_t_s > planned_arrival_t_s:
            lo = mid
        else:
            hi = mid
    return math.ceil(hi * 10.0) / 10.0  # one decimal, as the mission is written


def with_commanded_speed(mission: Mission, speed_m_s: float) -> Mission:
    """The mission with its DO_CHANGE_SPEED items commanding ``speed_m_s`` (records the planned one)."""
    if abs(speed_m_s - mission.cruise_speed_m_s) < 1e-9:
        return mission
    items = tuple(replace(it, param2=float(speed_m_s)) if it.command == MAV_CMD_DO_CHANGE_SPEED else it
                  for it in mission.items)
    extras = {**mission.extras, "commanded_speed_m_s": float(speed_m_s),
              "commanded_speed_why": "ArduCopter's corners and climb (copter_timing): the planned arrival"}
    return replace(mission, items=items, extras=extras, hover_speed_m_s=float(speed_m_s))


def commanded_speed_m_s(mission: Mission) -> float:
    """The speed the mission's (first) DO_CHANGE_SPEED commands, else its cruise speed."""
    for it in mission.items:
        if it.command == MAV_CMD_DO_CHANGE_SPEED and math.isfinite(it.param2) and it.param2 > 0:
            return float(it.param2)
    return float(mission.cruise_speed_m_s)


def timing_warnings(problem: Problem, flights: list[tuple[Vehicle, FlownTiming, float]]) -> list[str]:
    """Open-loop hazards of multirotor missions: (vehicle, predicted flight, planned arrival) for each.

    - a predicted exit arrival beyond α_t of the plan's;
    - two same-altitude multirotors predicted closer than d_safe (each from the end of its climb; after its last
      waypoint it hovers there — waiting for its exit time, descending to land — or, with no landing, until the
      later one has arrived and α_t more).
    """
    out: list[str] = []
    for v, f, planned in flights:
        late = f.arrival_t_s - planned
        if abs(late) > v.exit.time_tolerance_s:
            out.append(f"{v.name}: flown open loop by ArduCopter (WPNAV_ACCEL {COPTER_ACCEL_M_S2:g} m/s², "
                       f"WPNAV_RADIUS {COPTER_CORNER_RADIUS_M:g} m: corners, acceleration, a {f.climb_s:.0f} s climb) "
                       f"its mission is predicted to reach the exit {late:+.0f} s from the plan's time at "
                       f"{f.speed_m_s:.1f} m/s (α_t {v.exit.time_tolerance_s:g} s); fly it with `tic3 fly` "
                       "(schedule keeping), raise WPNAV_ACCEL / WPNAV_RADIUS, or give it a faster speed_range_m_s")
    if problem.d_safe_m <= 0 or len(flights) < 2:
        return out
    t_end = max(max(f.arrival_t_s, p) + v.exit.time_tolerance_s for v, f, p in flights)
    t_beg = min(float(v.entry.t_s) for v, _, _ in flights)
    grid = np.arange(t_beg, t_end + 0.5, 0.5)
    pos = {v.name: f.position_at(grid) for v, f, _ in flights}
    # at altitude from the end of its climb; a vehicle that lands at its exit (or home) is down after its
    # descent at WPNAV_SPEED_DN (the flown check ends a track when its mission completes, too)
    started = {v.name: (grid >= float(v.entry.t_s) + f.climb_s)
               & (grid <= (f.arrival_t_s + max(planned - f.arrival_t_s, 0.0)
                           + float(v.altitude_m) / COPTER_DESCENT_RATE_M_S
                           if v.end_action in ("land", "rtl") else math.inf))
               for v, f, planned in flights}
    for i, (vi, _, _) in enumerate(flights):
        for vj, _, _ in flights[i + 1:]:
            if not math.isclose(float(vi.altitude_m), float(vj.altitude_m), abs_tol=1e-6):
                continue
            both = started[vi.name] & started[vj.name]
            if not both.any():
                continue
            d = np.hypot(pos[vi.name][0] - pos[vj.name][0], pos[vi.name][1] - pos[vj.name][1])
            d = np.where(both, d, np.inf)
            k = int(np.argmin(d))
            if d[k] < problem.d_safe_m:
                out.append(f"{vi.name}/{vj.name}: flown open loop with ArduCopter's timing (corners, acceleration, "
                           f"climb) their missions are predicted {d[k]:.0f} m apart at t = {grid[k]:.0f} s "
                           f"(d_safe {problem.d_safe_m:g} m): the plan keeps them apart in time, the open-loop "
                           "flight does not; fly them with `tic3 fly` (schedule keeping)")
    return out
