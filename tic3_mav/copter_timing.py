"""How long a multirotor autopilot takes to fly a waypoint route: acceleration limits and corner slowdown.

ArduCopter (4.x, ``AC_WPNav`` with ``SCurve``) does not fly a waypoint mission at constant speed. Each leg is a
jerk-limited S-curve from rest to rest at ``WPNAV_ACCEL`` (default 250 cm/s²); at a corner the next leg starts
while the current one decelerates ("fast waypoint": ``SCurve::advance_target_along_track``), but only once the
blended turn's mid point is within ``WPNAV_RADIUS`` (default 200 cm) of the waypoint. A waypoint with a delay
(param1 > 0), a landing, a loiter or the mission's end is flown to a stop. Take-off climbs at ``WPNAV_SPEED_UP``
(250 cm/s). Source: ArduPilot ``libraries/AC_WPNav/AC_WPNav.cpp`` (defaults) and ``libraries/AP_Math/SCurve.cpp``.

The model here keeps the constant acceleration of that blend and leaves out its jerk limit (so it errs fast, not
slow): decelerating at ``a`` on one leg while accelerating at ``a`` on the next, the mid point of the blend is
``2 d sin(θ/2)`` from the waypoint when each leg has ``d = a τ²/8`` left/done (θ the deflection, τ the blend's
duration), so the blend starts at ``v_b = sqrt(4 a r / sin(θ/2))`` (at most the cruise speed) and the slowest
point of the corner is ``v_b cos(θ/2)``: a 90° corner at the defaults is taken at 3.8 m/s, a reversal from rest.
Between corners the speed follows a trapezoid (accelerate at ``a``, cruise, brake at ``a``).

Pure functions; metres, seconds, radians. The mock autopilot (``sim.vehicle``) flies with the same law, and the
ground side (``tic3 plan``'s flown-timing check, schedule keeping) predicts with it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

#: ArduCopter ``WPNAV_ACCEL`` default (AC_WPNav.h ``WPNAV_ACCELERATION`` 250 cm/s²).
COPTER_ACCEL_M_S2 = 2.5
#: ArduCopter ``WPNAV_RADIUS`` default (AC_WPNav.cpp ``WPNAV_WP_RADIUS_CM`` 200 cm): the corner blend's reach.
COPTER_CORNER_RADIUS_M = 2.0
#: ArduCopter ``WPNAV_SPEED_UP`` default (AC_WPNav.cpp ``WPNAV_WP_SPEED_UP_CMS`` 250 cm/s): take-off climb rate.
COPTER_CLIMB_RATE_M_S = 2.5
#: ArduCopter ``WPNAV_SPEED_DN`` default (AC_WPNav.cpp ``WPNAV_WP_SPEED_DOWN_CMS`` 150 cm/s): descent rate.
COPTER_DESCENT_RATE_M_S = 1.5


def deflection_rad(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    """The turn at ``b`` from leg a→b to leg b→c (0 straight on, π a reversal); 0 for a degenerate leg."""
    ux, uy = b[0] - a[0], b[1] - a[1]
    vx, vy = c[0] - b[0], c[1] - b[1]
    lu, lv = math.hypot(ux, uy), math.hypot(vx, vy)
    if lu < 1e-6 or lv < 1e-6:
        return 0.0
    cos = (ux * vx + uy * vy) / (lu * lv)
    return math.acos(max(-1.0, min(1.0, cos)))


def corner_speed_m_s(deflection: float, speed_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2,
                     radius_m: float = COPTER_CORNER_RADIUS_M) -> float:
    """The slowest speed through a corner of ``deflection`` radians flown at cruise ``speed_m_s``."""
    half = 0.5 * min(max(deflection, 0.0), math.pi)
    s = math.sin(half)
    if s < 1e-9:
        return speed_m_s
    v_blend = min(speed_m_s, math.sqrt(4.0 * accel_m_s2 * max(radius_m, 0.0) / s))
    return max(v_blend * math.cos(half), 0.0)


def leg_time_s(length_m: float, v_in_m_s: float, v_out_m_s: float, v_max_m_s: float, *,
               accel_m_s2: float = COPTER_ACCEL_M_S2) -> float:
    """Time to fly a straight leg entered at ``v_in`` and left at ``v_out`` (trapezoid, at most ``v_max``)."""
    d = max(length_m, 0.0)
    a = max(accel_m_s2, 1e-6)
    v0, v1 = min(v_in_m_s, v_max_m_s), min(v_out_m_s, v_max_m_s)
    # a leg too short to reach the exit speed: the speed changes all along it
    if abs(v1 * v1 - v0 * v0) >= 2 * a * d:
        v_end = math.sqrt(max(v0 * v0 + math.copysign(2 * a * d, v1 - v0), 0.0))
        return 2 * d / max(v0 + v_end, 1e-6)
    peak = min(v_max_m_s, math.sqrt(a * d + 0.5 * (v0 * v0 + v1 * v1)))
    d_acc = (peak * peak - v0 * v0) / (2 * a)
    d_dec = (peak * peak - v1 * v1) / (2 * a)
    cruise = max(d - d_acc - d_dec, 0.0)
    return (peak - v0) / a + (peak - v1) / a + cruise / max(peak, 1e-6)


def route_times_s(points: Sequence[tuple[float, float]], speed_m_s: float, *,
                  stops: Sequence[bool] | None = None, v_start_m_s: float = 0.0, stop_at_end: bool = True,
                  accel_m_s2: float = COPTER_ACCEL_M_S2, radius_m: float = COPTER_CORNER_RADIUS_M) -> list[float]:
    """Seconds from the first point to each point of a waypoint route (holds not included): the leg times with
    the corner speeds of :func:`corner_speed_m_s`; ``stops[i]`` true where the vehicle stops (a delay)."""
    n = len(points)
    if n == 0:
        return []
    v_at = [speed_m_s] * n
    v_at[0] = v_start_m_s
    for i in range(1, n - 1):
        if stops is not None and stops[i]:
            v_at[i] = 0.0
        else:
            v_at[i] = corner_speed_m_s(deflection_rad(points[i - 1], points[i], points[i + 1]), speed_m_s,
                                       accel_m_s2=accel_m_s2, radius_m=radius_m)
    if n > 1:
        v_at[-1] = 0.0 if stop_at_end else speed_m_s
    legs = [math.dist(a, b) for a, b in itertools.pairwise(points)]
    for i in range(n - 2, -1, -1):  # brake in time for every corner ...
        v_at[i] = min(v_at[i], braking_speed_m_s(legs[i], v_at[i + 1], accel_m_s2=accel_m_s2))
    for i in range(n - 1):  # ... and accelerate no faster than the limit
        v_at[i + 1] = min(v_at[i + 1], braking_speed_m_s(legs[i], v_at[i], accel_m_s2=accel_m_s2))
    out = [0.0]
    for i, d in enumerate(legs):
        out.append(out[-1] + leg_time_s(d, v_at[i], v_at[i + 1], speed_m_s, accel_m_s2=accel_m_s2))
    return out


def braking_speed_m_s(distance_m: float, v_end_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2) -> float:
    """The highest speed from which the vehicle still slows to ``v_end`` within ``distance_m``."""
    return math.sqrt(v_end_m_s * v_end_m_s + 2.0 * accel_m_s2 * max(distance_m, 0.0))
