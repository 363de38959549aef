"""Synthetic plans for the report tests: lawnmower-like polylines flown at each vehicle's speed.

Not a planner: the paths only have to look like plans (lanes, turns, a return to the exit) so the
pictures, tables and the HTML page can be checked. Local metres, seconds from mission start.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from tic3_mav.mission import (
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    Mission,
    MissionItem,
    deg_to_e7,
)
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan, PlanStatus, Trajectory


def polyline_trajectory(name: str, pts: list[tuple[float, float]], speed_m_s: float, *, t0_s: float = 0.0,
                        end_t_s: float | None = None, step_m: float = 5.0) -> Trajectory:
    """The polyline through ``pts`` at constant speed, sampled every ``step_m``; waits at the end until end_t_s."""
    xs, ys = [pts[0][0]], [pts[0][1]]
    for (x0, y0), (x1, y1) in itertools.pairwise(pts):
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / step_m))
        s = np.linspace(0, 1, n + 1)[1:]
        xs += list(x0 + s * (x1 - x0))
        ys += list(y0 + s * (y1 - y0))
    x, y = np.array(xs), np.array(ys)
    d = np.hypot(np.diff(x), np.diff(y))
    t = t0_s + np.concatenate([[0.0], np.cumsum(d)]) / speed_m_s
    h = np.arctan2(np.diff(y), np.diff(x))
    h = np.append(h, h[-1])
    if end_t_s is not None and end_t_s > t[-1] + 1e-6:
        t, x, y, h = np.append(t, end_t_s), np.append(x, x[-1]), np.append(y, y[-1]), np.append(h, h[-1])
    return Trajectory(name, t, x, y, h, np.zeros(len(t)))


def lanes(x_lo: float, x_hi: float, y_lo: float, y_hi: float, spacing_m: float, *, vertical: bool = True
          ) -> list[tuple[float, float]]:
    """Boustrophedon lane end points over the box, lanes ``spacing_m`` apart."""
    pts: list[tuple[float, float]] = []
    if vertical:
        for k, x in enumerate(np.arange(x_lo, x_hi + 1e-6, spacing_m)):
            a, b = (y_lo, y_hi) if k % 2 == 0 else (y_hi, y_lo)
            pts += [(float(x), a), (float(x), b)]
    else:
        for k, y in enumerate(np.arange(y_lo, y_hi + 1e-6, spacing_m)):
            a, b = (x_lo, x_hi) if k % 2 == 0 else (x_hi, x_lo)
            pts += [(a, float(y)), (b, float(y))]
    return pts


def synthetic_plan(problem: Problem, boxes: dict[str, tuple[float, float, float, float, bool]],
                   *, spacing_factor: float = 1.9, method: str = "synthetic") -> Plan:
    """One lawnmower per vehicle over its box (x_lo, x_hi, y_lo, y_hi, vertical), entry -> lanes -> exit."""
    trs = []
    for v in problem.vehicles:
        box = boxes[v.name]
        pts = [(v.entry.x_m, v.entry.y_m), *lanes(*box[:4], spacing_factor * v.footprint_radius_m, vertical=box[4]),
               (v.exit.x_m, v.exit.y_m)]
        trs.append(polyline_trajectory(v.name, pts, v.speed_m_s, t0_s=v.entry.t_s, end_t_s=v.exit.t_s,
                                       step_m=max(5.0, v.speed_m_s * 2.0)))
    return Plan(method, PlanStatus.APPROXIMATE, tuple(trs), problem.planner, runtime_s=1.25)


def small_field_plan(problem: Problem) -> Plan:
    """A synthetic plan for missions/small_field.toml (quad1 west, quad2/quad3 the east arm)."""
    return synthetic_plan(problem, {
        "quad1": (40, 660, 40, 1360, True),
        "quad2": (740, 1460, 40, 290, False),
        "quad3": (740, 1460, 330, 560, False),
    })


def mission_from_trajectory(problem: Problem, tr: Trajectory, *, every: int = 10) -> Mission:
    """A plain ArduPilot multirotor mission (home, takeoff, every n-th sample as a waypoint, land)."""
    v = problem.vehicle(tr.vehicle)
    idx = [*list(range(0, len(tr.t_s), every)), len(tr.t_s) - 1]
    lat, lon = problem.frame.to_wgs84(tr.x_m[idx], tr.y_m[idx])
    items = [MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                         deg_to_e7(lat[0]), deg_to_e7(lon[0]), problem.frame.origin_alt_amsl_m)]
    for k, (la, lo) in enumerate(zip(lat, lon, strict=True)):
        cmd = MAV_CMD_NAV_TAKEOFF if k == 0 else MAV_CMD_NAV_LAND if k == len(lat) - 1 else MAV_CMD_NAV_WAYPOINT
        items.append(MissionItem(len(items), MAV_FRAME_GLOBAL_RELATIVE_ALT, cmd, 0, 1, 0, 0, 0, float("nan"),
                                 deg_to_e7(la), deg_to_e7(lo), v.altitude_m))
    return Mission(v.name, v.sysid, v.kind.value, "ardupilot", float(lat[0]), float(lon[0]),
                   problem.frame.origin_alt_amsl_m, v.speed_m_s, tuple(items), altitude_m=v.altitude_m)


def wobble(tr: Trajectory, amplitude_m: float, *, seed: int = 0) -> Trajectory:
    """A 'flown' version of a trajectory: a smooth cross-track wobble (deterministic)."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * math.pi)
    k = np.arange(len(tr.t_s))
    dx = amplitude_m * np.sin(0.05 * k + phase)
    dy = amplitude_m * np.cos(0.037 * k + phase)
    dx[0] = dy[0] = 0.0
    return Trajectory(tr.vehicle, tr.t_s.copy(), tr.x_m + dx, tr.y_m + dy, tr.heading_rad.copy(),
                      np.zeros(len(tr.t_s)))
