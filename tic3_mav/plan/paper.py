"""TIC³ as the paper writes it (Sec. III, eqs. 17-26): ``method = "tic3-paper"``.

Common stage times for the whole fleet: stage k starts at t_k = t_0 + k·τ (every vehicle's δ = δ1 + δ2 is τ,
or a whole number of τ with per-vehicle steps), and at every stage ONE integer program over all deciding
vehicles picks each vehicle's curvature sequence for the horizon [t_k, t_k + H·δ] (eq. 24):

- decisions: per vehicle, one sequence of H curvature levels out of K(ρ_i) = {j/(m_i·ρ_i)} (eq. 22), each
  level held δ1 seconds after a linear δ2-second change from the level before, adjacent levels only
  (|l - j| ≤ 1): binary x_{i,s}, Σ_s x_{i,s} = 1;
- objective: the area of Ω(k-1) (cells not seen yet) the chosen sequences see (cell variables y_c ≤ Σ x over
  the sequences that see cell c), minus the terminal costs C (eqs. 25-26: 0 when the slack
  t_exit - (t + T_i) exceeds t_safe, 1/(slack + ε) below, ∞ when negative) with T_i the visibility-graph
  shortest time to the exit around the no-fly zones;
- constraints: same-altitude vehicles keep d_safe (x_{i,s} + x_{j,s'} ≤ 1 for sequence pairs closer than
  d_safe at a common sample time); sequences that enter a no-fly zone are not in the program (A_k γ > B_k);
- cells (eqs. 17-20): a hexagonal covering of Ω by disks of radius r (the least capable sensor x
  ``planner.resolution``); a footprint of radius R at p sees cell B_r(c) when the disk is inside it,
  ‖c - p‖ ≤ R - r (:meth:`HexGrid.seen_by_disk` with ``planner.cell_inset`` = 1, the default, applied once).

Only the first step of every vehicle's sequence is flown; Ω(k) is updated and stage k + 1 begins. When the
program separates (no cell or conflict couples two vehicles) every vehicle's part is solved exactly by
enumeration; every coupled part goes to CBC or HiGHS (``planner.solver``) through PuLP.

Deviations the method cannot do without (listed with reasons in docs/planner.md):

- the final approach: RHC cannot enforce ‖γ(t_o) - exit‖ ≤ α_d (the paper says so); when no sequence keeps
  the exit reachable in time the vehicle flies a clear Dubins route to its exit timed to arrive within α_t
  (:func:`~tic3_mav.plan.rhc.timed_exit_route`);
- safety margins: the planned separation is d_safe + the separation margin and paths keep the no-fly
  margin (flown paths deviate from planned ones, :func:`~tic3_mav.plan.rhc.separation_margin_m`); every
  step end keeps a clear turning circle, so the final approach always has a way out;
- a tie-break: a sequence whose end is nearer to ground not seen yet is preferred by a small amount
  (:data:`TIE_BREAK`); without it a vehicle over seen ground has only equal (zero) choices and circles;
- corridor claims (:func:`_corridor_claims`): cells that a vehicle with little slack sees on any route it
  can fly are worth nothing to the others (the myopic objective had them swept twice);
- a stage IP without a solution (every same-altitude sequence pair in conflict) takes the sequences that keep
  the pairs farthest apart (:func:`_safest`);
- the terminal cost is weighted by the area one step sweeps x ε (the paper adds C, in 1/s, to an area);
- the settings search also tries the "centre rule" (``cell_inset`` = 0: a cell counts as seen when its centre
  is inside the footprint, not its whole disk as eq. 19 says): with eq. 19 a pass of width 2R is planned as
  one of width 2(R - r) (23 of a UAV's 30 km on the paper scenario), the strips along its edges stay "unseen"
  and draw later passes back over them (see docs/planner.md; the plan kept says which rule it used;
  ``planner.centre_rule`` = false: the paper's rule only);
- the paper leaves δ1, δ2, m, H, r, t_safe open. The first run takes the stage period τ = min_i R_i/v_i (a step
  moves the vehicle whose footprint is smallest for its speed one footprint radius) for every vehicle, δ2 = δ/4,
  m_i the smallest with a first-level step turning at most 90° (never below ``planner.curvature_levels``),
  H = ``planner.horizon_steps``; :func:`plan_paper` then tries other choices of these numbers within the budget
  (:func:`paper_choices`: per-vehicle steps δ_v = n_v·τ for slow vehicles with large footprints, which decide at
  every n_v-th stage time, longer horizons and stage periods, a shorter δ2, finer cells) and keeps the best plan.

Frame: local metres (x east, y north), seconds from mission start.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import pulp
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import evaluate
from tic3_mav.plan import milp
from tic3_mav.plan.grid import HexGrid, default_cell_radius_m, hex_grid
from tic3_mav.plan.primitives import Segment, primitive_set
from tic3_mav.plan.rhc.expand import escape_clear
from tic3_mav.plan.rhc.run import trajectory_of
from tic3_mav.plan.rhc.setup import VehicleSetup, VehicleState
from tic3_mav.plan.rhc.stage_ip import quiet_stdout
from tic3_mav.plan.safety import final_approach, no_fly_margin_m, separation_margin_m
from tic3_mav.plan.terminal import exit_timer, terminal_cost
from tic3_mav.plan.termination import Budget
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus

METHOD = "tic3-paper"

#: weight of the tie-break, per metre nearer to unseen ground, x the vehicle's swath width 2R (m²/m): a
#: sequence that sees 5 % less of one step's fresh sweep but ends one step nearer unseen ground ties
TIE_BREAK = 0.05

#: the transition δ2 as a share of the step δ = δ1 + δ2
TRANSITION_SHARE = 0.25


@dataclass(frozen=True)
class PaperChoice:
    """One choice of the numbers the paper leaves open (Sec. III does not state δ1, δ2, m, H or r): a candidate
    of the settings search of :func:`plan_paper`. Every candidate is the paper's method with these numbers."""

    label: str
    #: planner settings changed from the scenario's (flat names, :data:`~tic3_mav.problem.PLANNER_KEYS`)
    settings: tuple[tuple[str, object], ...] = ()
    #: the stage period τ = ``stage_factor`` x min_i R_i / v_i
    stage_factor: float = 1.0
    #: per-vehicle steps: 0 = every vehicle steps τ; else a vehicle whose own ``vehicle_step_share`` x R_v / v_v
    #: (at most T_v / 8) spans n ≥ 2 stage periods steps n·τ and decides at every n-th stage time (a slow vehicle
    #: with a large footprint looks further ahead)
    vehicle_step_share: float = 0.0
    #: δ2 as a share of the step (``planner.transition_s`` overrides)
    transition_share: float = 0.25

    def problem(self, problem: Problem) -> Problem:
        return problem.with_planner(**dict(self.settings)) if self.settings else problem

    def as_dict(self) -> dict[str, object]:
        return {"label": self.label, "settings": dict(self.settings), "stage_factor": self.stage_factor,
                "vehicle_step_share": self.vehicle_step_share, "transition_share": self.transition_share}


#: the paper's method with the scenario's settings, one step τ for every vehicle (the first candidate)
AS_GIVEN = PaperChoice("as given")


def paper_choices(problem: Problem) -> list[PaperChoice]:
    """The settings search's candidates, in the order they are tried (the scenario's settings first).

    Numbers the paper leaves open: per-vehicle steps for slow vehicles with large footprints, a longer horizon,
    a longer stage period, a shorter δ2, finer cells; and one deviation from eq. 19, the "centre rule"
    (``cell_inset`` = 0, a cell seen when its centre is inside the footprint; not when ``planner.centre_rule`` is
    false or the scenario chose ``cell_inset`` = 0 itself), second and fourth so that a budget cut on a loaded
    machine still tries it. ``planner.variants`` = 1: the first only.
    """
    s = problem.planner
    h = s.horizon.horizon_steps
    res = s.horizon.resolution
    centre = s.search.centre_rule and s.rhc.cell_inset != 0.0
    rule = (("cell_inset", 0.0),)

    def centre_rule(*choices: PaperChoice) -> list[PaperChoice]:
        return list(choices) if centre else []

    out = [AS_GIVEN,
           *centre_rule(PaperChoice("centre rule, own steps 1.5", settings=rule, vehicle_step_share=1.5)),
           PaperChoice("own steps 0.5", vehicle_step_share=0.5),
           *centre_rule(PaperChoice("centre rule, own steps 0.5", settings=rule, vehicle_step_share=0.5)),
           PaperChoice("own steps 1", vehicle_step_share=1.0),
           PaperChoice(f"horizon {h + 1}", settings=(("horizon_steps", h + 1),)),
           PaperChoice(f"horizon {h + 1}, own steps 0.5", settings=(("horizon_steps", h + 1),), vehicle_step_share=0.5),
           PaperChoice("stage x1.5", stage_factor=1.5),
           PaperChoice("stage x2, own steps 0.5", stage_factor=2.0, vehicle_step_share=0.5),
           *centre_rule(PaperChoice("centre rule", settings=rule)),
           PaperChoice("transition 0.15, own steps 0.5", transition_share=0.15, vehicle_step_share=0.5),
           PaperChoice("cells x0.8, own steps 0.5", settings=(("resolution", round(0.8 * res, 4)),),
                       vehicle_step_share=0.5),
           PaperChoice("own steps 0.75", vehicle_step_share=0.75),
           PaperChoice(f"horizon {h + 1}, stage x1.5, own steps 0.5", settings=(("horizon_steps", h + 1),),
                       stage_factor=1.5, vehicle_step_share=0.5),
           PaperChoice(f"horizon {h + 2}, own steps 0.5", settings=(("horizon_steps", h + 2),), vehicle_step_share=0.5),
           PaperChoice(f"horizon {h + 2}, stage x1.5, own steps 0.5", settings=(("horizon_steps", h + 2),),
                       stage_factor=1.5, vehicle_step_share=0.5)]
    if s.horizon.step_s:  # a fixed step: no per-vehicle steps, no other stage period
        out = [c for c in out if c.vehicle_step_share == 0.0 and c.stage_factor == 1.0]
    n = s.search.variants if s.search.variants > 0 else len(out)
    return out[:max(1, n)]


def paper_step_s(problem: Problem, choice: PaperChoice = AS_GIVEN) -> float:
    """The stage period τ (s), common to the fleet: ``planner.step_s``, else ``stage_factor`` x min_i R_i / v_i,
    at most T/8 of the shortest task."""
    s = problem.planner
    if s.horizon.step_s:
        return float(s.horizon.step_s)
    step = choice.stage_factor * min(v.footprint_radius_m / v.speed_m_s for v in problem.vehicles)
    return min(step, min(v.task_s for v in problem.vehicles) / 8.0)


def paper_vehicle_step_s(problem: Problem, v: Vehicle, stage_s: float, choice: PaperChoice = AS_GIVEN) -> float:
    """Vehicle ``v``'s step δ_v = n·τ (s): the whole stage periods τ = ``stage_s`` in its own
    ``vehicle_step_share`` x R_v / v_v (at most T_v / 8), at least one (τ when the share is 0)."""
    if choice.vehicle_step_share <= 0:
        return stage_s
    own = min(choice.vehicle_step_share * v.footprint_radius_m / v.speed_m_s, v.task_s / 8.0)
    return stage_s * max(1, math.floor(own / stage_s + 1e-9))


#: The cost model (seconds of the 2-core development machine, one run alone, fitted on the paper scenario,
#: the small field and the two benchmark shapes, 2026-12-25, and rounded up): per sequence node tried (its
#: chords against the no-fly zones, the exit timer), per node x cell entry of the sequences kept, per (sample,
#: cell) pair looked up, per stage IP that goes to the solver, and per run (grid, timers, exact evaluation).
#: The settings search sizes itself with it from deterministic counts, never with the clock.
NODE_S = 120e-6
NODE_CELL_S = 25e-9
CELL_PAIR_S = 60e-9
IP_SOLVE_S = 0.2
RUN_OVERHEAD_S = 1.0


def model_run_s(work: dict[str, int], ip_solves: int) -> float:
    """Model seconds of a run that did ``work`` (``diagnostics.work_counts``) and ``ip_solves`` solver calls."""
    return (RUN_OVERHEAD_S + NODE_S * work["nodes"] + NODE_CELL_S * work["node_cells"]
            + CELL_PAIR_S * work["cell_pairs"] + IP_SOLVE_S * ip_solves)


def estimate_paper_run_s(problem: Problem, choice: PaperChoice = AS_GIVEN) -> float:
    """A priori model seconds of one run of ``choice`` on ``problem`` (every vehicle planning its whole task,
    every sequence kept, no IP): a function of the problem only. The search uses it for the ratios between
    candidates; the measured counts of the first run (:func:`model_run_s`) scale them to the problem."""
    sub = choice.problem(problem)
    r = default_cell_radius_m(sub)
    cells = float(sub.area.buffer(r).area) / (1.5 * math.sqrt(3.0) * r * r)
    seqs = sum(3**d for d in range(1, sub.planner.horizon.horizon_steps + 1))
    tau = paper_step_s(sub, choice)
    nodes = sum(math.ceil(v.task_s / paper_vehicle_step_s(sub, v, tau, choice)) for v in sub.vehicles) * seqs
    return RUN_OVERHEAD_S + nodes * (NODE_S + NODE_CELL_S * cells)


def paper_levels(v: Vehicle, hold_s: float, at_least: int) -> int:
    """m for vehicle ``v``: the smallest with a first-level (1/(mρ)) hold of ``hold_s`` turning ≤ 90°."""
    m = math.ceil(2.0 * v.speed_m_s * hold_s / (math.pi * v.turn_radius_m) - 1e-9)
    return max(1, at_least, m)


def paper_vehicle(problem: Problem, v: Vehicle, grid: HexGrid, step_s: float, *,
                  transition_share: float = TRANSITION_SHARE) -> VehicleSetup:
    """Vehicle ``v``'s primitives (K(ρ_v), δ1, δ2; m = ``prims.m``), sample times and exit timer, as the
    receding-horizon stage's :class:`~tic3_mav.plan.rhc.setup.VehicleSetup` (the paper's cell rule: the disk
    inside the footprint, ``seen_radius_m`` = R)."""
    s = problem.planner
    trans = float(s.horizon.transition_s) if s.horizon.transition_s else transition_share * step_s
    trans = min(trans, 0.5 * step_s)
    hold = step_s - trans
    m = paper_levels(v, hold, s.horizon.curvature_levels)
    prims = primitive_set(turn_radius_m=v.turn_radius_m, speed_m_s=v.speed_m_s, m=m, hold_s=hold,
                          transition_s=trans)
    spacing = min(grid.radius_m, 0.5 * v.footprint_radius_m)
    q = max(3, math.ceil(v.speed_m_s * step_s / spacing))
    tau = step_s * np.arange(1, q + 1) / q
    chord = v.speed_m_s * step_s / q
    nf = no_fly_margin_m(problem, v)
    clearance = chord * chord / (8.0 * v.turn_radius_m) + 1.0 + nf
    timer = exit_timer((v.exit.x_m, v.exit.y_m), [z.polygon for z in problem.no_fly], speed_m_s=v.speed_m_s,
                       turn_radius_m=v.turn_radius_m, margin_m=3.0 * v.turn_radius_m + nf)
    rate = 2.0 * v.footprint_radius_m * v.speed_m_s
    return VehicleSetup(v, prims, s.horizon.horizon_steps, tau, v.footprint_radius_m, timer, rate,
                        rate * step_s * s.horizon.epsilon_s, clearance, nf)


@dataclass(frozen=True, eq=False)
class _Tree:
    """A vehicle's feasible sequences at one stage: levels, samples, cells seen (mask) and costs."""

    levels: NDArray[np.int64]  # (L, d)
    t: NDArray[np.float64]  # (L, d·q)
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    sees: NDArray[np.bool_]  # (L, n_cells): unseen cells the sequence sees
    cost: NDArray[np.float64]  # (L,) terminal cost + tie-break (m²)
    q: int
    depth: int


class _Run:
    """Read-only context of one run: grid, blockers, same-altitude pairs."""

    def __init__(self, problem: Problem, grid: HexGrid) -> None:
        self.problem = problem
        self.grid = grid
        nf = [z.polygon for z in problem.no_fly]
        self.no_fly = shapely.unary_union(nf) if nf else None
        self.sep_need_m = problem.d_safe_m + separation_margin_m(problem)
        self.cell_inset = float(problem.planner.rhc.cell_inset)
        self._blockers: dict[float, BaseGeometry | None] = {}
        self._grown: dict[float, BaseGeometry | None] = {}
        self.inside = None
        #: work done (deterministic counts, the cost model's units): sequence nodes tried, node x cell entries
        #: of the sequences kept, (sample, cell) pairs looked up
        self.work = {"nodes": 0, "node_cells": 0, "cell_pairs": 0}
        #: per vehicle, the cells the other vehicles' corridors claim (:func:`_corridor_claims`)
        self.claimed: dict[str, NDArray[np.bool_] | None] = {}
        if problem.planner.safety.keep_inside_area:
            self.inside = problem.area.buffer(1e-6)
            shapely.prepare(self.inside)

    def cells_seen(self, x_m: NDArray[np.float64], y_m: NDArray[np.float64], footprint_radius_m: float
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(point, cell) pairs of the cells a footprint of this radius at the points sees: the cell's centre within
        R - ``cell_inset`` x r (1, the scenario default: eq. 19, the cell's disk inside the footprint; 0: its
        centre inside, the deviation of the settings search's "centre rule" candidates)."""
        return self.grid.seen_by_disk(x_m, y_m, footprint_radius_m, inset=self.cell_inset)

    def blocker(self, clearance_m: float) -> BaseGeometry | None:
        if clearance_m not in self._blockers:
            g = self.no_fly.buffer(clearance_m) if self.no_fly is not None else None
            if g is not None:
                shapely.prepare(g)
            self._blockers[clearance_m] = g
        return self._blockers[clearance_m]

    def grown(self, margin_m: float) -> BaseGeometry | None:
        if margin_m not in self._grown:
            g = self.no_fly.buffer(margin_m, join_style="mitre", mitre_limit=2.0) if self.no_fly is not None else None
            if g is not None:
                shapely.prepare(g)
            self._grown[margin_m] = g
        return self._grown[margin_m]


#: claim corridors (a deviation, docs/planner.md): cells any route of a vehicle with little slack must see
CLAIM_CORRIDORS = True
#: the corridor's half-width is R - CLAIM_SLACK_SHARE x (v·T - D) - r (0.5: what every route must see)
CLAIM_SLACK_SHARE = 0.5


def _corridor_claims(problem: Problem, grid: HexGrid, states: list[VehicleState]) -> list[NDArray[np.bool_] | None]:
    """Per vehicle, the cells that the corridors of the *other* vehicles claim (None: none).

    A vehicle whose travel v·T exceeds its straight entry-exit distance D by less than its footprint diameter
    cannot stray far from that line: every route of length v·T stays within (v·T - D)/2 of it, so the cells
    within R - (v·T - D)/2 of the line are seen by it whatever it does (its shortest route must be the straight
    line, clear of the no-fly zones). Other vehicles sweeping them early would sweep them twice."""
    claims: list[NDArray[np.bool_] | None] = []
    for st in states:
        v = st.setup.vehicle
        ex, ey, nx, ny = v.entry.x_m, v.entry.y_m, v.exit.x_m, v.exit.y_m
        d = math.hypot(nx - ex, ny - ey)
        slack_m = v.speed_m_s * (v.exit.t_s - v.entry.t_s) - d
        width = v.footprint_radius_m - CLAIM_SLACK_SHARE * slack_m - grid.radius_m
        if width <= 0 or d <= 0:
            claims.append(None)
            continue
        if abs(float(st.setup.timer.min_time_s(ex, ey, math.atan2(ny - ey, nx - ex))[0]) * v.speed_m_s - d) > 0.01 * d:
            claims.append(None)  # the shortest route is not the straight line (a no-fly zone in the way)
            continue
        c = grid.xy_m
        u = np.clip(((c[:, 0] - ex) * (nx - ex) + (c[:, 1] - ey) * (ny - ey)) / (d * d), 0.0, 1.0)
        dist = np.hypot(c[:, 0] - (ex + u * (nx - ex)), c[:, 1] - (ey + u * (ny - ey)))
        claims.append(dist <= width)
    out: list[NDArray[np.bool_] | None] = []
    for i in range(len(states)):
        others = [m for j, m in enumerate(claims) if j != i and m is not None]
        out.append(np.any(others, axis=0) if others else None)
    return out


def _expand(run: _Run, st: VehicleState, seen: NDArray[np.bool_], fixed: list[VehicleState], horizon: int
            ) -> _Tree | None:
    """Every feasible curvature sequence of ``st`` over the horizon (shorter when none reaches it)."""
    pv = st.setup
    prims = pv.prims
    v = pv.vehicle
    grid = run.grid
    nlev = len(prims.levels_1_m)
    q = len(pv.sample_tau_s)
    px, py, pth, plev = np.array([st.x]), np.array([st.y]), np.array([st.th]), np.array([st.level])
    h_lev = np.zeros((1, 0), dtype=np.int64)
    h_t, h_x, h_y = np.zeros((1, 0)), np.zeros((1, 0)), np.zeros((1, 0))
    sees = np.zeros((1, grid.n), dtype=bool)
    best: tuple | None = None
    nf_block = run.blocker(pv.clearance_m)
    grown = run.grown(pv.no_fly_margin_m)
    claimed = run.claimed.get(v.name)
    open_w = ~seen if claimed is None else ~seen & ~claimed
    for d in range(1, horizon + 1):
        par = np.repeat(np.arange(len(px)), 3)
        clev = np.repeat(plev, 3) + np.tile(np.array([-1, 0, 1]), len(px))
        ok = (clev >= 0) & (clev < nlev)
        par, clev = par[ok], clev[ok]
        tau = np.broadcast_to(pv.sample_tau_s, (len(par), q))
        xs, ys, ths = prims.advance_step(px[par], py[par], pth[par], plev[par], clev, tau)
        ts = st.t + (d - 1) * prims.step_s + tau
        valid = np.ones(len(par), dtype=bool)
        if nf_block is not None or run.inside is not None:
            coords = np.concatenate([np.stack([px[par], py[par]], -1)[:, None, :], np.stack([xs, ys], -1)], axis=1)
            lines = shapely.linestrings(coords)
            if nf_block is not None:
                valid &= ~shapely.intersects(nf_block, lines)
            if run.inside is not None:
                valid &= shapely.covers(run.inside, lines)
        ex, ey, eth = xs[:, -1], ys[:, -1], ths[:, -1]
        slack = v.exit.t_s - (st.t + d * prims.step_s) - pv.timer.min_time_s(ex, ey, eth)
        valid &= slack >= 0
        if grown is not None:
            valid &= escape_clear(grown, ex, ey, eth, v.turn_radius_m)
        for o in fixed:
            if not math.isclose(o.setup.vehicle.altitude_m, v.altitude_m, abs_tol=1e-6):
                continue
            ot, ox, oy = o.committed()
            if ot[-1] < ts[0, 0]:
                continue
            oxi = np.interp(ts, ot, ox, left=np.nan, right=np.nan)
            oyi = np.interp(ts, ot, oy, left=np.nan, right=np.nan)
            dist = np.where(np.isnan(oxi), np.inf, np.hypot(xs - oxi, ys - oyi))
            valid &= dist.min(axis=1) >= run.sep_need_m
        if not np.any(valid):
            break
        keep = np.nonzero(valid)[0]
        par, clev = par[keep], clev[keep]
        xs, ys, ths, ts, slack = xs[keep], ys[keep], ths[keep], ts[keep], slack[keep]
        # eq. 19: the cells whose disk lies inside the footprint at some sample of the step (centre rule: centre)
        pi, ci = run.cells_seen(xs.ravel(), ys.ravel(), v.footprint_radius_m)
        run.work["nodes"] += len(valid)
        run.work["node_cells"] += len(keep) * grid.n
        run.work["cell_pairs"] += len(pi)
        new = np.zeros((len(keep), grid.n), dtype=bool)
        new[pi // q, ci] = True
        sees = (sees[par] | new) & open_w[None, :]
        h_lev = np.concatenate([h_lev[par], clev[:, None]], axis=1)
        h_t = np.concatenate([h_t[par], ts], axis=1)
        h_x = np.concatenate([h_x[par], xs], axis=1)
        h_y = np.concatenate([h_y[par], ys], axis=1)
        px, py, pth, plev = xs[:, -1], ys[:, -1], ths[:, -1], clev
        best = (h_lev, h_t, h_x, h_y, sees, slack, px, py, d)
    if best is None:
        return None
    h_lev, h_t, h_x, h_y, sees, slack, px, py, d = best
    s = run.problem.planner
    cost = pv.terminal_weight_m2_s * terminal_cost(slack, t_safe_s=s.horizon.t_safe_s, epsilon_s=s.horizon.epsilon_s)
    if np.any(open_w):
        c = grid.xy_m[open_w]
        near = np.min(np.hypot(px[:, None] - c[None, :, 0], py[:, None] - c[None, :, 1]), axis=1)
        cost = cost + TIE_BREAK * 2.0 * v.footprint_radius_m * near
    return _Tree(h_lev, h_t, h_x, h_y, sees, cost, q, d)


def _conflicts(run: _Run, ta: _Tree, tb: _Tree) -> list[tuple[int, int]]:
    """Sequence pairs (i of a, j of b) closer than the planned separation at a common sample time."""
    lo, hi = max(ta.t[0, 0], tb.t[0, 0]), min(ta.t[0, -1], tb.t[0, -1])
    if hi < lo:
        return []
    sel = (ta.t[0] >= lo) & (ta.t[0] <= hi)
    tt = ta.t[0][sel]
    ax, ay = ta.x[:, sel], ta.y[:, sel]
    bx = np.array([np.interp(tt, tb.t[j], tb.x[j]) for j in range(len(tb.t))])
    by = np.array([np.interp(tt, tb.t[j], tb.y[j]) for j in range(len(tb.t))])
    need = run.sep_need_m
    # quick reject: every pair's sample points far apart
    spread = np.ptp(ax) + np.ptp(bx) + np.ptp(ay) + np.ptp(by)
    if np.hypot(ax.mean() - bx.mean(), ay.mean() - by.mean()) > need + spread:
        return []
    dmin = np.min(np.hypot(ax[:, None, :] - bx[None, :, :], ay[:, None, :] - by[None, :, :]), axis=2)
    return [(int(i), int(j)) for i, j in zip(*np.nonzero(dmin < need), strict=True)]


def _solve_stage(run: _Run, states: list[VehicleState], trees: list[_Tree], diag: dict, *, time_limit_s: float
                 ) -> list[int]:
    """Eq. 24 for the stage: one IP over every deciding vehicle (exactly by parts when it separates)."""
    n = len(trees)
    w = run.grid.weight_m2
    any_cells = np.array([t.sees.any(axis=0) for t in trees])  # (n, cells)
    count = any_cells.sum(axis=0)
    contested = count >= 2
    # couplings: shared unseen cells, same-altitude conflicts
    conflicts: dict[tuple[int, int], list[tuple[int, int]]] = {}
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a in range(n):
        for b in range(a + 1, n):
            linked = bool(np.any(any_cells[a] & any_cells[b]))
            if math.isclose(states[a].setup.vehicle.altitude_m, states[b].setup.vehicle.altitude_m, abs_tol=1e-6):
                c = _conflicts(run, trees[a], trees[b])
                if c:
                    conflicts[(a, b)] = c
                    linked = True
            if linked:
                parent[find(a)] = find(b)
    own = [t.sees[:, ~contested].astype(float) @ w[~contested] - t.cost for t in trees]
    pick = [int(np.argmax(o)) for o in own]
    groups: dict[int, list[int]] = {}
    for a in range(n):
        groups.setdefault(find(a), []).append(a)
    for members in groups.values():
        if len(members) == 1:
            diag["separate_parts"] += 1
            continue
        got = _solve_ip(run, members, trees, own, contested, conflicts, diag, states, time_limit_s=time_limit_s)
        for a, k in zip(members, got, strict=True):
            pick[a] = k
    return pick


def _solve_ip(run: _Run, members: list[int], trees: list[_Tree], own: list[NDArray[np.float64]],
              contested: NDArray[np.bool_], conflicts: dict[tuple[int, int], list[tuple[int, int]]], diag: dict,
              states: list[VehicleState], *, time_limit_s: float) -> list[int]:
    """The coupled part of the stage IP through PuLP (binary x per sequence, y per contested cell)."""
    w = run.grid.weight_m2
    cells = np.nonzero(contested & np.any([trees[a].sees.any(axis=0) for a in members], axis=0))[0]
    scale = 1.0 / max(float(w.max()), 1.0)
    lp = pulp.LpProblem("tic3_paper_stage", pulp.LpMaximize)
    x = {a: [lp.add_variable(f"x_{a}_{i}", cat="Binary") for i in range(len(own[a]))] for a in members}
    y = {int(c): lp.add_variable(f"y_{int(c)}", lowBound=0, upBound=1) for c in cells}
    lp += (pulp.lpSum(float(own[a][i]) * scale * x[a][i] for a in members for i in range(len(own[a])))
           + pulp.lpSum(float(w[c]) * scale * yv for c, yv in y.items()))
    for a in members:
        lp += pulp.lpSum(x[a]) == 1
    sub = {a: trees[a].sees[:, cells] for a in members}
    for k, c in enumerate(cells.tolist()):
        seers = [x[a][i] for a in members for i in np.nonzero(sub[a][:, k])[0].tolist()]
        lp += y[c] <= pulp.lpSum(seers)
    n_conf = 0
    for (a, b), pairs in conflicts.items():
        if a in x and b in x:
            for i, j in pairs:
                lp += x[a][i] + x[b][j] <= 1
                n_conf += 1
    t0 = time.perf_counter()
    if run.problem.planner.horizon.solver == "highs":
        with quiet_stdout():
            lp.solve(milp.solver("highs", time_limit_s=max(0.5, time_limit_s)))
    else:
        lp.solve(milp.solver("cbc", time_limit_s=time_limit_s))
    diag["ip_solves"] += 1
    diag["ip_solve_s"] += time.perf_counter() - t0
    diag["ip_max_binaries"] = max(diag["ip_max_binaries"], sum(len(v) for v in x.values()))
    diag["ip_max_conflicts"] = max(diag["ip_max_conflicts"], n_conf)
    out = []
    infeasible = lp.status == pulp.LpStatusInfeasible
    for a in members:
        vals = [pulp.value(xv) or 0.0 for xv in x[a]]
        k = int(np.argmax(vals))
        if infeasible or vals[k] < 0.5:  # no integer solution (infeasible, or the time limit): the safest choice
            diag["ip_fallbacks"] += 1
            return _safest(run, members, trees, own, states)
        out.append(k)
    return out


def _pair_distance(ta: _Tree, tb: _Tree) -> NDArray[np.float64]:
    """(La, Lb) smallest distance between every sequence of a and every one of b at a's sample times that b's
    sequences span (inf where they share none)."""
    lo, hi = max(ta.t[0, 0], tb.t[0, 0]), min(ta.t[0, -1], tb.t[0, -1])
    if hi < lo:
        return np.full((len(ta.t), len(tb.t)), np.inf)
    sel = (ta.t[0] >= lo) & (ta.t[0] <= hi)
    tt = ta.t[0][sel]
    bx = np.array([np.interp(tt, tb.t[j], tb.x[j]) for j in range(len(tb.t))])
    by = np.array([np.interp(tt, tb.t[j], tb.y[j]) for j in range(len(tb.t))])
    ax, ay = ta.x[:, sel], ta.y[:, sel]
    return np.min(np.hypot(ax[:, None, :] - bx[None, :, :], ay[:, None, :] - by[None, :, :]), axis=2)


def _safest(run: _Run, members: list[int], trees: list[_Tree], own: list[NDArray[np.float64]],
            states: list[VehicleState]) -> list[int]:
    """When no choice keeps every same-altitude pair of the part apart: the choices that keep the pairs farthest
    apart, by coordinate ascent from every vehicle's best own sequence (each vehicle in turn takes the sequence
    farthest from the others' current ones; sequences the planned separation apart all tie, the best own value
    breaks the tie), so the conflict is as brief and as mild as the horizon allows."""
    chosen = {a: int(np.argmax(own[a])) for a in members}
    alt = {a: states[a].setup.vehicle.altitude_m for a in members}
    pairs = {(a, b): _pair_distance(trees[a], trees[b]) for a in members for b in members
             if a != b and math.isclose(alt[a], alt[b], abs_tol=1e-6)}
    for _ in range(4):
        changed = False
        for a in members:
            far = np.full(len(own[a]), run.sep_need_m)
            for (i, b), d in pairs.items():
                if i == a:
                    far = np.minimum(far, d[:, chosen[b]])
            best = np.flatnonzero(far >= far.max() - 1e-9)
            k = int(best[np.argmax(own[a][best])])
            changed |= k != chosen[a]
            chosen[a] = k
        if not changed:
            break
    return [chosen[a] for a in members]


def _commit(run: _Run, st: VehicleState, tree: _Tree, leaf: int, seen: NDArray[np.bool_]) -> None:
    """Fly the first step of the chosen sequence: segments, exact end pose, cells seen on the way."""
    prims = st.setup.prims
    nl = int(tree.levels[leaf, 0])
    st.segments.extend(prims.step_segments(st.level, nl))
    xa, ya, tha = prims.advance_step(np.array([st.x]), np.array([st.y]), np.array([st.th]), np.array([st.level]),
                                     np.array([nl]), np.array([[prims.step_s]]))
    q = tree.q
    xs, ys, ts = tree.x[leaf, :q], tree.y[leaf, :q], tree.t[leaf, :q]
    st.ct.append(np.concatenate([[st.t], ts]))
    st.cx.append(np.concatenate([[st.x], xs]))
    st.cy.append(np.concatenate([[st.y], ys]))
    st.x, st.y, st.th = float(xa[0, 0]), float(ya[0, 0]), float(tha[0, 0])
    st.t += prims.step_s
    st.level = nl
    _, ci = run.cells_seen(xs, ys, st.setup.vehicle.footprint_radius_m)
    seen[ci] = True


def _final_approach(run: _Run, st: VehicleState, states: list[VehicleState], seen: NDArray[np.bool_]) -> None:
    """The timed Dubins route to the exit (see the module docstring), clear of the same-altitude vehicles'
    committed paths where some timing of it can be."""
    v = st.setup.vehicle
    others = [o.committed() for o in states if o is not st
              and math.isclose(o.setup.vehicle.altitude_m, v.altitude_m, abs_tol=1e-6)]
    others = [c for c in others if c[0][-1] >= st.t]
    st.final = final_approach(run.problem, v, (st.x, st.y, st.th), st.t, margin_m=st.setup.no_fly_margin_m,
                              others=others, separation_m=run.sep_need_m)
    st.done = True
    tr = st.final
    st.ct.append(tr.t_s)
    st.cx.append(tr.x_m)
    st.cy.append(tr.y_m)
    _, ci = run.cells_seen(tr.x_m, tr.y_m, v.footprint_radius_m)
    seen[ci] = True


#: The solver's time limit per stage IP under a work budget (s): far above what a stage IP takes (< 1 s on the
#: benchmark scenarios), so that it never decides the solution and the plan stays the same on any machine
WORK_IP_TIME_LIMIT_S = 120.0


class _OutOfTime(Exception):
    """A later candidate of the settings search ran past the time budget (it is dropped)."""


def _plan_once(problem: Problem, choice: PaperChoice, *, clock: bool, budget: float, degrade: bool,
               covered: BaseGeometry | None, progress: object) -> Plan:
    """One run of the paper's receding-horizon IP with the numbers of ``choice`` (see the module docstring).

    The work is fixed by the settings (horizon, δ, cells), not by the clock. With ``clock`` and past ``budget``
    seconds: ``degrade`` makes the remaining stages look one step ahead (``diagnostics.degraded_at_stage``);
    otherwise the run stops (:class:`_OutOfTime`).
    """
    t_start = time.perf_counter()
    cpu0 = time.process_time()
    problem = choice.problem(problem)
    s = problem.planner
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    if s.horizon.horizon_steps < 1:
        raise PlanningError(f"planner.horizon_steps must be at least 1, got {s.horizon.horizon_steps}")
    r = default_cell_radius_m(problem)
    grid = hex_grid(problem.area, r)
    seen = np.zeros(grid.n, dtype=bool)
    if covered is not None and not covered.is_empty:
        seen |= grid.cells_in_geometry(covered)
    run = _Run(problem, grid)
    step = paper_step_s(problem, choice)
    t0 = min(v.entry.t_s for v in problem.vehicles)
    states: list[VehicleState] = []
    for v in problem.vehicles:
        if run.no_fly is not None and run.no_fly.buffer(-1e-6).contains(shapely.Point(v.entry.x_m, v.entry.y_m)):
            raise PlanningError(f"vehicle {v.name!r}: its entry point lies inside a no-fly zone")
        if v.exit.t_s <= v.entry.t_s:
            raise PlanningError(f"vehicle {v.name!r}: exit time {v.exit.t_s:.0f} s is not after entry "
                                f"{v.entry.t_s:.0f} s")
        pv = paper_vehicle(problem, v, grid, paper_vehicle_step_s(problem, v, step, choice),
                           transition_share=choice.transition_share)
        st = VehicleState(pv, v.entry.x_m, v.entry.y_m, v.entry.heading_rad, v.entry.t_s, pv.prims.m)
        # a vehicle entering between two stage times flies straight to the next one (common stage times)
        k = math.ceil((v.entry.t_s - t0) / step - 1e-9)
        lead = t0 + k * step - v.entry.t_s
        if lead > 1e-9:
            seg = Segment(lead, 0.0)
            st.segments.append(seg)
            xa, ya, tha = pv.prims.advance_step(np.array([st.x]), np.array([st.y]), np.array([st.th]),
                                                np.array([pv.prims.m]), np.array([pv.prims.m]), np.array([[lead]]))
            st.x, st.y, st.th, st.t = float(xa[0, 0]), float(ya[0, 0]), float(tha[0, 0]), t0 + k * step
        states.append(st)
    if CLAIM_CORRIDORS:
        for st, claimed in zip(states, _corridor_claims(problem, grid, states), strict=True):
            run.claimed[st.setup.vehicle.name] = claimed
    diag: dict = {"stage_s": round(step, 3), "cell_radius_m": round(r, 1), "cells": grid.n,
                  "horizon_steps": s.horizon.horizon_steps, "stages": 0, "ip_solves": 0, "ip_solve_s": 0.0,
                  "ip_max_binaries": 0, "ip_max_conflicts": 0, "ip_fallbacks": 0, "separate_parts": 0,
                  "coupled_stages": 0, "degraded_at_stage": None,
                  "vehicles": {st.setup.vehicle.name: {"m": st.setup.prims.m, "hold_s": round(st.setup.prims.hold_s, 3),
                                           "transition_s": round(st.setup.prims.transition_s, 3),
                                           "max_curvature_1_m": float(st.setup.prims.levels_1_m[-1])}
                               for st in states}}
    total_w = float(grid.weight_m2.sum())
    cov_t, cov_f = [t0], [float(grid.weight_m2[seen].sum()) / total_w]
    k_stage = 0
    n_est = max(1, math.ceil(max(v.exit.t_s for v in problem.vehicles) - t0) // max(step, 1e-9))
    while any(not st.done for st in states):
        t_now = t0 + k_stage * step
        horizon = s.horizon.horizon_steps
        if clock and time.perf_counter() - t_start > budget:
            if not degrade:
                raise _OutOfTime
            horizon = 1
            if diag["degraded_at_stage"] is None:
                diag["degraded_at_stage"] = k_stage
        deciders = [st for st in states if not st.done and st.t <= t_now + 1e-6]
        # vehicles done, or in the middle of a longer step (per-vehicle steps): their paths are fixed here
        fixed = [st for st in states if st.done or st.t > t_now + 1e-6]
        trees: list[_Tree] = []
        tstates: list[VehicleState] = []
        for st in deciders:
            tree = _expand(run, st, seen, fixed, horizon)
            if tree is None:
                _final_approach(run, st, states, seen)
                fixed.append(st)
                continue
            trees.append(tree)
            tstates.append(st)
        if trees:
            before = diag["ip_solves"]
            if clock:
                left = max(1.0, budget - (time.perf_counter() - t_start))
                ip_limit = min(left, max(1.0, 0.05 * budget))
            else:  # a work budget: no clock-dependent solver limit (a solve cut by it would differ run to run)
                ip_limit = WORK_IP_TIME_LIMIT_S
            picks = _solve_stage(run, tstates, trees, diag, time_limit_s=ip_limit)
            diag["coupled_stages"] += int(diag["ip_solves"] > before)
            for st, tree, k in zip(tstates, trees, picks, strict=True):
                _commit(run, st, tree, k, seen)
        k_stage += 1
        cov_t.append(t_now + step)
        cov_f.append(float(grid.weight_m2[seen].sum()) / total_w)
        if callable(progress):
            progress(k_stage, max(n_est, k_stage), cov_f[-1], budget - (time.perf_counter() - t_start))
    diag["stages"] = k_stage
    diag["ip_solve_s"] = round(diag["ip_solve_s"], 3)
    trajs = tuple(trajectory_of(st) for st in states)
    ev = evaluate(problem, trajs)
    diag["exact_coverage"] = round(ev.coverage_fraction, 5)
    diag["planner_cell_coverage"] = round(cov_f[-1], 5)
    diag["failed"] = [c.name for c in ev.checks if not c.ok]
    runtime = time.perf_counter() - t_start
    status = PlanStatus.EXACT if ev.all_ok else PlanStatus.APPROXIMATE
    if diag["degraded_at_stage"] is not None:
        diag["degraded"] = "the time budget ran out: later stages looked one step ahead"
    diag["runtime_s"] = round(runtime, 2)
    diag["choice"] = choice.as_dict()
    diag["work_counts"] = dict(run.work)
    diag["cpu_s"] = round(time.process_time() - cpu0, 3)
    return Plan(METHOD, status, trajs, s, runtime, np.asarray(cov_t), np.asarray(cov_f),
                PlanDiagnostics.from_dict(diag))


def plan_paper(problem: Problem, budget_obj: Budget, *, covered: BaseGeometry | None = None,
               progress: object = None) -> Plan:
    """Plan every vehicle with the paper's receding-horizon IP, choosing the numbers the paper leaves open.

    A settings search: the candidates of :func:`paper_choices` (the scenario's settings first) are run one
    after another while their estimated cost fits the budget: the first run's work counts in model seconds
    (:func:`model_run_s`), scaled to each later candidate by :func:`estimate_paper_run_s`, so which candidates
    run is decided from counts and ``budget_obj.sizing_s``, never from the clock, and a work budget gives the
    same plan on any machine. The plan that keeps every hard constraint and sees the most of Ω (exactly,
    :func:`tic3_mav.evaluate.evaluate`) wins, ties going to the earlier candidate. With a time budget the
    clock also drops a later candidate that would run past the budget (``diagnostics.clock_cut``), and the
    first one looks one step ahead once the budget is spent. ``covered``: ground (local metres) seen already.
    """
    t_start = time.perf_counter()
    budget = budget_obj.sizing_s
    cands = paper_choices(problem)
    apriori = [estimate_paper_run_s(problem, c) for c in cands]
    best: Plan | None = None
    best_key = (False, -1.0)
    log: list[dict[str, object]] = []
    cut: str | None = None
    spent = 0.0  # model seconds of the runs so far (from their counts: deterministic)
    scale = 1.0  # measured / a priori, from the first run
    for i, c in enumerate(cands):
        est = scale * apriori[i]
        if i and spent + est > budget:
            log.append({"label": c.label, "estimate_s": round(est, 1), "skipped": "does not fit the budget"})
            continue  # a cheaper later candidate may fit
        left = budget - (time.perf_counter() - t_start)
        # a time budget: the estimate in this machine's seconds (as much slower than the model as the runs so far)
        slow = max(1.0, (time.perf_counter() - t_start) / spent) if spent > 0 else 1.0
        if i and budget_obj.clock and left < est * slow:
            cut = c.label
            log.append({"label": c.label, "estimate_s": round(est, 1), "dropped": "past the time budget"})
            break
        try:
            pl = _plan_once(problem, c, clock=budget_obj.clock, budget=left if i else budget, degrade=i == 0,
                            covered=covered, progress=progress if i == 0 else None)
        except _OutOfTime:
            cut = c.label
            log.append({"label": c.label, "estimate_s": round(est, 1), "dropped": "past the time budget"})
            break
        d = pl.diagnostics.as_dict()
        used = model_run_s(d["work_counts"], int(d["ip_solves"]))
        if i == 0:
            scale = used / apriori[0]
        spent += used
        log.append({"label": c.label, "estimate_s": round(est, 1), "model_s": round(used, 1),
                    "runtime_s": round(pl.runtime_s, 2), "coverage": d["exact_coverage"], "ok": not d["failed"]})
        key = (not d["failed"], float(d["exact_coverage"]))
        if best is None or key > best_key:
            best, best_key = pl, key
    assert best is not None  # the first candidate always runs to the end
    diag = best.diagnostics.as_dict()
    diag["search"] = {"candidates": log, "chosen": diag["choice"]["label"], "model_s": round(spent, 1)}
    if cut is not None:
        diag["clock_cut"] = [*diag.get("clock_cut", []), f"settings search: {cut!r} dropped past the time budget"]
    runtime = time.perf_counter() - t_start
    diag["runtime_s"] = round(runtime, 2)
    return dataclasses.replace(best, runtime_s=runtime, diagnostics=PlanDiagnostics.from_dict(diag))


__all__ = ["AS_GIVEN", "METHOD", "PaperChoice", "estimate_paper_run_s", "model_run_s", "paper_choices", "paper_levels",
           "paper_step_s", "paper_vehicle", "paper_vehicle_step_s", "plan_paper"]
