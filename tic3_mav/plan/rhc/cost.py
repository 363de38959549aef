"""The receding-horizon planner's cost model: how long a run takes, estimated from the problem alone.

The search and the refinement size their work with :func:`estimate_run_s` (never with the clock), so the
same scenario, seed and budget give the same plan on any machine.
"""

from __future__ import annotations

import math

from tic3_mav.plan.grid import default_cell_radius_m
from tic3_mav.problem import PlannerSettings, Problem, Vehicle


def step_length_s(s: PlannerSettings, v: Vehicle) -> float:
    """δ1 + δ2 of vehicle ``v``: ``step_s``, else a step turning ``turn_per_step_rad`` at the largest level."""
    if s.horizon.step_s:
        return float(s.horizon.step_s)
    rho_p = max(v.turn_radius_m, s.rhc.planning_radius_factor * v.footprint_radius_m)
    step = min(s.rhc.turn_per_step_rad * rho_p / v.speed_m_s, v.task_s / s.rhc.min_steps)
    # never a step shorter than the vehicle needs to turn at its own limit by that angle
    return max(step, s.rhc.turn_per_step_rad * v.turn_radius_m / v.speed_m_s)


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
#: :data:`RUN_COST_S` assumes); the plan is then marked TIMEOUT and ``diagnostics.clock_cut`` says where.
CLOCK_CUT_FACTOR = 1.25


def estimate_run_s(problem: Problem, *, vehicles: frozenset[str] | None = None, share: float = 1.0) -> float:
    """Conservative wall seconds of one receding-horizon run of ``problem`` (:data:`RUN_COST_S` model).

    ``vehicles``: only these are planned (a refinement re-plan with the others fixed); ``share``: the
    fraction of their task that is planned (a tail re-plan). A function of the problem and its settings only.
    """
    s = problem.planner
    r = default_cell_radius_m(problem)
    cells = float(problem.area.buffer(r).area) / (1.5 * math.sqrt(3.0) * r * r)
    seqs = sum(3**d for d in range(1, s.horizon.horizon_steps + 1))
    if s.rhc.beam_width > 0:
        seqs = min(seqs, 3 * s.rhc.beam_width * s.horizon.horizon_steps)
    work = 0.0
    for v in problem.vehicles:
        if vehicles is not None and v.name not in vehicles:
            continue
        work += math.ceil(share * v.task_s / step_length_s(s, v)) * seqs * cells
    return RUN_OVERHEAD_S + RUN_COST_S * work
