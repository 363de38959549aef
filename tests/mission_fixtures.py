"""Synthetic plans for the mission/export tests: each vehicle flies a verified no-fly-free Dubins transit
from its entry to its exit (with loiters to arrive on time), so tests do not depend on the planner."""

from __future__ import annotations

import numpy as np

from tic3_mav.plan.dubins import route_to_trajectory
from tic3_mav.plan.transit import loiter_until, transit_route
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus, Trajectory


def synthetic_plan(problem: Problem, *, dt_s: float | None = None) -> Plan:
    """A Plan whose trajectories go entry -> exit around the no-fly zones and arrive on time."""
    obs = [z.polygon for z in problem.no_fly]
    trs: list[Trajectory] = []
    for v in problem.vehicles:
        start = (v.entry.x_m, v.entry.y_m, v.entry.heading_rad)
        route = transit_route(start, (v.exit.x_m, v.exit.y_m), v.turn_radius_m, obs)
        assert route is not None, v.name
        route = loiter_until(route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, due_t_s=v.exit.t_s,
                             tolerance_s=v.exit.time_tolerance_s, radius_m=v.turn_radius_m, obstacles=obs)
        step = dt_s if dt_s is not None else max(1.0, v.turn_radius_m / v.speed_m_s / 4)
        trs.append(route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=step))
    return Plan("synthetic", PlanStatus.EXACT, tuple(trs), problem.planner, 0.01,
                np.array([0.0]), np.array([0.0]), PlanDiagnostics(details={"note": "synthetic transit plan for tests"}))


#: Three vehicle kinds over a 3 x 2 km field with a no-fly block: fixed wing (loiter), multirotor (land),
#: surface boat (rtl). Metres, small enough that evaluation takes well under a second.
MIXED_SCENARIO = """\
name = "mixed"

[frame]
origin_lat_deg = 47.3
origin_lon_deg = 8.5
origin_alt_amsl_m = 420
length_unit = "m"

[area]
polygon = [[0, 0], [3000, 0], [3000, 2000], [0, 2000]]

[[no_fly]]
name = "block"
polygon = [[1300, 500], [1700, 500], [1700, 1500], [1300, 1500]]

[fleet]
d_safe_m = 30

[[vehicles]]
name = "wing"
type = "fixed_wing"
speed_m_s = 20
turn_radius_m = 60
altitude_m = 120
footprint = { type = "disk", radius_m = 80 }
entry = { xy = [200, 0], heading_deg = 0, t_s = 0 }
exit = { xy = [2800, 2000], t_min = 8 }

[[vehicles]]
name = "quad"
type = "multirotor"
speed_m_s = 8
turn_radius_m = 5
altitude_m = 60
footprint = { type = "disk", radius_m = 40 }
entry = { xy = [100, 100], heading_deg = 90, t_s = 0 }
exit = { xy = [2900, 1900], t_min = 12 }

[[vehicles]]
name = "boat"
type = "surface"
speed_m_s = 4
turn_radius_m = 10
end_action = "rtl"
footprint = { type = "disk", radius_m = 100 }
entry = { xy = [2900, 100], heading_deg = 270, t_s = 0 }
exit = { xy = [100, 1900], t_min = 20 }
"""


def mixed_scenario(tmp_path):
    """The MIXED_SCENARIO loaded from a file in ``tmp_path``."""
    from tic3_mav.scenario import load_scenario

    p = tmp_path / "mixed.toml"
    p.write_text(MIXED_SCENARIO, encoding="utf-8")
    return load_scenario(p)
