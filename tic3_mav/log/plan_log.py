"""``plan.mcap``: a plan before it is flown, for review in Foxglove (Map, 3D, Plot, Raw Messages).

:func:`write_plan_mcap` is what ``tic3 plan`` calls after planning and exporting. Everything it logs is
computed from the scenario, the trajectories and the missions; the coverage figures come from the
independent evaluator's geometry (swaths of the paths, :func:`tic3_mav.log.coverage.coverage_series`: the
numbers of :func:`tic3_mav.evaluate.coverage_timeline`), never from the planner.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tic3_mav.evaluate import Evaluation
from tic3_mav.log import channels as ch
from tic3_mav.log.coverage import coverage_series
from tic3_mav.log.metadata import write_metadata
from tic3_mav.log.writer import McapLog, MissionClock
from tic3_mav.mission import Mission
from tic3_mav.scenario import Scenario
from tic3_mav.trajectory import Plan

#: Default number of exact coverage samples on /coverage (and every 4th also as geometry).
COVERAGE_POINTS = 121
FOOTPRINT_EVERY = 4


@dataclass(frozen=True)
class LogResult:
    """What was written: file, size, message count, topics, the mission clock and the time it took."""

    path: Path
    size_bytes: int
    message_count: int
    topics: dict[str, str]
    mission_start_unix_ns: int
    write_s: float
    complete: bool


def auto_position_period_s(duration_s: float) -> float:
    """Position sampling period: about 1500 samples over the mission, between 1 s and 30 s."""
    return float(min(30.0, max(1.0, duration_s / 1500.0)))


def write_plan_mcap(path: str | Path, *, scenario: Scenario, plan: Plan, missions: Sequence[Mission] = (),
                    evaluation: Evaluation | None = None, mission_start_unix_ns: int | None = None,
                    position_period_s: float | None = None, coverage_points: int = COVERAGE_POINTS,
                    footprint_every: int = FOOTPRINT_EVERY, extra_metadata: dict[str, dict[str, Any]] | None = None
                    ) -> LogResult:
    """Write ``path`` (normally ``DIR/plan.mcap``) for a plan; returns what was written.

    - ``scenario``: the loaded scenario (its text goes into the metadata; its problem gives frame and fleet).
    - ``plan``: the planner's result; its trajectories are sampled for positions, paths and coverage.
    - ``missions``: the MAVLink missions exported for the plan (one per vehicle; may be empty).
    - ``evaluation``: :func:`tic3_mav.evaluate.evaluate` of the plan, for the summary metadata.
    - ``mission_start_unix_ns``: the mission-start epoch (ns since the Unix epoch). Store it with the
      plan (plan.json) and give the same value to the replay logger so plan.mcap and replay.mcap share
      one clock; None means now, rounded down to a whole second (read it back from the result).
    - ``position_period_s``: position and /tf sampling period (default: about 1500 samples, 1-30 s).
    - ``coverage_points`` exact coverage samples; every ``footprint_every``-th is also drawn as geometry.

    Raises :class:`OSError` when the file cannot be written (``path`` is then left untouched). If an
    exception interrupts the writing, the file is still finished and marked incomplete (``tic3.status``).
    """
    t_start = time.perf_counter()
    problem = scenario.problem
    clock = MissionClock(mission_start_unix_ns) if mission_start_unix_ns is not None else MissionClock.now()
    start_ns = clock.start_unix_ns
    trajs = list(plan.trajectories)
    duration = max((tr.end_t_s for tr in trajs), default=0.0)
    period = position_period_s if position_period_s is not None else auto_position_period_s(duration)
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"position_period_s must be a positive number, got {position_period_s!r}")

    log = McapLog(path, clock=clock, on_backwards="raise")
    with log:
        write_metadata(log, scenario=scenario, plan=plan, missions=missions, evaluation=evaluation,
                       extra=extra_metadata, kind="plan")
        # What is known at mission start goes in first, so even an interrupted file shows the set-up.
        static = ch.area_events(problem, clock.ns(0.0))
        static += ch.mission_events(missions, clock.ns(0.0))
        static.append(ch.scene_event(problem, clock.ns(0.0), paths=trajs, missions=missions))
        for e in static:
            log.add_at_ns(e.topic, e.schema, e.ns, e.message)
        events = ch.position_events(problem, trajs, start_ns, period_s=period)
        if trajs:
            # the exact timeline and the drawn geometry in one pass (the times of evaluate.coverage_timeline)
            n_t = max(2, coverage_points)
            ts = np.linspace(min(tr.start_t_s for tr in trajs), max(tr.end_t_s for tr in trajs), n_t)
            keep = ch.footprint_indices(n_t, footprint_every)
            fleet, per, snaps = coverage_series(problem, trajs, [float(t) for t in ts], keep=set(keep))
            events += ch.coverage_events(problem, trajs, start_ns, times_s=ts, fleet_fraction=fleet,
                                         per_vehicle_fraction=per, footprint_every=footprint_every,
                                         snapshots=snaps)
        for e in ch.ordered(events):
            log.add_at_ns(e.topic, e.schema, e.ns, e.message)
    out = Path(path)
    return LogResult(out, out.stat().st_size, log.message_count, log.topics, start_ns,
                     time.perf_counter() - t_start, bool(log.complete))
