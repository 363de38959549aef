"""What has been seen so far, as geometry, at chosen times: the footprint and coverage channels.

The fractions plotted on ``/coverage`` are those of :func:`tic3_mav.evaluate.coverage_timeline`
(:func:`coverage_series` computes them in the same pass as the geometry); the geometry drawn on
``/coverage/area`` and ``/vehicles/<name>/footprint`` is accumulated here from
:func:`tic3_mav.evaluate.swath` of consecutive time slices of the paths (the union of the slices' swaths is
the swath of the whole path, so this is exact too), then simplified for drawing only.
Frame: local metres; times in seconds from mission start.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.evaluate import swath
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Trajectory


@dataclass(frozen=True)
class CoverageSnapshot:
    """The part of Ω seen by ``t_s``: by the whole fleet and by each vehicle (local metres, exact)."""

    t_s: float
    fleet: BaseGeometry
    per_vehicle: dict[str, BaseGeometry]


def slice_between(tr: Trajectory, t0_s: float, t1_s: float) -> Trajectory | None:
    """The part of ``tr`` between two times (interpolated ends), or None when it does not overlap them."""
    if t1_s < tr.start_t_s or t0_s > tr.end_t_s or t1_s < t0_s:
        return None
    t0, t1 = max(t0_s, tr.start_t_s), min(t1_s, tr.end_t_s)
    inner = (tr.t_s > t0) & (tr.t_s < t1)
    ts = np.concatenate([[t0], tr.t_s[inner], [t1]])
    if t1 <= t0:
        ts = np.array([t0, t0 + 1e-9])
    x, y = tr.position_at(ts)
    h = np.interp(ts, tr.t_s, np.unwrap(tr.heading_rad))
    return Trajectory(tr.vehicle, ts, x, y, h, np.zeros_like(ts))


def coverage_snapshots(problem: Problem, trajectories: Sequence[Trajectory], times_s: Sequence[float]
                       ) -> list[CoverageSnapshot]:
    """Seen geometry at each of the increasing ``times_s``, accumulated slice by slice."""
    return coverage_series(problem, trajectories, times_s)[2]


def coverage_series(problem: Problem, trajectories: Sequence[Trajectory], times_s: Sequence[float], *,
                    keep: Collection[int] | None = None
                    ) -> tuple[np.ndarray, dict[str, np.ndarray], list[CoverageSnapshot]]:
    """The exact coverage timeline and the seen geometry in one pass: at each of the increasing ``times_s``,
    the fleet's and each vehicle's fraction of Ω seen (the numbers of
    :func:`tic3_mav.evaluate.coverage_timeline` at these times), and the snapshots at the indices ``keep``
    (default every time). One accumulation of time-sliced swaths serves both (``plan.mcap`` computed it twice)."""
    acc = {tr.vehicle: shapely.Polygon() for tr in trajectories}
    fleet: BaseGeometry = shapely.Polygon()
    out = []
    n = len(times_s)
    fleet_fraction = np.zeros(n)
    per = {tr.vehicle: np.zeros(n) for tr in trajectories}
    prev = min((tr.start_t_s for tr in trajectories), default=0.0)
    for k, t in enumerate(times_s):
        pieces = []
        for tr in trajectories:
            sl = slice_between(tr, prev, float(t))
            if sl is None:
                continue
            sw = swath(sl, problem.vehicle(tr.vehicle).footprint_radius_m).intersection(problem.area)
            acc[tr.vehicle] = acc[tr.vehicle].union(sw)
            pieces.append(sw)
        if pieces:
            fleet = unary_union([fleet, *pieces])
        fleet_fraction[k] = fleet.area / problem.area_m2
        for name in per:
            per[name][k] = acc[name].area / problem.area_m2
        if keep is None or k in keep:
            out.append(CoverageSnapshot(float(t), fleet, dict(acc)))
        prev = max(prev, float(t))
    return fleet_fraction, per, out


def simplified(geom: BaseGeometry, tolerance_m: float) -> BaseGeometry:
    """A lighter copy for drawing (valid: Douglas-Peucker, or its topology-preserving variant where the plain
    one breaks the polygon); the exact geometry stays for the figures. The plain one is about 15x faster on
    a plan's coverage snapshots (paper scenario: 0.43 -> 0.02 s CPU for the 155 drawn, same vertex count)."""
    if geom.is_empty or tolerance_m <= 0:
        return geom
    fast = shapely.simplify(geom, tolerance_m, preserve_topology=False)
    if not fast.is_empty and fast.is_valid:
        return fast
    return shapely.simplify(geom, tolerance_m, preserve_topology=True)
