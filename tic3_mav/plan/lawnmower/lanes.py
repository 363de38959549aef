"""Boustrophedon lanes over a region, at most 2r apart, in a chosen direction and order.

Frame: local metres; angles in radians CCW from east.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString
from shapely.geometry.base import BaseGeometry


@dataclass(frozen=True)
class Sweep:
    """How one vehicle sweeps its region: lane direction, lane order, where lanes stop short of the edge."""

    angle_rad: float
    reverse: bool  # lanes taken from high w to low w
    flip: bool  # the first lane is flown against the lane direction
    inset_frac: float  # lane ends stop this fraction of r inside the region


def _rotate(x: NDArray[np.float64] | float, y: NDArray[np.float64] | float, angle: float):
    c, s = math.cos(angle), math.sin(angle)
    return x * c + y * s, -x * s + y * c


def _unrotate(u: float, w: float, angle: float) -> tuple[float, float]:
    c, s = math.cos(angle), math.sin(angle)
    return u * c - w * s, u * s + w * c


def lanes(region: BaseGeometry, fly: BaseGeometry, radius_m: float, sweep: Sweep
          ) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Boustrophedon lane segments ((x0, y0), (x1, y1)) over ``region``, in flying order.

    Lanes run along ``sweep.angle_rad``, evenly spaced at most 2r apart across the region's extent (the
    first and last half a spacing inside), clipped to ``fly`` (where the vehicle may fly), their ends moved
    ``inset_frac``·r inwards; alternate lanes are flown in opposite directions.
    """
    if region.is_empty:
        return []
    coords = np.asarray(shapely.get_coordinates(region))
    u, w = _rotate(coords[:, 0], coords[:, 1], sweep.angle_rad)
    wmin, wmax = float(w.min()), float(w.max())
    umin, umax = float(u.min()) - 10.0, float(u.max()) + 10.0
    width = wmax - wmin
    n = max(1, math.ceil(width / (2.0 * radius_m) - 1e-9))
    spacing = width / n
    offsets = [wmin + spacing * (i + 0.5) for i in range(n)]
    if sweep.reverse:
        offsets.reverse()
    target = region.intersection(fly) if fly is not None else region
    inset = sweep.inset_frac * radius_m
    out = []
    forward = not sweep.flip
    for wo in offsets:
        a = _unrotate(umin, wo, sweep.angle_rad)
        b = _unrotate(umax, wo, sweep.angle_rad)
        inter = LineString([a, b]).intersection(target)
        segs = []
        for g in getattr(inter, "geoms", [inter]):
            if g.is_empty or g.geom_type != "LineString" or g.length <= 0:
                continue
            cs = np.asarray(g.coords)
            uu, _ = _rotate(cs[:, 0], cs[:, 1], sweep.angle_rad)
            u0, u1 = float(uu.min()), float(uu.max())
            if u1 - u0 > 2 * inset:
                u0, u1 = u0 + inset, u1 - inset
            else:
                u0 = u1 = 0.5 * (u0 + u1)
            segs.append((u0, u1))
        segs.sort()
        if not forward:
            segs = [(u1, u0) for u0, u1 in reversed(segs)]
        for s0, s1 in segs:
            out.append((_unrotate(s0, wo, sweep.angle_rad), _unrotate(s1, wo, sweep.angle_rad)))
        if segs:
            forward = not forward
    return out


def cut_lanes(stations: Sequence[float], cut_m: float) -> float:
    """How many lanes were flown before leaving at ``cut_m`` (stations: 0, then lane start/end pairs)."""
    done = 0.0
    for i in range(1, len(stations) - 1, 2):
        s0, s1 = stations[i], stations[i + 1]
        if cut_m >= s1:
            done += 1.0
        elif cut_m > s0:
            done += (cut_m - s0) / max(s1 - s0, 1e-9)
    return done
