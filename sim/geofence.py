"""Geofence checking of the mock autopilot: where the vehicle is against the uploaded fence polygons.

Like ArduPilot's AC_PolyFence / PX4's geofence: the vehicle must stay inside every inclusion polygon and
out of every exclusion polygon. :class:`FenceMonitor` is fed the vehicle's position each step and records
every breach as an interval (which polygon, when it started and ended, how far the vehicle got beyond the
boundary). Frame: the vehicle model's local east-north metres (``tic3_mav.geo.LocalFrame`` at its home).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import shapely
from shapely.geometry import Point, Polygon

from tic3_mav.geo import LocalFrame
from tic3_mav.mission import MissionItem, fence_from_items

#: What the mock does on a breach (AutopilotOptions.fence_action): only record it (default, so a replay
#: measures the plan as flown), or switch to RTL as ArduPilot's FENCE_ACTION 1 / PX4's GF_ACTION 3 do.
FENCE_ACTIONS = ("report", "rtl")


@dataclass(frozen=True)
class FenceBreach:
    """One breach of one fence polygon: ``polygon`` is its 0-based index among the uploaded polygons;
    ``depth_m`` the largest distance beyond its boundary (outside an inclusion, inside an exclusion polygon)
    during the breach; times in simulated seconds; ``end_t_s`` None while the breach lasts."""

    polygon: int
    inclusion: bool
    start_t_s: float
    end_t_s: float | None
    depth_m: float

    @property
    def kind(self) -> str:
        return "inclusion" if self.inclusion else "exclusion"

    def describe(self) -> str:
        where = "outside inclusion" if self.inclusion else "inside exclusion"
        end = "" if self.end_t_s is None else f"-{self.end_t_s:.0f}"
        return f"{where} polygon {self.polygon} at t = {self.start_t_s:.0f}{end} s, {self.depth_m:,.1f} m deep"

    def to_dict(self) -> dict[str, Any]:
        return {"polygon": self.polygon, "kind": self.kind, "start_t_s": self.start_t_s, "end_t_s": self.end_t_s,
                "depth_m": self.depth_m}


class FenceMonitor:
    """The uploaded fence in local metres and the breaches seen so far (mutable: one per mock autopilot)."""

    def __init__(self, polygons: Sequence[Polygon] = (), inclusion: Sequence[bool] = ()) -> None:
        self.polygons = list(polygons)
        self.inclusion = list(inclusion)
        for p in self.polygons:
            shapely.prepare(p)
        self._bounds = [p.bounds for p in self.polygons]
        self._open: dict[int, FenceBreach] = {}
        self._closed: list[FenceBreach] = []

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], frame: LocalFrame) -> FenceMonitor:
        """From FENCE_POLYGON_VERTEX_* items (circles and return points are ignored)."""
        polys, inc = [], []
        for fp in fence_from_items(tuple(items)):
            if len(fp.vertices_latlon) < 3:
                continue
            lat = [v[0] for v in fp.vertices_latlon]
            lon = [v[1] for v in fp.vertices_latlon]
            x, y = frame.to_local(lat, lon)
            poly = Polygon(list(zip(x.tolist(), y.tolist(), strict=True)))
            if not poly.is_valid:
                poly = shapely.make_valid(poly)
            polys.append(poly)
            inc.append(fp.inclusion)
        return cls(polys, inc)

    @property
    def enabled(self) -> bool:
        return bool(self.polygons)

    def violated(self, x_m: float, y_m: float) -> list[int]:
        """Indices of the polygons this position breaches."""
        out = []
        for i, (p, inc) in enumerate(zip(self.polygons, self.inclusion, strict=True)):
            x0, y0, x1, y1 = self._bounds[i]
            # bounding box first (cheap): most positions are far outside most exclusion zones
            inside = x0 <= x_m <= x1 and y0 <= y_m <= y1 and bool(shapely.contains_xy(p, x_m, y_m))
            if inside != inc:
                out.append(i)
        return out

    def update(self, t_s: float, x_m: float, y_m: float) -> list[FenceBreach]:
        """Check one position at time ``t_s``; returns the breaches that start now."""
        if not self.polygons:
            return []
        now = set(self.violated(x_m, y_m))
        started = []
        for i in list(self._open):
            if i not in now:
                self._closed.append(replace(self._open.pop(i), end_t_s=t_s))
        for i in now:
            depth = float(self.polygons[i].boundary.distance(Point(x_m, y_m)))
            b = self._open.get(i)
            if b is None:
                b = FenceBreach(i, self.inclusion[i], t_s, None, depth)
                started.append(b)
            elif depth > b.depth_m:
                b = replace(b, depth_m=depth)
            self._open[i] = b
        return started

    @property
    def breaches(self) -> tuple[FenceBreach, ...]:
        """Every breach so far, in order of start (ongoing ones with ``end_t_s`` None)."""
        return tuple(sorted([*self._closed, *self._open.values()], key=lambda b: (b.start_t_s, b.polygon)))
