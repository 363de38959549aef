"""The layout stage's runs, sized from its budget by a cost model (model seconds, not the clock): the
lawnmower start, round one of fresh runs, round two continuing the best with reheats.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from shapely.geometry import LineString
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.plan.lawnmower.search import plan_lawnmower
from tic3_mav.plan.layout.anneal import XY, GuideRoutes, optimise_layout
from tic3_mav.plan.termination import Budget
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan, Trajectory

#: annealing proposals per second of one core the search is sized with (sizing is by this model, never by
#: the clock, so plans are deterministic). The compiled loop (layout/kernel.py) measured 18,900/s of CPU time
#: on the paper scenario (the Python reference loop 2,700/s) when this was 15,000; since the separation is
#: summed again only after the changed waypoint (2026-12-25, shared 2-core Xeon at load ~8, from each
#: scenario's lawnmower start): paper 4 / 8 / 16 vehicles 29,700 / 27,200 / 29,800, small_field 43,300,
#: bench_bay 40,600, bench_one_altitude 85,200; the slowest, less a fifth for a loaded machine
ITERATIONS_PER_S = 22000.0


#: model cost (s) of the lawnmower plan the fresh runs start from, four vehicles, growing as vehicles^1.5
#: (:func:`lawnmower_layout_s`; one layout, measured 2026-12-25 at load ~4: 0.33-0.58 s on the paper scenario,
#: bench_bay and bench_one_altitude, 1.3 s for 8 vehicles, 2.9 s for 16; the small field's quads 1.5-3 s)
LAWNMOWER_INIT_S = 0.4

#: at most this many layouts for the lawnmower start, and no more than fit in START_SHARE of the layout budget
#: (a quarter of it before 2026-12-25, at a model cost a third of the measured one). More layouts give a better
#: lawnmower plan but not a better annealed layout: 40,000 proposals from the start of 1 / 3 / 11 layouts, exact
#: coverage, mean of seeds 0-5: paper 87.9 / 87.9 / 87.9 % (every count picks the first layout), bench_bay
#: 63.1 / 63.1 / 62.3 %, bench_one_altitude 67.7 / 67.8 / 67.2 % (16 seeds of 24,000 proposals: 67.0 against
#: 67.2 % for 8 layouts), small_field 96.8 / 96.9 / 94.2 %; the 11-layout start took 4-20 s at load ~6, one
#: layout 0.5-3 s. The paper scenario's start is now one layout at 10 s, two at work 10, twelve at 60 s
START_LAYOUTS = 12
START_SHARE = 0.1


#: model cost (s) per vehicle of flying one run's layout and measuring it exactly
EVALUATE_S = 0.06


#: iterations of a fresh run (from the lawnmower plan or from the direct route) and of one reheat of a
#: continued run (lower temperature, smaller moves: annealing again from a good layout keeps improving it)
FRESH_ITERATIONS = 24_000


REHEAT_ITERATIONS = 25_000


REHEAT_TEMP_START = 2e-4


REHEAT_SIGMA_START = 0.04


#: at most this many waypoints per vehicle taken from the lawnmower plan (the simplification coarsens until so)
MAX_INIT_WAYPOINTS = 200


@dataclass(frozen=True)
class LayoutRun:
    """One annealing run of the search.

    ``init``: "lawnmower" (start from a quick lawnmower plan), "warm" (from given routes: a flying fleet's
    current plans, :func:`guide_points`), "direct" (straight to the exit) or "continue" (``reheats``
    low-temperature runs from the ``parent``-th best layout of the first round).
    """

    seed: int
    init: str
    iterations: int
    reheats: int = 0
    parent: int = -1

    @property
    def model_s(self) -> float:
        return self.iterations * max(1, self.reheats) / ITERATIONS_PER_S


def lawnmower_layouts(n_vehicles: int, budget_s: float | None = None) -> int:
    """Layouts the lawnmower start tries: at most :data:`START_LAYOUTS`, and with a layout budget ``budget_s``
    (model seconds) no more than fit in :data:`START_SHARE` of it (at least one)."""
    if budget_s is None:
        return START_LAYOUTS
    return max(1, min(START_LAYOUTS, int(START_SHARE * budget_s / lawnmower_layout_s(n_vehicles))))


def lawnmower_layout_s(n_vehicles: int) -> float:
    """Model seconds of one layout of the lawnmower start: :data:`LAWNMOWER_INIT_S` for four vehicles,
    growing as vehicles^1.5 (16 vehicles: 8 x as long)."""
    return LAWNMOWER_INIT_S * (max(1, n_vehicles) / 4.0) ** 1.5


def lawnmower_start_s(n_vehicles: int, budget_s: float | None = None) -> float:
    """Model seconds of the lawnmower start for a layout budget ``budget_s`` (:func:`lawnmower_layouts`)."""
    return lawnmower_layouts(n_vehicles, budget_s) * lawnmower_layout_s(n_vehicles)


def layout_rounds(budget_s: float, *, workers: int, seed: int, n_vehicles: int = 4
                  ) -> tuple[list[LayoutRun], list[LayoutRun]]:
    """The runs of a layout search of ``budget_s`` wall time on ``workers`` parallel workers (model time),
    decided up front (callers pass the planned parallelism, not the CPU count, so the plan does not depend
    on the machine).

    Every fresh run starts from the same quick lawnmower plan (computed once before the runs,
    :func:`lawnmower_start_s`) with its own seed, and every run's layout is flown and measured
    exactly after it (:data:`EVALUATE_S` per vehicle); both are serial and come off the budget first. Round
    one: two fresh runs per worker when the budget holds them and the reheats after, else one per worker using
    the whole budget. Round two: the best ``workers`` layouts of round one continued with reheats for the
    rest of the budget.
    """
    w = max(1, workers)
    serial_s = lawnmower_start_s(n_vehicles, budget_s)
    fresh_s = FRESH_ITERATIONS / ITERATIONS_PER_S
    reheat_s = REHEAT_ITERATIONS / ITERATIONS_PER_S
    two_rounds = budget_s - serial_s - EVALUATE_S * n_vehicles * (3 * w + 1)
    if two_rounds < 2 * fresh_s + reheat_s:
        left = budget_s - serial_s - EVALUATE_S * n_vehicles * (w + 1)
        its = max(2000, int(left * ITERATIONS_PER_S))
        return [LayoutRun(seed + k, "lawnmower", its) for k in range(w)], []
    budget_s = two_rounds
    first = [LayoutRun(seed + k, "lawnmower", FRESH_ITERATIONS) for k in range(2 * w)]
    spent = sum(r.model_s for r in first) / w
    n_reheats = max(1, int((budget_s - spent) / reheat_s))
    second = [LayoutRun(seed + 2 * w + k, "continue", REHEAT_ITERATIONS, n_reheats, k) for k in range(w)]
    return first, second


def lawnmower_init(problem: Problem, *, covered: BaseGeometry | None, seed: int) -> dict[str, list[XY]]:
    """Interior waypoints of a quick lawnmower plan, simplified to its turn points (:func:`lawnmower_start`)."""
    return lawnmower_start(problem, covered=covered, seed=seed)[0]


def lawnmower_start(problem: Problem, *, covered: BaseGeometry | None, seed: int, budget_s: float | None = None,
                    time_limit_s: float | None = None) -> tuple[dict[str, list[XY]], Plan]:
    """A quick lawnmower plan (:func:`lawnmower_layouts` for a layout budget of ``budget_s`` model seconds)
    and its interior waypoints, simplified to its turn points. ``time_limit_s`` (time budgets only): the clock
    also stops its search there (its cost model counts vehicles, not how many lanes a field needs: the small
    field's quads take 8x the model's time)."""

    # sized by its number of layouts alone, on a work budget (its own clock would make the start load-dependent)
    start_budget = (Budget.from_limits(time_limit_s=LAWNMOWER_INIT_S, work_s=LAWNMOWER_INIT_S)
                    if time_limit_s is None else Budget.from_limits(time_limit_s=time_limit_s))
    lp = plan_lawnmower(problem, start_budget, covered=covered,
                        max_layouts=lawnmower_layouts(len(problem.vehicles), budget_s), seed=seed)
    info = lp.diagnostics.details.get("vehicles", {})
    loiter = {tr.vehicle: float(info.get(tr.vehicle, {}).get("loiter_s", 0.0) or 0.0) for tr in lp.trajectories}
    return guide_points(problem, lp.trajectories, loiter_s=loiter), lp


def guide_points(problem: Problem, trajectories: Sequence[Trajectory], *,
                 loiter_s: Mapping[str, float] | None = None) -> dict[str, list[XY]]:
    """Each trajectory's interior waypoints as a layout start (local metres): its path simplified to its turn
    points (tolerance 2ρ or a quarter of the footprint radius, coarsened until at most
    :data:`MAX_INIT_WAYPOINTS`), first and last point left out. ``loiter_s``: per vehicle, the seconds of
    loitering at the end of its trajectory, cut off first (circles are no guide)."""
    out: dict[str, list[XY]] = {}
    for tr in trajectories:
        v = problem.vehicle(tr.vehicle)
        hold = float((loiter_s or {}).get(tr.vehicle, 0.0))
        sweep = tr.until(tr.end_t_s - hold) if 0 < hold < tr.duration_s else tr
        if len(sweep.t_s) < 2:
            out[tr.vehicle] = []
            continue
        # turn points only (a multirotor's tiny turn radius would keep every sample of its turns)
        tol = max(2.0 * v.turn_radius_m, 0.25 * v.footprint_radius_m)
        c = list(LineString(sweep.xy).simplify(tol).coords)
        while len(c) > MAX_INIT_WAYPOINTS:
            tol *= 2.0
            c = list(LineString(sweep.xy).simplify(tol).coords)
        out[tr.vehicle] = [(float(p[0]), float(p[1])) for p in c[1:-1]]
    return out


def run_layout(problem: Problem, run: LayoutRun, covered: BaseGeometry | None, deadline: float | None,
               start: GuideRoutes | None = None, init: dict[str, list[XY]] | None = None, *,
               fill_until: float | None = None) -> GuideRoutes | PlanningError:
    """One run of the search (top level, for worker processes); planning errors are returned, not raised.

    A "continue" run anneals ``run.reheats`` times from ``start`` (each from the previous one's result); a
    "lawnmower" run from ``init`` (:func:`lawnmower_init`, computed here when not given), a "warm" one from
    ``init`` as given; "direct" from the
    entry straight to the exit. ``fill_until`` (time budgets only): the run's schedule follows the clock to
    end then (:func:`~.anneal.optimise_layout`); a continued run's reheats share the time left equally.
    """
    try:
        if run.init == "continue":
            if start is None:
                raise PlanningError("a continued layout run needs the layout it continues")
            g = start
            done = 0
            for r in range(run.reheats):
                until = None
                if fill_until is not None:
                    now = time.time()
                    until = now + max(0.0, fill_until - now) / (run.reheats - r)
                g = optimise_layout(problem, iterations=run.iterations, seed=run.seed * 1000 + r, covered=covered,
                                    init={n: g.interior(n) for n in g.points_m}, deadline=deadline,
                                    temp_start=REHEAT_TEMP_START, sigma_start=REHEAT_SIGMA_START, fill_until=until)
                done += g.iterations
                if (deadline is not None and time.time() > deadline) or (
                        fill_until is None and g.iterations < run.iterations):
                    break
            return GuideRoutes(g.points_m, g.raster_coverage, done)
        if run.init == "lawnmower" and init is None:
            init = lawnmower_init(problem, covered=covered, seed=run.seed)
        return optimise_layout(problem, iterations=run.iterations, seed=run.seed, covered=covered,
                               init=init if run.init in ("lawnmower", "warm") else None, deadline=deadline,
                               fill_until=fill_until)
    except PlanningError as e:
        return e
