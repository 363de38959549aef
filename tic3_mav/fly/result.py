"""The value types of a flown replay: one vehicle's measured flight, the whole run's result.

Frame: the scenario's local metres (or the vehicle's home frame without a scenario); times are seconds of
mission time (the fleet's simulated clock, missions starting at t = 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim.fleet import SimulationError
from sim.geofence import FenceBreach
from tic3_mav.evaluate import Check, Evaluation
from tic3_mav.trajectory import Trajectory

__all__ = ["ReplayProgressFn", "ReplayResult", "SimulationError", "VehicleReplay"]

ReplayProgressFn = Callable[[float, float, dict[str, tuple[int, int, bool]]], None]
"""progress(sim_t_s, expected_end_s, {vehicle: (current_seq, total, complete)})."""


@dataclass(frozen=True)
class VehicleReplay:
    """One vehicle's flown result (local metres of the scenario frame, seconds of mission time)."""

    vehicle: str
    sysid: int
    url: str
    track: Trajectory | None
    completed: bool
    completion_t_s: float | None
    exit_arrival_t_s: float | None
    exit_error_m: float | None
    exit_time_error_s: float | None
    within_exit_tolerance: bool
    no_fly_intrusion_m: float
    mission_items: int
    reached_items: int
    upload: dict[str, Any] = field(default_factory=dict)
    fence_breaches: tuple[FenceBreach, ...] = ()
    fence_polygons: int = 0
    lost_t_s: float | None = None
    """The last mission time the vehicle was heard, when it was lost (silent for the lost-after time)."""


@dataclass(frozen=True)
class ReplayResult:
    """The outcome of :func:`run_replay`."""

    scenario: str
    vehicles: tuple[VehicleReplay, ...]
    evaluation: Evaluation | None
    planned: dict[str, Any]
    wall_s: float
    sim_s: float
    step_s: float
    speedup: float | None
    via: str
    upload_wall_s: float
    mcap_path: str | None = None
    sim_warnings: tuple[str, ...] = ()
    mcap_close_s: float = 0.0
    checks: tuple[Check, ...] = ()
    """The flown hard-constraint checks: no_fly, separation (evaluator), exit (arrival within α_d/α_t),
    geofence (the mock autopilots' own fence checks); without a scenario only geofence."""

    faults: dict[str, Any] = field(default_factory=dict)
    """What was injected (:meth:`tic3_mav.fly.faults.FlightFaults.to_dict`); empty for a fault-free flight."""
    replans: tuple[dict[str, Any], ...] = ()
    """The closed-loop controller's actions: re-plans and speed corrections (:mod:`tic3_mav.fly.controller`)."""
    controller: dict[str, Any] = field(default_factory=dict)

    @property
    def all_complete(self) -> bool:
        """Every vehicle not lost finished its mission."""
        return all(v.completed for v in self.vehicles if v.lost_t_s is None)

    @property
    def failed_checks(self) -> tuple[Check, ...]:
        """The flown hard-constraint checks that failed (no-fly, separation, exit, geofence)."""
        return tuple(c for c in self.checks if not c.ok)

    @property
    def coverage_fraction(self) -> float | None:
        return None if self.evaluation is None else self.evaluation.coverage_fraction
