"""The planning problem in the local frame: what every stage after the scenario file works on.

Frame: x east, y north, metres, around the scenario origin (see :mod:`tic3_mav.geo`). Angles are radians,
counter-clockwise from east (the paper's θ "with respect to the y = 0 axis"). Times are seconds from the
scenario's mission start (t = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from enum import StrEnum
from typing import Any, NamedTuple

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
class BudgetSettings:
    """What :func:`tic3_mav.plan.plan` turns into its one :class:`~tic3_mav.plan.termination.Budget`, and the
    worker processes it may spend it on."""

    time_limit_s: float = 60.0
    """The planning budget (s): every planner sizes its work from it by its cost model; ``plan(work_s=)`` /
    ``tic3 plan --work`` replace it with a clock-free work budget."""
    workers: int = 0
    """Worker processes for the layout runs and the receding-horizon search (0 = min(2, CPU count), 1 = in
    this process); the plan does not depend on it."""


@dataclass(frozen=True)
class SafetySettings:
    """The margins every planner plans with beyond the hard limits the evaluator checks (flown paths deviate
    from planned ones); read by :mod:`tic3_mav.plan.safety`."""

    separation_margin_m: float | None = None
    """Same-altitude vehicles are planned d_safe + this apart; None = max(10 % of d_safe, 2 x (waypoint
    tolerance + 0.5 s of flight at cruise speed)) over the same-altitude vehicles."""
    no_fly_margin_m: float | None = None
    """No-fly zones are inflated by this for every planned path; None = per vehicle max(0.1·ρ, 2 x waypoint
    tolerance) + 2 m (an autopilot's fence margin, e.g. ArduPilot FENCE_MARGIN)."""
    keep_inside_area: bool = False
    """Keep whole paths inside Ω, not only the coverage (the evaluator then checks it too)."""


@dataclass(frozen=True)
class HorizonSettings:
    """The paper's receding-horizon parameters (Sec. III): both TIC³'s receding-horizon stage
    (:mod:`tic3_mav.plan.rhc`) and the paper's method as written (``tic3-paper``, :mod:`tic3_mav.plan.paper`)
    read them. None means "choose per vehicle"."""

    horizon_steps: int = 3
    """N: the horizon, in curvature steps."""
    step_s: float | None = None
    """δ1 + δ2: one curvature step (s); None = per vehicle (see :class:`RhcSettings`)."""
    transition_s: float | None = None
    """δ2: the linear change between adjacent curvature levels (s); None = a quarter of the step."""
    curvature_levels: int = 1
    """m: curvatures i/(m·ρ_p), i = -m..m."""
    t_safe_s: float = 600.0
    """Slack (s) above which the terminal cost is 0."""
    epsilon_s: float = 1.0
    """ε in the terminal cost 1/(slack + ε) (s)."""
    cell_radius_m: float | None = None
    """r of the hexagonal disk covering of Ω (m); None = ``resolution`` x the smallest footprint radius."""
    resolution: float = 0.35
    """r as a fraction of the smallest footprint radius, when ``cell_radius_m`` is None."""
    solver: str = "cbc"
    """The stage IPs' solver: ``cbc`` (PuLP's bundled CBC) or ``highs`` (HiGHS through highspy)."""


@dataclass(frozen=True)
class RhcSettings:
    """TIC³'s own receding-horizon stage beyond the paper (:mod:`tic3_mav.plan.rhc`): the per-vehicle
    discretisation, the objective's extra terms, region allocation and the stage IP's enumeration.
    ``tic3-paper`` ignores them."""

    execute_steps: int = 1
    """Steps flown per receding-horizon stage."""
    planning_radius_factor: float = 1.0
    """Per vehicle (``step_s`` None): the largest curvature level is 1/max(ρ, factor·r_footprint)."""
    turn_per_step_rad: float = 1.5707963267948966
    """Per vehicle: a step turns at most this far at the largest curvature level (no scenario key; the
    settings search also tries π/3, :mod:`tic3_mav.plan.rhc.variants`)."""
    min_steps: int = 24
    """Per vehicle: a step lasts at most T_i / min_steps."""
    cell_inset: float = 1.0
    """A cell counts as seen when its centre is within r_footprint - cell_inset·r_cell (1 = the paper's rule:
    the cell's disk inside the footprint; 0 = its centre inside)."""
    cost_to_go: float = 1.0
    """Weight of the cost-to-go (area swept over covered ground to reach uncovered cells); 0 = off."""
    terminal_weight: float | None = None
    """Weight of the terminal cost (x sweep rate·step·ε); None = 1."""
    regions: bool = True
    """Allot regions of Ω to vehicles for the cost-to-go and the cell values."""
    foreign_cell_weight: float = 0.3
    """Value (x its weight) of a cell in another vehicle's region while that vehicle is still sweeping."""
    allocation: str = "corridor"
    """How cells are allotted to vehicles: ``corridor`` (only low-slack vehicles get their swath reserved, the
    others roam), ``power`` (capacity-balanced power diagram) or ``lp`` (transport LP)."""
    heading_value: float = 0.5
    """x value of the unseen cells a straight flight from the end of a sequence would see next; 0 = off."""
    thin_target: float = 0.7
    """Cost-to-go targets: cells around which a footprint pass sees at least this fraction of open cells
    (thin leftovers along another vehicle's swath do not pull a vehicle into loops); 0 = any cell."""
    intent_weight: float = 0.3
    """Value (x weight) of cells another vehicle plans to see over the rest of its chosen sequence (1 = off)."""
    beam_width: int = 0
    """Keep the best beam_width partial sequences per step (0 = enumerate all 3^horizon, as the paper)."""
    ip_enumerate_max: int = 20000
    """Stage IPs with at most this many sequence combinations are solved by exact enumeration (no solver
    start-up); larger ones go to the solver (0 = always the solver). No scenario key."""


@dataclass(frozen=True)
class SearchSettings:
    """TIC³'s search over receding-horizon plans (:mod:`tic3_mav.plan.rhc.search`, ``.refine``): settings
    variants, then best-response refinement (re-plan one vehicle at a time with the others' trajectories
    fixed, kept when the fleet's exact coverage grows). Used when the layout is off, and by the refinement
    after the layout (``layout_share`` < 1)."""

    centre_rule: bool = True
    """``tic3-paper``: its settings search also tries the centre rule (``cell_inset`` = 0, a deviation from the
    paper's eq. 19, docs/planner.md); false = the paper's cell rule only."""
    variants: int = 24
    """At most this many settings variants (each a full receding-horizon plan; the best exact coverage wins),
    fewer when the budget does not allow them by the cost estimate (decided up front: deterministic); 0 = as
    many as the budget allows, 1 = exactly these settings."""
    refine_rounds: int = 3
    """Refinement passes over the fleet; 0 = off."""
    refine_top: int = 4
    """How many of the best search plans are refined."""
    refine_share: float = 0.15
    """Share of the budget kept for the final refinement."""
    refine_tries: int = 3
    """Settings tried per re-plan (the plan's own and local perturbations)."""
    refine_each_s: float = 4.0
    """Inside the search, each variant's plan gets one refinement pass of up to this much work (s; 0 = only
    the top ones)."""


@dataclass(frozen=True)
class LayoutSettings:
    """TIC³'s global layout stage (:mod:`tic3_mav.plan.layout`): guide routes for the whole fleet chosen
    together by simulated annealing, flown with Dubins legs; the receding horizon then re-plans vehicles
    against it with the rest of the budget (kept when the fleet's exact coverage grows)."""

    enabled: bool = True
    """Scenario key ``layout``; False = the receding-horizon search alone."""
    share: float = 1.0
    """Scenario key ``layout_share``: the layout's share of the budget (default 1.0, the whole budget:
    measured, work 10: paper 87.1 -> 88.4 %, 8 vehicles 87.4 -> 88.5 %, 16 vehicles 81.0 -> 85.5 % against
    0.8 with the re-plans)."""


@dataclass(frozen=True)
class MappingSettings:
    """``objective = "mapping"`` (:mod:`tic3_mav.plan.mapping`): photogrammetry lanes."""

    lane_heading_deg: float | None = None
    """The lane heading (compass degrees); None = chosen per cell to minimise turns."""
    crosshatch: bool = False
    """A second pass over every region at 90°."""
    turnaround_m: float | None = None
    """The straight run-in/run-out beyond each lane's photo run (m); None = QGroundControl's default: 10 m
    multirotor, 30 m otherwise."""


#: The groups of :class:`PlannerSettings`, by attribute name.
PLANNER_GROUPS: dict[str, type] = {
    "budget": BudgetSettings, "safety": SafetySettings, "horizon": HorizonSettings, "rhc": RhcSettings,
    "search": SearchSettings, "layout": LayoutSettings, "mapping": MappingSettings}


class PlannerKey(NamedTuple):
    """One planner setting: where it lives in :class:`PlannerSettings` and how the scenario's ``[planner]``
    table gives it (:mod:`tic3_mav.scenario` reads and checks it from this alone)."""

    group: str | None
    """The :data:`PLANNER_GROUPS` attribute holding it; None: a field of :class:`PlannerSettings` itself."""
    field: str
    """Its field name in that group."""
    kind: str | None
    """The scenario key's kind: ``str``, ``int``, ``float``, ``bool`` or a dimension of
    :data:`tic3_mav.checks.UNITS` (``time``, ``length``: given with a unit suffix, the flat name without its
    ``_s``/``_m``); None: no scenario key (set from code)."""
    lo: float | None = None
    """Lowest value (inclusive; ``int``, ``float``). A quantity is positive unless ``nonneg``."""
    hi: float | None = None
    """Highest value (inclusive; ``int``: default :data:`tic3_mav.checks.MAX_INTEGER`)."""
    choices: tuple[str, ...] | None = None
    """The values a ``str`` may take."""
    nonneg: bool = False
    """A quantity that may be 0."""


#: Every planner setting by its flat name (plan.json's ``settings``; :meth:`PlannerSettings.of`; the
#: scenario's ``[planner]`` key, for a quantity without its ``_s``/``_m`` suffix), in the order plan.json has
#: always listed them. **Adding a setting**: its field in a group dataclass and one row here.
PLANNER_SETTINGS: dict[str, PlannerKey] = {
    "method": PlannerKey(None, "method", "str", choices=("tic3", "tic3-paper", "lawnmower")),
    "horizon_steps": PlannerKey("horizon", "horizon_steps", "int", lo=1, hi=30),
    "step_s": PlannerKey("horizon", "step_s", "time"),
    "transition_s": PlannerKey("horizon", "transition_s", "time"),
    "curvature_levels": PlannerKey("horizon", "curvature_levels", "int", lo=1, hi=20),
    "cell_radius_m": PlannerKey("horizon", "cell_radius_m", "length"),
    "resolution": PlannerKey("horizon", "resolution", "float", lo=1e-3, hi=10.0),
    "t_safe_s": PlannerKey("horizon", "t_safe_s", "time"),
    "epsilon_s": PlannerKey("horizon", "epsilon_s", "time"),
    "execute_steps": PlannerKey("rhc", "execute_steps", "int", lo=1, hi=30),
    "seed": PlannerKey(None, "seed", "int", lo=0, hi=2**63 - 1),
    "time_limit_s": PlannerKey("budget", "time_limit_s", "time"),
    "solver": PlannerKey("horizon", "solver", "str", choices=("cbc", "highs")),
    "keep_inside_area": PlannerKey("safety", "keep_inside_area", "bool"),
    "planning_radius_factor": PlannerKey("rhc", "planning_radius_factor", "float", lo=0.05, hi=10.0),
    "turn_per_step_rad": PlannerKey("rhc", "turn_per_step_rad", None),
    "min_steps": PlannerKey("rhc", "min_steps", "int", lo=1),
    "cell_inset": PlannerKey("rhc", "cell_inset", "float", lo=0.0, hi=2.0),
    "cost_to_go": PlannerKey("rhc", "cost_to_go", "float", lo=0.0, hi=10.0),
    "terminal_weight": PlannerKey("rhc", "terminal_weight", "float", lo=0.0, hi=1000.0),
    "regions": PlannerKey("rhc", "regions", "bool"),
    "foreign_cell_weight": PlannerKey("rhc", "foreign_cell_weight", "float", lo=0.0, hi=1.0),
    "allocation": PlannerKey("rhc", "allocation", "str", choices=("corridor", "power", "lp")),
    "heading_value": PlannerKey("rhc", "heading_value", "float", lo=0.0, hi=10.0),
    "variants": PlannerKey("search", "variants", "int", lo=0),
    "centre_rule": PlannerKey("search", "centre_rule", "bool"),
    "workers": PlannerKey("budget", "workers", "int", lo=0),
    "ip_enumerate_max": PlannerKey("rhc", "ip_enumerate_max", None),
    "refine_rounds": PlannerKey("search", "refine_rounds", "int", lo=0),
    "refine_top": PlannerKey("search", "refine_top", "int", lo=1),
    "refine_share": PlannerKey("search", "refine_share", "float", lo=0.0, hi=0.9),
    "refine_tries": PlannerKey("search", "refine_tries", "int", lo=1),
    "refine_each_s": PlannerKey("search", "refine_each_s", "time"),
    "beam_width": PlannerKey("rhc", "beam_width", "int", lo=0),
    "thin_target": PlannerKey("rhc", "thin_target", "float", lo=0.0, hi=1.0),
    "intent_weight": PlannerKey("rhc", "intent_weight", "float", lo=0.0, hi=1.0),
    "separation_margin_m": PlannerKey("safety", "separation_margin_m", "length", nonneg=True),
    "no_fly_margin_m": PlannerKey("safety", "no_fly_margin_m", "length", nonneg=True),
    "layout": PlannerKey("layout", "enabled", "bool"),
    "layout_share": PlannerKey("layout", "share", "float", lo=0.05, hi=1.0),
    "objective": PlannerKey(None, "objective", "str", choices=("coverage", "mapping")),
    "lane_heading_deg": PlannerKey("mapping", "lane_heading_deg", "float", lo=-360.0, hi=360.0),
    "crosshatch": PlannerKey("mapping", "crosshatch", "bool"),
    "turnaround_m": PlannerKey("mapping", "turnaround_m", "length", nonneg=True),
}

#: Every planner setting by its flat name -> (group, field) (:data:`PLANNER_SETTINGS` without the scenario
#: part).
PLANNER_KEYS: dict[str, tuple[str | None, str]] = {k: (s.group, s.field) for k, s in PLANNER_SETTINGS.items()}


@dataclass(frozen=True)
class PlannerSettings:
    """Planner settings as the scenario's ``[planner]`` table gives them, grouped by the stage that reads them.

    The scenario file, plan.json and :meth:`of` / :meth:`changed` / :meth:`Problem.with_planner` use the flat
    names of :data:`PLANNER_KEYS` (``layout_share``, ``refine_rounds``, …); code reads the groups
    (``settings.layout.share``, ``settings.search.refine_rounds``). docs/scenario.md lists every key with its
    group.
    """

    method: str = "tic3"
    """``tic3`` (layout, then the receding horizon), ``tic3-paper`` (the paper's Sec. III as written) or
    ``lawnmower`` (the QGroundControl-style baseline; it has no settings of its own: it reads ``seed`` and
    ``safety``)."""
    objective: str = "coverage"
    """``coverage`` (the paper's objective: ground seen by the footprint disk) or ``mapping`` (photogrammetry:
    straight parallel lanes, every point photographed with the [mission] side and front overlaps)."""
    seed: int = 0
    """Seeds the layout annealing, the settings search and the lawnmower's layouts."""
    budget: BudgetSettings = field(default_factory=BudgetSettings)
    safety: SafetySettings = field(default_factory=SafetySettings)
    horizon: HorizonSettings = field(default_factory=HorizonSettings)
    rhc: RhcSettings = field(default_factory=RhcSettings)
    search: SearchSettings = field(default_factory=SearchSettings)
    layout: LayoutSettings = field(default_factory=LayoutSettings)
    mapping: MappingSettings = field(default_factory=MappingSettings)

    @classmethod
    def of(cls, **flat: Any) -> PlannerSettings:
        """The defaults with some settings given by their flat names (keyword-only, :data:`PLANNER_KEYS`)."""
        return cls().changed(**flat)

    def changed(self, **flat: Any) -> PlannerSettings:
        """These settings with some changed, by their flat names (:data:`PLANNER_KEYS`); an unknown name is a
        TypeError, as for a dataclass constructor."""
        by_group: dict[str | None, dict[str, Any]] = {}
        for k, v in flat.items():
            if k not in PLANNER_KEYS:
                raise TypeError(f"unknown planner setting {k!r}")
            group, name = PLANNER_KEYS[k]
            by_group.setdefault(group, {})[name] = v
        top = by_group.pop(None, {})
        for group, changes in by_group.items():
            assert group is not None
            top[group] = replace(getattr(self, group), **changes)
        return replace(self, **top) if top else self

    def value(self, key: str) -> Any:
        """One setting by its flat name."""
        group, name = PLANNER_KEYS[key]
        return getattr(self if group is None else getattr(self, group), name)

    def flat(self) -> dict[str, Any]:
        """Every setting by its flat name, in :data:`PLANNER_KEYS` order (plan.json's ``settings``)."""
        return {k: self.value(k) for k in PLANNER_KEYS}

    @staticmethod
    def key_fields() -> dict[str, Any]:
        """The :class:`dataclasses.Field` of every flat name (its ``type`` is a string: annotations are lazy)."""
        own = {f.name: f for f in fields(PlannerSettings)}
        by_group = {g: {f.name: f for f in fields(t)} for g, t in PLANNER_GROUPS.items()}
        return {k: (own[n] if g is None else by_group[g][n]) for k, (g, n) in PLANNER_KEYS.items()}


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
        keeps paths inside Ω when ``planner.safety.keep_inside_area`` asks for it."""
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
        """The same problem with some planner settings changed, by their flat names (keyword-only,
        :data:`PLANNER_KEYS`: ``layout=False``, ``refine_rounds=0``, ``time_limit_s=10.0``)."""
        return replace(self, planner=self.planner.changed(**changes))

    def contains_point(self, x_m: float, y_m: float, *, tolerance_m: float = 1.0) -> bool:
        return bool(self.area.buffer(tolerance_m).covers(Point(x_m, y_m)))


def _fmt_len(m: float) -> str:
    return f"{m / 1000:g} km" if m >= 1000 else f"{m:g} m"
