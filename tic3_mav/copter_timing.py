"""How long a multirotor autopilot takes to fly a waypoint route: acceleration limits and corner slowdown.

ArduCopter (4.x, ``AC_WPNav`` with ``SCurve``) does not fly a waypoint mission at constant speed. Each leg is a
jerk-limited S-curve from rest to rest at ``WPNAV_ACCEL`` (default 250 cm/s²); at a corner the next leg starts
while the current one decelerates ("fast waypoint": ``SCurve::advance_target_along_track``), but only once the
blended turn's mid point is within ``WPNAV_RADIUS`` (default 200 cm) of the waypoint. A waypoint with a delay
(param1 > 0), a landing, a loiter or the mission's end is flown to a stop. Take-off climbs at ``WPNAV_SPEED_UP``
(250 cm/s). Source: ArduPilot ``libraries/AC_WPNav/AC_WPNav.cpp`` (defaults) and ``libraries/AP_Math/SCurve.cpp``.

Speed changes are jerk-limited (``WPNAV_JERK``, default 1 m/s³; ``AC_WPNav::calc_scurve_jerk_and_snap`` takes
the smaller of it and the attitude controller's rate limits, unset by default): a change of Δv takes
``Δv/a + a/j`` (``2 sqrt(Δv/j)`` when Δv < a²/j), at its mean speed, with zero acceleration at both ends. (The
raised-cosine snap ramps of ``SCurve::calculate_path``, 0.15 s at ATC_INPUT_TC 0.15, are left out.) The corner
blend: the next leg starts while the current one still brakes to rest at the waypoint, once the blend's mid point
(τ before the current leg's end, τ into the next) is within ``WPNAV_RADIUS``: ``2 d(τ) sin(θ/2) < r`` with
``d(τ) = j τ³/6`` the distance an S-curve brakes in its last τ (while τ < a/j), and the summed velocity
``2 v(τ) cos(θ/2)`` under the cruise speed, ``v(τ) = j τ²/2`` (``SCurve::advance_target_along_track``). The slowest
point of the corner is that summed speed: a 90° corner at the defaults is taken at 2.94 m/s (ArduCopter 4.5.6
SITL: 2.9 m/s, docs/sitl.md; the constant-acceleration blend of before gave 3.8), a reversal from rest. Between
corners the speed follows the jerk-limited trapezoid (accelerate, cruise, brake), up to the leg's top speed: ArduCopter
plans each leg as an S-curve from rest to rest over its length (``SCurve::add_segments``), so a leg too short for the
cruise speed peaks at what an S-curve from rest reaches in half its length (:func:`leg_peak_m_s`), and the corner
blend works on those peaks. On small_field quad1's 156-item mission this predicts ArduCopter 4.5.6 SITL within 1 %
(1,524 s predicted, 1,509-1,513 s flown; 1,230 s before the jerk limit and the leg peaks).

Pure functions; metres, seconds, radians. The mock autopilot (``sim.vehicle``) flies with the same law, and the
ground side (``tic3 plan``'s flown-timing check, schedule keeping) predicts with it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

#: ArduCopter ``WPNAV_ACCEL`` default (AC_WPNav.h ``WPNAV_ACCELERATION`` 250 cm/s²).
COPTER_ACCEL_M_S2 = 2.5
#: ArduCopter ``WPNAV_JERK`` default (AC_WPNav.cpp ``AP_GROUPINFO("JERK", ..., 1.0f)``, m/s³): the S-curve's jerk.
COPTER_JERK_M_S3 = 1.0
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


def change_time_s(dv_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2, jerk_m_s3: float = COPTER_JERK_M_S3
                  ) -> float:
    """Seconds a jerk-limited speed change of ``|dv|`` takes from zero acceleration to zero acceleration."""
    d = abs(dv_m_s)
    a, j = max(accel_m_s2, 1e-6), max(jerk_m_s3, 1e-6)
    if d >= a * a / j:
        return d / a + a / j
    return 2.0 * math.sqrt(d / j)


def change_distance_m(v0_m_s: float, v1_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2,
                      jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """Metres a jerk-limited speed change from ``v0`` to ``v1`` covers: its mean speed times its time (the profile
    is point-symmetric about its middle)."""
    return 0.5 * (v0_m_s + v1_m_s) * change_time_s(v1_m_s - v0_m_s, accel_m_s2=accel_m_s2, jerk_m_s3=jerk_m_s3)


def change_speed_at_m_s(t_s: float, v0_m_s: float, v1_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2,
                        jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """The speed ``t_s`` seconds into a jerk-limited speed change from ``v0`` to ``v1`` (``v1`` after its end)."""
    a, j = max(accel_m_s2, 1e-6), max(jerk_m_s3, 1e-6)
    T = change_time_s(v1_m_s - v0_m_s, accel_m_s2=a, jerk_m_s3=j)
    sgn = 1.0 if v1_m_s >= v0_m_s else -1.0
    t = min(max(t_s, 0.0), T)
    ramp = min(a / j, 0.5 * T)  # the jerk ramps' length (the whole half of a small change)
    if t <= ramp:
        return v0_m_s + sgn * 0.5 * j * t * t
    if t >= T - ramp:
        return v1_m_s - sgn * 0.5 * j * (T - t) ** 2
    return v0_m_s + sgn * (0.5 * j * ramp * ramp + a * (t - ramp))


def _brake_profile(tau_s: float, accel_m_s2: float, jerk_m_s3: float) -> tuple[float, float]:
    """(distance m, speed m/s) an S-curve braking to rest has left ``tau_s`` before its end (from a cruise it
    reached, so its full acceleration)."""
    a, j = accel_m_s2, jerk_m_s3
    r = a / j
    if tau_s <= r:
        return j * tau_s**3 / 6.0, 0.5 * j * tau_s * tau_s
    u = tau_s - r
    return j * r**3 / 6.0 + 0.5 * j * r * r * u + 0.5 * a * u * u, 0.5 * j * r * r + a * u


def corner_speed_m_s(deflection: float, speed_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2,
                     radius_m: float = COPTER_CORNER_RADIUS_M, jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """The slowest speed through a corner of ``deflection`` radians flown at cruise ``speed_m_s``: the blend's
    summed speed 2·v(τ)·cos(θ/2) at the largest τ whose mid point is within ``radius_m`` (module docstring)."""
    half = 0.5 * min(max(deflection, 0.0), math.pi)
    s, c = math.sin(half), math.cos(half)
    if s < 1e-9:
        return speed_m_s
    a, j = max(accel_m_s2, 1e-6), max(jerk_m_s3, 1e-6)
    r = a / j  # the jerk ramp
    d_r, v_r = j * r**3 / 6.0, 0.5 * j * r * r  # distance and speed left at the ramp's start
    # the largest τ whose mid point is within the radius: d(τ) = radius / (2 sin(θ/2)) ...
    d = max(radius_m, 0.0) / (2.0 * s)
    # (beyond the ramp: d_r + v_r u + a u²/2 = d)
    tau_pos = ((6.0 * d / j) ** (1.0 / 3.0) if d <= d_r
               else r + (-v_r + math.sqrt(v_r * v_r + 2.0 * a * (d - d_r))) / a)
    # ... and whose summed speed 2 v(τ) cos(θ/2) stays under the cruise speed
    v = speed_m_s / (2.0 * c) if c > 1e-9 else math.inf
    tau_vel = math.sqrt(2.0 * v / j) if v <= v_r else r + (v - v_r) / a
    # a blend longer than half the braking would start before the braking does
    tau = min(tau_pos, tau_vel, 0.5 * change_time_s(speed_m_s, accel_m_s2=a, jerk_m_s3=j))
    return min(max(2.0 * _brake_profile(tau, a, j)[1] * c, 0.0), speed_m_s)


def leg_profile(length_m: float, v_in_m_s: float, v_out_m_s: float, v_max_m_s: float, *,
                accel_m_s2: float = COPTER_ACCEL_M_S2, jerk_m_s3: float = COPTER_JERK_M_S3
                ) -> tuple[float, float, float, float]:
    """How a straight leg entered at ``v_in`` and left at ``v_out`` is flown: (peak speed, seconds speeding up to
    it, seconds at it, seconds slowing to ``v_out``). A leg too short for the change ends at the speed it reaches
    (no slowing phase), as :func:`braking_speed_m_s` keeps routes from asking for it."""
    d = max(length_m, 0.0)
    kw = {"accel_m_s2": accel_m_s2, "jerk_m_s3": jerk_m_s3}
    v0, v1 = min(v_in_m_s, v_max_m_s), min(v_out_m_s, v_max_m_s)
    if change_distance_m(v0, v1, **kw) >= d:
        if v1 >= v0:  # the speed the leg's length allows towards v1
            dv = _change_for_distance(d, v0, accel_m_s2, jerk_m_s3)
            return v0 + dv, change_time_s(dv, **kw), 0.0, 0.0
        lo, hi = v1, v0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if change_distance_m(v0, mid, **kw) <= d else (mid, hi)
        return v0, 0.0, 0.0, change_time_s(v0 - hi, **kw)
    top = max(v_max_m_s, max(v0, v1))
    if change_distance_m(v0, top, **kw) + change_distance_m(top, v1, **kw) <= d:
        lo = hi = top
    else:
        lo, hi = max(v0, v1), top
    for _ in range(40 if hi > lo else 0):
        mid = 0.5 * (lo + hi)
        if change_distance_m(v0, mid, **kw) + change_distance_m(mid, v1, **kw) <= d:
            lo = mid
        else:
            hi = mid
    peak = lo
    cruise = d - change_distance_m(v0, peak, **kw) - change_distance_m(peak, v1, **kw)
    return peak, change_time_s(peak - v0, **kw), max(cruise, 0.0) / max(peak, 1e-6), change_time_s(peak - v1, **kw)


def leg_time_s(length_m: float, v_in_m_s: float, v_out_m_s: float, v_max_m_s: float, *,
               accel_m_s2: float = COPTER_ACCEL_M_S2, jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """Time to fly a straight leg entered at ``v_in`` and left at ``v_out`` (jerk-limited trapezoid, at most
    ``v_max``)."""
    _, t_up, t_cruise, t_down = leg_profile(length_m, v_in_m_s, v_out_m_s, v_max_m_s, accel_m_s2=accel_m_s2,
                                            jerk_m_s3=jerk_m_s3)
    return t_up + t_cruise + t_down


def leg_speed_at_m_s(t_s: float, profile: tuple[float, float, float, float], v_in_m_s: float, v_out_m_s: float, *,
                     accel_m_s2: float = COPTER_ACCEL_M_S2, jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """The speed ``t_s`` seconds into a leg flown as ``profile`` (:func:`leg_profile`)."""
    peak, t_up, t_cruise, t_down = profile
    kw = {"accel_m_s2": accel_m_s2, "jerk_m_s3": jerk_m_s3}
    if t_s < t_up:
        return change_speed_at_m_s(t_s, v_in_m_s, peak, **kw)
    if t_s < t_up + t_cruise or t_down <= 0:
        return peak
    return change_speed_at_m_s(t_s - t_up - t_cruise, peak, v_out_m_s, **kw)


def route_times_s(points: Sequence[tuple[float, float]], speed_m_s: float, *,
                  stops: Sequence[bool] | None = None, v_start_m_s: float = 0.0, stop_at_end: bool = True,
                  accel_m_s2: float = COPTER_ACCEL_M_S2, radius_m: float = COPTER_CORNER_RADIUS_M,
                  jerk_m_s3: float = COPTER_JERK_M_S3) -> list[float]:
    """Seconds from the first point to each point of a waypoint route (holds not included): the leg times with
    the corner speeds of :func:`corner_speed_m_s`; ``stops[i]`` true where the vehicle stops (a delay)."""
    n = len(points)
    if n == 0:
        return []
    kw = {"accel_m_s2": accel_m_s2, "jerk_m_s3": jerk_m_s3}
    legs = [math.dist(a, b) for a, b in itertools.pairwise(points)]
    top = [leg_peak_m_s(d, speed_m_s, **kw) for d in legs]
    v_at = [speed_m_s] * n
    v_at[0] = v_start_m_s
    for i in range(1, n - 1):
        if stops is not None and stops[i]:
            v_at[i] = 0.0
        else:
            v_at[i] = corner_speed_m_s(deflection_rad(points[i - 1], points[i], points[i + 1]),
                                       min(top[i - 1], top[i]), radius_m=radius_m, **kw)
    if n > 1:
        v_at[-1] = 0.0 if stop_at_end else speed_m_s
    for i in range(n - 2, -1, -1):  # brake in time for every corner ...
        v_at[i] = min(v_at[i], braking_speed_m_s(legs[i], v_at[i + 1], **kw))
    for i in range(n - 1):  # ... and accelerate no faster than the limit
        v_at[i + 1] = min(v_at[i + 1], braking_speed_m_s(legs[i], v_at[i], **kw))
    out = [0.0]
    for i, d in enumerate(legs):
        out.append(out[-1] + leg_time_s(d, v_at[i], v_at[i + 1], max(top[i], v_at[i], v_at[i + 1]), **kw))
    return out


def leg_peak_m_s(length_m: float, speed_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2,
                 jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """The top speed of a leg: ArduCopter plans every leg as an S-curve from rest to rest (``SCurve::add_segments``:
    the speed-up within half the leg), so a short leg peaks below the cruise speed whatever speed the corner
    before it leaves it with."""
    return min(speed_m_s, braking_speed_m_s(0.5 * max(length_m, 0.0), 0.0, accel_m_s2=accel_m_s2,
                                            jerk_m_s3=jerk_m_s3))


def _change_for_distance(distance_m: float, v_low_m_s: float, accel_m_s2: float, jerk_m_s3: float) -> float:
    """The speed change Δ ≥ 0 whose jerk-limited change between ``v_low`` and ``v_low + Δ`` covers ``distance_m``:
    (v_low + Δ/2)·T(Δ) = d, a cubic in sqrt(Δ) while Δ < a²/j (T = 2 sqrt(Δ/j)), a quadratic above (T = Δ/a + a/j)."""
    d, v = max(distance_m, 0.0), max(v_low_m_s, 0.0)
    a, j = max(accel_m_s2, 1e-6), max(jerk_m_s3, 1e-6)
    if d <= 0:
        return 0.0
    full = a * a / j
    if (v + 0.5 * full) * change_time_s(full, accel_m_s2=a, jerk_m_s3=j) >= d:
        # x = sqrt(Δ): (2v + x²)·x / sqrt(j) = d  ->  x³ + 2v x - d sqrt(j) = 0 (one real root, Cardano)
        q = d * math.sqrt(j)
        pp = 2.0 * v
        r = math.sqrt(0.25 * q * q + pp**3 / 27.0)
        x = math.cbrt(0.5 * q + r) + math.cbrt(0.5 * q - r)
        return max(x, 0.0) ** 2
    # (v + Δ/2)(Δ/a + a/j) = d  ->  Δ²/(2a) + Δ (v/a + a/(2j)) + v a/j - d = 0
    qa, qb, qc = 0.5 / a, v / a + 0.5 * a / j, v * a / j - d
    return max((-qb + math.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa), 0.0)


def braking_speed_m_s(distance_m: float, v_end_m_s: float, *, accel_m_s2: float = COPTER_ACCEL_M_S2,
                      jerk_m_s3: float = COPTER_JERK_M_S3) -> float:
    """The highest speed from which the vehicle still slows to ``v_end`` within ``distance_m`` (a jerk-limited
    change, :func:`change_distance_m`)."""
    return v_end_m_s + _change_for_distance(distance_m, v_end_m_s, accel_m_s2, jerk_m_s3)
