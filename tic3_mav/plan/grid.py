"""Discretisation of Ω (eqs. 17-20): a hexagonal covering by disks of radius r, cell weights, footprint lookups.

Disk centres sit on a hexagonal lattice (rows 1.5·r apart, columns √3·r apart, odd rows shifted by √3·r/2):
the disks are the circumcircles of a hexagonal tiling, so they cover the plane. Ω^d keeps the disks that
meet Ω (eq. 18); each cell weighs area(disk ∩ Ω) in m², so edge cells do not over-count.

A disk footprint of radius R centred at p sees the cells whose disk lies inside it (eq. 19): centre within
R - r of p. ``inset`` generalises this: a cell counts as seen when its centre is within R - inset·r
(inset = 1 is the paper's rule; inset = 0 counts a cell as seen when its centre is, which is unbiased for
the area actually swept). Lookups go through the lattice indices (a bucket grid), never all pairs.

Frame: local metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.problem import Problem

_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True, eq=False)
class HexGrid:
    """Ω^d: disk cells of radius ``radius_m`` with centres ``xy_m`` (n, 2) and weights ``weight_m2`` (n,).

    ``index`` maps lattice (row, col) to the cell number or -1 (cells not meeting Ω).
    """

    radius_m: float
    x0_m: float
    y0_m: float
    xy_m: NDArray[np.float64]
    weight_m2: NDArray[np.float64]
    row: NDArray[np.int64]
    col: NDArray[np.int64]
    index: NDArray[np.int64]

    @property
    def n(self) -> int:
        return len(self.weight_m2)

    @property
    def dx_m(self) -> float:
        return _SQRT3 * self.radius_m

    @property
    def dy_m(self) -> float:
        return 1.5 * self.radius_m

    def centre(self, row: NDArray[np.int64], col: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lattice centres (x_m, y_m) of (row, col)."""
        x = self.x0_m + (col + 0.5 * (row & 1)) * self.dx_m
        y = np.asarray(self.y0_m + row * self.dy_m, dtype=np.float64)
        return x, y

    def cells_within(self, x_m: NDArray[np.float64], y_m: NDArray[np.float64], distance_m: float
                     ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """All (point index, cell index) pairs with the cell centre within ``distance_m`` of point (x_m, y_m).

        Vectorised over the points; the candidates of each point are a fixed lattice stencil around it.
        """
        x = np.asarray(x_m, dtype=float).ravel()
        y = np.asarray(y_m, dtype=float).ravel()
        if distance_m < 0 or x.size == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        nr = math.ceil(distance_m / self.dy_m) + 1
        nc = math.ceil(distance_m / self.dx_m) + 1
        gr, gc = np.meshgrid(np.arange(-nr, nr + 1), np.arange(-nc, nc + 1), indexing="ij")
        dr = gr.ravel()
        dc = gc.ravel()
        r0 = np.rint((y - self.y0_m) / self.dy_m).astype(np.int64)
        rows = r0[:, None] + dr[None, :]
        cols = np.rint((x[:, None] - self.x0_m) / self.dx_m - 0.5 * (rows & 1)).astype(np.int64) + dc[None, :]
        nrow, ncol = self.index.shape
        ok = (rows >= 0) & (rows < nrow) & (cols >= 0) & (cols < ncol)
        rows_c = np.where(ok, rows, 0)
        cols_c = np.where(ok, cols, 0)
        cell = np.where(ok, self.index[rows_c, cols_c], -1)
        cx, cy = self.centre(rows_c, cols_c)
        inside = (cell >= 0) & ((cx - x[:, None]) ** 2 + (cy - y[:, None]) ** 2 <= distance_m * distance_m)
        pi, si = np.nonzero(inside)
        return pi.astype(np.int64), cell[pi, si].astype(np.int64)

    def seen_by_disk(self, x_m: NDArray[np.float64], y_m: NDArray[np.float64], footprint_radius_m: float, *,
                     inset: float = 1.0) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """ψ^d (eq. 19) for disk footprints at the points: (point index, cell index) pairs.

        A cell is seen when its centre lies within R - inset·r of the point (inset = 1: the disk is inside).
        """
        return self.cells_within(x_m, y_m, footprint_radius_m - inset * self.radius_m)

    def neighbours(self) -> NDArray[np.int64]:
        """(n, 6) indices of each cell's lattice neighbours in Ω^d (-1 where the neighbour is not a cell)."""
        r = self.row[:, None]
        c = self.col[:, None]
        odd = (self.row & 1)[:, None]
        dr = np.array([[0, 0, -1, -1, 1, 1]])
        dc_even = np.array([[-1, 1, -1, 0, -1, 0]])
        dc_odd = np.array([[-1, 1, 0, 1, 0, 1]])
        rr = r + dr
        cc = c + np.where(odd == 1, dc_odd, dc_even)
        nrow, ncol = self.index.shape
        ok = (rr >= 0) & (rr < nrow) & (cc >= 0) & (cc < ncol)
        return np.where(ok, self.index[np.clip(rr, 0, nrow - 1), np.clip(cc, 0, ncol - 1)], -1)

    def cells_in_geometry(self, geom: BaseGeometry, *, fraction: float = 0.5) -> NDArray[np.bool_]:
        """Boolean mask of cells whose disk has at least ``fraction`` of its Ω-part inside ``geom``.

        Used to count area seen by other vehicles (``covered``) as already seen.
        """
        if geom is None or geom.is_empty:
            return np.zeros(self.n, dtype=bool)
        disks = shapely.buffer(shapely.points(self.xy_m), self.radius_m, quad_segs=8)
        prepared = geom
        shapely.prepare(prepared)
        inside = shapely.contains(prepared, disks)
        maybe = ~inside & shapely.intersects(prepared, disks)
        out = inside.copy()
        if np.any(maybe):
            idx = np.nonzero(maybe)[0]
            a = shapely.area(shapely.intersection(disks[idx], geom))
            tot = shapely.area(disks[idx])
            out[idx] = a >= fraction * tot
        return out


def default_cell_radius_m(problem: Problem) -> float:
    """r from the least capable sensor and the resolution: min footprint radius x planner.resolution."""
    if problem.planner.horizon.cell_radius_m:
        return float(problem.planner.horizon.cell_radius_m)
    return min(v.footprint_radius_m for v in problem.vehicles) * problem.planner.horizon.resolution


def hex_grid(area: Polygon, radius_m: float) -> HexGrid:
    """The hexagonal disk covering of ``area`` (Ω^d, eq. 18) with weights area(disk ∩ Ω) in m²."""
    if radius_m <= 0:
        raise ValueError(f"hex_grid: cell radius must be positive, got {radius_m}")
    minx, miny, maxx, maxy = area.bounds
    dx, dy = _SQRT3 * radius_m, 1.5 * radius_m
    x0 = minx - dx
    y0 = miny - dy
    nrow = math.ceil((maxy - y0) / dy) + 2
    ncol = math.ceil((maxx - x0) / dx) + 2
    grr, gcc = np.meshgrid(np.arange(nrow), np.arange(ncol), indexing="ij")
    rr = grr.ravel()
    cc = gcc.ravel()
    xs = x0 + (cc + 0.5 * (rr & 1)) * dx
    ys = y0 + rr * dy
    pts = shapely.points(xs, ys)
    shapely.prepare(area)
    dist = shapely.distance(area, pts)
    meets = dist <= radius_m
    interior = shapely.contains(area, pts) & (shapely.distance(area.exterior, pts) >= radius_m)
    if area.interiors:
        for ring in area.interiors:
            interior &= shapely.distance(ring, pts) >= radius_m
    w = np.where(interior, math.pi * radius_m * radius_m, 0.0)
    edge = np.nonzero(meets & ~interior)[0]
    if edge.size:
        disks = shapely.buffer(pts[edge], radius_m, quad_segs=64)
        # normalise by the polygon's disk area so an interior disk weighs exactly π r²
        full = math.pi * radius_m * radius_m / float(shapely.area(disks[0]))
        w[edge] = shapely.area(shapely.intersection(disks, area)) * full
    keep = meets & (w > 0)
    index = np.full((nrow, ncol), -1, dtype=np.int64)
    ids = np.nonzero(keep)[0]
    index[rr[ids], cc[ids]] = np.arange(ids.size)
    return HexGrid(radius_m=float(radius_m), x0_m=float(x0), y0_m=float(y0),
                   xy_m=np.column_stack([xs[ids], ys[ids]]), weight_m2=w[ids],
                   row=rr[ids].astype(np.int64), col=cc[ids].astype(np.int64), index=index)


def open_mass_fraction(grid: HexGrid, open_: NDArray[np.bool_], radius_m: float, *,
                        at: NDArray[np.int64] | None = None) -> NDArray[np.float64]:
    """Per cell (the open ones, or those in ``at``): weight of open cells with centres within ``radius_m``
    over that of a full disk of cells (0 elsewhere)."""
    idx = np.nonzero(open_)[0] if at is None else at
    out = np.zeros(grid.n)
    if idx.size == 0 or radius_m <= 0:
        return out
    pi, ci = grid.cells_within(grid.xy_m[idx, 0], grid.xy_m[idx, 1], radius_m)
    keep = open_[ci]
    mass = np.bincount(pi[keep], weights=grid.weight_m2[ci[keep]], minlength=idx.size)
    full = math.pi * radius_m**2 / (1.5 * math.sqrt(3.0) * grid.radius_m**2) * math.pi * grid.radius_m**2
    out[idx] = mass / full
    return out
