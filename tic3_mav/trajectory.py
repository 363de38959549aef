"""Values the planners return: time-stamped trajectories and the plan that bundles them.

Frame: local metres (x east, y north); headings in radians CCW from east; curvature in 1/m, signed
(positive = turning left); times in seconds from mission start.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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


class PlanStatus(StrEnum):
    """Outcome of a planner run, as OMPL reports it."""

    EXACT = "exact"  # every hard constraint holds
    APPROXIMATE = "approximate"  # a plan exists but some constraint is violated (see diagnostics)
    TIMEOUT = "timeout"  # the time budget ran out; the plan is the best found (may be partial)
    INFEASIBLE = "infeasible"  # no plan could be produced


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
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def trajectory(self, vehicle: str) -> Trajectory:
        for tr in self.trajectories:
            if tr.vehicle == vehicle:
                return tr
        raise KeyError(vehicle)
