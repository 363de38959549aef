"""Motion primitives of the TIC³ planner: discretised curvature (eqs. 21-22) and exact pose integration (Theorem 1).

A constant-speed Dubins vehicle is fully described by its initial pose and its curvature function κ(t)
(Theorem 1, eqs. 8-11): θ(t) = θ0 + v∫κ, x(t) = x0 + v∫cos θ, y(t) = y0 + v∫sin θ. Curvature is in 1/m,
signed (positive = turning left, counter-clockwise), so dθ/dt = v·κ.

A path here is a list of :class:`Segment` values, each a time interval over which κ is linear in time
(constant when ``kappa_start == kappa_end``). Constant-curvature segments (lines and arcs) are integrated in
closed form; linear-curvature segments (the δ2 transitions between adjacent levels, clothoid arcs) with
composite Gauss-Legendre quadrature whose error bound is stated in :func:`quadrature_error_bound_m`.

Frame: local metres (x east, y north), heading radians counter-clockwise from east, time in seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tic3_mav.problem import Pose
from tic3_mav.trajectory import Trajectory

#: Gauss-Legendre order used for the linear-curvature segments.
GL_ORDER = 8
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GL_ORDER)
#: The largest heading rate x sub-interval length the quadrature allows (radians); see quadrature_error_bound_m.
_MAX_TURN_PER_PIECE_RAD = 1.0


def curvature_levels(turn_radius_m: float, m: int) -> NDArray[np.float64]:
    """K(ρ) = { i/(mρ) : i = -m..m } (eq. 22), in 1/m, ascending; index ``m`` is the straight line."""
    if m < 1:
        raise ValueError(f"curvature_levels: m must be >= 1, got {m}")
    if turn_radius_m <= 0:
        raise ValueError(f"curvature_levels: turn radius must be positive, got {turn_radius_m}")
    return np.arange(-m, m + 1, dtype=float) / (m * turn_radius_m)


@dataclass(frozen=True)
class Segment:
    """A time interval of ``duration_s`` over which curvature goes linearly from ``kappa_start`` to ``kappa_end``.

    Curvatures in 1/m (signed, positive = left). Constant curvature (a line or a circular arc) when equal.
    """

    duration_s: float
    kappa_start_1_m: float
    kappa_end_1_m: float = float("nan")

    def __post_init__(self) -> None:
        if math.isnan(self.kappa_end_1_m):
            object.__setattr__(self, "kappa_end_1_m", self.kappa_start_1_m)
        if not self.duration_s >= 0:
            raise ValueError(f"segment duration must be >= 0, got {self.duration_s}")

    @property
    def is_constant(self) -> bool:
        return self.kappa_start_1_m == self.kappa_end_1_m

    @property
    def max_abs_curvature_1_m(self) -> float:
        return max(abs(self.kappa_start_1_m), abs(self.kappa_end_1_m))

    def curvature_at(self, tau_s: ArrayLike) -> NDArray[np.float64]:
        """κ at times ``tau_s`` (seconds from the segment start)."""
        tau = np.asarray(tau_s, dtype=float)
        if self.duration_s <= 0 or self.is_constant:
            return np.full_like(tau, self.kappa_start_1_m)
        return self.kappa_start_1_m + (self.kappa_end_1_m - self.kappa_start_1_m) * tau / self.duration_s


def quadrature_error_bound_m(speed_m_s: float, duration_s: float) -> float:
    """Bound on the position error (each of x, y, metres) of :func:`advance` over a linear-curvature segment.

    The integrand f(s) = cos θ(s) (or sin θ(s)) with θ quadratic in s is entire. On every quadrature piece
    of length h the integrator keeps v·|κ|max·h ≤ 1 and h ≤ the segment duration, so on a circle of radius
    R = h around any point of the piece |Im θ| ≤ v|κ|R + ½v|κ'|R² ≤ 1.5, hence (Cauchy)
    |f^(2n)| ≤ (2n)! e^1.5 / h^(2n). The Gauss-Legendre remainder h^(2n+1) (n!)^4 / ((2n+1) ((2n)!)^3) · |f^(2n)|
    then gives, after multiplying by v and summing over the pieces,
    |error| ≤ v · T · e^1.5 · (n!)^4 / ((2n+1) ((2n)!)^2)   (n = GL_ORDER = 8: 1.6e-9 · arc length).
    """
    n = GL_ORDER
    c_n = math.factorial(n) ** 4 / ((2 * n + 1) * math.factorial(2 * n) ** 2)
    return speed_m_s * duration_s * math.exp(1.5) * c_n


def _sinc_half(phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """sin(φ/2)/(φ/2), stable at 0."""
    return np.sinc(phi / (2 * np.pi))


def advance(x_m: ArrayLike, y_m: ArrayLike, heading_rad: ArrayLike, speed_m_s: float, segment: Segment,
            tau_s: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Poses after flying ``tau_s`` seconds (default: the whole segment) of ``segment`` from the given poses.

    All array arguments broadcast together. Returns (x_m, y_m, heading_rad) arrays. Exact for constant
    curvature (chord formula); Gauss-Legendre with the bound of :func:`quadrature_error_bound_m` otherwise.
    """
    x0 = np.asarray(x_m, dtype=float)
    y0 = np.asarray(y_m, dtype=float)
    th0 = np.asarray(heading_rad, dtype=float)
    tau = np.asarray(segment.duration_s if tau_s is None else tau_s, dtype=float)
    v = float(speed_m_s)
    k0 = segment.kappa_start_1_m
    if segment.is_constant or segment.duration_s <= 0:
        phi = v * k0 * tau
        chord = v * tau * _sinc_half(phi)
        mid = th0 + 0.5 * phi
        return x0 + chord * np.cos(mid), y0 + chord * np.sin(mid), th0 + phi
    a = (segment.kappa_end_1_m - k0) / segment.duration_s  # dκ/dt, 1/(m s)
    tau_max = float(np.max(tau)) if tau.size else 0.0
    h_limit = min(_MAX_TURN_PER_PIECE_RAD / max(v * segment.max_abs_curvature_1_m, 1e-300), segment.duration_s)
    n_pieces = max(1, math.ceil(tau_max / h_limit - 1e-12))
    # nodes: for each piece j, s = tau * (j + (ξ+1)/2) / n_pieces; the pieces scale with tau (h = tau/n <= h_limit)
    frac = (np.arange(n_pieces)[:, None] + 0.5 * (_GL_X[None, :] + 1.0)).ravel() / n_pieces  # (n*GL,)
    wts = np.tile(_GL_W, n_pieces) * 0.5 / n_pieces
    s = tau[..., None] * frac  # (..., n*GL)
    dth = v * (k0 * s + 0.5 * a * s * s)
    th_nodes = th0[..., None] + dth
    cx = np.sum(np.cos(th_nodes) * wts, axis=-1)
    sy = np.sum(np.sin(th_nodes) * wts, axis=-1)
    x = x0 + v * tau * cx
    y = y0 + v * tau * sy
    th = th0 + v * (k0 * tau + 0.5 * a * tau * tau)
    return x, y, th


def integrate(pose: tuple[float, float, float], speed_m_s: float, segments: Sequence[Segment]
              ) -> tuple[float, float, float]:
    """The pose (x_m, y_m, heading_rad) at the end of ``segments`` flown from ``pose``."""
    x, y, th = pose
    for seg in segments:
        xa, ya, tha = advance(x, y, th, speed_m_s, seg)
        x, y, th = float(xa), float(ya), float(tha)
    return x, y, th


def _n_samples(seg: Segment, speed_m_s: float, max_turn_rad: float, max_spacing_m: float) -> int:
    turn = speed_m_s * seg.duration_s * seg.max_abs_curvature_1_m
    length = speed_m_s * seg.duration_s
    return max(1, math.ceil(turn / max_turn_rad), math.ceil(length / max_spacing_m))


def sample_segments(vehicle: str, start: Pose, speed_m_s: float, segments: Sequence[Segment], *,
                    max_turn_rad: float = 0.05, max_spacing_m: float = 2000.0) -> Trajectory:
    """Sample the path of ``segments`` flown from ``start`` into a :class:`Trajectory` (exact samples).

    Samples are at most ``max_spacing_m`` apart and the heading changes by at most ``max_turn_rad`` between
    samples, so the polyline stays within ρ·max_turn_rad²/8 of the true curve. Zero-length segments are
    skipped. Curvature at each sample is κ(t) of the segment the sample lies in.
    """
    ts = [start.t_s]
    xs = [start.x_m]
    ys = [start.y_m]
    hs = [start.heading_rad]
    ks = [segments[0].kappa_start_1_m if segments else 0.0]
    x, y, th, t = start.x_m, start.y_m, start.heading_rad, start.t_s
    for seg in segments:
        if seg.duration_s <= 0:
            continue
        n = _n_samples(seg, speed_m_s, max_turn_rad, max_spacing_m)
        tau = seg.duration_s * np.arange(1, n + 1) / n
        xa, ya, tha = advance(x, y, th, speed_m_s, seg, tau)
        ts.extend((t + tau).tolist())
        xs.extend(xa.tolist())
        ys.extend(ya.tolist())
        hs.extend(tha.tolist())
        ks.extend(seg.curvature_at(tau).tolist())
        x, y, th, t = float(xa[-1]), float(ya[-1]), float(tha[-1]), t + seg.duration_s
    if len(ts) < 2:
        raise ValueError(f"sample_segments: {vehicle!r} has no segment of positive duration")
    ks[0] = next(s.kappa_start_1_m for s in segments if s.duration_s > 0)
    return Trajectory(vehicle, np.asarray(ts), np.asarray(xs), np.asarray(ys), np.asarray(hs), np.asarray(ks))


def concatenate(trajectories: Sequence[Trajectory]) -> Trajectory:
    """Join trajectories of one vehicle end to start (each must start where and when the previous one ends)."""
    first = trajectories[0]
    parts = [first]
    for tr in trajectories[1:]:
        prev = parts[-1]
        gap_m = math.hypot(tr.x_m[0] - prev.x_m[-1], tr.y_m[0] - prev.y_m[-1])
        if abs(tr.start_t_s - prev.end_t_s) > 1e-6 or gap_m > 1e-3:
            raise ValueError(f"concatenate: {tr.vehicle!r} piece starting at t = {tr.start_t_s:.3f} s does not "
                             f"continue the previous one (ends t = {prev.end_t_s:.3f} s)")
        parts.append(tr)
    cat = [np.concatenate([getattr(parts[0], a)] + [getattr(p, a)[1:] for p in parts[1:]])
           for a in ("t_s", "x_m", "y_m", "heading_rad", "curvature_1_m")]
    return Trajectory(first.vehicle, *cat)


@dataclass(frozen=True)
class PrimitiveSet:
    """One vehicle's discretised controls: curvature levels K, hold time δ1 and transition time δ2.

    A step starts at level j and ends at level l with |l - j| ≤ 1: δ2 seconds of linear curvature change
    (a hold when l = j) followed by δ1 seconds at κ_l, so every step lasts ``step_s`` = δ1 + δ2 and κ(t)
    is continuous (the path is C²).
    """

    levels_1_m: NDArray[np.float64]
    hold_s: float
    transition_s: float
    speed_m_s: float

    @property
    def step_s(self) -> float:
        return self.hold_s + self.transition_s

    @property
    def m(self) -> int:
        return (len(self.levels_1_m) - 1) // 2

    def step_segments(self, level_from: int, level_to: int) -> tuple[Segment, Segment]:
        """The two segments (transition, hold) of one step between level indices."""
        if abs(level_to - level_from) > 1:
            raise ValueError(f"step from level {level_from} to {level_to}: only adjacent levels are allowed")
        k0, k1 = float(self.levels_1_m[level_from]), float(self.levels_1_m[level_to])
        return Segment(self.transition_s, k0, k1), Segment(self.hold_s, k1, k1)

    def nearest_level(self, kappa_1_m: float) -> int:
        return int(np.argmin(np.abs(self.levels_1_m - kappa_1_m)))

    def advance_step(self, x_m: NDArray[np.float64], y_m: NDArray[np.float64], heading_rad: NDArray[np.float64],
                     level_from: NDArray[np.int64], level_to: NDArray[np.int64], tau_s: NDArray[np.float64]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Poses at times ``tau_s`` (shape (n, q), 0..step_s) into steps from the (n,) start poses and levels.

        Vectorised over many steps at once; used to sample candidate sequences.
        """
        k0 = self.levels_1_m[level_from][:, None]
        k1 = self.levels_1_m[level_to][:, None]
        v = self.speed_m_s
        d2 = self.transition_s
        x0, y0, th0 = x_m[:, None], y_m[:, None], heading_rad[:, None]
        tr = np.minimum(tau_s, d2)
        # transition part (linear κ), by Gauss-Legendre on [0, tr]; the same bound as advance() applies
        kmax = float(np.max(np.abs(self.levels_1_m)))
        h_limit = min(_MAX_TURN_PER_PIECE_RAD / max(v * kmax, 1e-300), d2) if d2 > 0 else 1.0
        n_pieces = max(1, math.ceil(d2 / h_limit - 1e-12)) if d2 > 0 else 1
        frac = (np.arange(n_pieces)[:, None] + 0.5 * (_GL_X[None, :] + 1.0)).ravel() / n_pieces
        wts = np.tile(_GL_W, n_pieces) * 0.5 / n_pieces
        a = (k1 - k0) / d2 if d2 > 0 else np.zeros_like(k0)
        s = tr[..., None] * frac
        thn = th0[..., None] + v * (k0[..., None] * s + 0.5 * a[..., None] * s * s)
        xt = x0 + v * tr * np.sum(np.cos(thn) * wts, axis=-1)
        yt = y0 + v * tr * np.sum(np.sin(thn) * wts, axis=-1)
        tht = th0 + v * (k0 * tr + 0.5 * a * tr * tr)
        # hold part (constant κ1), closed form
        th_ = np.maximum(tau_s - d2, 0.0)
        phi = v * k1 * th_
        chord = v * th_ * _sinc_half(phi)
        mid = tht + 0.5 * phi
        return xt + chord * np.cos(mid), yt + chord * np.sin(mid), tht + phi


def primitive_set(*, turn_radius_m: float, speed_m_s: float, m: int, hold_s: float, transition_s: float,
                  planning_radius_m: float | None = None) -> PrimitiveSet:
    """K(ρ_p) with m levels each side for a vehicle, ρ_p = max(ρ, planning_radius_m) (never tighter than ρ)."""
    rho = max(turn_radius_m, planning_radius_m or 0.0)
    return PrimitiveSet(curvature_levels(rho, m), float(hold_s), float(transition_s), float(speed_m_s))


def sequence_segments(prims: PrimitiveSet, start_level: int, levels: Sequence[int]) -> list[Segment]:
    """The segments of a curvature sequence (level indices per step) starting at ``start_level``."""
    segs: list[Segment] = []
    cur = start_level
    for lv in levels:
        segs.extend(prims.step_segments(cur, lv))
        cur = lv
    return segs
