"""Can the fleet map the field at the requested overlaps? The lanes' length against what the camera vehicles fly.

``mapping_capacity(problem) -> MappingCapacity``: for each camera vehicle, the lanes it would fly mapping the
whole ground alone (photo runs, and the flight with run-ins, run-outs and a U-turn per lane), and what it flies
in its task time (speed x (exit time - entry time)); the fleet has the capacity when the shares it can fly add
up to at least the whole ground (Σ flyable_i / needed_i ≥ 1). An estimate before planning (transits to and
from the lanes not counted): the planner decides, and names a vehicle that cannot finish its share.
"""

from __future__ import annotations

from dataclasses import dataclass

from tic3_mav.geo import compass_deg_to_math_rad
from tic3_mav.overlap import mapping_target
from tic3_mav.plan.mapping.lanes import lane_grid
from tic3_mav.plan.mapping.regions import choose_regions, flight_cost_m
from tic3_mav.plan.mapping.survey import survey_geometry
from tic3_mav.problem import CameraFootprint, Problem


@dataclass(frozen=True)
class VehicleCapacity:
    vehicle: str
    lanes: int
    photo_run_km: float  # the photo runs of the lanes alone
    needed_km: float  # with run-ins, run-outs and the turns
    flyable_km: float  # speed x task time
    area_over_spacing_km: float  # Ω's area (holes out) over the lane spacing: the lanes with no extensions

    @property
    def share(self) -> float:
        """The part of the ground this vehicle could map alone in its task time."""
        return self.flyable_km / self.needed_km if self.needed_km > 0 else float("inf")


@dataclass(frozen=True)
class MappingCapacity:
    vehicles: tuple[VehicleCapacity, ...]
    no_camera: tuple[str, ...]
    target_km2: float

    @property
    def fleet_share(self) -> float:
        return sum(v.share for v in self.vehicles)

    @property
    def enough(self) -> bool:
        return self.fleet_share >= 1.0

    @property
    def flyable_km(self) -> float:
        return sum(v.flyable_km for v in self.vehicles)


def mapping_capacity(problem: Problem) -> MappingCapacity:
    """The capacity estimate (see the module docstring)."""
    target = mapping_target(problem)
    heading = (None if problem.planner.mapping.lane_heading_deg is None
               else compass_deg_to_math_rad(problem.planner.mapping.lane_heading_deg))
    out = []
    for v in problem.vehicles:
        if not isinstance(v.footprint, CameraFootprint):
            continue
        g = survey_geometry(problem, v)
        regions = choose_regions(target, g, heading_rad=heading, crosshatch=problem.planner.mapping.crosshatch)
        lanes = [ln for r in regions for row in lane_grid(r, g).lanes for ln in row]
        need = sum(flight_cost_m(r.ground, r.heading_rad, g) for r in regions)
        out.append(VehicleCapacity(v.name, len(lanes), sum(ln.photo_run_m for ln in lanes) / 1000.0, need / 1000.0,
                                   v.speed_m_s * v.task_s / 1000.0,
                                   problem.area_m2 / v.footprint.lane_spacing_m(problem.mission.side_overlap) / 1e3))
    no_cam = tuple(v.name for v in problem.vehicles if not isinstance(v.footprint, CameraFootprint))
    return MappingCapacity(tuple(out), no_cam, float(target.area) / 1e6)


def describe_capacity(problem: Problem, cap: MappingCapacity) -> list[str]:
    """Lines for ``tic3 validate``."""
    m = problem.mission
    lines = [f"  mapping at side {m.side_overlap:.2f} / front {m.front_overlap:.2f}: {cap.target_km2:.3f} km² to map "
             "(Ω without holes and the no-fly zones' unmappable band)"]
    for v in cap.vehicles:
        lines.append(f"    {v.vehicle:<10} alone: {v.lanes} lanes, {v.photo_run_km:,.1f} km of photo runs, "
                     f"{v.needed_km:,.1f} km with run-ins and turns; it flies {v.flyable_km:,.1f} km "
                     f"({100 * v.share:.0f} % of the ground)")
    for n in cap.no_camera:
        lines.append(f"    {n:<10} has no camera: it takes no lanes (flies to its exit)")
    verdict = ("enough" if cap.enough else
               "NOT ENOUGH: the fleet lacks the capacity for these overlaps (raise the altitude, lower the "
               "overlaps, add a camera vehicle or lengthen the task)")
    if len(cap.vehicles) and len({round(v.needed_km, 3) for v in cap.vehicles}) == 1:
        v0 = cap.vehicles[0]
        lines.append(f"    lanes {v0.photo_run_km:,.1f} km (area / lane spacing: {v0.area_over_spacing_km:,.1f} km; "
                     f"{v0.needed_km:,.1f} km flown) vs {cap.flyable_km:,.1f} km flyable by the camera vehicles: "
                     f"{verdict}")
    else:
        lines.append(f"    the camera vehicles together could map {100 * cap.fleet_share:.0f} % of it: {verdict}")
    return lines
