"""Lanes of a region: straight, parallel, spaced for the side overlap, each with a photo run long enough for
the front overlap and a straight run-in and run-out (QGroundControl's turnaround distance).

A region (the ground mapped at one lane heading) gets a grid of lane positions across it, the outermost
``cross_extension_m`` beyond its sides. At each position the lane's footprint band (cross-track within W/2)
sees some of the ground; where that ground falls apart along the lane (a hole, a bay of a concave area, a
no-fly zone) the lane splits into sub-lanes, one per stretch, so no lane flies across a gap. Neighbouring
sub-lanes that join one to one form a *cell* (boustrophedon decomposition at lane resolution): inside a cell
every lane is one straight run, and cells meet only where the ground's connectivity changes.

Frame: lane positions in the region's lane frame (u along the heading, w across, metres; see :mod:`.cells`);
:meth:`Lane.stations` gives points in the local frame (x east, y north, metres).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

from shapely.geometry import LineString, box
from shapely.geometry.base import BaseGeometry

from tic3_mav.plan.mapping.cells import polygons_of, to_lane_frame
from tic3_mav.plan.mapping.survey import SurveyGeometry

XY = tuple[float, float]
#: The trigger stays on this many trigger distances past a lane's last planned photo: a distance trigger fires
#: a little late each time (the autopilot checks the distance at its loop rate), so over a long lane the photos
#: drift back; the extra run keeps the last one (up to 0.9·D of drift, e.g. 0.5 m per photo over 50 photos).
TRIGGER_TAIL = 0.9


@dataclass(frozen=True)
class Region:
    """Ground mapped at one lane heading (rad CCW from east), with its cross-track extent in the lane frame."""

    index: int
    ground: BaseGeometry
    heading_rad: float
    w_min_m: float
    w_max_m: float

    @property
    def width_m(self) -> float:
        return self.w_max_m - self.w_min_m


def make_region(index: int, ground: BaseGeometry, heading_rad: float) -> Region:
    _, w0, _, w1 = to_lane_frame(ground, heading_rad).bounds
    return Region(index, ground, heading_rad, float(w0), float(w1))


@dataclass(frozen=True)
class Lane:
    """One straight lane at cross-track ``w_m`` of heading ``heading_rad``: photos every ``trigger_m`` from
    ``u_first_m`` to ``u_last_m`` (lane frame), ``run_m`` of straight flight before the first and after the
    trigger stops (``TRIGGER_TAIL`` trigger distances past the last photo). ``cell`` numbers its cell in the grid."""

    heading_rad: float
    w_m: float
    u_first_m: float
    u_last_m: float
    trigger_m: float
    run_m: float
    region: int
    cell: int

    @property
    def photos(self) -> int:
        return round((self.u_last_m - self.u_first_m) / self.trigger_m) + 1

    @property
    def photo_run_m(self) -> float:
        return self.u_last_m - self.u_first_m

    @property
    def flown_m(self) -> float:
        """Straight flight of the lane: run-in, photo run, the trigger's tail, run-out."""
        return 2 * self.run_m + self.photo_run_m + TRIGGER_TAIL * self.trigger_m

    def _xy(self, u: float) -> XY:
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return (u * c - self.w_m * s, u * s + self.w_m * c)

    def stations(self, *, forward: bool) -> tuple[XY, XY, XY, XY]:
        """(run-in start, trigger on = first photo, trigger off, run-out end) in local metres, flying along the
        heading (``forward``) or against it."""
        return self._forward_stations if forward else self._backward_stations

    @functools.cached_property
    def _forward_stations(self) -> tuple[XY, XY, XY, XY]:
        return self._stations(True)

    @functools.cached_property
    def _backward_stations(self) -> tuple[XY, XY, XY, XY]:
        return self._stations(False)

    def _stations(self, forward: bool) -> tuple[XY, XY, XY, XY]:
        half = TRIGGER_TAIL * self.trigger_m
        if forward:
            us = (self.u_first_m - self.run_m, self.u_first_m, self.u_last_m + half, self.u_last_m + half + self.run_m)
        else:
            us = (self.u_last_m + self.run_m, self.u_last_m, self.u_first_m - half, self.u_first_m - half - self.run_m)
        a, b, c, d = (self._xy(u) for u in us)
        return a, b, c, d

    def direction_rad(self, *, forward: bool) -> float:
        return self.heading_rad if forward else math.remainder(self.heading_rad + math.pi, 2 * math.pi)


@dataclass(frozen=True)
class LaneGrid:
    """Every lane of a region for one survey geometry: ``positions_m`` across (lane frame), and per position
    its sub-lanes (none where the band sees no ground)."""

    region: int
    heading_rad: float
    positions_m: tuple[float, ...]
    lanes: tuple[tuple[Lane, ...], ...]

    @property
    def cells(self) -> int:
        return 1 + max((ln.cell for row in self.lanes for ln in row), default=-1)


def lane_positions(w_lo_m: float, w_hi_m: float, g: SurveyGeometry) -> list[float]:
    """Cross-track positions of the lanes that map [w_lo, w_hi] at the requested side overlap: spacing d,
    centred on the span, the outermost ``cross_extension_m`` beyond it, and at least ``n_side`` of them."""
    span = max(0.0, w_hi_m - w_lo_m)
    need = span + 2.0 * g.cross_extension_m
    n = max(g.n_side, math.ceil(need / g.spacing_m - 1e-9) + 1 if need > 0 else 1)
    mid = 0.5 * (w_lo_m + w_hi_m)
    return [mid + (k - 0.5 * (n - 1)) * g.spacing_m for k in range(n)]


def _intervals(pieces: list[tuple[float, float]], gap_m: float) -> list[tuple[float, float]]:
    """u-intervals merged where they overlap or lie less than ``gap_m`` apart."""
    out: list[list[float]] = []
    for a, b in sorted(pieces):
        if out and a - out[-1][1] <= gap_m:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _subtract(iv: tuple[float, float], blocked: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = [iv]
    for b0, b1 in blocked:
        nxt = []
        for a0, a1 in out:
            if b1 <= a0 or b0 >= a1:
                nxt.append((a0, a1))
                continue
            if b0 > a0:
                nxt.append((a0, b0))
            if b1 < a1:
                nxt.append((b1, a1))
        out = nxt
    return out


def lane_grid(region: Region, g: SurveyGeometry, *, obstacles: BaseGeometry | None = None) -> LaneGrid:
    """The lanes of ``region`` for survey geometry ``g`` (see the module docstring).

    A sub-lane's photo run covers, ``along_extension_m`` to spare at both ends, the stretch of ground its band
    sees; stretches closer than a lane's two extensions and run-outs are one sub-lane (splitting would only
    fly the gap twice). Where the lane's line crosses ``obstacles`` (local metres: no-fly zones grown by the
    clearance) the photo run stops short of it by the trigger's tail, the run-out and a turn radius (and half
    a trigger distance, the run's rounding), so no straight enters it; the ground a lane cut so
    loses lies in the no-fly zones' unmappable band (:func:`tic3_mav.overlap.mapping_band_m`)."""
    rot = to_lane_frame(region.ground, region.heading_rad)
    obs = None if obstacles is None or obstacles.is_empty else to_lane_frame(obstacles, region.heading_rad)
    minx, _, maxx, _ = rot.bounds
    if obs is not None:
        minx, maxx = min(minx, obs.bounds[0]), max(maxx, obs.bounds[2])
    run = max(g.turnaround_m, 1.0)
    gap = 2.0 * (max(0.0, g.along_extension_m) + run) + 2.0 * g.turn_radius_m
    keep_off = (TRIGGER_TAIL + 0.5) * g.trigger_m + run + g.turn_radius_m
    positions = lane_positions(region.w_min_m, region.w_max_m, g)
    rows: list[list[Lane]] = []
    for w in positions:
        lo, hi = w - 0.5 * g.width_m, w + 0.5 * g.width_m
        seen = polygons_of(rot.intersection(box(minx - 1.0, lo, maxx + 1.0, hi)))
        blocked: list[tuple[float, float]] = []
        if obs is not None:
            cut = LineString([(minx - 1e4, w), (maxx + 1e4, w)]).intersection(obs)
            for part in getattr(cut, "geoms", [cut]):
                if not part.is_empty and part.length > 0:
                    blocked.append((part.bounds[0] - keep_off, part.bounds[2] + keep_off))
        row = []
        for u_lo, u_hi in _intervals([(p.bounds[0], p.bounds[2]) for p in seen], gap):
            for a, b in _subtract((u_lo - g.along_extension_m, u_hi + g.along_extension_m), blocked):
                k = max(0, math.ceil((b - a) / g.trigger_m - 1e-9))
                u0 = 0.5 * (a + b) - 0.5 * k * g.trigger_m
                row.append(Lane(region.heading_rad, w, u0, u0 + k * g.trigger_m, g.trigger_m, run, region.index, -1))
        rows.append(row)
    return LaneGrid(region.index, region.heading_rad, tuple(positions), _group_cells(rows))


def _overlap(a: Lane, b: Lane) -> bool:
    return min(a.u_last_m, b.u_last_m) - max(a.u_first_m, b.u_first_m) > -1e-6


def _group_cells(rows: list[list[Lane]]) -> tuple[tuple[Lane, ...], ...]:
    """Cell numbers for the sub-lanes: a sub-lane continues the cell of the one before it when the two overlap
    along the lane one to one (each has exactly that one neighbour), else it starts a new cell."""
    out: list[tuple[Lane, ...]] = []
    prev: list[Lane] = []
    n_cells = 0
    for row in rows:
        links = [[j for j, q in enumerate(prev) if _overlap(q, ln)] for ln in row]
        ups: dict[int, int] = {}
        for js in links:
            for j in js:
                ups[j] = ups.get(j, 0) + 1
        now = []
        for ln, js in zip(row, links, strict=True):
            if len(js) == 1 and ups[js[0]] == 1:
                cell = prev[js[0]].cell
            else:
                cell, n_cells = n_cells, n_cells + 1
            now.append(replace(ln, cell=cell))
        out.append(tuple(now))
        prev = now
    return tuple(out)
