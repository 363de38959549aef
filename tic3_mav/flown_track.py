"""The track a fixed wing flies along its mission's waypoints: the turns the autopilot makes, not the planned arcs.

``predict_corner_track(x_m, y_m, acceptance_m, *, turn_radius_m, speed_m_s, start, stop) -> (x, y)``: a plane at
constant speed, turn rate at most v/ρ, reaches a waypoint inside its acceptance radius or when it passes the line
through the waypoint perpendicular to the leg (ArduPlane's "past the finish line"), and steers by pure pursuit of a
point one look-ahead ahead on the polyline through the leg and the next three waypoints, look-ahead max(ρ/2, v/2)
(an L1-like law: L1 navigation aims at a point L1 ahead on the path). It is the lateral law of the test range's
mock plane (``sim/vehicle.py``), written once more here because the exporter may not depend on the test range
(tests/test_sim_layering.py); tests/test_flown_track.py flies both and compares them.

Why it matters: a planned turn at the minimum radius ρ leaves the autopilot no authority to spare, so any lag in
starting it swings the flown track outside the arc, and a turn vertex of θ lies ρ·(1/cos(θ/2) - 1) outside its arc
(0.41 ρ at 90°), which pulls the pursuit point outwards too. ArduPlane 4.5.6 SITL (L1, docs/sitl.md) passed 17 m
inside a 90° corner and overshot the new leg by 25 m. The planner keeps only ``no_fly_margin_m`` (about 0.1 ρ)
from a zone, so the mission, not the planned path, is what must be checked against the zones.

Frame: local metres (x east, y north), heading radians counter-clockwise from east.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

#: Waypoints looked past the current one by the pursuit (the mock plane's ``_upcoming_points(seq, 3)``).
LOOK_PAST = 3


def lookahead_m(turn_radius_m: float, speed_m_s: float) -> float:
    """The pursuit look-ahead: half a turn radius, at least half a second of travel (and 1 m)."""
    return max(0.5 * turn_radius_m, 0.5 * speed_m_s, 1.0)


def _walk(px: Sequence[float], py: Sequence[float], s: float) -> tuple[float, float]:
    for k in range(len(px) - 1):
        seg = math.hypot(px[k + 1] - px[k], py[k + 1] - py[k])
        if s <= seg and seg > 0:
            f = s / seg
            return px[k] + f * (px[k + 1] - px[k]), py[k] + f * (py[k + 1] - py[k])
        s -= seg
    return px[-1], py[-1]


def predict_corner_track(x_m: NDArray[np.float64] | Sequence[float], y_m: NDArray[np.float64] | Sequence[float],
                         acceptance_m: NDArray[np.float64] | Sequence[float], *, turn_radius_m: float,
                         speed_m_s: float, start: int = 0, stop: int | None = None, dt_s: float | None = None,
                         max_steps: int = 2_000_000) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The flown track (positions every ``dt_s``) from waypoint ``start``, on the leg to ``start + 1`` and heading
    along it, until waypoint ``stop`` (default the last) is reached. ``acceptance_m``: each waypoint's acceptance
    radius as the autopilot holds it. ``dt_s`` defaults to a tenth of the time to turn one radian (at most a
    quarter of the smallest acceptance radius travelled), as the test range steps."""
    x = [float(v) for v in x_m]
    y = [float(v) for v in y_m]
    acc = [float(a) for a in acceptance_m]
    n = len(x)
    stop = n - 1 if stop is None else min(int(stop), n - 1)
    if n < 2 or start >= stop:
        return np.array(x[start : start + 1]), np.array(y[start : start + 1])
    v = float(speed_m_s)
    rho = max(float(turn_radius_m), 1e-6)
    w_max = v / rho
    L = lookahead_m(rho, v)
    if dt_s is None:
        positive = [a for a in acc[start + 1 : stop + 1] if a > 0]
        dt_s = min(0.1 * rho / v, 0.25 * min(positive) / v if positive else 1.0, 1.0)
    dt = max(float(dt_s), 1e-3)
    px, py = x[start], y[start]
    th = math.atan2(y[start + 1] - py, x[start + 1] - px)
    tgt = start + 1
    out_x, out_y = [px], [py]
    steps = 0
    while tgt <= stop and steps < max_steps:
        steps += 1
        # reached: inside the acceptance radius, or past the line through the target perpendicular to the leg
        while tgt <= stop:
            fx, fy, tx, ty = x[tgt - 1], y[tgt - 1], x[tgt], y[tgt]
            lx, ly = tx - fx, ty - fy
            leg = math.hypot(lx, ly)
            passed = leg > 1e-6 and ((px - fx) * lx + (py - fy) * ly) / leg >= leg
            if math.hypot(tx - px, ty - py) <= acc[tgt] or passed:
                tgt += 1
                continue
            break
        if tgt > stop:
            break
        pts_x = [x[tgt - 1], x[tgt], *x[tgt + 1 : min(tgt + 1 + LOOK_PAST, n)]]
        pts_y = [y[tgt - 1], y[tgt], *y[tgt + 1 : min(tgt + 1 + LOOK_PAST, n)]]
        lx, ly = pts_x[1] - pts_x[0], pts_y[1] - pts_y[0]
        leg = math.hypot(lx, ly)
        if leg < 1e-6:
            ax, ay = pts_x[1], pts_y[1]
        else:
            ux, uy = lx / leg, ly / leg
            s = (px - pts_x[0]) * ux + (py - pts_y[0]) * uy
            cross = abs((px - pts_x[0]) * uy - (py - pts_y[0]) * ux)
            ahead = math.sqrt(max(L * L - cross * cross, 0.0)) if cross < L else 0.0
            ax, ay = _walk(pts_x, pts_y, max(s, 0.0) + ahead)
        err = math.remainder(math.atan2(ay - py, ax - px) - th, 2 * math.pi)
        w = 2.0 * v * math.sin(err) / L
        if abs(err) > math.pi / 2:
            w = math.copysign(w_max, err)
        w = max(-abs(err) / dt, min(abs(err) / dt, w))
        w = max(-w_max, min(w_max, w))
        if abs(w) > 1e-9:
            th2 = th + w * dt
            r = v / w
            px += r * (math.sin(th2) - math.sin(th))
            py -= r * (math.cos(th2) - math.cos(th))
            th = th2
        else:
            px += v * dt * math.cos(th)
            py += v * dt * math.sin(th)
        out_x.append(px)
        out_y.append(py)
    return np.asarray(out_x), np.asarray(out_y)
