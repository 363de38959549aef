"""The path values of the pipeline: time-stamped trajectories, the plan that bundles them (what the planners
return), and the waypoints a trajectory becomes (:func:`tic3_mav.waypoints.to_waypoints`) with their camera
triggers. Value types only: this module imports no stage.

Frame: local metres (x east, y north); headings in radians CCW from east; curvature in 1/m, signed
(positive = turning left); times in seconds from mission start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import LineString

from tic3_mav.problem import PlannerSettings


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One vehicle's planned path, sampled densely enough to draw, evaluate and fly.

    Arrays have one entry per sample, strictly increasing ``t_s``. Between samples the path is the exact
    motion of the constant-speed vehicle (samples are taken from exact integration, not an approximation).
    """

    vehicle: str
    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    curvature_1_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("x_m", "y_m", "heading_rad", "curvature_1_m"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"trajectory {self.vehicle!r}: {name} has {len(getattr(self, name))} samples, t_s {n}")
        if n < 2:
            raise ValueError(f"trajectory {self.vehicle!r}: needs at least 2 samples, got {n}")

    @property
    def start_t_s(self) -> float:
        return float(self.t_s[0])

    @property
    def end_t_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def duration_s(self) -> float:
        return self.end_t_s - self.start_t_s

    @property
    def length_m(self) -> float:
        """Length of the sampled polyline (a lower bound of the arc length, equal to it up to sampling)."""
        return float(np.hypot(np.diff(self.x_m), np.diff(self.y_m)).sum())

    @property
    def xy(self) -> NDArray[np.float64]:
        """(n, 2) array of positions."""
        return np.column_stack([self.x_m, self.y_m])

    def line(self) -> LineString:
        """The sampled path as a shapely LineString (local metres)."""
        return LineString(self.xy)

    def position_at(self, t_s: NDArray[np.float64] | float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions at the given times, linearly interpolated between samples; clamped to the ends."""
        t = np.asarray(t_s, dtype=float)
        return np.interp(t, self.t_s, self.x_m), np.interp(t, self.t_s, self.y_m)

    def until(self, t_s: float) -> Trajectory:
        """The part of the trajectory up to time ``t_s`` (interpolating the last sample)."""
        if t_s >= self.end_t_s:
            return self
        k = int(np.searchsorted(self.t_s, t_s, side="right"))
        k = max(k, 1)
        x, y = self.position_at(t_s)
        return Trajectory(
            self.vehicle,
            np.append(self.t_s[:k], t_s),
            np.append(self.x_m[:k], x),
            np.append(self.y_m[:k], y),
            np.append(self.heading_rad[:k], np.interp(t_s, self.t_s, np.unwrap(self.heading_rad))),
            np.append(self.curvature_1_m[:k], self.curvature_1_m[k - 1]),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle,
            "t_s": self.t_s.tolist(),
            "x_m": self.x_m.tolist(),
            "y_m": self.y_m.tolist(),
            "heading_rad": self.heading_rad.tolist(),
            "curvature_1_m": self.curvature_1_m.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Trajectory:
        return cls(
            str(d["vehicle"]),
            *(np.asarray(d[k], dtype=float) for k in ("t_s", "x_m", "y_m", "heading_rad", "curvature_1_m")),
        )


@dataclass(frozen=True)
class Loiter:
    """Whole laps of a circle the plan flies from waypoint ``index`` back to it: centre (local metres), radius (m,
    MAVLink sign: positive clockwise), number of laps and their duration (s)."""

    index: int
    cx_m: float
    cy_m: float
    radius_m: float
    turns: int
    duration_s: float


@dataclass(frozen=True)
class CameraTrigger:
    """Camera distance triggering from waypoint ``index`` on: the camera fires every ``distance_m`` metres of
    flight along the legs that leave waypoint ``index`` and the following ones (``distance_m = 0``: it stops
    firing there), until the next trigger.

    The mission (:func:`tic3_mav.mission.to_mission`) emits it as ``MAV_CMD_DO_SET_CAM_TRIGG_DIST``
    (param1 = distance_m, param3 = 1: one photo at once when it starts) right after waypoint ``index``'s
    navigation item, so the firmware applies it as the vehicle leaves that waypoint (a DO item runs when the
    navigation item before it is reached)."""

    index: int
    distance_m: float

    def __post_init__(self) -> None:
        if not (self.index >= 0 and math.isfinite(self.distance_m) and self.distance_m >= 0):
            raise ValueError(f"camera trigger at waypoint {self.index}: distance {self.distance_m} m "
                             "(needs index >= 0 and a finite distance >= 0)")

    @property
    def on(self) -> bool:
        return self.distance_m > 0


@dataclass(frozen=True, eq=False)
class Waypoints:
    """One vehicle's waypoint sequence (local metres) with the times the plan passes each point.

    ``index`` are the indices of the waypoints in ``reference`` (the planned path they were taken from,
    possibly refined on arcs); ``max_deviation_m`` is the largest distance from a point of the reference
    path to the leg that replaces it.
    """

    vehicle: str
    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    index: NDArray[np.int64]
    tolerance_m: float
    max_deviation_m: float
    reference: Trajectory
    no_fly_splits: int = 0
    camera: tuple[CameraTrigger, ...] = ()
    """Where the camera starts / stops distance triggering (waypoint order, at most one per waypoint)."""
    acceptance_m: NDArray[np.float64] | None = None
    """Per-waypoint acceptance radius (m) the path needs (turn vertices of a fixed wing: where its own turn
    must begin to follow the planned one), or None to let the mission choose (:mod:`tic3_mav.mission`)."""
    hold_s: NDArray[np.float64] | None = None
    """Seconds the plan spends loitering from each waypoint (whole laps), or None."""
    loiters: tuple[Loiter, ...] = ()
    """The plan's loiters of whole laps, each starting and ending at a waypoint (a multirotor hovers there for
    their duration; a fixed wing flies NAV_LOITER_TURNS around their centre)."""
    style: str = "samples"
    """How the points were chosen: ``"samples"`` (points of the planned path, :func:`to_waypoints`) or
    ``"corners"`` (turn vertices, :func:`to_corner_waypoints`)."""

    @property
    def count(self) -> int:
        return len(self.t_s)

    def with_camera(self, triggers: Sequence[CameraTrigger]) -> Waypoints:
        """These waypoints with ``triggers`` as their camera plan (replacing any): sorted by waypoint, at most
        one per waypoint, every index a waypoint of this path."""
        out = tuple(sorted(triggers, key=lambda c: c.index))
        idx = [c.index for c in out]
        if len(set(idx)) != len(idx):
            raise ValueError(f"{self.vehicle}: two camera triggers at one waypoint ({idx})")
        if out and out[-1].index >= self.count:
            raise ValueError(f"{self.vehicle}: camera trigger at waypoint {out[-1].index}, the path has {self.count}")
        return replace(self, camera=out)

    def camera_legs_m(self) -> list[tuple[float, float]]:
        """(distance_m, length_m) of every stretch flown with the camera on, in path order."""
        out: list[tuple[float, float]] = []
        legs = self.leg_lengths_m
        for k, c in enumerate(self.camera):
            end = self.camera[k + 1].index if k + 1 < len(self.camera) else self.count - 1
            if c.on and end > c.index:
                out.append((c.distance_m, float(legs[c.index:end].sum())))
        return out

    def expected_photos(self) -> int:
        """Photos the camera plan takes on the waypoint path: one when triggering starts (param3 = 1), then
        one every ``distance_m`` along each stretch flown with the camera on."""
        return sum(1 + math.floor(length / d + 1e-9) for d, length in self.camera_legs_m())

    @property
    def xy(self) -> NDArray[np.float64]:
        return np.column_stack([self.x_m, self.y_m])

    @property
    def length_m(self) -> float:
        """Length of the straight-leg path, metres."""
        return float(np.hypot(np.diff(self.x_m), np.diff(self.y_m)).sum())

    @property
    def leg_lengths_m(self) -> NDArray[np.float64]:
        return np.hypot(np.diff(self.x_m), np.diff(self.y_m))

    def line(self) -> LineString:
        return LineString(self.xy)

    def as_trajectory(self) -> Trajectory:
        """The waypoint path as a Trajectory (straight legs, planned times at the waypoints, κ = 0).

        Headings are the planned ones at the waypoints (so the entry check still applies); the curvature
        array is zero, so evaluate it with ``check_curvature=False``."""
        return Trajectory(self.vehicle, self.t_s.copy(), self.x_m.copy(), self.y_m.copy(),
                          self.heading_rad.copy(), np.zeros(self.count))


class PlanStatus(StrEnum):
    """Outcome of a planner run, as OMPL reports it."""

    EXACT = "exact"  # every hard constraint holds
    APPROXIMATE = "approximate"  # a plan exists but some constraint is violated (see diagnostics)
    TIMEOUT = "timeout"  # the time budget ran out; the plan is the best found (may be partial)
    INFEASIBLE = "infeasible"  # no plan could be produced


@dataclass(frozen=True)
class WorkReport:
    """How much of the work a TIC³ plan's budget sized was done (``diagnostics.work``; plan.json keeps the
    same keys)."""

    mode: str
    """``"time"`` (a wall-clock budget) or ``"work"`` (clock-free: ``plan(work_s=)`` / ``--work``)."""
    sizing_s: float
    """The seconds of work on the cost model's reference machine the search was sized for."""
    slower_than_model: float
    """How much slower than the cost model this machine measured (1.0 for a work budget)."""
    layout_iterations_planned: int
    layout_iterations_done: int
    done_share: float
    """layout_iterations_done / layout_iterations_planned."""
    replans: int
    """Receding-horizon re-plans the refinement after the layout made."""
    wall_s: float
    stopped_by_clock: bool = False
    """True when the clock stopped some work at its share of the budget (time budgets only)."""

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        if not self.stopped_by_clock:
            del d["stopped_by_clock"]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> WorkReport:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


#: The keys of plan.json's ``diagnostics`` that :class:`PlanDiagnostics` holds as typed fields.
_TYPED_DIAGNOSTICS = ("exact_coverage", "reason", "clock_cut", "stage", "work", "layout", "search", "mapping",
                      "decision_states")


@dataclass(frozen=True)
class PlanDiagnostics:
    """What a planner says about its plan, built before the :class:`Plan` (never written to afterwards).

    The typed fields are what other stages read (the exporters, the report, the CLI, the refinement, the
    benchmarks); ``details`` holds the rest of the planner's own record (counters, per-vehicle discretisation,
    search logs: :mod:`tic3_mav.plan`'s modules say what they write), JSON-able, for people and plan.json, not
    an API. The section mappings (``layout``, ``search``, ``mapping``, ``details``) are read-only by contract:
    build a new value with :func:`dataclasses.replace`. :meth:`as_dict` is plan.json's ``diagnostics`` (the
    same keys and values as the dict it replaced) and :meth:`from_dict` reads it back.
    """

    exact_coverage: float | None = None
    """The plan's exact coverage fraction as the planner measured it with :func:`tic3_mav.evaluate.evaluate`
    (None: not measured, e.g. the mapping planner)."""
    reason: str | None = None
    """Why a plan is infeasible or incomplete ("" or None: nothing to say)."""
    clock_cut: tuple[str, ...] = ()
    """Where the clock stopped work (time budgets only; a work budget never looks at the clock)."""
    stage: str | None = None
    """TIC³: the stage whose plan this is (``"layout"``, ``"layout + receding-horizon refinement"``)."""
    work: WorkReport | None = None
    """TIC³: the work done against the work planned."""
    layout: Mapping[str, Any] | None = None
    """TIC³'s layout stage record (runs, the winner, ``used``, ``rhc_refinement``), or the lawnmower's chosen
    partition (``order``, ``cuts``, ``weight_factors``)."""
    search: Mapping[str, Any] | None = None
    """The receding-horizon search record (variants tried and planned, the best, the refinement log)."""
    mapping: Mapping[str, Any] | None = None
    """``objective = "mapping"``: lanes, photos and camera trigger windows per vehicle, regions, problems."""
    decision_states: Mapping[str, Sequence[Sequence[float]]] | None = None
    """Receding horizon: each vehicle's decision states [t_s, x_m, y_m, heading_rad, curvature level]
    (the refinement re-plans from them)."""
    details: Mapping[str, Any] = field(default_factory=dict)
    """The rest of the planner's record (plan.json's other ``diagnostics`` keys)."""

    def as_dict(self) -> dict[str, Any]:
        """plan.json's ``diagnostics``: ``details`` with the typed fields that are set."""
        d: dict[str, Any] = dict(self.details)
        for k in _TYPED_DIAGNOSTICS:
            v = getattr(self, k)
            if v is None or (k == "clock_cut" and not v):
                continue
            if isinstance(v, WorkReport):
                v = v.as_dict()
            elif isinstance(v, tuple):
                v = list(v)
            d[k] = v
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PlanDiagnostics:
        """Diagnostics from plan.json (keys :meth:`as_dict` writes; unknown keys go to ``details``)."""
        rest = {k: v for k, v in d.items() if k not in _TYPED_DIAGNOSTICS}
        work: WorkReport | None = None
        if isinstance(d.get("work"), Mapping):
            try:
                work = WorkReport.from_dict(d["work"])
            except TypeError:  # a record this version does not know: kept as it is
                rest["work"] = d["work"]
        cov = d.get("exact_coverage")
        return cls(
            exact_coverage=None if cov is None else float(cov), reason=d.get("reason"),
            clock_cut=tuple(str(c) for c in d.get("clock_cut") or ()), stage=d.get("stage"), work=work,
            layout=d.get("layout"), search=d.get("search"), mapping=d.get("mapping"),
            decision_states=d.get("decision_states"), details=rest)


@dataclass(frozen=True, eq=False)
class Plan:
    """A planner's answer: one trajectory per requested vehicle plus what the planner knows about it.

    ``coverage_t_s``/``coverage_fraction`` is the planner's own (cell-based) coverage timeline; the exact
    figure comes from :func:`tic3_mav.evaluate.evaluate`, never from here.
    """

    method: str
    status: PlanStatus
    trajectories: tuple[Trajectory, ...]
    settings: PlannerSettings
    runtime_s: float
    coverage_t_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    coverage_fraction: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    diagnostics: PlanDiagnostics = field(default_factory=PlanDiagnostics)

    def trajectory(self, vehicle: str) -> Trajectory:
        for tr in self.trajectories:
            if tr.vehicle == vehicle:
                return tr
        raise KeyError(vehicle)
