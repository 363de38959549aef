"""The lawnmower's partition of Ω: guillotine cuts (strips and recursive splits) in proportion to each
vehicle's sweep capacity 2·r·v·T.

Frame: local metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.problem import Problem


@dataclass(frozen=True)
class Cut:
    """One guillotine split: the first ``k`` vehicles of the group go to the right of a line heading
    ``angle_rad`` (so 0: they go south, π/2: east, π: north, 3π/2: west)."""

    k: int
    angle_rad: float


def _polys(g: BaseGeometry) -> list[Polygon]:
    if g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    return [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon) and not p.is_empty]


def _clean(g: BaseGeometry) -> BaseGeometry:
    """Only the areal part of ``g`` (drop the lines and points a cut can leave)."""
    ps = [p for p in _polys(g) if p.area > 0]
    if not ps:
        return Polygon()
    return ps[0] if len(ps) == 1 else MultiPolygon(ps)


def _halfplane(angle_rad: float, offset_m: float, centre: tuple[float, float], size_m: float) -> Polygon:
    """The half plane {w ≤ offset} (w across the direction ``angle_rad``, from ``centre``) as a big polygon."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    ux, uy, wx, wy = c, s, -s, c
    big = size_m
    pts = [(-big, -big), (big, -big), (big, offset_m), (-big, offset_m)]
    return Polygon([(centre[0] + a * ux + b * wx, centre[1] + a * uy + b * wy) for a, b in pts])


def split_by_area(region: BaseGeometry, fraction: float, angle_rad: float) -> tuple[BaseGeometry, BaseGeometry]:
    """Cut ``region`` by a line along ``angle_rad`` so the part below it has ``fraction`` of the area."""
    fraction = min(max(fraction, 0.0), 1.0)
    cx, cy = region.centroid.x, region.centroid.y
    minx, miny, maxx, maxy = region.bounds
    size = 4.0 * max(maxx - minx, maxy - miny, 1.0)
    coords = np.asarray(shapely.get_coordinates(region))
    w = -(coords[:, 0] - cx) * math.sin(angle_rad) + (coords[:, 1] - cy) * math.cos(angle_rad)
    lo, hi = float(w.min()), float(w.max())
    target = fraction * region.area
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if region.intersection(_halfplane(angle_rad, mid, (cx, cy), size)).area < target:
            lo = mid
        else:
            hi = mid
    below = _halfplane(angle_rad, 0.5 * (lo + hi), (cx, cy), size)
    return _clean(region.intersection(below)), _clean(region.difference(below))


def guillotine_regions(region: BaseGeometry, names: Sequence[str], weights: dict[str, float],
                       cuts: Sequence[Cut]) -> dict[str, BaseGeometry]:
    """Split ``region`` among ``names`` (in that order) by recursive cuts, areas ∝ ``weights``.

    ``cuts`` are consumed depth-first (group, then its lower part, then its upper part); a missing cut
    splits off the first vehicle horizontally. With every ``k == 1`` and one angle this is a strip split.
    """
    it = iter(cuts)
    out: dict[str, BaseGeometry] = {}

    def rec(reg: BaseGeometry, group: list[str]) -> None:
        if len(group) == 1:
            out[group[0]] = reg
            return
        cut = next(it, Cut(1, 0.0))
        k = min(max(cut.k, 1), len(group) - 1)
        wa = sum(weights[n] for n in group[:k])
        wt = sum(weights[n] for n in group)
        a, b = split_by_area(reg, wa / wt if wt > 0 else k / len(group), cut.angle_rad)
        rec(a, group[:k])
        rec(b, group[k:])

    rec(region, list(names))
    return out


def sweep_weights(problem: Problem) -> dict[str, float]:
    """Each vehicle's sweep capacity 2·r·v·T (m²): the share of Ω it is given."""
    return {v.name: v.sweep_capacity_m2 for v in problem.vehicles}


def free_area(problem: Problem, covered: BaseGeometry | None) -> BaseGeometry:
    area: BaseGeometry = problem.area
    if covered is not None and not covered.is_empty:
        rest = _clean(area.difference(covered))
        if rest.area > 1e-6 * area.area:
            area = rest
    return area
