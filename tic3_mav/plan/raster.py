"""Raster coverage on a square pixel grid of Ω: the fast coverage estimates the layout stage and the
lawnmower search score their candidates with (never the reported coverage: that is exact, from shapely).

:class:`PixelRaster` (pixel = a fifth of the smallest footprint radius, at most :data:`MAX_PIXELS`; area
weights, rows = y) is the layout stage's; :class:`CellRaster` (a quarter radius, boolean cells, per-vehicle
footprint templates, indexed [x, y]) the lawnmower's; each has its coverage timeline.

Frame: local metres (x east, y north); times in seconds from mission start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from tic3_mav.plan.dubins import (
    Route,
    poses_along,
)
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Trajectory

MAX_PIXELS = 40_000


@dataclass
class PixelRaster:
    x0: float
    y0: float
    px_m: float
    weight: NDArray[np.float64]  # (ny, nx): area (m²) of the pixel counted in the objective (inside Ω, unseen)
    cx: NDArray[np.float64]  # pixel centre x per column
    cy: NDArray[np.float64]  # pixel centre y per row


def pixel_raster(problem: Problem, covered: BaseGeometry | None, *, pixels_per_radius: float = 5.0) -> PixelRaster:
    rmin = min(v.footprint_radius_m for v in problem.vehicles)
    minx, miny, maxx, maxy = problem.area.bounds
    px = max(rmin / pixels_per_radius, math.sqrt((maxx - minx) * (maxy - miny) / MAX_PIXELS))
    nx = max(1, math.ceil((maxx - minx) / px))
    ny = max(1, math.ceil((maxy - miny) / px))
    cx = minx + (np.arange(nx) + 0.5) * px
    cy = miny + (np.arange(ny) + 0.5) * px
    gx, gy = np.meshgrid(cx, cy)
    inside = shapely.contains_xy(problem.area, gx, gy)
    if covered is not None and not covered.is_empty:
        inside &= ~shapely.contains_xy(covered, gx, gy)
    return PixelRaster(minx, miny, px, inside.astype(float) * px * px, cx, cy)


def raster_timeline(problem: Problem, trajectories: Sequence[Trajectory], covered: BaseGeometry | None, *,
                    n_points: int = 40) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The planner's own (raster) coverage fraction of Ω over time: when each pixel is first seen (ground
    already ``covered`` counts as seen from the start)."""
    ras = pixel_raster(problem, None)
    ny, nx = ras.weight.shape
    first = np.full((ny, nx), np.inf)
    if covered is not None and not covered.is_empty:
        gx, gy = np.meshgrid(ras.cx, ras.cy)
        first[shapely.contains_xy(covered, gx, gy)] = -np.inf
    t_end = max(tr.end_t_s for tr in trajectories)
    t0 = min(tr.start_t_s for tr in trajectories)
    for tr in trajectories:
        r = problem.vehicle(tr.vehicle).footprint_radius_m
        k = math.ceil(r / ras.px_m) + 1
        gi, gj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
        di, dj = gi.ravel(), gj.ravel()
        # samples about a pixel apart along the path; a pixel is seen when its centre is within r of one
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tr.x_m), np.diff(tr.y_m)))])
        ss = np.linspace(0.0, s[-1], max(2, math.ceil(s[-1] / ras.px_m) + 1))
        x, y, t = np.interp(ss, s, tr.x_m), np.interp(ss, s, tr.y_m), np.interp(ss, s, tr.t_s)
        i = np.floor((x - ras.x0) / ras.px_m).astype(np.int64)
        j = np.floor((y - ras.y0) / ras.px_m).astype(np.int64)
        ii = (i[:, None] + di[None, :]).ravel()
        jj = (j[:, None] + dj[None, :]).ravel()
        tt = np.repeat(t, len(di))
        ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        ii, jj, tt = ii[ok], jj[ok], tt[ok]
        px_x = ras.x0 + (ii + 0.5) * ras.px_m
        px_y = ras.y0 + (jj + 0.5) * ras.px_m
        near = (px_x - np.repeat(x, len(di))[ok]) ** 2 + (px_y - np.repeat(y, len(di))[ok]) ** 2 <= r * r
        ii, jj, tt = ii[near], jj[near], tt[near]
        ok = slice(None)
        np.minimum.at(first, (jj[ok], ii[ok]), tt[ok])
    total = float(ras.weight.sum()) or 1.0
    times = np.linspace(t0, t_end, n_points)
    frac = np.array([float(ras.weight[first <= tk].sum()) / total for tk in times])
    return times, frac




@dataclass
class CellRaster:
    x0: float
    y0: float
    cell_m: float
    inside: NDArray[np.bool_]  # cells whose centre lies in Ω
    seen0: NDArray[np.bool_]  # cells already covered before planning
    templates: dict[str, NDArray[np.int64]]  # per vehicle: (m, 2) cell offsets within the footprint

    @property
    def n_inside(self) -> int:
        return int(self.inside.sum())


def cell_raster(problem: Problem, covered: BaseGeometry | None) -> CellRaster:
    rmin = min(v.footprint_radius_m for v in problem.vehicles)
    minx, miny, maxx, maxy = problem.area.bounds
    cell = max(rmin / 4.0, math.sqrt((maxx - minx) * (maxy - miny) / 60_000.0))
    nx = max(1, math.ceil((maxx - minx) / cell))
    ny = max(1, math.ceil((maxy - miny) / cell))
    xs = minx + (np.arange(nx) + 0.5) * cell
    ys = miny + (np.arange(ny) + 0.5) * cell
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    inside = shapely.contains_xy(problem.area, gx, gy)
    seen0 = np.zeros_like(inside)
    if covered is not None and not covered.is_empty:
        seen0 = shapely.contains_xy(covered, gx, gy) & inside
    templates = {}
    for v in problem.vehicles:
        k = math.ceil(v.footprint_radius_m / cell)
        di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
        m = (di * cell) ** 2 + (dj * cell) ** 2 <= v.footprint_radius_m**2
        templates[v.name] = np.column_stack([di[m], dj[m]])
    return CellRaster(minx, miny, cell, inside, seen0, templates)


def route_cells(route: Route, v: Vehicle, ras: CellRaster) -> NDArray[np.bool_]:
    """Flat boolean mask of the raster cells of Ω seen along the route."""
    step = max(ras.cell_m, v.footprint_radius_m / 3.0)
    n = max(2, math.ceil(route.length_m / step) + 1)
    s = np.linspace(0.0, route.length_m, n)
    x, y, _h, _k = poses_along(route, s)
    nx, ny = ras.inside.shape
    i = np.floor((x - ras.x0) / ras.cell_m).astype(np.int64)
    j = np.floor((y - ras.y0) / ras.cell_m).astype(np.int64)
    t = ras.templates[v.name]
    pad = int(np.abs(t).max()) + 1
    near = (i >= -pad) & (i < nx + pad) & (j >= -pad) & (j < ny + pad)  # farther points see no cell
    pts = np.zeros((nx + 2 * pad, ny + 2 * pad), dtype=bool)
    pts[i[near] + pad, j[near] + pad] = True
    pi, pj = np.nonzero(pts)
    hit = np.zeros(nx * ny, dtype=bool)
    ii = (pi[:, None] - pad + t[None, :, 0]).ravel()
    jj = (pj[:, None] - pad + t[None, :, 1]).ravel()
    ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
    hit[ii[ok] * ny + jj[ok]] = True
    return hit & ras.inside.ravel()


def cell_raster_coverage(cells: Sequence[NDArray[np.bool_]], ras: CellRaster) -> float:
    seen = ras.seen0.ravel().copy()
    for c in cells:
        seen |= c
    return float(seen.sum()) / max(ras.n_inside, 1)


def cell_raster_timeline(problem: Problem, routes: Mapping[str, Route], covered: BaseGeometry | None,
                         n_points: int = 40
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The planner's own (raster) coverage fraction over time: when each cell is first seen."""
    ras = cell_raster(problem, covered)
    nx, ny = ras.inside.shape
    first = np.full(nx * ny, np.inf)
    first[ras.seen0.ravel()] = -np.inf
    t_end = -np.inf
    for n, route in routes.items():
        v = problem.vehicle(n)
        step = max(ras.cell_m, v.footprint_radius_m / 3.0)
        s = np.linspace(0.0, route.length_m, max(2, math.ceil(route.length_m / step) + 1))
        x, y, _h, _k = poses_along(route, s)
        t = v.entry.t_s + s / v.speed_m_s
        t_end = max(t_end, float(t[-1]))
        i = np.floor((x - ras.x0) / ras.cell_m).astype(np.int64)
        j = np.floor((y - ras.y0) / ras.cell_m).astype(np.int64)
        tpl = ras.templates[n]
        ii = (i[:, None] + tpl[None, :, 0]).ravel()
        jj = (j[:, None] + tpl[None, :, 1]).ravel()
        tt = np.repeat(t, len(tpl))
        ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        np.minimum.at(first, ii[ok] * ny + jj[ok], tt[ok])
    first[~ras.inside.ravel()] = np.inf
    t0 = min(problem.vehicle(n).entry.t_s for n in routes)
    times = np.linspace(t0, t_end, n_points)
    frac = np.array([(first <= tk).sum() for tk in times], dtype=float) / max(ras.n_inside, 1)
    return times, frac
