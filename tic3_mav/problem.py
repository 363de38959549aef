"""The planning problem in the local frame: what every stage after the scenario file works on.

Frame: x east, y north, metres, around the scenario origin (see :mod:`tic3_mav.geo`). Angles are radians,
counter-clockwise from east (the paper's θ "with respect to the y = 0 axis"). Times are seconds from the
scenario's mission start (t = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from tic3_mav.geo import LocalFrame


class VehicleKind(StrEnum):
    FIXED_WING = "fixed_wing"
    MULTIROTOR = "multirotor"
    SURFACE = "surface"


@dataclass(frozen=True)
class DiskFootprint:
    """A sensor that sees a disk of ``radius_m`` on the ground, centred below the vehicle."""

    radius_m: float
    kind: str = "disk"

    @property
    def effective_radius_m(self) -> float:
        """Radius of the disk the planner and the evaluator use."""
        return self.radius_m

    def describe(self) -> str:
        return f"disk r = {_fmt_len(self.radius_m)}"


@dataclass(frozen=True)
class CameraFootprint:
    """A nadir camera, given as QGroundControl's camera settings, at the vehicle's altitude.

    The ground footprint is a ``ground_width_m`` x ``ground_height_m`` rectangle (width across the image's
    long side). Because the vehicle's heading changes, the planner uses the inscribed disk (radius half the
    shorter side): whatever the heading, that disk is seen.
    """

    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int
    altitude_m: float
    kind: str = "camera"

    @property
    def ground_width_m(self) -> float:
        return self.altitude_m * self.sensor_width_mm / self.focal_length_mm

    @property
    def ground_height_m(self) -> float:
        return self.altitude_m * self.sensor_height_mm / self.focal_length_mm

    @property
    def gsd_cm_px(self) -> float:
        """Ground sampling distance in centimetres per pixel (across the image width)."""
        return 100.0 * self.ground_width_m / self.image_width_px

    @property
    def effective_radius_m(self) -> float:
        return 0.5 * min(self.ground_width_m, self.ground_height_m)

    def lane_spacing_m(self, side_overlap: float) -> float:
        """Distance between neighbouring survey lanes (m) for a side overlap fraction: the ground width
        (across track, landscape mounting) times (1 - overlap), as QGroundControl's CameraCalc computes it."""
        return self.ground_width_m * (1.0 - side_overlap)

    def trigger_distance_m(self, front_overlap: float) -> float:
        """Distance between photos along a lane (m) for a front overlap fraction: the ground height (along
        track) times (1 - overlap), QGroundControl's AdjustedFootprintFrontal (DO_SET_CAM_TRIGG_DIST param1)."""
        return self.ground_height_m * (1.0 - front_overlap)

    def describe(self) -> str:
        return (
            f"camera {self.sensor_width_mm:g}x{self.sensor_height_mm:g} mm, f {self.focal_length_mm:g} mm, "
            f"{self.image_width_px}x{self.image_height_px} px -> ground {self.ground_width_m:.0f} x "
            f"{self.ground_height_m:.0f} m at {self.altitude_m:g} m, GSD {self.gsd_cm_px:.2f} cm/px, "
            f"disk r = {_fmt_len(self.effective_radius_m)}"
        )


Footprint = DiskFootprint | CameraFootprint


@dataclass(frozen=True)
class Pose:
    """A position and heading at a time: local metres, radians CCW from east, seconds from mission start."""

    x_m: float
    y_m: float
    heading_rad: float
    t_s: float


@dataclass(frozen=True)
class ExitState:
    """Where and when a vehicle must end its task, with the paper's tolerances α_d (m) and α_t (s).

    ``heading_rad`` is None when the exit heading is free.
    """

    x_m: float
    y_m: float
    t_s: float
    heading_rad: float | None
    distance_tolerance_m: float
    time_tolerance_s: float


#: The launch a vehicle kind has when the scenario does not say: multirotors take off from the ground at their
#: entry (as tic3 always did), fixed wings and vessels are already under way there (the paper's assumption).
DEFAULT_LAUNCH = {"fixed_wing": "airborne", "multirotor": "ground", "surface": "airborne"}


@dataclass(frozen=True)
class Vehicle:
    """One constant-speed Dubins vehicle of the fleet, in the local frame."""

    name: str
    kind: VehicleKind
    sysid: int
    speed_m_s: float
    turn_radius_m: float
    altitude_m: float
    footprint: Footprint
    entry: Pose
    exit: ExitState
    end_action: str = "none"
    launch: str | None = None
    """``"airborne"`` (already flying / under way at the entry at the entry time: the paper's assumption) or
    ``"ground"`` (standing at the launch point: the mission takes off and reaches the entry at the entry time);
    None: the kind's default (:data:`DEFAULT_LAUNCH`)."""

    @property
    def launch_mode(self) -> str:
        """The launch, resolved: ``"airborne"`` or ``"ground"``."""
        return self.launch or DEFAULT_LAUNCH[self.kind.value]

    speed_range_m_s: tuple[float, float] | None = None
    """The speeds the in-flight controller may command (scenario ``speed_range_m_s = [lo, hi]``); None: the
    default band :attr:`speed_band_m_s`."""

    @property
    def speed_band_m_s(self) -> tuple[float, float]:
        """The band schedule keeping commands within: the scenario's, or ±15 % of the planned speed."""
        if self.speed_range_m_s is not None:
            return self.speed_range_m_s
        return 0.85 * self.speed_m_s, 1.15 * self.speed_m_s

    @property
    def footprint_radius_m(self) -> float:
        return self.footprint.effective_radius_m

    @property
    def task_s(self) -> float:
        """T_i = t_exit - t_entry, seconds."""
        return self.exit.t_s - self.entry.t_s

    @property
    def max_curvature_1_m(self) -> float:
        return 1.0 / self.turn_radius_m

    @property
    def sweep_capacity_m2(self) -> float:
        """2·r·v·T: the area a straight sweep over the whole task would see (no overlap, no caps)."""
        return 2.0 * self.footprint_radius_m * self.speed_m_s * self.task_s

    @property
    def straight_line_to_exit_m(self) -> float:
        return math.hypot(self.exit.x_m - self.entry.x_m, self.exit.y_m - self.entry.y_m)


@dataclass(frozen=True)
class PlannerSettings:
    """Planner settings as the scenario's ``[planner]`` table gives them; None means "choose per vehicle"."""

    method: str = "tic3"
    horizon_steps: int = 3
    step_s: float | None = None
    transition_s: float | None = None
    curvature_levels: int = 1
    cell_radius_m: float | None = None
    resolution: float = 0.35
    t_safe_s: float = 600.0
    epsilon_s: float = 1.0
    execute_steps: int = 1
    seed: int = 0
    time_limit_s: float = 60.0
    solver: str = "cbc"
    keep_inside_area: bool = False
    # TIC³ discretisation per vehicle (used when step_s is None): the largest curvature level is
    # 1/max(ρ, planning_radius_factor·r_footprint); a step turns at most turn_per_step_rad at that level and
    # lasts at most T_i/min_steps.
    planning_radius_factor: float = 1.0
    turn_per_step_rad: float = 1.5707963267948966
    min_steps: int = 24
    # a cell counts as seen when its centre is within r_footprint - cell_inset·r_cell (1 = the paper's rule: the
    # cell's disk inside the footprint; applied once, the receding horizon used R - (1 + cell_inset)·r before)
    cell_inset: float = 1.0
    # objective weights: cost-to-go (area swept over covered ground to reach uncovered cells, x this);
    # terminal cost weight (x sweep rate·step·ε, None = 1); allot regions to vehicles for the cost-to-go
    cost_to_go: float = 1.0
    terminal_weight: float | None = None
    regions: bool = True
    # value of a cell in another vehicle's region (x its weight) while that vehicle is still sweeping
    foreign_cell_weight: float = 0.3
    # how cells are allotted to vehicles: "corridor" (only low-slack vehicles get their swath reserved, the
    # others roam), "power" (capacity-balanced power diagram) or "lp" (transport LP)
    allocation: str = "corridor"
    # x value of the unseen cells a straight flight from the end of a sequence would see next
    heading_value: float = 0.5
    # TIC³ search: at most this many settings variants (each a full receding-horizon plan; the best exact
    # coverage wins), fewer when time_limit_s does not allow them by the planner's cost estimate (decided up
    # front, not by the clock: deterministic); 0 = as many as time_limit_s allows, 1 = exactly these settings.
    variants: int = 24
    # worker processes for the search (0 = min(2, CPU count), 1 = in this process)
    workers: int = 0
    # stage IPs with at most this many sequence combinations are solved by exact enumeration (no solver
    # start-up); larger ones go to the solver (0 = always the solver)
    ip_enumerate_max: int = 20000
    # best-response refinement after the search: re-plan one vehicle at a time with the others' whole
    # trajectories fixed (kept when the fleet's exact coverage grows), refine_rounds passes over the
    # fleet, on the refine_top best plans, with refine_share of the time budget, each re-plan tried with
    # refine_tries settings (the plan's own and local perturbations); 0 rounds = off
    refine_rounds: int = 3
    refine_top: int = 4
    refine_share: float = 0.15
    refine_tries: int = 3
    # inside the search, each variant's plan gets one refinement pass of up to this long (s; 0 = only the top ones)
    refine_each_s: float = 4.0
    # beam search over the curvature sequences: keep the best beam_width partial sequences per step
    # (0 = enumerate all 3^horizon, the paper's exhaustive enumeration)
    beam_width: int = 0
    # cost-to-go targets: cells around which a footprint pass sees at least this fraction of open cells
    # (thin leftovers along another vehicle's swath do not pull a vehicle into loops); 0 = any cell
    thin_target: float = 0.7
    # value (x weight) of cells another vehicle plans to see over the rest of its chosen sequence
    intent_weight: float = 0.3
    # safety margins TIC³ plans with, beyond the hard limits the evaluator checks (flown paths deviate from
    # planned ones): same-altitude vehicles are planned d_safe + separation_margin_m apart, None = max(10 %
    # of d_safe, 2 x (waypoint tolerance + 0.5 s of flight at cruise speed)) over the same-altitude vehicles;
    # no-fly zones are inflated by no_fly_margin_m for every planned path, None = per vehicle
    # max(0.1·ρ, 2 x waypoint tolerance) + 2 m (an autopilot's fence margin, e.g. ArduPilot FENCE_MARGIN)
    separation_margin_m: float | None = None
    no_fly_margin_m: float | None = None
    # the global layout stage (tic3_mav.plan.layout): guide routes for the whole fleet chosen together by
    # simulated annealing with layout_share of the budget, flown with Dubins legs; the receding-horizon IP then
    # re-plans vehicles against it with the rest (kept when the fleet's exact coverage grows); False = the
    # receding-horizon search alone. Default 1.0: the whole budget to the layout (measured, work 10: paper
    # 87.1 -> 88.4 %, 8 vehicles 87.4 -> 88.5 %, 16 vehicles 81.0 -> 85.5 % against 0.8 with the re-plans)
    layout: bool = True
    layout_share: float = 1.0
    # what a plan is for: "coverage" (the paper's objective: ground seen by the footprint disk) or "mapping"
    # (photogrammetry: straight parallel lanes, every point photographed with the [mission] side and front
    # overlaps; tic3_mav.plan.mapping); for mapping: the lane heading (compass degrees, None = chosen per
    # cell to minimise turns), a second pass at 90°, and the straight run-in/run-out beyond each lane's photo
    # run (m, None = QGroundControl's default: 10 m multirotor, 30 m otherwise)
    objective: str = "coverage"
    lane_heading_deg: float | None = None
    crosshatch: bool = False
    turnaround_m: float | None = None


#: Default cross-track tolerance of the waypoint legs as a fraction of the footprint radius.
DEFAULT_TOLERANCE_FRACTION = 0.02


def default_tolerance_m(footprint_radius_m: float) -> float:
    """The default cross-track tolerance (m): 2 % of the footprint radius."""
    return DEFAULT_TOLERANCE_FRACTION * footprint_radius_m


@dataclass(frozen=True)
class MissionSettings:
    """How plans become MAVLink missions: the ``[mission]`` table."""

    firmware: str = "ardupilot"
    altitude_frame: str = "relative"
    waypoint_tolerance_m: float | None = None
    # photogrammetric overlaps (fractions) for camera vehicles: side (between lanes) and front (between
    # photos along a lane; the camera trigger distance follows from it)
    side_overlap: float = 0.7
    front_overlap: float = 0.75
    max_items: int | None = None
    """Mission items one vehicle's autopilot stores (home included); None: the firmware's own capacity
    (:func:`tic3_mav.mission.mission_capacity`)."""

    def tolerance_m(self, vehicle: Vehicle) -> float:
        """The cross-track tolerance (m) of ``vehicle``'s waypoint legs: ``waypoint_tolerance_m``, else
        :func:`default_tolerance_m` of its footprint radius. The planner sizes its margins with it."""
        if self.waypoint_tolerance_m is not None:
            return float(self.waypoint_tolerance_m)
        return default_tolerance_m(vehicle.footprint_radius_m)


@dataclass(frozen=True)
class NoFlyZone:
    name: str
    polygon: Polygon


@dataclass(frozen=True)
class Problem:
    """Area Ω, no-fly zones and fleet in the local frame (metres), ready for a planner."""

    name: str
    frame: LocalFrame
    area: Polygon
    no_fly: tuple[NoFlyZone, ...]
    vehicles: tuple[Vehicle, ...]
    d_safe_m: float
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    mission: MissionSettings = field(default_factory=MissionSettings)

    @property
    def no_fly_union(self) -> Polygon:
        """The union of all no-fly polygons (an empty Polygon when there are none)."""
        if not self.no_fly:
            return Polygon()
        return unary_union([z.polygon for z in self.no_fly])

    def outside_area(self) -> Polygon:
        """Everything outside Ω within a frame one Ω-size wide around it (local metres): the obstacle that
        keeps paths inside Ω when ``planner.keep_inside_area`` asks for it."""
        minx, miny, maxx, maxy = self.area.bounds
        pad = max(maxx - minx, maxy - miny)
        return shapely.box(minx - pad, miny - pad, maxx + pad, maxy + pad).difference(self.area)

    @property
    def area_m2(self) -> float:
        return float(self.area.area)

    @property
    def sweep_ceiling_fraction(self) -> float:
        """Σ 2·r·v·T over the fleet divided by the area of Ω, capped at 1: no plan can exceed it by much."""
        return min(1.0, sum(v.sweep_capacity_m2 for v in self.vehicles) / self.area_m2)

    def vehicle(self, name: str) -> Vehicle:
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)

    def with_vehicles(self, names: list[str] | tuple[str, ...]) -> Problem:
        """The same problem restricted to the named vehicles, in the given order."""
        return replace(self, vehicles=tuple(self.vehicle(n) for n in names))

    def with_planner(self, **changes: Any) -> Problem:
        """The same problem with some planner settings changed (keyword-only, names of PlannerSettings)."""
        return replace(self, planner=replace(self.planner, **changes))

    def contains_point(self, x_m: float, y_m: float, *, tolerance_m: float = 1.0) -> bool:
        return bool(self.area.buffer(tolerance_m).covers(Point(x_m, y_m)))


def _fmt_len(m: float) -> str:
    return f"{m / 1000:g} km" if m >= 1000 else f"{m:g} m"
