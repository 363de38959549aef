"""The TIC³ receding-horizon planner (eq. 24): one integer program per stage over curvature sequences.

At a stage every vehicle due for a decision enumerates its feasible curvature sequences over the horizon
(:class:`~tic3_mav.plan.primitives.PrimitiveSet` steps between adjacent levels), pruning those that enter a
no-fly zone, leave Ω (when ``keep_inside_area``), come within d_safe of a same-altitude vehicle's committed
path, or can no longer reach the exit in time (terminal cost ∞, eqs. 25-26). One IP then picks a sequence per
vehicle (binary x), with cell variables y ≤ Σ x over the sequences that see the cell, maximising the newly
seen weight of Ω(k-1) minus the terminal costs and a cost-to-go; same-altitude sequence pairs closer than
d_safe at a sampled time exclude each other (x_a + x_b ≤ 1). The first ``execute_steps`` steps are flown,
Ω(k) is updated and the next stage begins. When no sequence keeps the exit reachable the vehicle flies its
final approach: a Dubins route around the no-fly zones (:mod:`tic3_mav.plan.dubins`), lengthened so that it
arrives within α_t of the exit time.

Vehicles may have different step lengths (a slow ship and a fast aircraft): stages are events, and a stage's
IP holds the vehicles whose step ends at that time. Cells only one vehicle's sequences can see enter that
vehicle's sequence coefficients directly, so the IP has y variables only for contested cells (an exact
reformulation); when no cell or conflict couples the deciding vehicles the IP separates and each vehicle's
part is solved by enumeration (also exact); small coupled IPs (``ip_enumerate_max`` combinations) are
enumerated too, larger ones go to CBC or HiGHS through PuLP.

Beyond the paper's terms (each can be switched off; the paper's plain RHC is ``regions = false,
cost_to_go = 0, heading_value = 0, thin_target = 0, intent_weight = 1, cell_inset = 1``):

- safety margins: same-altitude vehicles are planned d_safe + :func:`separation_margin_m` apart and every
  path (sequences, final approach) keeps :func:`no_fly_margin_m` from the no-fly zones; every step end keeps
  a clear turning circle so that the final approach always has a way out;
- per-vehicle discretisation (:func:`vehicle_setup`): the largest curvature level is 1/max(ρ, r_footprint),
  a step turns 90° at that level (at most T_i/24), so a half turn joins adjacent sweeps;
- corridor vehicles (slack v·T - d(entry, exit) below the footprint diameter, the paper's USV) get the best
  single-bend route and its swath reserved (:func:`allocate_regions`); ``allocation = "power"|"lp"`` also
  allots the rest of Ω to the other vehicles;
- a cost-to-go: the area swept uselessly while transiting from the end of a sequence to the nearest
  "thick" uncovered cell (one a footprint pass would see a fair share around) still reachable in time;
- a heading value (unseen cells straight ahead of a sequence's end) and shared intent (cells another
  vehicle plans to see over the rest of its chosen sequence are worth less to the others);
- a settings search (:func:`variants`, worker processes) and a best-response refinement (:func:`refine`:
  one vehicle, or its tail, re-planned with every other trajectory fixed, kept when exact coverage grows),
  both sized up front from the time budget with :func:`estimate_run_s` (deterministic: the clock only cuts
  a much slower machine short, and the plan says so).

Frame: local metres, seconds from mission start.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

import numpy as np
import pulp
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import coverage_fraction, evaluate
from tic3_mav.plan import dubins
from tic3_mav.plan.grid import HexGrid, default_cell_radius_m, hex_grid
from tic3_mav.plan.primitives import PrimitiveSet, Segment, concatenate, primitive_set, sample_segments
from tic3_mav.plan.terminal import ExitTimer, exit_timer, terminal_cost
from tic3_mav.problem import PlannerSettings, Pose, Problem, Vehicle
from tic3_mav.trajectory import Plan, PlanStatus, Trajectory

ProgressFn = Callable[[int, int, float, float], None]


@dataclass(frozen=True, eq=False)
class VehicleSetup:
    """One vehicle's discretisation: primitives, horizon, sample times per step, lookups."""

    vehicle: Vehicle
    prims: PrimitiveSet
    horizon: int
    sample_tau_s: NDArray[np.float64]
    seen_radius_m: float
    timer: ExitTimer
    sweep_rate_m2_s: float
    terminal_weight_m2_s: float
    clearance_m: float = 0.0  # no-fly margin + chord sagitta: how far sampled paths keep from a no-fly zone
    no_fly_margin_m: float = 0.0  # the planned clearance to every no-fly zone (see :func:`no_fly_margin_m`)


#: Cross-track error allowed for in the separation margin: half a second of flight at cruise speed.
ALONG_TRACK_ERROR_S = 0.5

#: An autopilot's fence margin (ArduPilot FENCE_MARGIN defaults to 2 m) added to the no-fly margin.
FENCE_MARGIN_M = 2.0


def separation_margin_m(problem: Problem) -> float:
    """Metres beyond d_safe the planner keeps same-altitude vehicles apart (``planner.separation_margin_m``).

    Default: max(10 % of d_safe, 2 x (waypoint tolerance + :data:`ALONG_TRACK_ERROR_S` of flight)) over the
    vehicles that share an altitude with another: each of two vehicles flies its waypoint legs within the
    tolerance of the plan (cross-track) and may run a little early or late along it.
    """
    s = problem.planner
    if s.separation_margin_m is not None:
        return float(s.separation_margin_m)
    worst = 0.0
    for v in problem.vehicles:
        if any(o is not v and math.isclose(o.altitude_m, v.altitude_m, abs_tol=1e-6) for o in problem.vehicles):
            worst = max(worst, problem.mission.tolerance_m(v) + ALONG_TRACK_ERROR_S * v.speed_m_s)
    return max(0.1 * problem.d_safe_m, 2.0 * worst)


def no_fly_margin_m(problem: Problem, v: Vehicle) -> float:
    """Planned clearance (m) of vehicle ``v``'s paths to every no-fly zone (``planner.no_fly_margin_m``).

    Default: max(0.1·ρ, 2 x waypoint tolerance) + :data:`FENCE_MARGIN_M`: the exported waypoint legs stay
    within the tolerance of the planned path and the autopilot tracks them within about as much again; a
    tenth of the turn radius covers turns overshooting in wind; the autopilot's own fence margin on top.
    """
    s = problem.planner
    if s.no_fly_margin_m is not None:
        return float(s.no_fly_margin_m)
    return max(0.1 * v.turn_radius_m, 2.0 * problem.mission.tolerance_m(v)) + FENCE_MARGIN_M


def _step_s(s: PlannerSettings, v: Vehicle) -> float:
    """δ1 + δ2 of vehicle ``v``: ``step_s``, else a step turning ``turn_per_step_rad`` at the largest level."""
    if s.step_s:
        return float(s.step_s)
    rho_p = max(v.turn_radius_m, s.planning_radius_factor * v.footprint_radius_m)
    step = min(s.turn_per_step_rad * rho_p / v.speed_m_s, v.task_s / s.min_steps)
    # never a step shorter than the vehicle needs to turn at its own limit by that angle
    return max(step, s.turn_per_step_rad * v.turn_radius_m / v.speed_m_s)


#: Seconds per (vehicle stage x sequence x cell of Ω's covering) of one receding-horizon run, measured on
#: the 2-core development machine (one run alone: small field 38 ns, paper scenario 54 ns) and rounded up:
#: the work the search and the refinement do is sized with this, not with the clock. With the conservative
#: refinement estimates a 60 s paper plan takes about 40 s there; a machine loaded by other jobs to half
#: its speed reaches the clock cut (:data:`CLOCK_CUT_FACTOR`).
RUN_COST_S = 60e-9

#: Fixed seconds per run (setup, region allotment, the exact evaluation of the result).
RUN_OVERHEAD_S = 0.5

#: The search sizes its work for this many runs at a time: a constant, not the machine's core count, so that
#: the same scenario and seed give the same plan on any machine.
PLANNED_PARALLELISM = 2

#: The clock cuts the work short only past this multiple of the time budget (a machine much slower than
#: :data:`RUN_COST_S` assumes); the plan is then marked TIMEOUT and ``diagnostics["clock_cut"]`` says where.
CLOCK_CUT_FACTOR = 1.25


def estimate_run_s(problem: Problem, *, vehicles: frozenset[str] | None = None, share: float = 1.0) -> float:
    """Conservative wall seconds of one receding-horizon run of ``problem`` (:data:`RUN_COST_S` model).

    ``vehicles``: only these are planned (a refinement re-plan with the others fixed); ``share``: the
    fraction of their task that is planned (a tail re-plan). A function of the problem and its settings only.
    """
    s = problem.planner
    r = default_cell_radius_m(problem)
    cells = float(problem.area.buffer(r).area) / (1.5 * math.sqrt(3.0) * r * r)
    seqs = sum(3**d for d in range(1, s.horizon_steps + 1))
    if s.beam_width > 0:
        seqs = min(seqs, 3 * s.beam_width * s.horizon_steps)
    work = 0.0
    for v in problem.vehicles:
        if vehicles is not None and v.name not in vehicles:
            continue
        work += math.ceil(share * v.task_s / _step_s(s, v)) * seqs * cells
    return RUN_OVERHEAD_S + RUN_COST_S * work


def vehicle_setup(problem: Problem, v: Vehicle, grid: HexGrid) -> VehicleSetup:
    """Per-vehicle primitives: a planning turn radius suited to the footprint, δ1/δ2 from it and the task.

    With ``step_s`` unset, the largest curvature level turns the vehicle by ``turn_per_step`` over one step
    and a step lasts at most T_i/``min_steps``; ``planning_radius_factor`` x footprint radius (but never
    less than ρ) sets the largest level, so a half turn joins two adjacent sweeps.
    """
    s = problem.planner
    R = v.footprint_radius_m
    rho_p = max(v.turn_radius_m, s.planning_radius_factor * R)
    step = _step_s(s, v)
    trans = float(s.transition_s) if s.transition_s else 0.25 * step
    trans = min(trans, 0.5 * step)
    hold = step - trans
    # levels: K(ρ_p); ρ_p never tighter than the vehicle can fly
    prims = primitive_set(turn_radius_m=v.turn_radius_m, speed_m_s=v.speed_m_s, m=s.curvature_levels,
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
    tw = s.terminal_weight if s.terminal_weight is not None else 1.0
    return VehicleSetup(v, prims, s.horizon_steps, tau, R - s.cell_inset * grid.radius_m, timer, rate,
                        tw * rate * step * s.epsilon_s, clearance, nf_margin)


@dataclass
class _VState:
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
class _Tree:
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


class _Ctx:
    """Read-only things every stage needs (built once per run)."""

    def __init__(self, problem: Problem, grid: HexGrid, region: NDArray[np.int64] | None) -> None:
        self.problem = problem
        self.grid = grid
        self.region = region
        nf = [z.polygon for z in problem.no_fly]
        self.no_fly = shapely.unary_union(nf) if nf else None
        self.keep_inside = problem.planner.keep_inside_area
        self.area_cover = problem.area.buffer(1e-6)
        shapely.prepare(self.area_cover)
        self.bends: dict[str, tuple[float, float]] = {}
        self.corridor: frozenset[str] = frozenset()
        self.neighbours = grid.neighbours()
        self.seen: NDArray[np.bool_] | None = None
        self.states_done: dict[str, bool] = {}
        self.states: list[_VState] = []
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

    def value_for(self, st: _VState, states: list[_VState]) -> NDArray[np.float64]:
        """Cell values (m²) for ``st``: full weight in its own region, in unassigned cells and in the regions
        of vehicles already flying their final approach; ``foreign_cell_weight`` x weight elsewhere."""
        w = self.grid.weight_m2
        if self.region is None:
            return self._intent(st, states, w.copy())
        me = _index_of(self, st)
        done = np.array([o.done for o in states] + [True])  # index -1 (unassigned) counts as done
        full = (self.region == me) | done[self.region]
        out = np.where(full, w, self.problem.planner.foreign_cell_weight * w)
        beta = self.problem.planner.edge_bonus
        if beta > 0 and self.seen is not None:
            # cells next to seen ground, another region or outside Ω are worth more: sweeps hug edges
            nb = self.neighbours
            nbc = np.maximum(nb, 0)
            other = (self.region[nbc] >= 0) & (self.region[nbc] != me)
            closed = np.where(nb >= 0, self.seen[nbc] | other, True)
            out = out * (1.0 + beta * closed.mean(axis=1))
        out = self._intent(st, states, out)
        # a corridor vehicle's cells will be seen on its way: worth nothing to the others meanwhile
        for name in self.corridor:
            k = [v.name for v in self.problem.vehicles].index(name)
            if k != me and not done[k]:
                out[self.region == k] = 0.0
        tb = self.problem.planner.thin_bonus
        if tb > 0 and self.seen is not None:
            # open ground in thin leftovers (strips narrower than a swath along edges and seen ground) is
            # worth more now: passing by later for it would cost a whole pass for part of a swath
            su = st.setup
            reach = su.horizon * su.prims.step_s * su.vehicle.speed_m_s + 2.0 * su.vehicle.footprint_radius_m
            _, near = self.grid.cells_within(np.array([st.x]), np.array([st.y]), reach)
            open_ = (out > 0) & ~self.seen
            near = near[open_[near]]
            if near.size:
                frac = _open_mass_fraction(self.grid, open_, su.seen_radius_m, at=near)
                out[near] *= 1.0 + tb * np.clip(1.0 - frac[near], 0.0, 1.0)
        return out

    def _intent(self, st: _VState, states: list[_VState], out: NDArray[np.float64]) -> NDArray[np.float64]:
        """Scale by ``intent_weight`` the cells other vehicles plan to see over the rest of their sequences."""
        iw = self.problem.planner.intent_weight
        if iw < 1.0:
            for o in states:
                if o is not st and not o.done and o.intent.size:
                    out[o.intent] *= iw
        return out

    def reachable_for(self, st: _VState) -> NDArray[np.bool_]:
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


def _expand(ctx: _Ctx, st: _VState, seen: NDArray[np.bool_], others: list[_VState],
            values: NDArray[np.float64] | None = None) -> _Tree | None:
    """Enumerate the feasible sequences of ``st`` over its horizon (depth shrinks when none reach it)."""
    su = st.setup
    prims = su.prims
    v = su.vehicle
    nlev = len(prims.levels_1_m)
    q = len(su.sample_tau_s)
    grid = ctx.grid
    # nodes of the current depth (vectorised)
    px, py, pth = np.array([st.x]), np.array([st.y]), np.array([st.th])
    plev = np.array([st.level])
    hist_lev = np.zeros((1, 0), dtype=np.int64)
    hist_t = np.zeros((1, 0))
    hist_x = np.zeros((1, 0))
    hist_y = np.zeros((1, 0))
    hist_cells: list[NDArray[np.int64]] = [np.zeros(0, dtype=np.int64)]
    t0 = st.t
    best: tuple | None = None
    same_alt = [o for o in others if math.isclose(o.setup.vehicle.altitude_m, v.altitude_m, abs_tol=1e-6)]
    for d in range(1, su.horizon + 1):
        dl = np.array([-1, 0, 1])
        par = np.repeat(np.arange(len(px)), 3)
        clev = np.repeat(plev, 3) + np.tile(dl, len(px))
        ok = (clev >= 0) & (clev < nlev)
        par, clev = par[ok], clev[ok]
        tau = np.broadcast_to(su.sample_tau_s, (len(par), q))
        xs, ys, ths = prims.advance_step(px[par], py[par], pth[par], plev[par], clev, tau)
        ts = t0 + (d - 1) * prims.step_s + tau
        valid = np.ones(len(par), dtype=bool)
        nf_block, inside = ctx.blockers(su.clearance_m)
        if nf_block is not None or inside is not None:
            coords = np.concatenate([np.stack([px[par], py[par]], -1)[:, None, :], np.stack([xs, ys], -1)], axis=1)
            lines = shapely.linestrings(coords)
            if nf_block is not None:
                valid &= ~shapely.intersects(nf_block, lines)
            if inside is not None:
                # the start may sit on Ω's edge (an entry): the samples must be well inside, the first chord inside
                valid &= shapely.contains(inside, shapely.linestrings(np.stack([xs, ys], -1)))
                valid &= shapely.covers(ctx.area_cover, shapely.linestrings(coords[:, :2, :]))
        ex, ey, eth = xs[:, -1], ys[:, -1], ths[:, -1]
        t_end = t0 + d * prims.step_s
        slack = v.exit.t_s - t_end - su.timer.min_time_s(ex, ey, eth)
        valid &= slack >= 0
        grown = ctx.grown_no_fly(su.no_fly_margin_m)
        if grown is not None:
            # every step end is a possible start of the final approach: it must keep a way out (a turning
            # circle of radius ρ clear of the grown no-fly zones, on which the vehicle can turn to any heading)
            valid &= _escape_clear(grown, ex, ey, eth, v.turn_radius_m)
        for o in same_alt:
            ot, ox, oy = o.committed(since_t_s=float(ts[0, 0]))
            if ot[-1] < ts[0, 0]:
                continue
            oxi = np.interp(ts, ot, ox, left=np.nan, right=np.nan)
            oyi = np.interp(ts, ot, oy, left=np.nan, right=np.nan)
            dist = np.hypot(xs - oxi, ys - oyi)
            close = np.nanmin(np.where(np.isnan(dist), np.inf, dist), axis=1) < ctx.sep_need_m * 1.05
            valid &= ~close
        if not np.any(valid):
            break
        keep = np.nonzero(valid)[0]
        par, clev = par[keep], clev[keep]
        xs, ys, ths, ts, slack = xs[keep], ys[keep], ths[keep], ts[keep], slack[keep]
        pi, ci = grid.seen_by_disk(xs.ravel(), ys.ravel(), su.seen_radius_m)
        node = pi // q
        m = ~seen[ci]
        node, ci = node[m], ci[m]
        order = np.argsort(node, kind="stable")
        node, ci = node[order], ci[order]
        bounds = np.searchsorted(node, np.arange(len(keep) + 1))
        new_cells = [np.unique(ci[bounds[k]:bounds[k + 1]]) for k in range(len(keep))]
        hist_cells = [np.union1d(hist_cells[p], new_cells[k]) for k, p in enumerate(par.tolist())]
        hist_lev = np.concatenate([hist_lev[par], clev[:, None]], axis=1)
        hist_t = np.concatenate([hist_t[par], ts], axis=1)
        hist_x = np.concatenate([hist_x[par], xs], axis=1)
        hist_y = np.concatenate([hist_y[par], ys], axis=1)
        px, py, pth, plev = xs[:, -1], ys[:, -1], ths[:, -1], clev
        beam = ctx.problem.planner.beam_width
        if beam > 0 and len(hist_cells) > beam and d < su.horizon and values is not None:
            # beam search: keep the best partial sequences (same score as the leaves, heading term aside)
            cost = _leaf_cost(ctx, st, seen, values, hist_cells, slack, px, py, pth, t0 + d * prims.step_s,
                              heading=False)
            score = np.array([values[c].sum() for c in hist_cells]) - cost
            top = np.sort(np.argsort(-score, kind="stable")[:beam])
            hist_cells = [hist_cells[k] for k in top.tolist()]
            hist_lev, hist_t, hist_x, hist_y = hist_lev[top], hist_t[top], hist_x[top], hist_y[top]
            px, py, pth, plev, slack = px[top], py[top], pth[top], plev[top], slack[top]
        best = (hist_lev, hist_cells, slack, hist_t, hist_x, hist_y, px, py, pth, d)
    if best is None:
        return None
    hist_lev, leaf_cells, slack, hist_t, hist_x, hist_y, px, py, pth, d = best
    ctx.last_targets = None
    cost = _leaf_cost(ctx, st, seen, values, leaf_cells, slack, px, py, pth, t0 + d * prims.step_s, heading=True)
    return _Tree(hist_lev, leaf_cells, cost, hist_t, hist_x, hist_y, q, d, ctx.last_targets)


def _escape_clear(grown: BaseGeometry, x: NDArray[np.float64], y: NDArray[np.float64], th: NDArray[np.float64],
                  radius_m: float) -> NDArray[np.bool_]:
    """Per pose: whether its left or its right turning circle of ``radius_m`` keeps out of ``grown``."""
    sn, cs = np.sin(th), np.cos(th)
    ok = np.zeros(len(x), dtype=bool)
    for side in (1.0, -1.0):
        c = shapely.points(np.stack([x - side * radius_m * sn, y + side * radius_m * cs], axis=-1))
        ok |= shapely.distance(grown, c) >= radius_m * (1.0 + 1e-6)
    return ok


def _leaf_cost(ctx: _Ctx, st: _VState, seen: NDArray[np.bool_], values: NDArray[np.float64] | None,
               cells: list[NDArray[np.int64]], slack: NDArray[np.float64], px: NDArray[np.float64],
               py: NDArray[np.float64], pth: NDArray[np.float64], t_s: float, *, heading: bool) -> NDArray[np.float64]:
    """Terminal cost (eqs. 25-26, weighted) + cost-to-go - heading value of sequences ending at (px, py, pth)."""
    s = ctx.problem.planner
    su = st.setup
    cost = su.terminal_weight_m2_s * terminal_cost(slack, t_safe_s=s.t_safe_s, epsilon_s=s.epsilon_s)
    if s.cost_to_go > 0:
        cost = cost + s.cost_to_go * _cost_to_go(ctx, st, seen, px, py, t_s)
    if heading and s.heading_value > 0 and values is not None:
        cost = cost - s.heading_value * _heading_value(ctx, st, seen, values, cells, px, py, pth)
    return cost


def _heading_value(ctx: _Ctx, st: _VState, seen: NDArray[np.bool_], values: NDArray[np.float64],
                   leaf_cells: list[NDArray[np.int64]], x: NDArray[np.float64], y: NDArray[np.float64],
                   th: NDArray[np.float64]) -> NDArray[np.float64]:
    """Value (m²) of the unseen cells a straight flight from each leaf's end pose would see next.

    The flight lasts one horizon (clipped to Ω's neighbourhood); cells already in the leaf do not count.
    Rewards sequences that end pointing into uncovered ground rather than at covered ground or a boundary.
    """
    su = st.setup
    length = min(su.horizon, 3) * su.prims.step_s * su.vehicle.speed_m_s
    n = max(2, math.ceil(length / min(ctx.grid.radius_m, 0.5 * su.vehicle.footprint_radius_m)))
    s = length * np.arange(1, n + 1) / n
    xs = x[:, None] + np.cos(th)[:, None] * s[None, :]
    ys = y[:, None] + np.sin(th)[:, None] * s[None, :]
    pi, ci = ctx.grid.seen_by_disk(xs.ravel(), ys.ravel(), su.seen_radius_m)
    leaf = pi // n
    keep = ~seen[ci]
    leaf, ci = leaf[keep], ci[keep]
    out = np.zeros(len(x))
    if leaf.size == 0:
        return out
    key = np.unique(leaf * ctx.grid.n + ci)
    leaf, ci = key // ctx.grid.n, key % ctx.grid.n
    for k in range(len(x)):
        m = leaf == k
        c = ci[m]
        if leaf_cells[k].size:
            c = c[~np.isin(c, leaf_cells[k])]
        out[k] = values[c].sum()
    return out


def _cost_to_go(ctx: _Ctx, st: _VState, seen: NDArray[np.bool_], x: NDArray[np.float64],
                y: NDArray[np.float64], t_s: float) -> NDArray[np.float64]:
    """Area (m²) swept over covered ground while transiting from (x, y) at ``t_s`` to the next uncovered cell.

    Candidate cells: uncovered cells of the vehicle's allotted region (any uncovered cell once its region is
    done) that it can still visit and reach its exit from in time. The next cell minimises the transit
    d(p, c) - r minus ``sweep_order`` x d(c, exit): with sweep_order > 0 the vehicle works from the far
    side of its region back toward its exit. Corridor vehicles (see :func:`allocate_regions`) instead pay
    the route length through their bend point.
    """
    grid = ctx.grid
    su = st.setup
    v = su.vehicle
    per_m = su.sweep_rate_m2_s / v.speed_m_s
    b = ctx.bends.get(st.name)
    ex = v.exit
    if b is not None:
        if math.hypot(st.x - b[0], st.y - b[1]) < 0.25 * v.footprint_radius_m:
            del ctx.bends[st.name]
        else:
            return per_m * (np.hypot(x - b[0], y - b[1]) + math.hypot(b[0] - ex.x_m, b[1] - ex.y_m))
    r = su.seen_radius_m
    budget = v.speed_m_s * (ex.t_s - t_s)
    # slivers at the edge of Ω are not worth a trip: targets are cells at least a third inside Ω
    todo = ~seen & ctx.reachable_for(st) & (grid.weight_m2 >= np.pi * grid.radius_m**2 / 3.0)
    dexit = np.hypot(grid.xy_m[:, 0] - ex.x_m, grid.xy_m[:, 1] - ex.y_m)
    beta = ctx.problem.planner.sweep_order
    if ctx.region is not None:
        me = _index_of(ctx, st)
        for name in ctx.corridor:
            k = [u.name for u in ctx.problem.vehicles].index(name)
            if k != me and not ctx.states_done.get(name, False):
                todo = todo & (ctx.region != k)
        mine = todo & (ctx.region == me)
        if np.any(mine):
            todo = mine
    thin = ctx.problem.planner.thin_target
    if thin > 0 and np.any(todo):
        # a pass over the target should see a fair share of a footprint's worth of open cells; tested on
        # the cells nearest the sequences' ends first (the target is the nearest thick one), then on all
        cand = np.nonzero(todo)[0]
        dn = np.min((x[:, None] - grid.xy_m[cand, 0][None, :]) ** 2 + (y[:, None] - grid.xy_m[cand, 1][None, :]) ** 2,
                    axis=0)
        near = cand[np.argsort(dn, kind="stable")[:96]]
        frac = _open_mass_fraction(grid, todo, su.seen_radius_m, at=near)
        if not np.any(frac[near] >= thin) and len(near) < len(cand):
            frac = _open_mass_fraction(grid, todo, su.seen_radius_m)
            thick = todo & (frac >= thin)
        else:
            thick = np.zeros(grid.n, dtype=bool)
            thick[near[frac[near] >= thin]] = True
        if np.any(thick):
            todo = thick
    claim = ctx.problem.planner.claim_radius_factor
    if claim > 0 and np.any(todo):
        # targets other vehicles are heading for are theirs (no two vehicles race for the same ground)
        free = todo.copy()
        for o in ctx.states:
            if o is st or o.done or o.target is None:
                continue
            rc = claim * o.setup.vehicle.footprint_radius_m
            free &= np.hypot(grid.xy_m[:, 0] - o.target[0], grid.xy_m[:, 1] - o.target[1]) > rc
        if np.any(free):
            todo = free
    if not np.any(todo):
        ctx.last_targets = None
        return np.zeros(len(x))
    idx = np.nonzero(todo)[0]
    c = grid.xy_m[idx]
    d = np.sqrt((x[:, None] - c[None, :, 0]) ** 2 + (y[:, None] - c[None, :, 1]) ** 2)
    lam = ctx.problem.planner.potential_length
    if lam > 0:
        # potential field: uncovered own mass nearby, discounted with distance (a smooth, less myopic pull)
        pot = np.exp(-np.maximum(d - r, 0.0) / (lam * v.footprint_radius_m)) @ grid.weight_m2[idx]
        return -pot
    hop = np.maximum(d - r, 0.0)
    late = hop + np.maximum(dexit[idx] - r, 0.0)[None, :] > budget
    score = np.where(late, np.inf, hop - beta * dexit[idx][None, :])
    best = np.min(score, axis=1)
    ctx.last_targets = c[np.argmin(score, axis=1)]
    if not np.all(np.isfinite(best)):
        return np.where(np.isfinite(best), per_m * best, 0.0) if np.any(np.isfinite(best)) else np.zeros(len(x))
    return per_m * best


def _open_mass_fraction(grid: HexGrid, open_: NDArray[np.bool_], radius_m: float, *,
                        at: NDArray[np.int64] | None = None) -> NDArray[np.float64]:
    """Per cell (the open ones, or those in ``at``): weight of open cells with centres within ``radius_m``
    over that of a full disk of cells (0 elsewhere)."""
    idx = np.nonzero(open_)[0] if at is None else at
    out = np.zeros(grid.n)
    if idx.size == 0 or radius_m <= 0:
        return out
    pi, ci = grid.cells_within(grid.xy_m[idx, 0], grid.xy_m[idx, 1], radius_m)
    keep = open_[ci]
    mass = np.bincount(pi[keep], weights=grid.weight_m2[ci[keep]], minlength=idx.size)
    full = math.pi * radius_m**2 / (1.5 * math.sqrt(3.0) * grid.radius_m**2) * math.pi * grid.radius_m**2
    out[idx] = mass / full
    return out


def _index_of(ctx: _Ctx, st: _VState) -> int:
    return [v.name for v in ctx.problem.vehicles].index(st.name)


def _solve_stage(ctx: _Ctx, trees: list[_Tree], states: list[_VState], values: list[NDArray[np.float64]], *,
                 time_limit_s: float, diag: dict) -> list[int]:
    """Pick one leaf per deciding vehicle: the stage IP (exact; separates when nothing couples them)."""
    n = len(trees)
    # contested cells: seen by leaves of two or more vehicles
    owner_sets = [np.unique(np.concatenate(t.leaf_cells)) if t.leaf_cells else np.zeros(0, np.int64) for t in trees]
    if n > 1:
        allc = np.concatenate(owner_sets)
        uc, cnt = np.unique(allc, return_counts=True)
        contested = uc[cnt > 1]
    else:
        contested = np.zeros(0, dtype=np.int64)
    # conflicts between same-altitude deciding vehicles
    conflicts: list[tuple[int, int, int, int]] = []
    dsafe = ctx.sep_need_m
    for a in range(n):
        for b in range(a + 1, n):
            va, vb = states[a].setup.vehicle, states[b].setup.vehicle
            if not math.isclose(va.altitude_m, vb.altitude_m, abs_tol=1e-6):
                continue
            ta, tb = trees[a], trees[b]
            # compare at a's sample times (interpolating b)
            lo = max(ta.leaf_t[0, 0], tb.leaf_t[0, 0])
            hi = min(ta.leaf_t[0, -1], tb.leaf_t[0, -1])
            if hi < lo:
                continue
            tt = ta.leaf_t[0][(ta.leaf_t[0] >= lo) & (ta.leaf_t[0] <= hi)]
            ax = np.array([np.interp(tt, ta.leaf_t[i], ta.leaf_x[i]) for i in range(len(ta.leaf_t))])
            ay = np.array([np.interp(tt, ta.leaf_t[i], ta.leaf_y[i]) for i in range(len(ta.leaf_t))])
            bx = np.array([np.interp(tt, tb.leaf_t[j], tb.leaf_x[j]) for j in range(len(tb.leaf_t))])
            by = np.array([np.interp(tt, tb.leaf_t[j], tb.leaf_y[j]) for j in range(len(tb.leaf_t))])
            dmin = np.min(np.hypot(ax[:, None, :] - bx[None, :, :], ay[:, None, :] - by[None, :, :]), axis=2)
            for i, j in zip(*np.nonzero(dmin < dsafe * 1.05), strict=True):
                conflicts.append((a, int(i), b, int(j)))
    cset = set(contested.tolist())
    coef = []
    for t, wv in zip(trees, values, strict=True):
        vals = np.empty(len(t.leaf_cells))
        for i, cells in enumerate(t.leaf_cells):
            own = cells[~np.isin(cells, contested)] if cset else cells
            vals[i] = wv[own].sum() - t.leaf_cost[i]
        coef.append(vals)
    grid_w = np.max(np.array(values), axis=0)
    if len(contested) == 0 and not conflicts:
        diag["separable_stages"] += 1
        return [int(np.argmax(c)) for c in coef]
    sizes = [len(t.leaf_cells) for t in trees]
    if math.prod(sizes) <= ctx.problem.planner.ip_enumerate_max:
        diag["ip_enumerated"] += 1
        return _enumerate_stage(trees, coef, contested, grid_w, conflicts)
    # the IP
    scale = 1.0 / max(float(grid_w.max()), 1.0)
    prob = pulp.LpProblem("tic3_stage", pulp.LpMaximize)
    x = [[pulp.LpVariable(f"x_{a}_{i}", cat="Binary") for i in range(len(trees[a].leaf_cells))] for a in range(n)]
    ys = {int(c): pulp.LpVariable(f"y_{int(c)}", lowBound=0, upBound=1) for c in contested}
    seers: dict[int, list[pulp.LpVariable]] = {c: [] for c in ys}
    for a in range(n):
        for i, cells in enumerate(trees[a].leaf_cells):
            for c in cells[np.isin(cells, contested)].tolist():
                seers[c].append(x[a][i])
    obj = pulp.lpSum(float(coef[a][i]) * scale * x[a][i] for a in range(n) for i in range(len(x[a])))
    obj += pulp.lpSum(float(grid_w[c]) * scale * ys[c] for c in ys)
    prob += obj
    for a in range(n):
        prob += pulp.lpSum(x[a]) == 1
    for c, yv in ys.items():
        prob += yv <= pulp.lpSum(seers[c])
    for a, i, b, j in conflicts:
        prob += x[a][i] + x[b][j] <= 1
    solver_name = ctx.problem.planner.solver
    t0 = time.perf_counter()
    if solver_name == "highs":
        solver = pulp.HiGHS(msg=False, timeLimit=time_limit_s)
        with _quiet_stdout():  # highspy prints its banner on every model, whatever msg says
            prob.solve(solver)
    else:
        solver = pulp.PULP_CBC_CMD(msg=False, timeLimit=max(1, math.ceil(time_limit_s)))
        prob.solve(solver)
    dt = time.perf_counter() - t0
    diag["ip_solves"] += 1
    diag["ip_solve_s"].append(round(dt, 4))
    diag["ip_sizes"].append({"binaries": sum(len(r) for r in x), "cells": len(ys), "conflicts": len(conflicts)})
    pick = []
    for a in range(n):
        vals = [pulp.value(xv) or 0.0 for xv in x[a]]
        k = int(np.argmax(vals))
        if vals[k] < 0.5:  # no integer solution reported (time limit): fall back to the best own value
            k = int(np.argmax(coef[a]))
        pick.append(k)
    return pick


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence the process's stdout (file descriptor 1) for a solver library that writes to it directly."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _enumerate_stage(trees: list[_Tree], coef: list[NDArray[np.float64]], contested: NDArray[np.int64],
                     grid_w: NDArray[np.float64], conflicts: list[tuple[int, int, int, int]]) -> list[int]:
    """The stage IP solved exactly by enumerating every combination (small instances: no solver start-up).

    Same model as the PuLP IP: Σ own coefficients + the weight of each contested cell seen by a chosen
    sequence, over combinations that violate no conflict constraint; ties go to the first combination.
    """
    n = len(trees)
    sizes = [len(t.leaf_cells) for t in trees]
    grids = np.meshgrid(*[np.arange(k) for k in sizes], indexing="ij")
    combo = np.stack([g.ravel() for g in grids], axis=1)  # (K, n)
    total = np.zeros(len(combo))
    for a in range(n):
        total += coef[a][combo[:, a]]
    if len(contested):
        pos = {int(c): j for j, c in enumerate(contested.tolist())}
        seen_any = np.zeros((len(combo), len(contested)), dtype=bool)
        for a, t in enumerate(trees):
            cover = np.zeros((sizes[a], len(contested)), dtype=bool)
            for i, cells in enumerate(t.leaf_cells):
                js = [pos[c] for c in cells.tolist() if c in pos]
                cover[i, js] = True
            seen_any |= cover[combo[:, a]]
        total += seen_any.astype(float) @ grid_w[contested]
    for a, i, b, j in conflicts:
        total[(combo[:, a] == i) & (combo[:, b] == j)] = -np.inf
    k = int(np.argmax(total))
    if not np.isfinite(total[k]):  # every combination conflicts: the least bad own choice per vehicle
        return [int(np.argmax(c)) for c in coef]
    return [int(v) for v in combo[k]]


def _commit(st: _VState, tree: _Tree, leaf: int, steps: int, seen: NDArray[np.bool_], grid: HexGrid) -> None:
    """Fly the first ``steps`` steps of the chosen leaf: append segments, move the state, mark cells seen."""
    su = st.setup
    prims = su.prims
    q = tree.step_samples
    k = min(steps, tree.depth)
    lev = st.level
    for j in range(k):
        nl = int(tree.leaf_levels[leaf, j])
        st.segments.extend(prims.step_segments(lev, nl))
        lev = nl
    xs = tree.leaf_x[leaf, : k * q]
    ys = tree.leaf_y[leaf, : k * q]
    ts = tree.leaf_t[leaf, : k * q]
    # exact end pose: integrate the committed steps (samples of the tree are exact, the heading too)
    end_pose = _end_pose(st, tree, leaf, k)
    st.x, st.y, st.th = end_pose
    st.t = st.t + k * prims.step_s
    st.level = lev
    st.decisions.append((st.t, st.x, st.y, st.th, st.level))
    st.ct.append(ts)
    st.cx.append(xs)
    st.cy.append(ys)
    _, ci = grid.seen_by_disk(xs, ys, su.seen_radius_m)
    seen[ci] = True
    cells = tree.leaf_cells[leaf]
    st.intent = cells[~seen[cells]]
    st.target = None if tree.leaf_target is None else (float(tree.leaf_target[leaf, 0]),
                                                        float(tree.leaf_target[leaf, 1]))


def _end_pose(st: _VState, tree: _Tree, leaf: int, k: int) -> tuple[float, float, float]:
    prims = st.setup.prims
    x, y, th, lev = np.array([st.x]), np.array([st.y]), np.array([st.th]), st.level
    for j in range(k):
        nl = int(tree.leaf_levels[leaf, j])
        xa, ya, tha = prims.advance_step(x, y, th, np.array([lev]), np.array([nl]), np.array([[prims.step_s]]))
        x, y, th, lev = xa[:, 0], ya[:, 0], tha[:, 0], nl
    return float(x[0]), float(y[0]), float(th[0])


def _final_approach(ctx: _Ctx, st: _VState) -> None:
    """Fly to the exit now: a Dubins route around the no-fly zones, timed to arrive within α_t of t_exit.

    The route keeps the vehicle's no-fly margin (the same grown zones the sequences were checked against)
    and, where some timing of it can, d_safe + the separation margin from the committed paths of the
    same-altitude vehicles.
    """
    v = st.setup.vehicle
    dt = max(0.5, min(5.0, 0.2 * v.turn_radius_m / v.speed_m_s))
    same_alt = [o for o in ctx.states if o is not st
                and math.isclose(o.setup.vehicle.altitude_m, v.altitude_m, abs_tol=1e-6)]
    others = [o.committed(since_t_s=st.t) for o in same_alt]
    others = [c for c in others if c[0][-1] >= st.t]

    def separation(route: dubins.Route) -> float:
        """Smallest distance to a committed same-altitude path minus the planned separation (m)."""
        if not others:
            return math.inf
        tr = dubins.route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=st.t, dt_s=dt)
        worst = math.inf
        for ot, ox, oy in others:
            oxi = np.interp(tr.t_s, ot, ox, left=np.nan, right=np.nan)
            oyi = np.interp(tr.t_s, ot, oy, left=np.nan, right=np.nan)
            d = np.hypot(tr.x_m - oxi, tr.y_m - oyi)
            d = d[~np.isnan(d)]
            if d.size:
                worst = min(worst, float(d.min()))
        return worst - ctx.sep_need_m

    route = timed_exit_route(ctx.problem, v, (st.x, st.y, st.th), st.t, margin_m=st.setup.no_fly_margin_m,
                             score=separation if others else None)
    st.final = dubins.route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=st.t, dt_s=dt)
    st.done = True


def route_obstacles(problem: Problem, v: Vehicle, near: Sequence[tuple[float, float]], *,
                    margin_m: float | None = None) -> list[BaseGeometry]:
    """What a route of ``v`` must not enter (local metres): the no-fly zones grown by ``margin_m`` (default
    :func:`no_fly_margin_m`; less where a point of ``near`` is closer than that: 0.9 x its distance), and
    Ω's outside when ``planner.keep_inside_area`` asks for it."""
    m = no_fly_margin_m(problem, v) if margin_m is None else float(margin_m)
    obstacles: list[BaseGeometry] = []
    if problem.no_fly and m > 0:
        raw = problem.no_fly_union
        m = min(m, 0.9 * min(float(raw.distance(shapely.Point(p))) for p in near))
        obstacles.append(raw.buffer(m, join_style="mitre", mitre_limit=2.0) if m > 0 else raw)
    else:
        obstacles.extend(z.polygon for z in problem.no_fly)
    if problem.planner.keep_inside_area:
        obstacles.append(problem.outside_area())
    return obstacles


def timed_exit_route(problem: Problem, v: Vehicle, pose: tuple[float, float, float], t0_s: float, *,
                     margin_m: float | None = None,
                     score: Callable[[dubins.Route], float] | None = None) -> dubins.Route:
    """A clear Dubins route from ``pose`` at ``t0_s`` to ``v``'s exit arriving within half of α_t of t_exit.

    The shortest transit (:func:`dubins.transit_route`) lengthened by :func:`dubins.loiter_until`; when that
    cannot hit the window (a wait shorter than a loiter circle), an initial turn of angle φ (radius ρ to 2ρ,
    either side) is prepended and φ scanned: the route's length varies continuously with φ from the shortest
    transit to one full circle longer, so some φ lands in the window. The no-fly zones are grown by
    ``margin_m`` (default :func:`no_fly_margin_m`; less where the pose or the exit is closer than that).
    When no direct transit exists (a pose facing a zone) the pre-turn scan also looks for one. ``score``
    (e.g. a separation margin) accepts a timed route when it is >= 0; when none is, the best scored one.
    Raises PlanningError when there is no route.
    """
    ex = v.exit
    obstacles = route_obstacles(problem, v, [(pose[0], pose[1]), (ex.x_m, ex.y_m)], margin_m=margin_m)
    tol = 0.5 * ex.time_tolerance_s
    goal = (ex.x_m, ex.y_m)

    def transit(p: tuple[float, float, float]) -> dubins.Route | None:
        return dubins.transit_route(p, goal, v.turn_radius_m, obstacles, goal_heading=ex.heading_rad)

    circle_s = 2 * np.pi * v.turn_radius_m / v.speed_m_s

    def timed(route: dubins.Route, *, short_waits: bool = True) -> dubins.Route | None:
        arrive = t0_s + route.length_m / v.speed_m_s
        if abs(arrive - ex.t_s) <= tol:
            return route
        if arrive > ex.t_s:
            return None
        if not short_waits and ex.t_s - arrive < circle_s:
            return None  # the caller's turn-angle scan handles waits shorter than a loiter circle
        try:
            out = dubins.loiter_until(route, speed_m_s=v.speed_m_s, t0_s=t0_s, due_t_s=ex.t_s, tolerance_s=tol,
                                      radius_m=v.turn_radius_m, obstacles=obstacles)
        except ValueError:
            return None
        return out if abs(t0_s + out.length_m / v.speed_m_s - ex.t_s) <= tol + 1e-6 else None

    def scan(*, want_timed: bool) -> Iterator[dubins.Route]:
        for scale in (1.0, 1.5, 2.0):
            radius = scale * v.turn_radius_m
            for left in (True, False):
                k = (1.0 if left else -1.0) / radius
                for phi in np.linspace(0.0, 2 * np.pi, 145)[1:]:
                    pre = dubins.Route(pose, (dubins.Segment(k, float(phi) * radius),), "turn")
                    if not dubins.route_clear(pre, obstacles):
                        continue
                    rest = transit(pre.end_pose())
                    if rest is None:
                        continue
                    if not want_timed:
                        yield pre.then(rest)
                        return
                    got = timed(pre.then(rest), short_waits=False)
                    if got is not None:
                        yield got

    base = transit(pose)
    if base is None:
        # facing a zone: turn first (on a clear circle) until a transit exists
        base = next(scan(want_timed=False), None)
    if base is None:
        raise PlanningError(f"vehicle {v.name!r}: no route to its exit avoiding the no-fly zones from "
                            f"({pose[0]:.0f}, {pose[1]:.0f}) m at t = {t0_s:.0f} s")
    if t0_s + base.length_m / v.speed_m_s > ex.t_s + ex.time_tolerance_s:
        raise PlanningError(f"vehicle {v.name!r}: cannot reach its exit by t = {ex.t_s:.0f} s "
                            f"(needs {base.length_m / v.speed_m_s:.0f} s from t = {t0_s:.0f} s)")
    first: dubins.Route | None = timed(base)
    best: tuple[float, dubins.Route] | None = None
    if first is not None:
        if score is None:
            return first
        best = (score(first), first)
        if best[0] >= 0:
            return first
    for n_seen, got in enumerate(scan(want_timed=True)):
        if score is None:
            return got
        sc = score(got)
        if sc >= 0:
            return got
        if best is None or sc > best[0]:
            best = (sc, got)
        if n_seen >= 48:  # enough alternatives tried
            break
    # last resort: the best timed route, else the shortest transit arriving early (reported by the exit check)
    return best[1] if best is not None else base


def _trajectory(st: _VState) -> Trajectory:
    v = st.setup.vehicle
    parts = []
    start = v.entry
    if st.prefix is not None:
        parts.append(st.prefix)
        pre = st.prefix
        start = Pose(float(pre.x_m[-1]), float(pre.y_m[-1]), float(pre.heading_rad[-1]), pre.end_t_s)
    if st.segments:
        parts.append(sample_segments(v.name, start, v.speed_m_s, st.segments, max_spacing_m=2000.0))
    if st.final is not None:
        parts.append(st.final)
    if not parts:
        raise PlanningError(f"vehicle {v.name!r}: no trajectory")
    tr = concatenate(parts) if len(parts) > 1 else parts[0]
    return Trajectory(tr.vehicle, tr.t_s, tr.x_m, tr.y_m, np.unwrap(tr.heading_rad), tr.curvature_1_m)


def detour_m(v: Vehicle, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Extra travel (m) vehicle ``v`` needs beyond its entry-exit distance to bring each cell into its footprint.

    min over points p at footprint radius r from the cell of d(entry, p) + d(p, exit) - d(entry, exit)
    (16 directions), floored at 0; 0 inside the corridor the straight entry-exit flight sees. A cell is
    reachable when this is within the vehicle's slack v·T - d(entry, exit).
    """
    ang = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    r = v.footprint_radius_m
    px = xy_m[:, 0:1] + r * np.cos(ang)[None, :]
    py = xy_m[:, 1:2] + r * np.sin(ang)[None, :]
    d = np.hypot(px - v.entry.x_m, py - v.entry.y_m) + np.hypot(px - v.exit.x_m, py - v.exit.y_m)
    best = np.min(d, axis=1) - v.straight_line_to_exit_m
    # a cell within r of the straight corridor needs no detour at all
    ax, ay, bx, by = v.entry.x_m, v.entry.y_m, v.exit.x_m, v.exit.y_m
    dx, dy = bx - ax, by - ay
    t = np.clip(((xy_m[:, 0] - ax) * dx + (xy_m[:, 1] - ay) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
    near = np.hypot(xy_m[:, 0] - ax - t * dx, xy_m[:, 1] - ay - t * dy) <= r
    return np.where(near, 0.0, np.maximum(best, 0.0))


def corridor_route(problem: Problem, v: Vehicle, grid: HexGrid, seen: NDArray[np.bool_], *,
                   n_grid: int = 24, rank: int = 0) -> tuple[tuple[float, float], NDArray[np.bool_]]:
    """For a vehicle with little slack: the bend point b of the route entry → b → exit that sees most cells.

    Grid search over b inside Ω's bounds with |entry b| + |b exit| within the vehicle's travel, counting the
    unseen cells within the footprint radius of the polyline (reachable, outside no-fly cores). Returns b and
    the mask of cells that route sees.
    """
    L = v.speed_m_s * v.task_s * 0.97
    minx, miny, maxx, maxy = problem.area.bounds
    gx, gy = np.meshgrid(np.linspace(minx, maxx, n_grid), np.linspace(miny, maxy, n_grid))
    bx, by = gx.ravel(), gy.ravel()
    ok = np.hypot(bx - v.entry.x_m, by - v.entry.y_m) + np.hypot(bx - v.exit.x_m, by - v.exit.y_m) <= L
    bx, by = np.append(bx[ok], 0.5 * (v.entry.x_m + v.exit.x_m)), np.append(by[ok], 0.5 * (v.entry.y_m + v.exit.y_m))
    w = np.where(seen, 0.0, grid.weight_m2)
    c = grid.xy_m
    r = v.footprint_radius_m

    def seg_dist(ax: float, ay: float, qx: NDArray[np.float64], qy: NDArray[np.float64]) -> NDArray[np.float64]:
        dx, dy = qx - ax, qy - ay
        L2 = np.maximum(dx * dx + dy * dy, 1e-9)
        t = np.clip(((c[None, :, 0] - ax) * dx[:, None] + (c[None, :, 1] - ay) * dy[:, None]) / L2[:, None], 0, 1)
        return np.hypot(c[None, :, 0] - ax - t * dx[:, None], c[None, :, 1] - ay - t * dy[:, None])

    d1 = seg_dist(v.entry.x_m, v.entry.y_m, bx, by)
    d2 = seg_dist(v.exit.x_m, v.exit.y_m, bx, by)
    dmin = np.minimum(d1, d2)
    score = (dmin <= r) @ w
    # rank > 0: the rank-th best bend among those at least a footprint radius from every better one
    order = np.argsort(-score, kind="stable")
    chosen: list[int] = []
    for j in order.tolist():
        if all(math.hypot(bx[j] - bx[i], by[j] - by[i]) >= r for i in chosen):
            chosen.append(j)
        if len(chosen) > rank:
            break
    k = chosen[min(rank, len(chosen) - 1)]
    # cells the route's footprint reaches into (centre within r + cell radius) count as its own: a partly
    # seen edge cell is not worth another vehicle's trip
    return (float(bx[k]), float(by[k])), dmin[k] <= r + grid.radius_m


def allocate_regions(problem: Problem, grid: HexGrid, seen: NDArray[np.bool_], *,
                     efficiency: float = 1.0) -> tuple[NDArray[np.int64], dict[int, tuple[float, float]]]:
    """Allot each unseen cell to one vehicle (-1: none); corridor vehicles also get a bend point.

    Vehicles whose slack v·T - d(entry, exit) is under their footprint diameter can only sweep one corridor:
    each gets the best single-bend route (:func:`corridor_route`) and the cells it sees. The other cells go
    through a capacity-constrained transport LP (:func:`_transport`).
    """
    out = np.full(grid.n, -1, dtype=np.int64)
    bends: dict[int, tuple[float, float]] = {}
    taken = seen.copy()
    free = []
    order = sorted(range(len(problem.vehicles)), key=lambda i: problem.vehicles[i].speed_m_s
                   * problem.vehicles[i].task_s - problem.vehicles[i].straight_line_to_exit_m
                   - 2 * problem.vehicles[i].footprint_radius_m)
    for i in order:
        v = problem.vehicles[i]
        slack = v.speed_m_s * v.task_s - v.straight_line_to_exit_m
        if slack < 2.0 * v.footprint_radius_m:
            b, mask = corridor_route(problem, v, grid, taken, rank=problem.planner.corridor_rank)
            bends[i] = b
            mine = mask & ~taken
            out[mine] = i
            taken |= mask
        else:
            free.append(i)
    if free and problem.planner.allocation != "corridor":
        if problem.planner.allocation == "lp":
            sub = _transport(problem, grid, taken, free, efficiency=efficiency)
        else:
            sub = _power_split(problem, grid, taken, free, efficiency=efficiency)
        out[sub >= 0] = sub[sub >= 0]
    return _drop_thin(problem, grid, out), bends


def _drop_thin(problem: Problem, grid: HexGrid, region: NDArray[np.int64], *, keep: float = 0.4
               ) -> NDArray[np.int64]:
    """Free (-1) the region cells a pass of the owner's footprint would see few own cells around.

    Thin slivers of a region (a strip narrower than the footprint along another vehicle's swath) pull a
    vehicle into loops for little area; freed cells still count for whoever sees them.
    """
    out = region.copy()
    hex_area = 1.5 * math.sqrt(3.0) * grid.radius_m**2
    for i, v in enumerate(problem.vehicles):
        mine = np.nonzero(region == i)[0]
        if mine.size == 0:
            continue
        R = v.footprint_radius_m
        full = math.pi * R * R / hex_area
        pi, ci = grid.cells_within(grid.xy_m[mine, 0], grid.xy_m[mine, 1], R)
        own = region[ci] == i
        mass = np.bincount(pi[own], weights=grid.weight_m2[ci[own]] / (math.pi * grid.radius_m**2),
                           minlength=mine.size)
        out[mine[mass < keep * full * (math.pi * grid.radius_m**2) / hex_area]] = -1
    return out


def _corridor_distance(v: Vehicle, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    ax, ay, bx, by = v.entry.x_m, v.entry.y_m, v.exit.x_m, v.exit.y_m
    dx, dy = bx - ax, by - ay
    t = np.clip(((xy_m[:, 0] - ax) * dx + (xy_m[:, 1] - ay) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
    return np.hypot(xy_m[:, 0] - ax - t * dx, xy_m[:, 1] - ay - t * dy)


def _power_split(problem: Problem, grid: HexGrid, seen: NDArray[np.bool_], vehicles: list[int], *,
                 efficiency: float = 1.0, iterations: int = 60) -> NDArray[np.int64]:
    """Allot unseen cells to ``vehicles`` by a capacity-balanced power diagram of their corridors.

    Cell c goes to argmin_i d(c, corridor_i)² - w_i, with the additive weights w_i adjusted (multiplicative
    updates) until each region's weight matches the vehicle's share of the sweep capacity 2r_i v_i T_i:
    regions are compact, contain their own corridor where it is free, and are sized to what the vehicle
    can sweep.
    """
    todo = np.nonzero(~seen)[0]
    out = np.full(grid.n, -1, dtype=np.int64)
    if todo.size == 0:
        return out
    veh = [problem.vehicles[i] for i in vehicles]
    xy = grid.xy_m[todo]
    w = grid.weight_m2[todo]
    D2 = np.array([_corridor_distance(v, xy) ** 2 for v in veh])
    cap = np.array([efficiency * v.sweep_capacity_m2 for v in veh]) * float(np.sum(grid.weight_m2)) / problem.area_m2
    target = cap * min(1.0, float(np.sum(w)) / float(np.sum(cap)))
    scale = float(np.median(D2)) + 1.0
    wt = np.zeros(len(veh))
    for _ in range(iterations):
        own = np.argmin(D2 - wt[:, None], axis=0)
        got = np.bincount(own, weights=w, minlength=len(veh))
        err = (target - got) / np.maximum(target, 1.0)
        if np.max(np.abs(err)) < 0.01:
            break
        wt = wt + 0.5 * scale * err
    own = np.argmin(D2 - wt[:, None], axis=0)
    out[todo] = np.asarray(vehicles)[own]
    return out


def _transport(problem: Problem, grid: HexGrid, seen: NDArray[np.bool_], vehicles: list[int], *,
               efficiency: float = 1.0) -> NDArray[np.int64]:
    """Allot each unseen cell to one of ``vehicles`` (indices; -1: none): a capacity-constrained transport LP.

    Minimise Σ w_c·detour_i(c)·a_ic subject to Σ_i a_ic = 1 per cell and Σ_c w_c·a_ic ≤ efficiency·2r_i v_i T_i
    per vehicle, with a_ic = 0 where vehicle i cannot reach cell c within its slack; each cell goes to its
    largest share. Vehicles then sweep regions that lie around their own entry-exit corridors.
    """
    todo = np.nonzero(~seen)[0]
    veh = [problem.vehicles[i] for i in vehicles]
    nv = len(veh)
    if todo.size == 0:
        return np.full(grid.n, -1, dtype=np.int64)
    xy = grid.xy_m[todo]
    w = grid.weight_m2[todo] / (np.pi * grid.radius_m**2)  # in cell units
    det = np.array([detour_m(v, xy) for v in veh])  # (nv, n)
    slack = np.array([v.speed_m_s * v.task_s - v.straight_line_to_exit_m for v in veh])
    feas = det <= slack[:, None]
    # capacities in cell units: the cells' weights over-count Ω by the covering density
    density = float(np.sum(grid.weight_m2)) / problem.area_m2
    cap = np.array([efficiency * v.sweep_capacity_m2 for v in veh]) * density / (np.pi * grid.radius_m**2)
    lp = pulp.LpProblem("tic3_regions", pulp.LpMinimize)
    a = {}
    for i in range(nv):
        for k in np.nonzero(feas[i])[0].tolist():
            a[i, k] = pulp.LpVariable(f"a_{i}_{k}", lowBound=0, upBound=1)
    # unassigned slack per cell (cells nobody can take, or over capacity) at a high price
    u = [pulp.LpVariable(f"u_{k}", lowBound=0, upBound=1) for k in range(len(todo))]
    scale = 1.0 / max(float(det[feas].max()) if feas.any() else 1.0, 1.0)
    lp += pulp.lpSum(float(w[k] * det[i, k] * scale) * var for (i, k), var in a.items()) + pulp.lpSum(
        10.0 * float(w[k]) * u[k] for k in range(len(todo)))
    per_cell: list[list[pulp.LpVariable]] = [[] for _ in range(len(todo))]
    per_veh: list[list[tuple[float, pulp.LpVariable]]] = [[] for _ in range(nv)]
    for (i, k), var in a.items():
        per_cell[k].append(var)
        per_veh[i].append((float(w[k]), var))
    for k in range(len(todo)):
        lp += pulp.lpSum(per_cell[k]) + u[k] == 1
    for i in range(nv):
        lp += pulp.lpSum(c * var for c, var in per_veh[i]) <= float(cap[i])
    lp.solve(pulp.PULP_CBC_CMD(msg=False, timeLimit=10))
    share = np.zeros((nv, len(todo)))
    for (i, k), var in a.items():
        share[i, k] = pulp.value(var) or 0.0
    out = np.full(grid.n, -1, dtype=np.int64)
    best = np.argmax(share, axis=0)
    has = share[best, np.arange(len(todo))] > 1e-6
    out[todo[has]] = np.asarray(vehicles)[best[has]]
    return out


#: Settings the variant search draws from (each a PlannerSettings field and its candidate values).
VARIANT_SPACE: dict[str, tuple] = {
    "resolution": (0.3, 0.35, 0.4),
    "curvature_levels": (1, 1, 2),
    "horizon_steps": (3, 4),
    "allocation": ("corridor", "corridor", "lp", "power"),
    "heading_value": (0.0, 0.5),
    "thin_target": (0.5, 0.7),
    "intent_weight": (0.0, 0.3, 1.0),
    "planning_radius_factor": (0.8, 1.0, 1.2),
    "cell_inset": (0.0, 0.0, 0.5),
    "turn_per_step_rad": (math.pi / 2, math.pi / 3),
}


#: Below this time budget (s) the search is skipped in favour of refining the given settings' plan.
SEARCH_MIN_BUDGET_S = 20.0

#: Local perturbations (multiplicative factors) of continuous settings around the given ones.
LOCAL_SPACE: dict[str, tuple[float, ...]] = {
    "resolution": (0.9, 0.95, 1.05, 1.1),
    "heading_value": (0.6, 0.8, 1.25, 1.5),
    "intent_weight": (0.5, 0.75, 1.33, 1.67),
    "thin_target": (0.85, 0.93, 1.08, 1.15),
    "planning_radius_factor": (0.9, 0.95, 1.05, 1.1),
    "cost_to_go": (0.8, 1.25),
}


def variants(settings: PlannerSettings, n: int) -> list[dict[str, object]]:
    """The first ``n`` settings variants tried by the search (seeded, deterministic).

    The given settings first; then alternately a local perturbation (two or three continuous settings of
    :data:`LOCAL_SPACE` scaled a little: the outcome of a receding-horizon plan is sensitive to them, so the
    best of several close variants beats any single one) and a broad draw from :data:`VARIANT_SPACE`.
    """
    rng = np.random.default_rng(settings.seed)
    out: list[dict[str, object]] = [{}]
    seen_keys = {()}
    tries = 0
    local_keys = list(LOCAL_SPACE)
    while len(out) < n and tries < 50 * n:
        tries += 1
        if len(out) % 3 != 0:
            ch: dict[str, object] = {}
            for k in rng.choice(local_keys, size=int(rng.integers(2, 4)), replace=False).tolist():
                f = LOCAL_SPACE[k][int(rng.integers(len(LOCAL_SPACE[k])))]
                val = float(getattr(settings, k)) * f
                if k in ("intent_weight", "thin_target"):
                    val = min(val, 1.0)
                ch[k] = round(val, 4)
        else:
            ch = {k: vals[int(rng.integers(len(vals)))] for k, vals in VARIANT_SPACE.items()}
        key = tuple(sorted(ch.items()))
        if key in seen_keys:
            continue
        seen_keys.add(key)
        out.append(ch)
    return out


def plan_rhc(problem: Problem, *, time_limit_s: float | None = None, covered: BaseGeometry | None = None,
             progress: ProgressFn | None = None) -> Plan:
    """Run the TIC³ receding-horizon planner on ``problem`` (see the module docstring).

    With ``planner.variants`` = 1 and no refinement: one receding-horizon run with the given settings.
    Otherwise a seeded search: the given settings first, then variants of the discretisation and objective
    settings (:func:`variants`), each a full run (refined once, ``refine_each_s``), ``planner.workers`` at a
    time in worker processes (0 = up to two); the plan that keeps every hard constraint and sees the most of Ω
    (exactly, :func:`tic3_mav.evaluate.evaluate`) wins, ties going to the earlier variant; then the
    best-response refinement of the best ``refine_top`` plans. Below :data:`SEARCH_MIN_BUDGET_S` of budget
    the search is skipped and the time goes to the refinement of the given settings' plan.

    Deterministic: how many variants are run and how many re-plans the refinements try is decided from
    the time budget and :func:`estimate_run_s` (a conservative cost model), never from the clock, so the
    same scenario and seed give the same plan on any machine. The clock only cuts the work short on a
    machine much slower than the model (past :data:`CLOCK_CUT_FACTOR` x the budget): the plan is then
    TIMEOUT and ``diagnostics["clock_cut"]`` records it.
    """
    t_start = time.perf_counter()
    s = problem.planner
    _check_settings(s)
    budget = float(time_limit_s if time_limit_s is not None else s.time_limit_s)
    do_refine = s.refine_rounds > 0 and len(problem.vehicles) > 1
    if s.variants == 1 and not do_refine:
        return _plan_once(problem, time_limit_s=budget, covered=covered, progress=progress)
    deadline = time.time() + CLOCK_CUT_FACTOR * budget  # safety only (cross-process clock)
    search_budget = budget * (1.0 - s.refine_share) if do_refine else budget
    # each variant's plan gets a short refinement of its own inside the search (local optima differ a lot)
    quick = s.refine_each_s if do_refine else 0.0
    n_max = s.variants if s.variants > 0 else 10_000
    cands = variants(s, min(n_max, 400))
    if s.variants == 1 or (do_refine and budget < SEARCH_MIN_BUDGET_S):
        cands = [{}]  # a short budget is better spent refining the plan of the given settings
    # size the search up front: variants while their estimated cost fits the search budget
    capacity = PLANNED_PARALLELISM * search_budget
    todo: list[dict[str, object]] = []
    est: list[float] = []
    for ch in cands:
        sub = problem.with_planner(**ch) if ch else problem
        e = estimate_run_s(sub) + quick
        if todo and sum(est) + e > capacity:
            break
        todo.append(ch)
        est.append(e)
    search_est_s = sum(est) / PLANNED_PARALLELISM
    workers = s.workers if s.workers > 0 else min(2, os.cpu_count() or 1)
    results: dict[int, Plan] = {}
    walls: dict[int, float] = {}
    errors: dict[int, str] = {}
    first_error: PlanningError | None = None
    clock_cut: list[str] = []
    n_refine_est = [0]  # estimated number of re-plans of the final refinement (for progress)
    refine_budget = max(0.0, budget - search_est_s) if do_refine else 0.0

    def n_total() -> int:
        return len(todo) + n_refine_est[0]

    def best_cov() -> float:
        return max((float(p.diagnostics["exact_coverage"]) for p in results.values()), default=0.0)

    def record(k: int, outcome: Plan | PlanningError, wall_s: float) -> None:
        nonlocal first_error
        if isinstance(outcome, PlanningError):
            errors[k] = str(outcome)
            if k == 0:
                first_error = outcome
            return
        results[k] = outcome
        walls[k] = wall_s
        if progress is not None:
            progress(len(results) + len(errors), n_total(), best_cov(), budget - (time.perf_counter() - t_start))

    if do_refine:
        top_n = min(max(1, s.refine_top), len(todo))
        per_top = refine_budget / top_n
        n_refine_est[0] = top_n * max(0, int(per_top / max(estimate_run_s(problem) / len(problem.vehicles), 1e-3)))

    def inner(k: int) -> ProgressFn | None:
        if progress is None:
            return None

        def show(stage: int, n_stages: int, frac: float, _left: float) -> None:
            # one in-process run: its share of the work so far, the best exact coverage (or its own so far)
            progress(k + 1 if stage >= n_stages else k, n_total(), max(best_cov(), frac),
                     budget - (time.perf_counter() - t_start))
        return show

    if workers <= 1 or len(todo) == 1:
        for k, ch in enumerate(todo):
            if k > 0 and time.time() > deadline:
                clock_cut.append(f"search: {k} of {len(todo)} variants run")
                break
            t0 = time.perf_counter()
            record(k, _run_variant(problem, ch, max(deadline - time.time(), 0.5), covered, quick_refine_s=quick,
                                   rounds=1, deadline=deadline, progress=inner(k)), time.perf_counter() - t0)
            if first_error is not None:
                raise first_error
    else:
        ctx_name = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(ctx_name)) as pool:
            running: dict[Future, tuple[int, float]] = {}
            nxt = 0
            while nxt < len(todo) or running:
                while nxt < len(todo) and len(running) < workers:
                    if nxt > 0 and time.time() > deadline:
                        clock_cut.append(f"search: {nxt} of {len(todo)} variants started")
                        nxt = len(todo)
                        break
                    fut = pool.submit(_run_variant, problem, todo[nxt], max(deadline - time.time(), 0.5), covered,
                                      None, None, quick_refine_s=quick, rounds=1, deadline=deadline)
                    running[fut] = (nxt, time.perf_counter())
                    nxt += 1
                if not running:
                    break
                done, _ = wait(list(running), timeout=1.0, return_when=FIRST_COMPLETED)
                for fut in done:
                    k, t0 = running.pop(fut)
                    record(k, fut.result(), time.perf_counter() - t0)
                if not done and progress is not None:
                    progress(len(results) + len(errors), n_total(), best_cov(),
                             budget - (time.perf_counter() - t_start))
                if first_error is not None:
                    for fut in running:
                        fut.cancel()
                    raise first_error
    if not results:
        raise PlanningError("the TIC³ search produced no plan: " + "; ".join(errors.values()))
    order = sorted(results)
    tried = [{"settings": {kk: (round(vv, 4) if isinstance(vv, float) else vv) for kk, vv in todo[k].items()},
              "coverage": round(float(results[k].diagnostics["exact_coverage"]), 4),
              "unrefined": round(float(results[k].diagnostics.get("unrefined_coverage",
                                                                  results[k].diagnostics["exact_coverage"])), 4),
              "ok": results[k].status == PlanStatus.EXACT, "wall_s": round(walls[k], 2)} for k in order]
    for k in order:
        if results[k].diagnostics.get("clock_cut"):
            clock_cut.append(f"variant {k}: " + "; ".join(results[k].diagnostics["clock_cut"]))

    def score(pl: Plan, k: int) -> tuple[bool, float, int]:
        return pl.status == PlanStatus.EXACT, float(pl.diagnostics["exact_coverage"]), -k

    # best: every constraint kept, then coverage; ties go to the earlier variant (deterministic)
    ranked = sorted(order, key=lambda k: score(results[k], k), reverse=True)
    k_best = ranked[0]
    pl = results[k_best]
    refined_log: list[dict[str, object]] = []
    if do_refine:
        # best-response refinement of the best few joint plans, sharing the rest of the (estimated) budget
        top = ranked[: max(1, s.refine_top)]
        done_before = len(order) + len(errors)
        for j, k in enumerate(top):
            if time.time() > deadline:
                clock_cut.append(f"refinement: {j} of {len(top)} plans refined")
                break

            def step(n_done: int, cov: float, _j: int = j, _best: float = float(pl.diagnostics["exact_coverage"])
                     ) -> None:
                if progress is not None:
                    progress(min(done_before + _j * (n_refine_est[0] // max(1, len(top))) + n_done, n_total()),
                             n_total(), max(cov, _best),
                             budget - (time.perf_counter() - t_start))

            got, log = refine(problem, results[k], todo[k], time_limit_s=refine_budget / len(top), covered=covered,
                              rounds=s.refine_rounds, n_tries=s.refine_tries, deadline=deadline, on_step=step)
            refined_log.append({"variant": k, "coverage": float(got.diagnostics["exact_coverage"]), "steps": log})
            clock_cut.extend(f"refinement of variant {k}: {e['clock_cut']}" for e in log if "clock_cut" in e)
            if score(got, k) > score(pl, k_best):
                pl, k_best = got, k
        if progress is not None:
            progress(n_total(), n_total(), float(pl.diagnostics["exact_coverage"]),
                     budget - (time.perf_counter() - t_start))
    diag = dict(pl.diagnostics)
    diag["search"] = {"variants_tried": len(order), "variants_planned": len(todo), "workers": workers,
                      "planned_parallelism": PLANNED_PARALLELISM, "estimated_s": round(search_est_s, 2),
                      "refine_budget_s": round(refine_budget, 2),
                      "best_index": k_best, "best": tried[order.index(k_best)]["settings"], "tried": tried,
                      "complete": len(order) + len(errors) == len(todo), "refined": refined_log}
    status = pl.status
    if clock_cut:
        diag["clock_cut"] = clock_cut
        if status == PlanStatus.EXACT:
            status = PlanStatus.TIMEOUT
    return Plan(method=pl.method, status=status, trajectories=pl.trajectories, settings=pl.settings,
                runtime_s=time.perf_counter() - t_start, coverage_t_s=pl.coverage_t_s,
                coverage_fraction=pl.coverage_fraction, diagnostics=diag)


def _run_variant(problem: Problem, changes: dict[str, object], time_limit_s: float,
                 covered: BaseGeometry | None, fixed: dict[str, Trajectory] | None = None,
                 resume: dict[str, tuple[Trajectory, list]] | None = None, *, quick_refine_s: float = 0.0,
                 rounds: int = 0, deadline: float | None = None,
                 progress: ProgressFn | None = None) -> Plan | PlanningError:
    """One search variant (top level so that worker processes can run it); planning errors are returned.

    ``time_limit_s`` only degrades the run when the clock passes it (a safety cut); with ``quick_refine_s``
    > 0 the variant's plan is refined (:func:`refine`) with that much estimated work.
    """
    sub = problem.with_planner(**changes) if changes else problem
    try:
        pl = _plan_once(sub, time_limit_s=time_limit_s, covered=covered, progress=progress, fixed=fixed,
                        resume=resume)
    except PlanningError as e:
        return e
    if quick_refine_s > 0 and rounds > 0 and len(problem.vehicles) > 1:
        before = float(pl.diagnostics["exact_coverage"])
        pl, log = refine(problem, pl, changes, time_limit_s=quick_refine_s, covered=covered, rounds=rounds,
                         tails=False, deadline=deadline)
        pl.diagnostics["unrefined_coverage"] = before
        cut = [e["clock_cut"] for e in log if "clock_cut" in e]
        if cut:
            pl.diagnostics["clock_cut"] = list(pl.diagnostics.get("clock_cut", [])) + cut
    return pl


def refine(problem: Problem, plan: Plan, changes: dict[str, object], *, time_limit_s: float,
           covered: BaseGeometry | None, rounds: int, n_tries: int = 1, tails: bool = True,
           deadline: float | None = None, on_step: Callable[[int, float], None] | None = None
           ) -> tuple[Plan, list[dict[str, object]]]:
    """Best-response refinement: re-plan one vehicle at a time with every other trajectory fixed.

    The re-planned vehicle knows the others' whole coverage (not only what they have seen so far), so it
    stops sweeping ground another vehicle sweeps later and goes for the real holes; a re-plan is kept when
    the fleet's exact coverage grows and every hard constraint still holds. Vehicles are taken in order of
    their marginal contribution (smallest first), ``rounds`` times over or until ``time_limit_s`` of
    *estimated* work (:func:`estimate_run_s` of each re-plan, not the clock: deterministic) is spent; each
    re-plan is tried with the plan's settings and ``n_tries`` - 1 local perturbations of them; with ``tails``
    a vehicle's tail is re-planned first (its beginning kept) from three of its decision states.
    ``deadline`` (time.time()) cuts the work short on a much slower machine (logged as ``clock_cut``);
    ``on_step(n_replans, coverage)`` is called after each re-plan.
    """
    def accept(got: Plan, name: str) -> Plan:
        """``got`` with the decision states of the vehicles it kept fixed carried over from ``best``."""
        dec = dict(best.diagnostics.get("decision_states", {}))
        dec[name] = got.diagnostics.get("decision_states", {}).get(name, [])
        got.diagnostics["decision_states"] = dec
        return got

    spent = 0.0
    n_done = 0
    best = plan
    best_cov = float(plan.diagnostics["exact_coverage"])
    log: list[dict[str, object]] = []
    # the plan's own settings first, then a few local perturbations (seeded) for each re-planned vehicle
    sub = problem.with_planner(**changes) if changes else problem
    local = [v for v in variants(sub.planner, 3 * max(1, n_tries))[1:] if set(v) <= set(LOCAL_SPACE)]
    tries: list[dict[str, object]] = [{}, *local[: max(0, n_tries - 1)]]
    tail_fracs = (0.75, 0.5, 0.25) if tails else ()

    def affordable(cost_s: float) -> bool:
        """Whether a re-plan of this estimated cost fits what is left (clock: safety cut only)."""
        if spent + cost_s > time_limit_s:
            return False
        if deadline is not None and time.time() > deadline:
            log.append({"clock_cut": f"stopped after {n_done} re-plans ({spent:.1f} of {time_limit_s:.1f} s "
                                     "estimated): the clock passed the safety deadline"})
            return False
        return True

    def replan(entry: dict[str, object], name: str, cost: float, ch: dict[str, object],
               fixed: dict[str, Trajectory], resume: dict[str, tuple[Trajectory, list]] | None) -> bool:
        """One re-plan of ``name`` (logged in ``entry``); True when it was kept as the new best plan."""
        nonlocal best, best_cov, n_done
        t0 = time.perf_counter()
        left_s = max((deadline - time.time()) if deadline is not None else 10.0 * cost, 0.5)
        got = _run_variant(problem, ch, left_s, covered, fixed, resume)
        n_done += 1
        entry["wall_s"] = round(time.perf_counter() - t0, 2)
        kept = False
        if isinstance(got, PlanningError):
            entry["error"] = str(got)
        else:
            cov = float(got.diagnostics["exact_coverage"])
            entry["coverage"] = round(cov, 4)
            if got.status == PlanStatus.EXACT and cov > best_cov + 1e-4:
                best, best_cov, kept = accept(got, name), cov, True
                entry["kept"] = True
        log.append(entry)
        if on_step is not None:
            on_step(n_done, best_cov)
        return kept

    for rnd in range(rounds):
        trajs = {tr.vehicle: tr for tr in best.trajectories}
        marginal = {name: best_cov - coverage_fraction(problem, [t for n, t in trajs.items() if n != name])
                    for name in trajs}
        improved = False
        for name in sorted(trajs, key=lambda n: (marginal[n], n)):
            # tail re-plans first: keep the vehicle's beginning, re-plan from a later decision on
            dec = best.diagnostics.get("decision_states", {}).get(name, [])
            for frac in tail_fracs if len(dec) >= 4 else ():
                cost = estimate_run_s(sub, vehicles=frozenset([name]), share=1.0 - frac)
                if not affordable(cost):
                    return best, log
                spent += cost
                cut = dec[: max(1, int(frac * len(dec)))]
                fixed = {n: t for n, t in trajs.items() if n != name}
                if replan({"round": rnd, "vehicle": name, "from_t_s": round(cut[-1][0], 1)}, name, cost, changes,
                          fixed, {name: (trajs[name], cut)}):
                    improved = True
                    trajs = {tr.vehicle: tr for tr in best.trajectories}
                    dec = best.diagnostics.get("decision_states", {}).get(name, [])
            fixed = {n: t for n, t in trajs.items() if n != name}
            for j, ch in enumerate(tries):
                cost = estimate_run_s(sub.with_planner(**ch) if ch else sub, vehicles=frozenset([name]))
                if not affordable(cost):
                    return best, log
                spent += cost
                if replan({"round": rnd, "vehicle": name, "try": j}, name, cost, {**changes, **ch}, fixed, None):
                    improved = True
                    trajs = {tr.vehicle: tr for tr in best.trajectories}
                    fixed = {n: t for n, t in trajs.items() if n != name}
        if not improved:
            break
    return best, log


def _plan_once(problem: Problem, *, time_limit_s: float, covered: BaseGeometry | None,
               progress: ProgressFn | None, fixed: dict[str, Trajectory] | None = None,
               resume: dict[str, tuple[Trajectory, list]] | None = None) -> Plan:
    """One receding-horizon run with the problem's settings.

    ``fixed``: trajectories of some of the problem's vehicles that are kept as they are; their ground counts
    as seen and same-altitude vehicles keep d_safe from them (used by the best-response refinement).
    ``resume``: per vehicle, a trajectory and its decision states [t, x, y, heading, level] up to the one
    to resume from (the last): the trajectory up to that time is kept and the vehicle is planned on from there.
    """
    fixed = fixed or {}
    resume = resume or {}
    t_start = time.perf_counter()
    s: PlannerSettings = problem.planner
    budget = float(time_limit_s if time_limit_s is not None else s.time_limit_s)
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    r = default_cell_radius_m(problem)
    grid = hex_grid(problem.area, r)
    seen = np.zeros(grid.n, dtype=bool)
    if covered is not None and not covered.is_empty:
        seen |= grid.cells_in_geometry(covered)
    region, bends = allocate_regions(problem, grid, seen) if s.regions else (None, {})
    ctx = _Ctx(problem, grid, region)
    ctx.bends = {problem.vehicles[i].name: b for i, b in bends.items()}
    ctx.corridor = frozenset(ctx.bends)
    ctx.seen = seen
    states = []
    for v in problem.vehicles:
        su = vehicle_setup(problem, v, grid)
        _check_entry(ctx, v)
        states.append(_VState(su, v.entry.x_m, v.entry.y_m, v.entry.heading_rad, v.entry.t_s, su.prims.m))
    for st in states:
        if st.name in resume:
            tr, decided = resume[st.name]
            t_r, x_r, y_r, _th_r, lev_r = decided[-1]
            lev_r = int(lev_r)
            keep = tr.t_s <= t_r + 1e-9
            st.prefix = Trajectory(tr.vehicle, tr.t_s[keep], tr.x_m[keep], tr.y_m[keep], tr.heading_rad[keep],
                                   tr.curvature_1_m[keep])
            gap_m = math.hypot(st.prefix.x_m[-1] - x_r, st.prefix.y_m[-1] - y_r)
            if abs(st.prefix.end_t_s - t_r) > 1e-6 or gap_m > 1.0:
                raise PlanningError(f"vehicle {st.name!r}: cannot resume at t = {t_r:.1f} s (no sample there)")
            # continue exactly from the kept path's last sample (same pose as the decision state)
            st.x, st.y, st.th = float(st.prefix.x_m[-1]), float(st.prefix.y_m[-1]), float(st.prefix.heading_rad[-1])
            st.t, st.level = float(st.prefix.end_t_s), lev_r
            st.ct, st.cx, st.cy = [st.prefix.t_s], [st.prefix.x_m], [st.prefix.y_m]
            ts = np.arange(tr.start_t_s, t_r, 0.5 * grid.radius_m / st.setup.vehicle.speed_m_s)
            fx, fy = tr.position_at(np.append(ts, t_r))
            _, ci = grid.seen_by_disk(fx, fy, st.setup.seen_radius_m)
            seen[ci] = True
            continue
        tr = fixed.get(st.name)
        if tr is None:
            continue
        st.done = True
        st.final = tr
        st.ct, st.cx, st.cy = [tr.t_s], [tr.x_m], [tr.y_m]
        v = st.setup.vehicle
        # the planner's own seen rule along the fixed path, sampled at most half a cell apart
        ts = np.arange(tr.start_t_s, tr.end_t_s, 0.5 * grid.radius_m / v.speed_m_s)
        fx, fy = tr.position_at(np.append(ts, tr.end_t_s))
        _, ci = grid.seen_by_disk(fx, fy, st.setup.seen_radius_m)
        seen[ci] = True
    ctx.states = states
    diag: dict = {"stages": 0, "ip_solves": 0, "ip_enumerated": 0, "separable_stages": 0,
                  "ip_solve_s": [], "ip_sizes": [],
                  "cell_radius_m": r, "cells": grid.n, "degraded": False,
                  "safety_margins": {"separation_m": round(ctx.sep_need_m - problem.d_safe_m, 3),
                                     "no_fly_m": {st.name: round(st.setup.no_fly_margin_m, 3) for st in states}},
                  "vehicles": {st.name: {"step_s": st.setup.prims.step_s, "hold_s": st.setup.prims.hold_s,
                                         "transition_s": st.setup.prims.transition_s,
                                         "max_planning_curvature_1_m": float(st.setup.prims.levels_1_m[-1]),
                                         "horizon_steps": st.setup.horizon} for st in states}}
    total_w = float(grid.weight_m2.sum())
    cov_t: list[float] = [0.0]
    cov_f: list[float] = [float(grid.weight_m2[seen].sum()) / total_w]
    n_est = sum(max(1, math.ceil(st.setup.vehicle.task_s / st.setup.prims.step_s)) for st in states)
    stage = 0
    while True:
        active = [st for st in states if not st.done]
        if not active:
            break
        t_now = min(st.t for st in active)
        ctx.states_done = {st.name: st.done for st in states}
        deciders = [st for st in active if st.t <= t_now + 1e-6]
        elapsed = time.perf_counter() - t_start
        late = elapsed > budget
        if late and not diag["degraded"]:
            diag["degraded"] = True
            diag["degraded_at_stage"] = stage
        trees: list[_Tree] = []
        tstates: list[_VState] = []
        for st in deciders:
            others = [o for o in states if o is not st]
            if late:
                st.setup = _shorter(st.setup)
            tree = _expand(ctx, st, seen, others, ctx.value_for(st, states))
            if tree is None:
                _final_approach(ctx, st)
                _mark_final(st, seen, grid)
                continue
            trees.append(tree)
            tstates.append(st)
        if trees:
            left = max(0.05, budget - (time.perf_counter() - t_start))
            values = [ctx.value_for(st, states) for st in tstates]
            picks = _solve_stage(ctx, trees, tstates, values, time_limit_s=min(left, max(1.0, 0.1 * budget)),
                                 diag=diag)
            for st, tree, k in zip(tstates, trees, picks, strict=True):
                _commit(st, tree, k, s.execute_steps, seen, grid)
        stage += 1
        frac = float(grid.weight_m2[seen].sum()) / total_w
        cov_t.append(t_now)
        cov_f.append(frac)
        if progress is not None:
            progress(stage, max(n_est, stage), frac, budget - (time.perf_counter() - t_start))
    diag["stages"] = stage
    trajs = tuple(fixed[st.name] if st.name in fixed else _trajectory(st) for st in states)
    runtime = time.perf_counter() - t_start
    status = PlanStatus.TIMEOUT if diag["degraded"] else PlanStatus.EXACT
    diag["exit_error"] = {}
    for tr in trajs:
        ex = problem.vehicle(tr.vehicle).exit
        d = math.hypot(tr.x_m[-1] - ex.x_m, tr.y_m[-1] - ex.y_m)
        dt = tr.end_t_s - ex.t_s
        diag["exit_error"][tr.vehicle] = {"distance_m": round(d, 1), "time_s": round(dt, 1)}
        if d > ex.distance_tolerance_m or abs(dt) > ex.time_tolerance_s:
            status = PlanStatus.APPROXIMATE
    diag["planner_cell_coverage"] = cov_f[-1]
    diag["decision_states"] = {st.name: [[float(a) for a in d[:4]] + [int(d[4])] for d in st.decisions]
                               for st in states}
    for st in states:  # a resumed vehicle keeps its earlier decisions
        if st.name in resume:
            diag["decision_states"][st.name] = [list(d) for d in resume[st.name][1]] + diag["decision_states"][st.name]
    # constraint margins from the independent evaluator (positive = satisfied)
    ev = evaluate(problem, trajs)
    diag["margins"] = {c.name: {"ok": c.ok, "margin": (None if not math.isfinite(c.margin) else round(c.margin, 3)),
                                "unit": c.unit} for c in ev.checks}
    diag["exact_coverage"] = round(ev.coverage_fraction, 5)
    if not ev.all_ok:
        status = PlanStatus.APPROXIMATE
    diag["ip_solve_s_total"] = round(float(sum(diag["ip_solve_s"])), 3)
    return Plan(method="tic3", status=status, trajectories=trajs, settings=s, runtime_s=runtime,
                coverage_t_s=np.asarray(cov_t), coverage_fraction=np.asarray(cov_f), diagnostics=diag)


def _shorter(su: VehicleSetup) -> VehicleSetup:
    """The same vehicle with a two-step horizon (used once the time budget is spent): one step of lookahead
    cannot see that a turn toward a no-fly zone needs two level changes to undo, two usually can."""
    if su.horizon <= 2:
        return su
    return VehicleSetup(su.vehicle, su.prims, 2, su.sample_tau_s, su.seen_radius_m, su.timer, su.sweep_rate_m2_s,
                        su.terminal_weight_m2_s, su.clearance_m, su.no_fly_margin_m)


def _mark_final(st: _VState, seen: NDArray[np.bool_], grid: HexGrid) -> None:
    if st.final is None:
        return
    tr = st.final
    _, ci = grid.seen_by_disk(tr.x_m, tr.y_m, st.setup.seen_radius_m)
    seen[ci] = True
    st.ct.append(tr.t_s)
    st.cx.append(tr.x_m)
    st.cy.append(tr.y_m)


def _check_settings(s: PlannerSettings) -> None:
    """Reject settings the planner cannot use, naming the [planner] key."""
    problems = []
    if s.allocation not in ("corridor", "power", "lp"):
        problems.append(f"planner.allocation must be 'corridor', 'power' or 'lp', got {s.allocation!r}")
    if s.solver not in ("cbc", "highs"):
        problems.append(f"planner.solver must be 'cbc' or 'highs', got {s.solver!r}")
    if s.horizon_steps < 1 or s.curvature_levels < 1 or s.execute_steps < 1:
        problems.append("planner.horizon_steps, curvature_levels and execute_steps must be at least 1")
    if not 0.0 <= s.refine_share < 1.0:
        problems.append(f"planner.refine_share must be in [0, 1), got {s.refine_share}")
    if problems:
        raise PlanningError("; ".join(problems))


def _check_entry(ctx: _Ctx, v: Vehicle) -> None:
    if ctx.no_fly is not None and ctx.no_fly.buffer(-1e-6).contains(shapely.Point(v.entry.x_m, v.entry.y_m)):
        raise PlanningError(f"vehicle {v.name!r}: its entry point lies inside a no-fly zone")
    if v.exit.t_s <= v.entry.t_s:
        raise PlanningError(f"vehicle {v.name!r}: exit time {v.exit.t_s:.0f} s is not after entry {v.entry.t_s:.0f} s")


__all__ = ["LOCAL_SPACE", "VARIANT_SPACE", "VehicleSetup", "allocate_regions", "plan_rhc", "variants", "vehicle_setup"]

