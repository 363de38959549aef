"""The planner's budget and progress types, shared by every planner (bottom of :mod:`tic3_mav.plan`).

A planner is given either a wall-clock budget (``time_limit_s``) or a fixed amount of work (``work_s``).
Both are sized the same way: a cost model says how much search fits in that many seconds of the reference
machine (the 2-core development machine the models were measured on), and the search is decided up front
from it (how many annealing runs, how many iterations, how many re-plans). The difference is the clock:

- work (``work_s``): nothing ever looks at the clock. The same problem and seed give bit-identical plans
  on any machine under any load; a slow machine simply takes longer.
- time (``time_limit_s``): the same plan as ``work_s = time_limit_s`` on a machine at least as fast as the
  model; on a slower (or loaded) one the clock stops each stage at its share of the budget, the stage
  returns the best it has, and the plan says how much of the planned work was done.

Times are ``time.time()`` seconds (comparable across worker processes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

#: ``progress(step, n_steps, coverage_fraction, time_left_s)``: called by a planner as it goes.
ProgressFn = Callable[[int, int, float, float], None]


@dataclass(frozen=True)
class Budget:
    """What a planner run may spend: ``sizing_s`` model seconds of work, clock-stopped when ``clock``.

    ``started_s`` is the ``time.time()`` of the start. Build with :meth:`from_limits`.
    """

    sizing_s: float
    clock: bool
    started_s: float

    @classmethod
    def from_limits(cls, *, time_limit_s: float, work_s: float | None = None, started_s: float | None = None
                    ) -> Budget:
        """A work budget when ``work_s`` is given (the time limit is then ignored), else a time budget."""
        t0 = time.time() if started_s is None else float(started_s)
        if work_s is not None:
            if not (work_s > 0 and math.isfinite(work_s)):
                raise ValueError(f"work must be a positive number of model seconds, got {work_s}")
            return cls(float(work_s), False, t0)
        if not (time_limit_s > 0 and math.isfinite(time_limit_s)):
            raise ValueError(f"time limit must be a positive number of seconds, got {time_limit_s}")
        return cls(float(time_limit_s), True, t0)

    @property
    def mode(self) -> str:
        return "time" if self.clock else "work"

    def deadline(self, share: float = 1.0, *, reserve_s: float = 0.0) -> float:
        """``time.time()`` by which the work of the first ``share`` of the budget must stop, ``reserve_s`` earlier
        (what comes after it needs that long); +inf for a work budget."""
        if not self.clock:
            return math.inf
        return self.started_s + max(0.0, share * self.sizing_s - reserve_s)

    def elapsed_s(self) -> float:
        return time.time() - self.started_s

    def left_s(self) -> float:
        """Seconds left of a time budget (+inf for a work budget)."""
        return self.sizing_s - self.elapsed_s() if self.clock else math.inf

    def remaining(self, *, spent_s: float, floor_s: float) -> Budget:
        """The budget for the rest of the call, at least ``floor_s``: a time budget keeps what the clock has
        left (and restarts its clock now); a work budget keeps ``sizing_s - spent_s`` (the model seconds the
        stages before were sized for), so it stays clock-free."""
        if self.clock:
            return Budget(max(floor_s, self.left_s()), True, time.time())
        return Budget(max(floor_s, self.sizing_s - spent_s), False, time.time())


__all__ = ["Budget", "ProgressFn"]
