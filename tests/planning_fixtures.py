"""Small planning problems shared by the planner tests (seconds, not minutes). Frame: local metres."""

from __future__ import annotations

import math

from shapely.geometry import box

from tic3_mav.geo import LocalFrame
from tic3_mav.problem import (
    DiskFootprint,
    ExitState,
    NoFlyZone,
    PlannerSettings,
    Pose,
    Problem,
    Vehicle,
    VehicleKind,
)


def fixed_wing(name, sysid, entry, exit_xy, t_exit_s, *, speed=20.0, rho=100.0, r=400.0, alt=100.0) -> Vehicle:
    """A fixed wing entering at ``entry`` = (x, y, heading) at t = 0, due at ``exit_xy`` at ``t_exit_s``
    (α_d 100 m, α_t 30 s), disk footprint of radius ``r``."""
    return Vehicle(name=name, kind=VehicleKind.FIXED_WING, sysid=sysid, speed_m_s=speed, turn_radius_m=rho,
                   altitude_m=alt, footprint=DiskFootprint(r),
                   entry=Pose(entry[0], entry[1], entry[2], 0.0),
                   exit=ExitState(exit_xy[0], exit_xy[1], t_exit_s, None, 100.0, 30.0))


def small_problem(**planner) -> Problem:
    """6 x 4 km field, a no-fly box in the middle, two same-altitude aircraft entering from the south.

    Planner settings default to one receding-horizon run (``variants = 1``, no refinement, no layout stage),
    a 20 s budget; keyword arguments change them."""
    area = box(0, 0, 6000, 4000)
    nf = (NoFlyZone("box", box(2600, 1500, 3400, 2500)),)
    v1 = fixed_wing("a", 1, (1000, 0, math.pi / 2), (1000, 4000), 700.0)
    v2 = fixed_wing("b", 2, (5000, 0, math.pi / 2), (5000, 4000), 700.0)
    planner.setdefault("variants", 1)
    planner.setdefault("refine_rounds", 0)
    planner.setdefault("layout", False)  # the receding-horizon stage alone (test_tic3: the pipeline)
    settings = PlannerSettings.of(time_limit_s=20.0, **planner)
    return Problem("small", LocalFrame.at(0.0, 0.0), area, nf, (v1, v2), d_safe_m=300.0, planner=settings)


def vehicle(name, sysid, *, speed, rho, alt, r, entry, exit_xy, t_exit, kind=VehicleKind.FIXED_WING) -> Vehicle:
    """A vehicle entering at ``entry`` = (x, y, heading) at t = 0, due at ``exit_xy`` at ``t_exit`` (α_d 200 m,
    α_t 30 s), disk footprint of radius ``r``."""
    return Vehicle(name, kind, sysid, speed, rho, alt, DiskFootprint(r), Pose(*entry, 0.0),
                   ExitState(exit_xy[0], exit_xy[1], t_exit, None, 200.0, 30.0))


def lawnmower_problem(**planner) -> Problem:
    """A 30 x 20 km area with a no-fly block; two same-altitude planes and a boat."""
    area = box(0, 0, 30_000, 20_000)
    nofly = NoFlyZone("block", box(13_000, 6_000, 17_000, 14_000))
    vs = (
        vehicle("a", 1, speed=40.0, rho=300.0, alt=500.0, r=1_500.0, entry=(2_000.0, 0.0, math.pi / 2),
                exit_xy=(2_000.0, 20_000.0), t_exit=2_400.0),
        vehicle("b", 2, speed=40.0, rho=300.0, alt=500.0, r=1_500.0, entry=(28_000.0, 20_000.0, -math.pi / 2),
                exit_xy=(28_000.0, 0.0), t_exit=2_400.0),
        vehicle("boat", 3, speed=8.0, rho=50.0, alt=0.0, r=4_000.0, entry=(15_000.0, 0.0, math.pi / 2),
                exit_xy=(20_000.0, 0.0), t_exit=4_000.0,
                kind=VehicleKind.SURFACE),
    )
    return Problem("small", LocalFrame.at(45.0, 7.0), area, (nofly,), vs, d_safe_m=500.0,
                   planner=PlannerSettings.of(method="lawnmower", time_limit_s=4.0, **planner))
