"""Boustrophedon decomposition: the ground to map split into cells that straight parallel lanes sweep whole.

A cell at lane heading θ is *monotone across the lanes*: every line along θ meets it in one interval, so each
lane of the cell is one straight run and no lane crosses a hole or a bay of a concave area. Cells come from
the classic construction (Choset's boustrophedon cellular decomposition): slice the ground at every vertex's
cross-track coordinate, then merge neighbouring slices while they join one to one.

Frame: local metres (x east, y north); θ in radians CCW from east. Inside, the lane frame (u along θ, w across)
is the local frame rotated by -θ about the origin.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import shapely
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

#: Cross-track coordinates closer than this (m) are one slicing position.
SLICE_TOLERANCE_M = 1e-3
#: Pieces smaller than this (m²) are slivers of the slicing, not ground.
MIN_CELL_AREA_M2 = 1.0


@dataclass(frozen=True)
class Cell:
    """One boustrophedon cell: its ground (local metres), the lane heading (rad CCW from east) and its extent
    across the lanes in the lane frame (``w_min_m`` .. ``w_max_m``)."""

    polygon: Polygon
    heading_rad: float
    w_min_m: float
    w_max_m: float

    @property
    def width_m(self) -> float:
        return self.w_max_m - self.w_min_m

    def in_lane_frame(self) -> Polygon:
        """The cell in its lane frame (u along the lanes, w across), metres."""
        return to_lane_frame(self.polygon, self.heading_rad)


def to_lane_frame(geom: BaseGeometry, heading_rad: float) -> BaseGeometry:
    """A local-frame geometry in the lane frame of ``heading_rad`` (rotated by -θ about the origin)."""
    return affinity.rotate(geom, -heading_rad, origin=(0.0, 0.0), use_radians=True)


def from_lane_frame(geom: BaseGeometry, heading_rad: float) -> BaseGeometry:
    return affinity.rotate(geom, heading_rad, origin=(0.0, 0.0), use_radians=True)


def polygons_of(geom: BaseGeometry) -> list[Polygon]:
    """The areal parts of a geometry as polygons (lines and points dropped)."""
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom] if geom.area > 0 else []
    return [p for g in getattr(geom, "geoms", []) for p in polygons_of(g)]


def _slice_positions(ground: BaseGeometry) -> list[float]:
    ws = sorted(float(c[1]) for c in shapely.get_coordinates(ground))
    out: list[float] = []
    for w in ws:
        if not out or w - out[-1] > SLICE_TOLERANCE_M:
            out.append(w)
    return out


def decompose(ground: BaseGeometry, heading_rad: float, *, merge: bool = True) -> tuple[Cell, ...]:
    """The boustrophedon cells of ``ground`` (local metres, holes allowed) for lanes at ``heading_rad``.

    Cells are returned ordered by their cross-track position (w of their lowest point, then u). ``merge=False``
    keeps every slice between two vertices as its own cell (a trapezoidal decomposition): where the ground's
    shape changes without its connectivity changing (the corner of an L), for the choice of headings."""
    rot = to_lane_frame(ground, heading_rad)
    if rot.is_empty:
        return ()
    minx, _, maxx, _ = rot.bounds
    ws = _slice_positions(rot)
    strips: list[list[Polygon]] = []
    for w0, w1 in itertools.pairwise(ws):
        band = box(minx - 1.0, w0, maxx + 1.0, w1)
        strips.append([p for p in polygons_of(rot.intersection(band)) if p.area > 1e-9])
    # chains of pieces: a piece continues the chain of the piece below when they join one to one
    chains: list[list[Polygon]] = []
    open_chain: dict[int, int] = {}  # piece index in the previous strip -> chain index
    prev: list[Polygon] = []
    for pieces in strips:
        links = [[j for j, q in enumerate(prev) if _touch_along(q, p)] for p in pieces]
        ups: dict[int, list[int]] = {}
        for i, js in enumerate(links):
            for j in js:
                ups.setdefault(j, []).append(i)
        now: dict[int, int] = {}
        for i, p in enumerate(pieces):
            js = links[i]
            if merge and len(js) == 1 and len(ups[js[0]]) == 1 and js[0] in open_chain:
                c = open_chain[js[0]]
                chains[c].append(p)
            else:
                chains.append([p])
                c = len(chains) - 1
            now[i] = c
        open_chain, prev = now, pieces
    cells = []
    for ch in chains:
        merged = unary_union(ch)
        for poly in polygons_of(merged.buffer(0)):
            if poly.area < MIN_CELL_AREA_M2:
                continue
            _, w0, _, w1 = poly.bounds
            cells.append((w0, poly.bounds[0], Cell(_clean(from_lane_frame(poly, heading_rad)), heading_rad, w0, w1)))
    cells.sort(key=lambda t: (round(t[0], 3), t[1]))
    return tuple(c for _, _, c in cells)


def _touch_along(lower: Polygon, upper: Polygon) -> bool:
    """Two pieces of neighbouring strips join when they share a piece of the slicing line (not just a point)."""
    inter = lower.intersection(upper)
    return float(inter.length) > 1e-6


#: Cell vertices are snapped to this grid (m): neighbouring cells then share their vertices exactly, which keeps
#: GEOS overlays of cells (their union, intersections) robust where a vertex lies on a neighbour's edge.
CELL_GRID_M = 1e-3


def _clean(poly: Polygon) -> Polygon:
    """The merged cell on the ``CELL_GRID_M`` grid, without the collinear vertices the slicing left."""
    out = shapely.set_precision(poly.simplify(1e-6, preserve_topology=True), CELL_GRID_M)
    return out if isinstance(out, Polygon) and out.is_valid and out.area > 0 else poly


def candidate_headings(ground: BaseGeometry, *, extra_rad: Sequence[float] = ()) -> list[float]:
    """Lane headings worth trying (rad, in [0, π)): along every edge of the ground's outlines (a lane along
    an edge leaves no ragged strip), east and north, and ``extra_rad``."""
    out: list[float] = [0.0, math.pi / 2, *[a % math.pi for a in extra_rad]]
    for poly in polygons_of(ground):
        for ring in [poly.exterior, *poly.interiors]:
            xy = list(ring.coords)
            for (x0, y0), (x1, y1) in itertools.pairwise(xy):
                if math.hypot(x1 - x0, y1 - y0) > 1.0:
                    out.append(math.atan2(y1 - y0, x1 - x0) % math.pi)
    uniq: list[float] = []
    for a in out:
        if all(abs(math.remainder(a - b, math.pi)) > math.radians(0.5) for b in uniq):
            uniq.append(a)
    return uniq


def as_multipolygon(geom: BaseGeometry) -> MultiPolygon:
    return MultiPolygon(polygons_of(geom))
