"""Schedule keeping: from what a vehicle has flown, learn how it flies (speed error, wind), predict its exit arrival
along the rest of its mission, and choose the commanded speed inside its band that brings it there on time.

Pure functions (no I/O). Frame: the scenario's local metres, angles radians CCW from east; times mission seconds.
A vehicle's ground velocity is modelled as ``f · v_cmd · (cos h, sin h) + w``: ``f`` the ratio of the speed it
really flies to the speed commanded (1.036 for the ArduPlane SITL run of issue 17), ``w`` the wind it drifts in
(zero for multirotors and boats, whose position controllers hold ground velocity), ``h`` its heading. Both are
fitted by least squares to the flown track with a weak prior (f = 1, w = 0), so a straight flight that cannot
separate the two still predicts its own direction right.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tic3_mav.copter_timing import COPTER_CORNER_RADIUS_M, route_times_s

#: A cruise-quantile fit (multirotors) needs this many moving samples; fewer: the prior (factor 1).
CRUISE_MIN_SAMPLES = 20


@dataclass(frozen=True)
class FlightModel:
    """How a vehicle actually flies: ground speed = ``factor`` x commanded, plus the wind (east, north) m/s."""

    factor: float = 1.0
    wind_e_m_s: float = 0.0
    wind_n_m_s: float = 0.0
    samples: int = 0
    accel_m_s2: float | None = None
    """A multirotor's WPNAV_ACCEL: routes are then timed as ArduCopter flies them (acceleration, corner slowdown:
    :mod:`tic3_mav.copter_timing`), not at constant speed; None: constant speed along each leg."""
    corner_radius_m: float = COPTER_CORNER_RADIUS_M

    def ground_speed_along_m_s(self, direction_rad: float, commanded_m_s: float) -> float:
        """Ground speed flying a leg of direction ``direction_rad`` at ``commanded_m_s`` (the heading is whatever
        crabs along it); a wind stronger than the airspeed across the leg gives a small positive floor."""
        air = self.factor * commanded_m_s
        dx, dy = math.cos(direction_rad), math.sin(direction_rad)
        along = self.wind_e_m_s * dx + self.wind_n_m_s * dy
        cross = -self.wind_e_m_s * dy + self.wind_n_m_s * dx
        if air <= abs(cross):
            return max(0.1 * air, 0.1)
        return max(along + math.sqrt(air * air - cross * cross), 0.1 * air, 0.1)


def fit_flight_model(t_s: NDArray[np.float64], x_m: NDArray[np.float64], y_m: NDArray[np.float64],
                     heading_rad: NDArray[np.float64], commanded_m_s: NDArray[np.float64], *,
                     prior_weight: float = 2.0, fit_wind: bool = True, min_dt_s: float = 0.5,
                     cruise_quantile: float | None = None) -> FlightModel:
    """Least-squares (factor, wind) from flown samples; ``commanded_m_s`` is the commanded speed at each sample.

    Ground velocities come from position differences over at least ``min_dt_s``; ``prior_weight`` is how many
    samples' worth of belief the prior (factor 1, no wind) carries. ``cruise_quantile`` (no wind): the factor is
    that quantile of the samples' speed ratios instead — a multirotor accelerating out of every corner flies below
    its commanded speed for part of each leg, which the corner model (``FlightModel.accel_m_s2``) already times.
    """
    t = np.asarray(t_s, float)
    if len(t) < 3:
        return FlightModel()
    keep = [0]
    for i in range(1, len(t)):
        if t[i] - t[keep[-1]] >= min_dt_s:
            keep.append(i)
    k = np.asarray(keep)
    if len(k) < 3:
        return FlightModel()
    dt = np.diff(t[k])
    vx = np.diff(np.asarray(x_m, float)[k]) / dt
    vy = np.diff(np.asarray(y_m, float)[k]) / dt
    h = np.asarray(heading_rad, float)[k]
    hm = np.arctan2(np.sin(h[:-1]) + np.sin(h[1:]), np.cos(h[:-1]) + np.cos(h[1:]))  # mid-interval heading
    vc = np.asarray(commanded_m_s, float)[k][:-1]
    dh = np.abs(np.remainder(h[1:] - h[:-1] + np.pi, 2 * np.pi) - np.pi)
    # sharp turns inside an interval blur its heading, and a vehicle barely moving over the ground (taking off,
    # climbing, hovering at a waypoint) says nothing about its cruise: both left out
    moving = (vc > 0.1) & (dh < 0.35) & (np.hypot(vx, vy) > 0.25 * vc)
    if moving.sum() < 2:
        return FlightModel()
    vx, vy, hm, vc = vx[moving], vy[moving], hm[moving], vc[moving]
    n = len(vx)
    if cruise_quantile is not None and not fit_wind:
        if n < CRUISE_MIN_SAMPLES:  # a take-off's first seconds are all acceleration: the prior until it cruises
            return FlightModel(1.0, 0.0, 0.0, n)
        ratio = (vx * np.cos(hm) + vy * np.sin(hm)) / vc
        q = float(np.quantile(ratio, min(max(cruise_quantile, 0.0), 1.0)))
        return FlightModel(q if math.isfinite(q) and q > 0.2 else 1.0, 0.0, 0.0, n)
    cols = 3 if fit_wind else 1
    a = np.zeros((2 * n + cols, cols))
    b = np.zeros(2 * n + cols)
    a[0:n, 0] = vc * np.cos(hm)
    a[n:2 * n, 0] = vc * np.sin(hm)
    b[0:n], b[n:2 * n] = vx, vy
    if fit_wind:
        a[0:n, 1] = 1.0
        a[n:2 * n, 2] = 1.0
    w = math.sqrt(prior_weight)
    scale = float(np.mean(vc))
    for j in range(cols):  # prior rows: factor 1, wind 0, each worth prior_weight samples
        a[2 * n + j, j] = w * (scale if j == 0 else 1.0)
    b[2 * n] = w * scale
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    f = float(sol[0]) if math.isfinite(sol[0]) and sol[0] > 0.2 else 1.0
    we, wn = (float(sol[1]), float(sol[2])) if fit_wind else (0.0, 0.0)
    return FlightModel(f, we, wn, n)


def flight_time_s(route_xy: Sequence[tuple[float, float]], commanded_m_s: float, model: FlightModel) -> float:
    """Time to fly the polyline ``route_xy`` at ``commanded_m_s`` under ``model``."""
    if model.accel_m_s2 is not None and len(route_xy) >= 2:
        v = model.factor * commanded_m_s
        return route_times_s(list(route_xy), v, v_start_m_s=v, accel_m_s2=model.accel_m_s2,
                             radius_m=model.corner_radius_m)[-1]
    total = 0.0
    for (ax, ay), (bx, by) in itertools.pairwise(route_xy):
        d = math.hypot(bx - ax, by - ay)
        if d > 1e-6:
            total += d / model.ground_speed_along_m_s(math.atan2(by - ay, bx - ax), commanded_m_s)
    return total


@dataclass(frozen=True)
class SpeedChoice:
    """The speed that brings a vehicle to its exit on time, within its band, and what remains of the error."""

    speed_m_s: float
    predicted_arrival_t_s: float
    predicted_error_s: float
    """Predicted arrival − exit time at ``speed_m_s`` (0 when the band allows an on-time arrival)."""
    saturated: bool


def choose_speed(route_xy: Sequence[tuple[float, float]], *, now_t_s: float, exit_t_s: float, model: FlightModel,
                 band_m_s: tuple[float, float], iterations: int = 40, wait_s: float = 0.0,
                 loiter_m: float = 0.0) -> SpeedChoice:
    """Bisection on the commanded speed (flight time falls as the speed rises) for arrival at ``exit_t_s``.

    ``wait_s``: the holds still ahead (seconds whatever the speed: a NAV_WAYPOINT's hold, NAV_LOITER_TIME);
    ``loiter_m``: the loiter laps still ahead (NAV_LOITER_TURNS), flown at the vehicle's air speed."""
    lo, hi = band_m_s
    t_left = exit_t_s - now_t_s - wait_s

    def flight_time(v: float) -> float:
        return flight_time_s(route_xy, v, model) + loiter_m / max(0.1, model.factor * v)

    slow, fast = flight_time(lo), flight_time(hi)
    if t_left <= fast:  # late even at the top of the band
        return SpeedChoice(hi, now_t_s + wait_s + fast, now_t_s + wait_s + fast - exit_t_s, True)
    if t_left >= slow:  # early even at the bottom
        return SpeedChoice(lo, now_t_s + wait_s + slow, now_t_s + wait_s + slow - exit_t_s, True)
    a, b = lo, hi
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        if flight_time(mid) > t_left:
            a = mid
        else:
            b = mid
    v = 0.5 * (a + b)
    arrival = now_t_s + wait_s + flight_time(v)
    return SpeedChoice(v, arrival, 0.0, False)


def predict_track(route_xy: Sequence[tuple[float, float]], holds_s: Sequence[float], *, now_t_s: float,
                  commanded_m_s: float, model: FlightModel, until_t_s: float, dt_s: float
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Where the vehicle will be every ``dt_s`` from ``now_t_s`` to ``until_t_s`` flying ``route_xy`` (its
    position first) at ``commanded_m_s`` under ``model``, holding ``holds_s[i]`` seconds at point i, then
    staying at the last point (at its exit: landed, hovering or circling there). Returns (t, x, y): at least two
    samples (``now_t_s`` and one ``dt_s`` later) even when ``until_t_s`` is not after ``now_t_s`` (a vehicle
    still flying after the last exit the caller looks to: a slow quad +500 s late)."""
    knots_t = [now_t_s]
    knots = [route_xy[0]]
    t = now_t_s
    copter = None
    if model.accel_m_s2 is not None and len(route_xy) >= 2:
        v = model.factor * commanded_m_s
        copter = route_times_s(list(route_xy), v, v_start_m_s=v, accel_m_s2=model.accel_m_s2,
                               radius_m=model.corner_radius_m,
                               stops=[i < len(holds_s) and holds_s[i] > 0 for i in range(len(route_xy))])
    for i in range(1, len(route_xy)):
        (ax, ay), (bx, by) = route_xy[i - 1], route_xy[i]
        d = math.hypot(bx - ax, by - ay)
        if copter is not None:
            t += copter[i] - copter[i - 1]
        elif d > 1e-6:
            t += d / model.ground_speed_along_m_s(math.atan2(by - ay, bx - ax), commanded_m_s)
        knots_t.append(t)
        knots.append((bx, by))
        h = holds_s[i] if i < len(holds_s) else 0.0
        if h > 0:
            t += h
            knots_t.append(t)
            knots.append((bx, by))
    times = np.arange(now_t_s, max(until_t_s, now_t_s + dt_s) + 0.5 * dt_s, dt_s)
    kt = np.asarray(knots_t)
    kx = np.asarray([k[0] for k in knots])
    ky = np.asarray([k[1] for k in knots])
    return times, np.interp(times, kt, kx), np.interp(times, kt, ky)


def separated_speed(wanted_m_s: float, current_m_s: float, band_m_s: tuple[float, float],
                    separation_m: Callable[[float], float], *, need_m: float, candidates: int = 13,
                    widest: bool = False) -> tuple[float, float]:
    """The speed to command instead of ``wanted_m_s`` (the schedule's) given the predicted separation from the
    other vehicles as a function of the commanded speed (``separation_m(speed)``, metres): the wanted speed when
    it keeps ``need_m`` (d_safe plus a margin); else the nearest of ``candidates`` speeds across the band that
    does (a conflict predicted ahead is fixed by a speed change when one can); else — no speed keeps it — the
    wanted speed when it keeps at least min(``need_m``, separation at the current speed) (a command never makes
    it worse than flying on), else the nearest candidate that does, else the current speed. ``widest`` (the final
    approach, where the schedule no longer counts): when no speed keeps ``need_m``, the speed (a candidate, the
    wanted or the current one) that keeps the vehicles farthest apart, the nearest to the wanted one of equals.
    Returns the speed and its predicted separation."""
    sep = separation_m(wanted_m_s)
    if sep >= need_m:
        return wanted_m_s, sep
    lo, hi = band_m_s
    cands = sorted(np.linspace(lo, hi, candidates).tolist(), key=lambda c: abs(c - wanted_m_s))
    scored = [(c, separation_m(c)) for c in cands]
    for c, cs in scored:
        if cs >= need_m:
            return c, cs
    if widest:
        allc = [*scored, (wanted_m_s, sep), (current_m_s, separation_m(current_m_s))]
        return max(allc, key=lambda cs: (cs[1], -abs(cs[0] - wanted_m_s)))
    floor = min(need_m, separation_m(current_m_s))
    if sep >= floor:
        return wanted_m_s, sep
    for c, cs in scored:
        if cs >= floor:
            return c, cs
    return current_m_s, separation_m(current_m_s)


#: The prediction-error margin grows with the look-ahead up to this horizon (s): a conflict farther ahead is looked
#: at again at every look before it comes (the speed can still be changed, the route re-planned).
ERROR_HORIZON_S = 300.0


def error_rate_m_s(errors: Sequence[tuple[float, float]], *, prior_m_s: float, min_horizon_s: float = 10.0,
                   min_samples: int = 3) -> float:
    """How fast a vehicle's predicted position drifts from where it really is: the largest error / look-ahead
    (m/s) over ``errors`` — (look-ahead s, error m) of its past predictions checked against its live position —
    with at least ``min_horizon_s`` of look-ahead; ``prior_m_s`` until ``min_samples`` are known."""
    rates = [e / h for h, e in errors if h >= min_horizon_s and math.isfinite(e)]
    if len(rates) < min_samples:
        return max(prior_m_s, max(rates, default=0.0))
    return max(rates)


def margined_separation_m(t_s: NDArray[np.float64], distance_m: NDArray[np.float64], *, now_t_s: float,
                          rate_m_s: float, horizon_s: float = ERROR_HORIZON_S) -> tuple[float, int]:
    """The smallest predicted distance less the prediction error expected at each time (``rate_m_s`` × the
    look-ahead, the look-ahead at most ``horizon_s``): (metres, index of that sample)."""
    if len(distance_m) == 0:
        return math.inf, 0
    ahead = np.clip(np.asarray(t_s, float)[: len(distance_m)] - now_t_s, 0.0, horizon_s)
    eff = np.asarray(distance_m, float) - rate_m_s * ahead
    k = int(np.argmin(eff))
    return float(eff[k]), k
