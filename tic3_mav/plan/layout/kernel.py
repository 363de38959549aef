"""Compiled inner loop of the layout annealing (numba): the same moves, penalties and raster score as the
Python reference loop of :func:`tic3_mav.plan.layout.anneal.optimise_layout` (``engine="reference"``), plus
one the reference loop lacks (reversing a run of waypoints, ``p_reverse``), ten times faster (CPU time,
paper scenario), so the search affords more proposals within a budget. Same-altitude separation is summed
again only from the first sample time a move changes (running sums per pair, ``sep_cum``): it was 60 % of
a proposal's cost on the paper scenario.

Everything here works on plain arrays (local metres): per vehicle a fixed-capacity waypoint array, the pixel
counts of its swath, the fleet's counts, the no-fly edges it may not cross and the same-altitude separation
model. Footprints are rasterised as capsules (every pixel whose centre is within r of a leg) row by row:
each row of a capsule is one interval, so a leg costs its area in pixels, not its bounding box.

Deterministic: numba's own generator seeded per call; no fast-math (no reordered float sums), so the same
inputs give the same result on any machine.
"""

# numba compiles explicit loops and needs explicit int(): generator expressions and bare floor() are not for it
# ruff: noqa: RUF046, SIM110
from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

_NJIT: dict[str, Any] = {"cache": True, "nogil": True}


@numba.njit(**_NJIT)
def _row_interval(ax: float, ay: float, bx: float, by: float, r: float, y: float) -> tuple[float, float]:
    """[lo, hi] of the x where (x, y) is within r of segment ab (lo > hi: empty)."""
    lo, hi = math.inf, -math.inf
    dy = y - ay
    if dy * dy <= r * r:
        h = math.sqrt(r * r - dy * dy)
        lo, hi = ax - h, ax + h
    dy = y - by
    if dy * dy <= r * r:
        h = math.sqrt(r * r - dy * dy)
        lo, hi = min(lo, bx - h), max(hi, bx + h)
    dx, dyy = bx - ax, by - ay
    ll = dx * dx + dyy * dyy
    if ll > 0.0:
        ln = math.sqrt(ll)
        # 0 <= (x - ax)·dx + (y - ay)·dy <= L²
        c = (y - ay) * dyy
        if dx > 0.0:
            l1, h1 = ax + (-c) / dx, ax + (ll - c) / dx
        elif dx < 0.0:
            l1, h1 = ax + (ll - c) / dx, ax + (-c) / dx
        elif 0.0 <= c <= ll:
            l1, h1 = -math.inf, math.inf
        else:
            l1, h1 = math.inf, -math.inf
        # |(x - ax)·dy - (y - ay)·dx| <= r·L
        e = (y - ay) * dx
        if dyy > 0.0:
            l2, h2 = ax + (e - r * ln) / dyy, ax + (e + r * ln) / dyy
        elif dyy < 0.0:
            l2, h2 = ax + (e + r * ln) / dyy, ax + (e - r * ln) / dyy
        elif abs(e) <= r * ln:
            l2, h2 = -math.inf, math.inf
        else:
            l2, h2 = math.inf, -math.inf
        bl, bh = max(l1, l2), min(h1, h2)
        if bl <= bh:
            lo = min(lo, bl)
            hi = max(hi, bh)
    return lo, hi


@numba.njit(**_NJIT)
def _stamp(dsub: NDArray[np.int32], row_lo: NDArray[np.int64], row_hi: NDArray[np.int64], ax: float, ay: float,
           bx: float, by: float, r: float, x0: float, y0: float, px: float, sign: int) -> None:
    """Add ``sign`` to the raster pixels of ``dsub`` in the capsule, widening each row's touched interval. The
    segment is stamped in one orientation whichever way it is given (a reversed leg stamps the same pixels to
    the last bit, so removing it later undoes exactly what adding it did)."""
    if ax > bx or (ax == bx and ay > by):
        ax, ay, bx, by = bx, by, ax, ay
    ny, nx = dsub.shape
    ja = max(0, int(math.floor((min(ay, by) - r - y0) / px - 0.5)))
    jb = min(ny - 1, int(math.ceil((max(ay, by) + r - y0) / px - 0.5)))
    for j in range(ja, jb + 1):
        yc = y0 + (j + 0.5) * px
        lo, hi = _row_interval(ax, ay, bx, by, r, yc)
        if lo > hi:
            continue
        ia = max(0, int(math.ceil((lo - x0) / px - 0.5)))
        ib = min(nx - 1, int(math.floor((hi - x0) / px - 0.5)))
        if ia > ib:
            continue
        for i in range(ia, ib + 1):
            dsub[j, i] += sign
        row_lo[j] = min(row_lo[j], ia)
        row_hi[j] = max(row_hi[j], ib)


@numba.njit(**_NJIT)
def capsule_count(ax: float, ay: float, bx: float, by: float, r: float, x0: float, y0: float, px: float, nx: int,
                  ny: int) -> NDArray[np.int32]:
    """The (ny, nx) 0/1 mask of one capsule (for tests against the reference)."""
    out = np.zeros((ny, nx), dtype=np.int32)
    lo = np.full(ny, nx, dtype=np.int64)
    hi = np.full(ny, -1, dtype=np.int64)
    _stamp(out, lo, hi, ax, ay, bx, by, r, x0, y0, px, 1)
    return out


@numba.njit(**_NJIT)
def _leg_length(dx: float, dy: float, prev: float, rho: float) -> tuple[float, float]:
    """One leg of :func:`_leg_lengths`: from heading ``prev`` (rad) over the offset (dx, dy) (m), the length of a
    turn at radius ``rho`` then the straight (a full circle more when the end lies inside the turn circle), and
    the leg's own heading."""
    ell = math.hypot(dx, dy)
    head = math.atan2(dy, dx)
    rel = head - prev
    bx = ell * math.cos(rel)
    byy = abs(ell * math.sin(rel))
    dyy = byy - rho
    dd = math.hypot(bx, dyy)
    if dd < rho * (1 - 1e-9):
        return 2 * math.pi * rho + ell, head
    t = math.sqrt(max(dd * dd - rho * rho, 0.0))
    phi = (math.atan2(dyy, bx) + math.atan2(rho, t)) % (2 * math.pi)
    return rho * phi + t, head


@numba.njit(**_NJIT)
def _leg_lengths(pts: NDArray[np.float64], n: int, heading0: float, rho: float, out: NDArray[np.float64]) -> float:
    """Turn-then-straight length of each leg of pts[:n] (the model of layout.leg_lengths_m); returns the sum."""
    tot = 0.0
    prev = heading0
    for j in range(n - 1):
        val, head = _leg_length(pts[j + 1, 0] - pts[j, 0], pts[j + 1, 1] - pts[j, 1], prev, rho)
        out[j] = val
        tot += val
        prev = head
    return tot


@numba.njit(**_NJIT)
def _leg_lengths_changed(pts: NDArray[np.float64], m: int, heading0: float, rho: float,
                         old: NDArray[np.float64], lo: int, hi: int, dn: int, out: NDArray[np.float64]) -> float:
    """:func:`_leg_lengths` of pts[:m] (into ``out``, returns the sum), computing only the legs a move changed:
    a move rewrote waypoints lo+1 .. hi-1+dn of a route whose legs were ``old`` (``dn`` waypoints more), so
    legs lo .. hi+dn are new (the last one only by its start heading) and the others are the old ones,
    shifted by dn after the change. Bit-identical to :func:`_leg_lengths` (the same operations on the same
    numbers, summed in the same order); a route of 200 waypoints took 26 µs per proposal."""
    e = min(hi + dn, m - 2)
    for j in range(lo):
        out[j] = old[j]
    prev = heading0 if lo == 0 else math.atan2(pts[lo, 1] - pts[lo - 1, 1], pts[lo, 0] - pts[lo - 1, 0])
    for j in range(lo, e + 1):
        val, head = _leg_length(pts[j + 1, 0] - pts[j, 0], pts[j + 1, 1] - pts[j, 1], prev, rho)
        out[j] = val
        prev = head
    for j in range(e + 1, m - 1):
        out[j] = old[j - dn]
    tot = 0.0
    for j in range(m - 1):
        tot += out[j]
    return tot


@numba.njit(**_NJIT)
def _on(px: float, py: float, qx: float, qy: float, rx: float, ry: float) -> bool:
    """Whether point r (collinear with pq) lies within the box of segment pq."""
    return min(px, qx) <= rx <= max(px, qx) and min(py, qy) <= ry <= max(py, qy)


@numba.njit(**_NJIT)
def _seg_cross(ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float) -> bool:
    """Whether closed segments ab and cd intersect (touching counts)."""
    d1 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d2 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    d3 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d4 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    if ((d1 > 0 and d2 < 0) or (d1 < 0 and d2 > 0)) and ((d3 > 0 and d4 < 0) or (d3 < 0 and d4 > 0)):
        return True
    if d1 == 0 and _on(cx, cy, dx, dy, ax, ay):
        return True
    if d2 == 0 and _on(cx, cy, dx, dy, bx, by):
        return True
    if d3 == 0 and _on(ax, ay, bx, by, cx, cy):
        return True
    return d4 == 0 and _on(ax, ay, bx, by, dx, dy)


@numba.njit(**_NJIT)
def _inside(x: float, y: float, edges: NDArray[np.float64], ne: int) -> bool:
    """Even-odd point-in-polygon over every ring's edges (x1, y1, x2, y2)."""
    c = False
    for e in range(ne):
        x1, y1, x2, y2 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        if (y1 > y) != (y2 > y):
            xi = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < xi:
                c = not c
    return c


@numba.njit(**_NJIT)
def _clear(ax: float, ay: float, bx: float, by: float, edges: NDArray[np.float64], ne: int) -> bool:
    """Whether segment ab keeps out of the forbidden region bounded by ``edges``."""
    if ne == 0:
        return True
    if _inside(ax, ay, edges, ne) or _inside(bx, by, edges, ne):
        return False
    for e in range(ne):
        if _seg_cross(ax, ay, bx, by, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]):
            return False
    return True


@numba.njit(**_NJIT)
def _positions(pts: NDArray[np.float64], n: int, legs: NDArray[np.float64], t_entry: float, speed: float,
               sep_t: NDArray[np.float64], out_x: NDArray[np.float64], out_y: NDArray[np.float64]) -> None:
    tw = np.empty(n)
    tw[0] = t_entry
    for j in range(n - 1):
        tw[j + 1] = tw[j] + legs[j] / speed
    out_x[:] = np.interp(sep_t, tw, pts[:n, 0])
    out_y[:] = np.interp(sep_t, tw, pts[:n, 1])


@numba.njit(**_NJIT)
def _violation(k: int, px: NDArray[np.float64], py: NDArray[np.float64], partners: NDArray[np.int64],
               pos_x: NDArray[np.float64], pos_y: NDArray[np.float64], need: float, dt: float,
               out: NDArray[np.float64]) -> float:
    out[:] = 0.0
    tot = 0.0
    for j in range(partners.shape[1]):
        if not partners[k, j]:
            continue
        s = 0.0
        for q in range(px.size):
            g = need - math.hypot(px[q] - pos_x[j, q], py[q] - pos_y[j, q])
            if g > 0:
                s += g
        out[j] = s * dt
        tot += out[j]
    return tot


@numba.njit(**_NJIT)
def _positions_from(pts: NDArray[np.float64], n: int, legs: NDArray[np.float64], t_entry: float, speed: float,
                    sep_t: NDArray[np.float64], lo: int, out_x: NDArray[np.float64], out_y: NDArray[np.float64],
                    tw: NDArray[np.float64]) -> int:
    """Model positions along pts[:n] (as :func:`_positions`) at the sample times from the first one at or after
    the route reaches waypoint ``lo`` (the route before it is unchanged, so are the positions before); returns
    that first sample's index. ``tw``: scratch for the waypoint times."""
    tw[0] = t_entry
    for j in range(n - 1):
        tw[j + 1] = tw[j] + legs[j] / speed
    nt = sep_t.size
    t_lo = tw[lo]
    a, b = 0, nt  # first q with sep_t[q] >= t_lo
    while a < b:
        mid = (a + b) // 2
        if sep_t[mid] < t_lo:
            a = mid + 1
        else:
            b = mid
    q0 = a
    j = lo
    last = n - 1
    for q in range(q0, nt):
        t = sep_t[q]
        while j < last and tw[j + 1] <= t:
            j += 1
        if j >= last:
            out_x[q] = pts[last, 0]
            out_y[q] = pts[last, 1]
            continue
        dt = tw[j + 1] - tw[j]
        f = (t - tw[j]) / dt if dt > 0.0 else 0.0
        out_x[q] = pts[j, 0] + f * (pts[j + 1, 0] - pts[j, 0])
        out_y[q] = pts[j, 1] + f * (pts[j + 1, 1] - pts[j, 1])
    return q0


@numba.njit(**_NJIT)
def _violation_from(k: int, q0: int, px: NDArray[np.float64], py: NDArray[np.float64],
                    partners: NDArray[np.int64], pos_x: NDArray[np.float64], pos_y: NDArray[np.float64],
                    need: float, dt: float, sep_cum: NDArray[np.float64], out: NDArray[np.float64]) -> float:
    """Per partner j, the separation violation (m·s, as :func:`_violation`) of ``k`` at positions ``px, py``
    that differ from its current ones only from sample ``q0`` on: the current running sum up to q0
    (``sep_cum[k, j, q0]``) plus the new samples'. Returns the total."""
    out[:] = 0.0
    tot = 0.0
    nt = px.size
    need2 = need * need
    for j in range(partners.shape[1]):
        if not partners[k, j]:
            continue
        acc = sep_cum[k, j, q0]
        for q in range(q0, nt):
            dx = px[q] - pos_x[j, q]
            dy = py[q] - pos_y[j, q]
            d2 = dx * dx + dy * dy
            if d2 < need2:
                acc += (need - math.sqrt(d2)) * dt
        out[j] = acc
        tot += acc
    return tot


@numba.njit(**_NJIT)
def separation_cumulative(k: int, q0: int, partners: NDArray[np.int64], pos_x: NDArray[np.float64],
                          pos_y: NDArray[np.float64], need: float, dt: float, sep_cum: NDArray[np.float64]) -> None:
    """Rewrite the running violation sums of ``k`` with every partner from sample ``q0`` on (both orders,
    ``sep_cum[k, j]`` and ``sep_cum[j, k]``), in the order :func:`_violation_from` adds them."""
    nt = pos_x.shape[1]
    need2 = need * need
    for j in range(partners.shape[1]):
        if not partners[k, j]:
            continue
        acc = sep_cum[k, j, q0]
        for q in range(q0, nt):
            dx = pos_x[k, q] - pos_x[j, q]
            dy = pos_y[k, q] - pos_y[j, q]
            d2 = dx * dx + dy * dy
            if d2 < need2:
                acc += (need - math.sqrt(d2)) * dt
            sep_cum[k, j, q + 1] = acc
            sep_cum[j, k, q + 1] = acc


@numba.njit(**_NJIT)
def _delta(k: int, cnt: NDArray[np.int32], fleet: NDArray[np.int32], weight: NDArray[np.float64],
           old: NDArray[np.float64], n_old: int, new: NDArray[np.float64], n_new: int, r: float, x0: float,
           y0: float, px: float, dsub: NDArray[np.int32], row_lo: NDArray[np.int64], row_hi: NDArray[np.int64]
           ) -> tuple[float, int, int]:
    """Score change of replacing legs ``old`` (rows ax, ay, bx, by) by ``new`` for vehicle k. The count
    changes are left in ``dsub`` over the rows j0..j1-1 (touched columns row_lo..row_hi): the caller applies
    them (:func:`_apply`) or clears them (:func:`_clear_delta`)."""
    ny, nx = fleet.shape
    ya, yb = math.inf, -math.inf
    for s in range(n_old):
        ya = min(ya, min(old[s, 1], old[s, 3]))
        yb = max(yb, max(old[s, 1], old[s, 3]))
    for s in range(n_new):
        ya = min(ya, min(new[s, 1], new[s, 3]))
        yb = max(yb, max(new[s, 1], new[s, 3]))
    j0 = max(0, int(math.floor((ya - r - y0) / px - 0.5)))
    j1 = min(ny, int(math.ceil((yb + r - y0) / px - 0.5)) + 1)
    if j0 >= j1:
        return 0.0, 0, 0
    for j in range(j0, j1):
        row_lo[j] = nx
        row_hi[j] = -1
    for s in range(n_old):
        _stamp(dsub, row_lo, row_hi, old[s, 0], old[s, 1], old[s, 2], old[s, 3], r, x0, y0, px, -1)
    for s in range(n_new):
        _stamp(dsub, row_lo, row_hi, new[s, 0], new[s, 1], new[s, 2], new[s, 3], r, x0, y0, px, 1)
    d = 0.0
    for j in range(j0, j1):
        for i in range(row_lo[j], row_hi[j] + 1):
            dv = dsub[j, i]
            if dv == 0:
                continue
            c = cnt[k, j, i]
            was = c > 0
            now = c + dv > 0
            if was != now:
                f = fleet[j, i]
                nf = f - (1 if was else 0) + (1 if now else 0)
                if (nf > 0) != (f > 0):
                    d += weight[j, i] if nf > 0 else -weight[j, i]
    return d, j0, j1


@numba.njit(**_NJIT)
def _apply(k: int, cnt: NDArray[np.int32], fleet: NDArray[np.int32], dsub: NDArray[np.int32], j0: int, j1: int,
           row_lo: NDArray[np.int64], row_hi: NDArray[np.int64]) -> None:
    for j in range(j0, j1):
        for i in range(row_lo[j], row_hi[j] + 1):
            dv = dsub[j, i]
            if dv == 0:
                continue
            c = cnt[k, j, i]
            was = c > 0
            now = c + dv > 0
            cnt[k, j, i] = c + dv
            if was != now:
                fleet[j, i] += 1 if now else -1
            dsub[j, i] = 0


@numba.njit(**_NJIT)
def _clear_delta(dsub: NDArray[np.int32], j0: int, j1: int, row_lo: NDArray[np.int64], row_hi: NDArray[np.int64]
                 ) -> None:
    for j in range(j0, j1):
        for i in range(row_lo[j], row_hi[j] + 1):
            dsub[j, i] = 0


@numba.njit(**_NJIT)
def set_route(k: int, pts: NDArray[np.float64], n_pts: NDArray[np.int64], new_pts: NDArray[np.float64],
              n_new: int, cnt: NDArray[np.int32], fleet: NDArray[np.int32], weight: NDArray[np.float64],
              radius: NDArray[np.float64], x0: float, y0: float, px: float, scratch: NDArray[np.int32]) -> float:
    """Replace vehicle k's whole route (counts and fleet updated); returns the score change."""
    n = n_pts[k]
    old = np.empty((max(1, n - 1), 4))
    for s in range(n - 1):
        old[s, 0], old[s, 1], old[s, 2], old[s, 3] = pts[k, s, 0], pts[k, s, 1], pts[k, s + 1, 0], pts[k, s + 1, 1]
    new = np.empty((max(1, n_new - 1), 4))
    for s in range(n_new - 1):
        new[s, 0], new[s, 1] = new_pts[s, 0], new_pts[s, 1]
        new[s, 2], new[s, 3] = new_pts[s + 1, 0], new_pts[s + 1, 1]
    row_lo = np.empty(fleet.shape[0], dtype=np.int64)
    row_hi = np.empty(fleet.shape[0], dtype=np.int64)
    d, j0, j1 = _delta(k, cnt, fleet, weight, old, max(0, n - 1), new, max(0, n_new - 1), radius[k], x0, y0,
                       px, scratch, row_lo, row_hi)
    _apply(k, cnt, fleet, scratch, j0, j1, row_lo, row_hi)
    pts[k, :n_new] = new_pts[:n_new]
    n_pts[k] = n_new
    return d


@numba.njit(**_NJIT)
def anneal_chunk(seed: int, first: bool, it0: int, it1: int, iterations: int,
                 pts: NDArray[np.float64], n_pts: NDArray[np.int64], lengths: NDArray[np.float64],
                 leg_len: NDArray[np.float64], budget: NDArray[np.float64], rate: NDArray[np.float64],
                 radius: NDArray[np.float64], rho: NDArray[np.float64], heading0: NDArray[np.float64],
                 t_entry: NDArray[np.float64],
                 speed: NDArray[np.float64], sig_scale: NDArray[np.float64], pick_cum: NDArray[np.float64],
                 edges: NDArray[np.float64], n_edges: NDArray[np.int64],
                 partners: NDArray[np.int64], has_partner: NDArray[np.bool_], sep_t: NDArray[np.float64],
                 sep_dt: float, need: float, sep_rate: NDArray[np.float64],
                 pos_x: NDArray[np.float64], pos_y: NDArray[np.float64], viol: NDArray[np.float64],
                 sep_cum: NDArray[np.float64],
                 cnt: NDArray[np.int32], fleet: NDArray[np.int32], weight: NDArray[np.float64],
                 x0: float, y0: float, px: float, bounds: NDArray[np.float64],
                 t_hi: float, t_lo: float, sig_hi: float, sig_lo: float, penalty_start: float, n_hard: int,
                 score: NDArray[np.float64], best: NDArray[np.float64], best_pts: NDArray[np.float64],
                 best_n: NDArray[np.int64], scratch: NDArray[np.int32], p_reverse: float = 0.0,
                 max_run: int = 8) -> None:
    """Iterations it0..it1-1 of one annealing run of ``iterations`` (state in the arrays, updated in place;
    ``score[0]`` the raster score, ``best[0]`` the best feasible score seen, its routes in best_pts/best_n;
    ``leg_len[k]`` the model length of each leg of route k, kept up to date here)
    ``first``: seed numba's generator (the first chunk of a run)."""
    if first:
        np.random.seed(seed)
    nveh = pts.shape[0]
    cap = pts.shape[1]
    new = np.empty((cap, 2))
    legs = np.empty(cap)
    old_legs = np.empty((8, 4))
    new_legs = np.empty((8, 4))
    npx = np.empty(sep_t.size)
    npy = np.empty(sep_t.size)
    vrow = np.empty(nveh)
    tw = np.empty(cap)
    q0 = 0
    row_lo = np.empty(fleet.shape[0], dtype=np.int64)
    row_hi = np.empty(fleet.shape[0], dtype=np.int64)
    minx, miny, maxx, maxy, span = bounds[0], bounds[1], bounds[2], bounds[3], bounds[4]
    for it in range(it0, it1):
        frac = it / max(1, iterations - 1)
        temp = t_hi * (t_lo / t_hi) ** frac
        sig = sig_hi * (sig_lo / sig_hi) ** frac
        hard = it >= iterations - n_hard
        lam = penalty_start * (50.0 / penalty_start) ** frac
        u0 = np.random.random()
        k = 0
        while k < nveh - 1 and u0 >= pick_cum[k]:
            k += 1
        sig_k = sig * sig_scale[k]
        n = n_pts[k]
        n_in = n - 2
        u = np.random.random()
        rev = False
        for q in range(n):
            new[q, 0] = pts[k, q, 0]
            new[q, 1] = pts[k, q, 1]
        if n_in == 0 or u < 0.25:  # insert a waypoint on a leg
            if n + 1 > cap:
                continue
            j = np.random.randint(0, n - 1)
            f = np.random.random()
            qx = pts[k, j, 0] + f * (pts[k, j + 1, 0] - pts[k, j, 0]) + np.random.normal(0.0, sig_k)
            qy = pts[k, j, 1] + f * (pts[k, j + 1, 1] - pts[k, j, 1]) + np.random.normal(0.0, sig_k)
            for q in range(n, j + 1, -1):
                new[q, 0] = new[q - 1, 0]
                new[q, 1] = new[q - 1, 1]
            new[j + 1, 0] = qx
            new[j + 1, 1] = qy
            m = n + 1
            lo, hi = j, j + 1
        elif u < 0.35 and n_in >= 1:  # delete one
            j = np.random.randint(1, n - 1)
            for q in range(j, n - 1):
                new[q, 0] = new[q + 1, 0]
                new[q, 1] = new[q + 1, 1]
            m = n - 1
            lo, hi = j - 1, j + 1
        elif u < 0.5 and n_in >= 2:  # translate a run of waypoints
            j0 = np.random.randint(1, n - 1)
            j1 = min(n - 2, j0 + np.random.randint(1, 4))
            dx = np.random.normal(0.0, sig_k)
            dy = np.random.normal(0.0, sig_k)
            for j in range(j0, j1 + 1):
                new[j, 0] = pts[k, j, 0] + dx
                new[j, 1] = pts[k, j, 1] + dy
            m = n
            lo, hi = j0 - 1, j1 + 1
        elif u < 0.5 + p_reverse and n_in >= 2:  # reverse a run of waypoints (2-opt: two legs change)
            j0 = np.random.randint(1, n - 2)
            j1 = min(n - 2, j0 + 1 + np.random.randint(0, max(1, min(n_in - 1, max_run))))
            for q in range(j0, j1 + 1):
                new[q, 0] = pts[k, j0 + j1 - q, 0]
                new[q, 1] = pts[k, j0 + j1 - q, 1]
            m = n
            lo, hi = j0 - 1, j1 + 1
            rev = True
        else:  # move one waypoint
            j = np.random.randint(1, n - 1)
            new[j, 0] = pts[k, j, 0] + np.random.normal(0.0, sig_k)
            new[j, 1] = pts[k, j, 1] + np.random.normal(0.0, sig_k)
            m = n
            lo, hi = j - 1, j + 1
        dn = m - n
        n_old = hi - lo
        n_new = hi + dn - lo
        ok = True
        for q in range(lo + 1, hi + dn):
            if not (minx - span <= new[q, 0] <= maxx + span and miny - span <= new[q, 1] <= maxy + span):
                ok = False
        if not ok:
            continue
        length = _leg_lengths_changed(new, m, heading0[k], rho[k], leg_len[k], lo, hi, dn, legs)
        pen_old = max(0.0, lengths[k] - budget[k]) * rate[k]
        pen_new = max(0.0, length - budget[k]) * rate[k]
        if hard and pen_new > 0 and pen_new >= pen_old:
            continue
        for s in range(n_new):
            if rev and 0 < s < n_new - 1:
                continue  # a reversed leg is the same segment
            a = lo + s
            if not _clear(new[a, 0], new[a, 1], new[a + 1, 0], new[a + 1, 1], edges[k], n_edges[k]):
                ok = False
                break
        if not ok:
            continue
        sep_old = 0.0
        sep_new = 0.0
        if has_partner[k]:
            q0 = _positions_from(new, m, legs, t_entry[k], speed[k], sep_t, lo, npx, npy, tw)
            sep_new = _violation_from(k, q0, npx, npy, partners, pos_x, pos_y, need, sep_dt, sep_cum, vrow)
            for j in range(nveh):
                sep_old += viol[k, j]
            if hard and sep_new > 0 and sep_new >= sep_old:
                continue
        if rev:  # the two end legs change; the legs between are the same segments (footprints unchanged)
            a, b = lo, hi - 1
            old_legs[0, 0], old_legs[0, 1], old_legs[0, 2], old_legs[0, 3] = pts[k, a, 0], pts[k, a, 1], \
                pts[k, a + 1, 0], pts[k, a + 1, 1]
            old_legs[1, 0], old_legs[1, 1], old_legs[1, 2], old_legs[1, 3] = pts[k, b, 0], pts[k, b, 1], \
                pts[k, b + 1, 0], pts[k, b + 1, 1]
            new_legs[0, 0], new_legs[0, 1], new_legs[0, 2], new_legs[0, 3] = new[a, 0], new[a, 1], new[a + 1, 0], \
                new[a + 1, 1]
            new_legs[1, 0], new_legs[1, 1], new_legs[1, 2], new_legs[1, 3] = new[b, 0], new[b, 1], new[b + 1, 0], \
                new[b + 1, 1]
            n_old = 2
            n_new = 2
        else:
            for s in range(n_old):
                a = lo + s
                old_legs[s, 0], old_legs[s, 1] = pts[k, a, 0], pts[k, a, 1]
                old_legs[s, 2], old_legs[s, 3] = pts[k, a + 1, 0], pts[k, a + 1, 1]
            for s in range(n_new):
                a = lo + s
                new_legs[s, 0], new_legs[s, 1], new_legs[s, 2], new_legs[s, 3] = new[a, 0], new[a, 1], \
                    new[a + 1, 0], new[a + 1, 1]
        d, j0w, j1w = _delta(k, cnt, fleet, weight, old_legs, n_old, new_legs, n_new, radius[k], x0, y0, px,
                             scratch, row_lo, row_hi)
        dj = d - lam * (pen_new - pen_old) - lam * sep_rate[k] * (sep_new - sep_old)
        if not (dj >= 0 or np.random.random() < math.exp(dj / temp)):
            _clear_delta(scratch, j0w, j1w, row_lo, row_hi)
        else:
            _apply(k, cnt, fleet, scratch, j0w, j1w, row_lo, row_hi)
            score[0] += d
            for q in range(m):
                pts[k, q, 0] = new[q, 0]
                pts[k, q, 1] = new[q, 1]
            n_pts[k] = m
            lengths[k] = length
            for q in range(m - 1):
                leg_len[k, q] = legs[q]
            if has_partner[k]:
                pos_x[k, q0:] = npx[q0:]
                pos_y[k, q0:] = npy[q0:]
                separation_cumulative(k, q0, partners, pos_x, pos_y, need, sep_dt, sep_cum)
                for j in range(nveh):
                    viol[k, j] = vrow[j]
                    viol[j, k] = vrow[j]
            if d > 0 and score[0] > best[0]:
                fits = True
                for q in range(nveh):
                    if lengths[q] > budget[q]:
                        fits = False
                if fits:
                    for a in range(nveh):
                        for b in range(nveh):
                            if viol[a, b] > 0:
                                fits = False
                if fits:
                    best[0] = score[0]
                    best_pts[:] = pts
                    best_n[:] = n_pts


def edges_of(geom: object) -> NDArray[np.float64]:
    """(n, 4) edges (x1, y1, x2, y2) of every ring of a (multi)polygon, for :func:`segment_clear`."""
    out: list[tuple[float, float, float, float]] = []
    for g in getattr(geom, "geoms", [geom]):
        if getattr(g, "is_empty", True) or not hasattr(g, "exterior"):
            continue
        for ring in (g.exterior, *g.interiors):
            c = list(ring.coords)
            out.extend((c[i][0], c[i][1], c[i + 1][0], c[i + 1][1]) for i in range(len(c) - 1))
    return np.asarray(out, dtype=float).reshape(-1, 4)


def ready() -> bool:
    """Whether the compiled loop can start without compiling: compiled in this process already, or in numba's
    cache beside this module *for this source and this CPU* (the first run after installing, after an edit
    of this file or on another CPU model compiles it once, tens of seconds: a stale cache file is not ready)."""
    if anneal_chunk.signatures:
        return True
    try:  # numba's cache index: empty when its source stamp is not this file's; keys name the CPU they are for
        index = anneal_chunk._cache._cache_file._load_index()
        magic = anneal_chunk.targetctx.codegen().magic_tuple()
        return any(key[1] == magic for key in index)
    except Exception:  # another numba version's internals: the cache file's presence alone
        import glob
        import os

        cache = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
        return bool(glob.glob(os.path.join(cache, "kernel.anneal_chunk-*.nbi")))


@contextlib.contextmanager
def compile_lock(needed: bool) -> Iterator[None]:
    """Hold an exclusive file lock beside numba's cache while this process compiles or loads the kernels for
    the first time (``needed``): two processes compiling into the same cache at once can fail ("no compiled
    object yet"). Without a writable cache directory, no lock."""
    if not needed:
        yield
        return
    import fcntl
    import os

    cache = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
    try:
        os.makedirs(cache, exist_ok=True)
        fd = os.open(os.path.join(cache, "kernel.compile.lock"), os.O_CREAT | os.O_RDWR, 0o644)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


#: proposals per compiled chunk (for time budgets the clock is looked at between chunks)
CHUNK = 1000

segment_clear = _clear
leg_lengths = _leg_lengths
leg_lengths_changed = _leg_lengths_changed
guide_positions = _positions
positions_from = _positions_from
separation_violation = _violation
violation_from = _violation_from

__all__ = [
    "CHUNK",
    "anneal_chunk",
    "capsule_count",
    "compile_lock",
    "edges_of",
    "guide_positions",
    "leg_lengths",
    "leg_lengths_changed",
    "positions_from",
    "ready",
    "segment_clear",
    "separation_cumulative",
    "separation_violation",
    "set_route",
    "violation_from",
]
