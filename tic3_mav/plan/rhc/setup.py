"""One receding-horizon run's discretisation and state: per-vehicle primitives and horizon
(:func:`vehicle_setup`), the per-vehicle state while planning, the feasible-sequence tree of a stage and the
run's shared state (:class:`RunState`).

Frame: local metres, seconds from mission start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.plan.grid import HexGrid
from tic3_mav.plan.primitives import PrimitiveSet, Segment, primitive_set
from tic3_mav.plan.rhc.cost import step_length_s
from tic3_mav.plan.safety import no_fly_margin_m, separation_margin_m
from tic3_mav.plan.terminal import ExitTimer, exit_timer
from tic3_mav.problem import PlannerSettings, Problem, Vehicle
from tic3_mav.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class VehicleSetup:
    """One vehicle's discretisation: primitives, horizon, sample times per step, lookups."""

    vehicle: Vehicle
    prims: PrimitiveSet
    horizon: int
    sample_tau_s: NDArray[np.float64]
    #: the radius handed to :meth:`HexGrid.seen_by_disk`, which takes the cell's own r off once more (eq. 19):
    #: R - (cell_inset - 1)·r, so cells within R - cell_inset·r of the path are seen (inset applied once)
    seen_radius_m: float
    timer: ExitTimer
    sweep_rate_m2_s: float
    terminal_weight_m2_s: float
    clearance_m: float = 0.0  # no-fly margin + chord sagitta: how far sampled paths keep from a no-fly zone
    no_fly_margin_m: float = 0.0  # the planned clearance to every no-fly zone (see :func:`no_fly_margin_m`)


def vehicle_setup(problem: Problem, v: Vehicle, grid: HexGrid) -> VehicleSetup:
    """Per-vehicle primitives: a planning turn radius suited to the footprint, δ1/δ2 from it and the task.

    With ``step_s`` unset, the largest curvature level turns the vehicle by ``turn_per_step`` over one step
    and a step lasts at most T_i/``min_steps``; ``planning_radius_factor`` x footprint radius (but never
    less than ρ) sets the largest level, so a half turn joins two adjacent sweeps.
    """
    s = problem.planner
    R = v.footprint_radius_m
    rho_p = max(v.turn_radius_m, s.rhc.planning_radius_factor * R)
    step = step_length_s(s, v)
    trans = float(s.horizon.transition_s) if s.horizon.transition_s else 0.25 * step
    trans = min(trans, 0.5 * step)
    hold = step - trans
    # levels: K(ρ_p); ρ_p never tighter than the vehicle can fly
    prims = primitive_set(turn_radius_m=v.turn_radius_m, speed_m_s=v.speed_m_s, m=s.horizon.curvature_levels,
                          hold_s=hold, transition_s=trans, planning_radius_m=rho_p)
    spacing = min(grid.radius_m, 0.5 * R)
    q = max(3, math.ceil(v.speed_m_s * step / spacing))
    tau = step * np.arange(1, q + 1) / q
    # the chords between samples may cut inside an arc by at most its sagitta: keep that much clear
    chord = v.speed_m_s * step / q
    nf_margin = no_fly_margin_m(problem, v)
    clearance = chord * chord * float(np.max(np.abs(prims.levels_1_m))) / 8.0 + 1.0 + nf_margin
    margin = 3.0 * v.turn_radius_m + nf_margin
    timer = exit_timer((v.exit.x_m, v.exit.y_m), [z.polygon for z in problem.no_fly], speed_m_s=v.speed_m_s,
                       turn_radius_m=v.turn_radius_m, margin_m=margin)
    rate = 2.0 * R * v.speed_m_s
    tw = s.rhc.terminal_weight if s.rhc.terminal_weight is not None else 1.0
    return VehicleSetup(v, prims, s.horizon.horizon_steps, tau, R - (s.rhc.cell_inset - 1.0) * grid.radius_m, timer,
                        rate, tw * rate * step * s.horizon.epsilon_s, clearance, nf_margin)


@dataclass
class VehicleState:
    """Mutable per-vehicle state inside one planner run (never escapes :func:`plan_rhc`)."""

    setup: VehicleSetup
    x: float
    y: float
    th: float
    t: float
    level: int
    segments: list[Segment] = field(default_factory=list)
    final: Trajectory | None = None
    done: bool = False
    intent: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    target: tuple[float, float] | None = None
    prefix: Trajectory | None = None  # a kept beginning (refinement), the segments start where it ends
    decisions: list[tuple[float, float, float, float, int]] = field(default_factory=list)
    # committed samples (t, x, y) for separation checks of later decisions
    ct: list[NDArray[np.float64]] = field(default_factory=list)
    cx: list[NDArray[np.float64]] = field(default_factory=list)
    cy: list[NDArray[np.float64]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.setup.vehicle.name

    def committed(self, since_t_s: float = -math.inf
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Committed samples (t, x, y), from the last piece that starts before ``since_t_s`` on."""
        if not self.ct:
            return np.array([self.t]), np.array([self.x]), np.array([self.y])
        k = len(self.ct) - 1
        while k > 0 and self.ct[k][0] > since_t_s:
            k -= 1
        return np.concatenate(self.ct[k:]), np.concatenate(self.cx[k:]), np.concatenate(self.cy[k:])


@dataclass(frozen=True, eq=False)
class SequenceTree:
    """The feasible sequences of one vehicle at one stage: leaves with their cells, costs and samples."""

    leaf_levels: NDArray[np.int64]  # (L, d) level index per step
    leaf_cells: list[NDArray[np.int64]]  # cells newly seen along each leaf's sequence
    leaf_cost: NDArray[np.float64]  # terminal cost + cost-to-go (m²)
    leaf_t: NDArray[np.float64]  # (L, S) sample times
    leaf_x: NDArray[np.float64]
    leaf_y: NDArray[np.float64]
    step_samples: int
    depth: int
    leaf_target: NDArray[np.float64] | None = None  # (L, 2) the cost-to-go target of each leaf


class RunState:
    """What the stages of one receding-horizon run share (built once per run, never escapes it; mutable).

    Fixed for the run: the problem, the grid, the regions and the no-fly union. Changing as the run goes:
    ``bends`` (a corridor vehicle's bend point, dropped once reached), ``seen``, ``states``/``states_done``,
    ``last_targets`` (the cost-to-go targets of the last expansion) and the cached grown geometries.
    """

    def __init__(self, problem: Problem, grid: HexGrid, region: NDArray[np.int64] | None) -> None:
        self.problem = problem
        self.grid = grid
        self.region = region
        nf = [z.polygon for z in problem.no_fly]
        self.no_fly = shapely.unary_union(nf) if nf else None
        self.keep_inside = problem.planner.safety.keep_inside_area
        self.area_cover = problem.area.buffer(1e-6)
        shapely.prepare(self.area_cover)
        self.bends: dict[str, tuple[float, float]] = {}
        self.corridor: frozenset[str] = frozenset()
        self.seen: NDArray[np.bool_] | None = None
        self.states_done: dict[str, bool] = {}
        self.states: list[VehicleState] = []
        self.last_targets: NDArray[np.float64] | None = None
        self._reach: dict[float, NDArray[np.bool_]] = {}
        self._blockers: dict[float, tuple[BaseGeometry | None, BaseGeometry | None]] = {}
        self._grown: dict[float, BaseGeometry | None] = {}
        #: same-altitude vehicles are planned at least this far apart (d_safe + the separation margin)
        self.sep_need_m = problem.d_safe_m + separation_margin_m(problem)

    def grown_no_fly(self, margin_m: float) -> BaseGeometry | None:
        """The no-fly union grown by ``margin_m`` (mitred corners), prepared; None without no-fly zones."""
        if margin_m not in self._grown:
            g = self.no_fly.buffer(margin_m, join_style="mitre", mitre_limit=2.0) if self.no_fly is not None else None
            if g is not None:
                shapely.prepare(g)
            self._grown[margin_m] = g
        return self._grown[margin_m]

    def blockers(self, clearance_m: float) -> tuple[BaseGeometry | None, BaseGeometry | None]:
        """(no-fly grown by the clearance, Ω shrunk by it when paths must stay inside), prepared."""
        if clearance_m not in self._blockers:
            nf = self.no_fly.buffer(clearance_m) if self.no_fly is not None else None
            ins = self.problem.area.buffer(-clearance_m) if self.keep_inside else None
            for g in (nf, ins):
                if g is not None:
                    shapely.prepare(g)
            self._blockers[clearance_m] = (nf, ins)
        return self._blockers[clearance_m]

    def value_for(self, st: VehicleState, states: list[VehicleState]) -> NDArray[np.float64]:
        """Cell values (m²) for ``st``: full weight in its own region, in unassigned cells and in the regions
        of vehicles already flying their final approach; ``foreign_cell_weight`` x weight elsewhere."""
        w = self.grid.weight_m2
        if self.region is None:
            return self._intent(st, states, w.copy())
        me = index_of_vehicle(self, st)
        done = np.array([o.done for o in states] + [True])  # index -1 (unassigned) counts as done
        full = (self.region == me) | done[self.region]
        out = np.where(full, w, self.problem.planner.rhc.foreign_cell_weight * w)
        out = self._intent(st, states, out)
        # a corridor vehicle's cells will be seen on its way: worth nothing to the others meanwhile
        for name in self.corridor:
            k = [v.name for v in self.problem.vehicles].index(name)
            if k != me and not done[k]:
                out[self.region == k] = 0.0
        return out

    def _intent(self, st: VehicleState, states: list[VehicleState], out: NDArray[np.float64]) -> NDArray[np.float64]:
        """Scale by ``intent_weight`` the cells other vehicles plan to see over the rest of their sequences."""
        iw = self.problem.planner.rhc.intent_weight
        if iw < 1.0:
            for o in states:
                if o is not st and not o.done and o.intent.size:
                    out[o.intent] *= iw
        return out

    def reachable_for(self, st: VehicleState) -> NDArray[np.bool_]:
        r = st.setup.seen_radius_m
        if r not in self._reach:
            self._reach[r] = self.reachable(r)
        return self._reach[r]

    def reachable(self, seen_radius_m: float) -> NDArray[np.bool_]:
        """Cells a footprint of this radius can see from some allowed point (not deep inside a no-fly zone)."""
        ok = np.ones(self.grid.n, dtype=bool)
        if self.no_fly is not None:
            pts = shapely.points(self.grid.xy_m)
            deep = shapely.contains(self.no_fly, pts) & (shapely.distance(self.no_fly.boundary, pts) > seen_radius_m)
            ok &= ~deep
        return ok


def index_of_vehicle(ctx: RunState, st: VehicleState) -> int:
    return [v.name for v in ctx.problem.vehicles].index(st.name)


def shorter_horizon(su: VehicleSetup) -> VehicleSetup:
    """The same vehicle with a two-step horizon (used once the time budget is spent): one step of lookahead
    cannot see that a turn toward a no-fly zone needs two level changes to undo, two usually can."""
    if su.horizon <= 2:
        return su
    return VehicleSetup(su.vehicle, su.prims, 2, su.sample_tau_s, su.seen_radius_m, su.timer, su.sweep_rate_m2_s,
                        su.terminal_weight_m2_s, su.clearance_m, su.no_fly_margin_m)


def check_settings(s: PlannerSettings) -> None:
    """Reject settings the planner cannot use, naming the [planner] key."""
    problems = []
    if s.rhc.allocation not in ("corridor", "power", "lp"):
        problems.append(f"planner.allocation must be 'corridor', 'power' or 'lp', got {s.rhc.allocation!r}")
    if s.horizon.solver not in ("cbc", "highs"):
        problems.append(f"planner.solver must be 'cbc' or 'highs', got {s.horizon.solver!r}")
    if s.horizon.horizon_steps < 1 or s.horizon.curvature_levels < 1 or s.rhc.execute_steps < 1:
        problems.append("planner.horizon_steps, curvature_levels and execute_steps must be at least 1")
    if not 0.0 <= s.search.refine_share < 1.0:
        problems.append(f"planner.refine_share must be in [0, 1), got {s.search.refine_share}")
    if problems:
        raise PlanningError("; ".join(problems))


def check_entry_pose(ctx: RunState, v: Vehicle) -> None:
    if ctx.no_fly is not None and ctx.no_fly.buffer(-1e-6).contains(shapely.Point(v.entry.x_m, v.entry.y_m)):
        raise PlanningError(f"vehicle {v.name!r}: its entry point lies inside a no-fly zone")
    if v.exit.t_s <= v.entry.t_s:
        raise PlanningError(f"vehicle {v.name!r}: exit time {v.exit.t_s:.0f} s is not after entry {v.entry.t_s:.0f} s")
