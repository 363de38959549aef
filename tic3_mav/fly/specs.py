"""The simulated vehicles for a plan folder's missions, and the step and recording rates that suit them.

Turns tic3's types (Mission, the scenario's Vehicle) into the test range's :class:`sim.vehicle.VehicleSpec`.
"""

from __future__ import annotations

from collections.abc import Sequence

from sim.vehicle import VehicleSpec, spec_for_mission
from tic3_mav.copter_timing import COPTER_CLIMB_RATE_M_S
from tic3_mav.mission import FIXED_WING_CLIMB_RATE_M_S, Mission, launch_point_m
from tic3_mav.problem import Problem, Vehicle


def spec_from(mission: Mission, vehicle: Vehicle | None, problem: Problem | None) -> VehicleSpec:
    """The simulated vehicle for ``mission``: limits and entry heading from the scenario vehicle when known.

    The vehicle boots at its scenario entry point (converted to WGS84), heading as the entry pose says;
    without a scenario it boots at home heading to its first waypoint.
    """
    if vehicle is None or problem is None:
        return spec_for_mission(mission)
    # An airborne vehicle boots in the air at its entry; a ground-launched one on the ground where it takes off.
    lat, lon = problem.frame.point_to_wgs84(*launch_point_m(vehicle))
    ground = vehicle.launch_mode == "ground"
    return VehicleSpec(name=mission.vehicle, sysid=mission.sysid, kind=mission.kind,
                       airborne_start=not ground,
                       climb_rate_m_s=(FIXED_WING_CLIMB_RATE_M_S if mission.kind == "fixed_wing" else
                                       COPTER_CLIMB_RATE_M_S if mission.kind == "multirotor"
                                       else VehicleSpec.climb_rate_m_s),
                       home_lat_deg=mission.home_lat_deg, home_lon_deg=mission.home_lon_deg,
                       home_alt_amsl_m=mission.home_alt_amsl_m, cruise_speed_m_s=vehicle.speed_m_s,
                       turn_radius_m=vehicle.turn_radius_m, altitude_m=mission.altitude_m,
                       initial_heading_rad=vehicle.entry.heading_rad, firmware=mission.firmware,
                       start_lat_deg=lat, start_lon_deg=lon)


def choose_step_s(specs: Sequence[VehicleSpec], missions: Sequence[Mission]) -> float:
    """A fixed step fine enough for every vehicle: ≤ 1/10 of its time to turn one radian and ≤ half its
    smallest acceptance radius travelled per step; between 0.02 s and 1 s."""
    dt = 1.0
    for s, m in zip(specs, missions, strict=True):
        v = s.cruise_speed_m_s
        if s.turn_radius_m > 0:
            dt = min(dt, 0.1 * s.turn_radius_m / v)
        accepts = [it.param2 for it in m.items if it.command == 16 and it.param2 > 0]
        acc = min(accepts) if accepts else s.acceptance_radius_m
        dt = min(dt, 0.5 * acc / v)
    return float(min(1.0, max(0.02, dt)))


def position_period_s(problem: Problem | None, specs: Sequence[VehicleSpec], step_s: float) -> float:
    """How often positions are recorded: a tenth of the smallest footprint radius travelled, in [step, 1 s]."""
    period = 1.0
    if problem is not None:
        for s in specs:
            with_fp = [v for v in problem.vehicles if v.name == s.name]
            if with_fp:
                period = min(period, 0.1 * with_fp[0].footprint_radius_m / s.cruise_speed_m_s)
    return max(step_s, min(1.0, period))


def mcap_position_period_s(problem: Problem | None) -> float:
    """Positions in replay.mcap: about 3000 per vehicle over the longest task, at most one per second
    (the flown coverage still uses every recorded sample)."""
    longest = max((v.exit.t_s for v in problem.vehicles), default=0.0) if problem is not None else 0.0
    return max(1.0, longest / 3000.0)
