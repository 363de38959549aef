"""Tests of the TIC³ motion primitives: K(ρ), transitions, Theorem-1 integration against fine integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from tic3_mav.plan.primitives import (
    Segment,
    advance,
    concatenate,
    curvature_levels,
    integrate,
    primitive_set,
    quadrature_error_bound_m,
    sample_segments,
    sequence_segments,
)
from tic3_mav.problem import Pose


def _simpson(f, t):
    h = t[1] - t[0]
    return h / 3.0 * (f[0] + f[-1] + 4.0 * f[1:-1:2].sum() + 2.0 * f[2:-1:2].sum())


def _fine(pose, v, segments, n_per_s=200):
    """Reference integration of eqs. 9-11: composite Simpson rule on a very fine grid with exact θ(t).

    (The trapezoid rule used before erred by up to ~1e-7 m on short, sharply changing transitions, more
    than the error estimate below allowed for it: the reference, not the integrator, was off.)"""
    x, y, th = pose
    for seg in segments:
        n = max(2000, int(seg.duration_s * n_per_s))
        n += n % 2  # Simpson needs an even number of intervals
        t = np.linspace(0.0, seg.duration_s, n + 1)
        a = 0.0 if seg.duration_s == 0 else (seg.kappa_end_1_m - seg.kappa_start_1_m) / seg.duration_s
        thet = th + v * (seg.kappa_start_1_m * t + 0.5 * a * t * t)
        x += v * _simpson(np.cos(thet), t)
        y += v * _simpson(np.sin(thet), t)
        th = float(thet[-1])
    return x, y, th


def test_curvature_levels_are_the_papers_set():
    k = curvature_levels(2500.0, 2)
    assert np.allclose(k, [-1 / 2500, -1 / 5000, 0.0, 1 / 5000, 1 / 2500])
    assert np.max(np.abs(curvature_levels(300.0, 5))) == pytest.approx(1 / 300)
    assert len(curvature_levels(1.0, 3)) == 7
    with pytest.raises(ValueError):
        curvature_levels(100.0, 0)


def test_constant_curvature_closed_form():
    # a full circle returns to the start; a half circle of radius R ends 2R to the side
    x, y, th = integrate((0.0, 0.0, 0.0), 10.0, [Segment(2 * math.pi * 100 / 10.0, 1 / 100)])
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert th == pytest.approx(2 * math.pi)
    x, y, th = integrate((0.0, 0.0, 0.0), 10.0, [Segment(math.pi * 100 / 10.0, -1 / 100)])
    assert (x, y) == pytest.approx((0.0, -200.0), abs=1e-9)
    x, y, _ = integrate((5.0, 6.0, math.pi / 2), 3.0, [Segment(10.0, 0.0)])
    assert (x, y) == pytest.approx((5.0, 36.0), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    k0=st.floats(-1 / 300, 1 / 300),
    k1=st.floats(-1 / 300, 1 / 300),
    dur=st.floats(0.5, 400.0),
    v=st.floats(5.0, 120.0),
    th0=st.floats(-math.pi, math.pi),
)
@example(k0=0.001953125, k1=-0.0024218681978651654, dur=5.0, v=7.0, th0=0.0)  # beat the trapezoid reference
def test_theorem1_integration_matches_fine_integration(k0, k1, dur, v, th0):
    seg = Segment(dur, k0, k1)
    x, y, th = integrate((100.0, -50.0, th0), v, [seg])
    xr, yr, thr = _fine((100.0, -50.0, th0), v, [seg])
    # the trapezoid reference itself errs by ~ v T (dt·vκ)²/12; allow that plus the stated quadrature bound
    dt = dur / max(2000, int(dur * 200))
    ref_err = v * dur * (dt * v * max(abs(k0), abs(k1)) + dt * v * abs(k1 - k0) / dur) ** 2 / 6 + 1e-9
    tol = quadrature_error_bound_m(v, dur) + ref_err + 1e-9 * v * dur
    assert abs(x - xr) <= tol and abs(y - yr) <= tol
    assert th == pytest.approx(thr, abs=1e-12)


def test_quadrature_bound_is_tight_enough_to_matter():
    # 1.6e-9 of the arc length: 100 km of transitions err by well under a millimetre
    assert quadrature_error_bound_m(100.0, 1000.0) < 1e-3


def test_transition_is_continuous_in_curvature_and_pose():
    prims = primitive_set(turn_radius_m=500.0, speed_m_s=20.0, m=2, hold_s=60.0, transition_s=20.0)
    segs = sequence_segments(prims, 2, [3, 4, 4, 3, 2, 1])
    tr = sample_segments("v", Pose(0.0, 0.0, 0.3, 0.0), 20.0, segs, max_turn_rad=0.02)
    # κ(t) is continuous: consecutive samples differ by at most the ramp slope x spacing
    dk = np.abs(np.diff(tr.curvature_1_m))
    dt = np.diff(tr.t_s)
    slope = (prims.levels_1_m[1] - prims.levels_1_m[0]) / prims.transition_s
    assert np.all(dk <= slope * dt + 1e-12)
    # the heading is the integral of v κ (checked numerically along the samples)
    dth = np.diff(tr.heading_rad)
    mid_k = 0.5 * (tr.curvature_1_m[1:] + tr.curvature_1_m[:-1])
    assert np.allclose(dth, 20.0 * mid_k * dt, atol=1e-9)
    # speed is constant: chord lengths never exceed v·dt and are close to it
    chords = np.hypot(np.diff(tr.x_m), np.diff(tr.y_m))
    assert np.all(chords <= 20.0 * dt + 1e-9)
    assert np.all(chords >= 20.0 * dt * (1 - 1e-3))
    # the end pose equals the pose integrated piece by piece
    x, y, th = integrate((0.0, 0.0, 0.3), 20.0, segs)
    assert (tr.x_m[-1], tr.y_m[-1], tr.heading_rad[-1]) == pytest.approx((x, y, th), abs=1e-9)
    assert np.max(np.abs(tr.curvature_1_m)) <= 1 / 500 + 1e-15


def test_only_adjacent_levels():
    prims = primitive_set(turn_radius_m=500.0, speed_m_s=20.0, m=2, hold_s=60.0, transition_s=20.0)
    with pytest.raises(ValueError):
        prims.step_segments(0, 2)


def test_planning_radius_never_tighter_than_vehicle():
    prims = primitive_set(turn_radius_m=500.0, speed_m_s=20.0, m=2, hold_s=60.0, transition_s=20.0,
                          planning_radius_m=100.0)
    assert np.max(np.abs(prims.levels_1_m)) == pytest.approx(1 / 500)


def test_vectorised_step_matches_scalar_integration():
    prims = primitive_set(turn_radius_m=800.0, speed_m_s=30.0, m=2, hold_s=50.0, transition_s=15.0)
    rng = np.random.default_rng(1)
    n = 20
    x = rng.uniform(-1e3, 1e3, n)
    y = rng.uniform(-1e3, 1e3, n)
    th = rng.uniform(-3, 3, n)
    lf = rng.integers(1, 4, n)
    lt = lf + rng.integers(-1, 2, n)
    tau = np.tile(np.linspace(0, prims.step_s, 7), (n, 1))
    xs, ys, ths = prims.advance_step(x, y, th, lf, lt, tau)
    for i in range(n):
        for j, t in enumerate(tau[i]):
            segs = prims.step_segments(int(lf[i]), int(lt[i]))
            rem = t
            pose = (x[i], y[i], th[i])
            for s in segs:
                d = min(rem, s.duration_s)
                pose = tuple(float(a) for a in advance(*pose, 30.0, s, d))
                rem -= d
            assert (xs[i, j], ys[i, j], ths[i, j]) == pytest.approx(pose, abs=1e-7)


def test_concatenate_checks_continuity():
    a = sample_segments("v", Pose(0, 0, 0, 0), 10.0, [Segment(10.0, 0.0)])
    b = sample_segments("v", Pose(100, 0, 0, 10.0), 10.0, [Segment(10.0, 0.01)])
    c = concatenate([a, b])
    assert c.start_t_s == 0 and c.end_t_s == pytest.approx(20.0)
    assert np.all(np.diff(c.t_s) > 0)
    with pytest.raises(ValueError):
        concatenate([a, sample_segments("v", Pose(50, 0, 0, 10.0), 10.0, [Segment(10.0, 0.0)])])
