"""The channels plan.mcap and replay.mcap share, built as time-stamped events (pure; no I/O).

Topic names (see docs/mcap.md):

========================================  ===========================  ==========================================
``/area``, ``/no_fly``                    foxglove.GeoJSON             Ω and the no-fly zones, WGS84
``/vehicles/<name>/mission``              foxglove.GeoJSON             waypoint path + numbered items
``/vehicles/<name>/mission_items``        tic3.MissionItemIntList      every MISSION_ITEM_INT field
``/vehicles/<name>/position``             foxglove.LocationFix         planned (plan) or flown (replay)
``/vehicles/<name>/footprint``            foxglove.GeoJSON             what that vehicle has seen so far
``/coverage/area``                        foxglove.GeoJSON             what the fleet has seen so far
``/coverage``                             tic3.Coverage                exact fractions over time (plottable)
``/scene``                                foxglove.SceneUpdate         local-frame scene for the 3D panel
``/tf``                                   foxglove.FrameTransforms     local -> <vehicle> frames over time
``/mavlink/<name>/<MSG_NAME>``            tic3.mavlink.<MSG_NAME>      replay only: raw traffic, both ways
========================================  ===========================  ==========================================
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapely.geometry import LineString

from tic3_mav.log import foxglove as fx
from tic3_mav.log.coverage import CoverageSnapshot, coverage_snapshots, simplified
from tic3_mav.log.schemas import COVERAGE, FRAME_TRANSFORMS, GEOJSON, LOCATION_FIX, MISSION_ITEMS, SCENE_UPDATE
from tic3_mav.mission import Mission, MissionItem
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Trajectory

AREA = "/area"
NO_FLY = "/no_fly"
COVERAGE_AREA = "/coverage/area"
COVERAGE_TOPIC = "/coverage"
SCENE = "/scene"
TF = "/tf"


def mission_topic(vehicle: str) -> str:
    return f"/vehicles/{vehicle}/mission"


def mission_items_topic(vehicle: str) -> str:
    return f"/vehicles/{vehicle}/mission_items"


def position_topic(vehicle: str) -> str:
    return f"/vehicles/{vehicle}/position"


def planned_position_topic(vehicle: str) -> str:
    """Replay only: the planned position, beside the flown ``/vehicles/<name>/position``."""
    return f"/planned/vehicles/{vehicle}/position"


def footprint_topic(vehicle: str) -> str:
    return f"/vehicles/{vehicle}/footprint"


def mavlink_topic(vehicle: str, msg_name: str) -> str:
    return f"/mavlink/{vehicle}/{msg_name}"


@dataclass(frozen=True)
class Event:
    """One message to log: MCAP time (ns), topic, schema name and the message (a dict)."""

    ns: int
    topic: str
    schema: str
    message: dict[str, Any]


def _ns(start_ns: int, t_s: float) -> int:
    return max(0, start_ns + round(float(t_s) * 1e9))


def vehicle_index(problem: Problem, name: str) -> int:
    for i, v in enumerate(problem.vehicles):
        if v.name == name:
            return i
    return len(problem.vehicles)


def scene_size_m(problem: Problem) -> float:
    """A marker size readable at the scale of the area (1/60 of its diagonal, at least 5 m)."""
    x0, y0, x1, y1 = problem.area.bounds
    return max(5.0, float(np.hypot(x1 - x0, y1 - y0)) / 60.0)


# ------------------------------------------------------------------------------------- static content


def area_events(problem: Problem, start_ns: int) -> list[Event]:
    """``/area`` and ``/no_fly`` at mission start."""
    f = problem.frame
    area = fx.geojson_message([fx.feature(fx.geometry_lonlat(f, problem.area),
                                          {"name": problem.name, "area_km2": round(problem.area_m2 * 1e-6, 6)})])
    nofly = fx.geojson_message([fx.feature(fx.geometry_lonlat(f, z.polygon),
                                           {"name": z.name, "area_km2": round(z.polygon.area * 1e-6, 6)})
                                for z in problem.no_fly])
    return [Event(start_ns, AREA, GEOJSON, area), Event(start_ns, NO_FLY, GEOJSON, nofly)]


def item_dict(it: MissionItem, *, sysid: int, compid: int = 1) -> dict[str, Any]:
    """Every MISSION_ITEM_INT field of one item (NaN -> null when encoded)."""
    return {"target_system": sysid, "target_component": compid, "seq": it.seq, "frame": it.frame,
            "command": it.command, "current": it.current, "autocontinue": it.autocontinue,
            "param1": it.param1, "param2": it.param2, "param3": it.param3, "param4": it.param4,
            "x": it.x, "y": it.y, "z": it.z, "mission_type": it.mission_type}


def mission_events(missions: Sequence[Mission], ns: int) -> list[Event]:
    """``/vehicles/<name>/mission`` (GeoJSON) and ``.../mission_items`` (every field) for each mission."""
    out = []
    for m in missions:
        out.append(Event(ns, mission_topic(m.vehicle), GEOJSON, fx.geojson_message(fx.mission_features(m))))
        fence, rally = m.fence_items(), m.rally_items()
        out.append(Event(ns, mission_items_topic(m.vehicle), MISSION_ITEMS, {
            "vehicle": m.vehicle, "sysid": m.sysid, "firmware": m.firmware, "kind": m.kind,
            "home_lat_deg": m.home_lat_deg, "home_lon_deg": m.home_lon_deg, "home_alt_amsl_m": m.home_alt_amsl_m,
            "mission_count": len(m.items), "fence_count": len(fence), "rally_count": len(rally),
            "mission": [item_dict(it, sysid=m.sysid) for it in m.items],
            "fence": [item_dict(it, sysid=m.sysid) for it in fence],
            "rally": [item_dict(it, sysid=m.sysid) for it in rally]}))
    return out


def scene_event(problem: Problem, ns: int, *, paths: Sequence[Trajectory] = (), missions: Sequence[Mission] = (),
                planned: Sequence[Trajectory] = (), path_tolerance_m: float | None = None) -> Event:
    """``/scene``: the whole local scene in one SceneUpdate (area, no-fly zones, paths, mission paths,
    vehicle markers locked to their frames), so any single message draws everything. ``planned`` (replay
    only) adds the planned paths, fainter, beside the flown ``paths``."""
    size = scene_size_m(problem)
    tol = path_tolerance_m if path_tolerance_m is not None else size / 20
    ents = [fx.entity(ns, "area", lines=fx.polygon_lines(problem.area, z_m=0, rgba_color=fx.rgba(0.9, 0.9, 0.9)))]
    for z in problem.no_fly:
        ents.append(fx.entity(ns, f"no_fly/{z.name}",
                              lines=fx.polygon_lines(z.polygon, z_m=0, rgba_color=fx.rgba(0.9, 0.1, 0.1),
                                                     thickness_px=3),
                              metadata={"name": z.name}))
    for tr in paths:
        v = problem.vehicle(tr.vehicle)
        i = vehicle_index(problem, tr.vehicle)
        xy = np.asarray(LineString(tr.xy).simplify(tol).coords) if len(tr.xy) > 2 else tr.xy
        ents.append(fx.entity(ns, f"path/{tr.vehicle}", lines=[fx.line(xy, z_m=v.altitude_m, rgba_color=fx.color(i))],
                              metadata={"vehicle": tr.vehicle, "points": str(len(xy))}))
    for tr in planned:
        v = problem.vehicle(tr.vehicle)
        i = vehicle_index(problem, tr.vehicle)
        xy = np.asarray(LineString(tr.xy).simplify(tol).coords) if len(tr.xy) > 2 else tr.xy
        ents.append(fx.entity(ns, f"planned/{tr.vehicle}",
                              lines=[fx.line(xy, z_m=v.altitude_m, rgba_color=fx.color(i, 0.35), thickness_px=1)],
                              metadata={"vehicle": tr.vehicle, "points": str(len(xy)), "kind": "planned"}))
    for m in missions:
        xy = fx.mission_local_xy(m, problem.frame)
        if len(xy) >= 2:
            i = vehicle_index(problem, m.vehicle)
            ents.append(fx.entity(ns, f"mission/{m.vehicle}",
                                  lines=[fx.line(xy, z_m=m.altitude_m, rgba_color=fx.color(i, 0.5), thickness_px=1)],
                                  metadata={"vehicle": m.vehicle, "items": str(len(m.items))}))
    for i, v in enumerate(problem.vehicles):
        ents.append(fx.vehicle_marker(ns, v.name, index=i, footprint_radius_m=v.footprint_radius_m, size_m=size))
    return Event(ns, SCENE, SCENE_UPDATE, fx.scene_update(ents))


# ---------------------------------------------------------------------------------------- over time


def sample_times(t0_s: float, t1_s: float, period_s: float) -> np.ndarray:
    """``t0, t0 + period, ...`` and always ``t1`` itself."""
    if t1_s <= t0_s:
        return np.array([t0_s])
    ts = np.arange(t0_s, t1_s, period_s)
    return np.append(ts, t1_s) if ts[-1] < t1_s - 1e-9 else ts


def position_events(problem: Problem, trajectories: Sequence[Trajectory], start_ns: int, *, period_s: float,
                    planned: bool = False) -> list[Event]:
    """``/vehicles/<name>/position`` along each trajectory and ``/tf`` on one common time grid; with
    ``planned`` (replay.mcap) ``/planned/vehicles/<name>/position`` only, fainter, and no ``/tf``."""
    f = problem.frame
    out: list[Event] = []
    for tr in trajectories:
        v = problem.vehicle(tr.vehicle)
        i = vehicle_index(problem, tr.vehicle)
        ts = sample_times(tr.start_t_s, tr.end_t_s, period_s)
        x, y = tr.position_at(ts)
        lat, lon = f.to_wgs84(x, y)
        h = np.interp(ts, tr.t_s, np.unwrap(tr.heading_rad))
        alt = f.origin_alt_amsl_m + v.altitude_m
        for k, t in enumerate(ts):
            ns = _ns(start_ns, t)
            out.append(Event(ns, planned_position_topic(tr.vehicle) if planned else position_topic(tr.vehicle),
                             LOCATION_FIX, fx.location_fix(
                                 ns, frame_id=tr.vehicle, lat_deg=lat[k], lon_deg=lon[k], alt_m=alt,
                                 heading_rad_cw_north=fx.math_to_foxglove_heading(h[k]),
                                 rgba_color=fx.color(i, 0.4 if planned else 1.0))))
    if trajectories and not planned:
        t0 = min(tr.start_t_s for tr in trajectories)
        t1 = max(tr.end_t_s for tr in trajectories)
        grid = sample_times(t0, t1, period_s)
        per = {}
        for tr in trajectories:
            x, y = tr.position_at(grid)
            per[tr.vehicle] = (x, y, np.interp(grid, tr.t_s, np.unwrap(tr.heading_rad)))
        for k, t in enumerate(grid):
            ns = _ns(start_ns, t)
            tfs = [fx.frame_transform(ns, name, x_m=x[k], y_m=y[k], z_m=problem.vehicle(name).altitude_m, yaw_rad=h[k])
                   for name, (x, y, h) in per.items()]
            out.append(Event(ns, TF, FRAME_TRANSFORMS, fx.frame_transforms(tfs)))
    return out


def coverage_message(problem: Problem, t_s: float, fleet_fraction: float, per_vehicle_fraction: dict[str, float]
                     ) -> dict[str, Any]:
    """A ``tic3.Coverage`` message (fractions of Ω's area, 0..1; areas in km²). ``vehicles`` repeats the
    per-vehicle fractions as a list in scenario order, so plots can address them by index."""
    a_km2 = problem.area_m2 * 1e-6
    order = [v.name for v in problem.vehicles if v.name in per_vehicle_fraction]
    order += [n for n in per_vehicle_fraction if n not in order]
    return {"t_s": t_s, "fleet_fraction": fleet_fraction, "fleet_percent": 100 * fleet_fraction,
            "covered_area_km2": fleet_fraction * a_km2, "area_km2": a_km2, "per_vehicle_fraction": per_vehicle_fraction,
            "vehicles": [{"name": n, "fraction": per_vehicle_fraction[n]} for n in order]}


def footprint_indices(n_times: int, footprint_every: int) -> list[int]:
    """The indices of a coverage timeline of ``n_times`` whose geometry is drawn: every ``footprint_every``-th
    and the last."""
    return sorted(set(range(0, n_times, max(1, footprint_every))) | {n_times - 1})


def coverage_events(problem: Problem, trajectories: Sequence[Trajectory], start_ns: int, *,
                    times_s: np.ndarray, fleet_fraction: np.ndarray, per_vehicle_fraction: dict[str, np.ndarray],
                    footprint_every: int, snapshots: Sequence[CoverageSnapshot] | None = None) -> list[Event]:
    """``/coverage`` at every time of the (exact) timeline; ``/coverage/area`` and
    ``/vehicles/<name>/footprint`` every ``footprint_every``-th time (and at the last), simplified.
    ``snapshots``: the seen geometry at those times when the caller has it already
    (:func:`~tic3_mav.log.coverage.coverage_series` at :func:`footprint_indices`)."""
    out = [Event(_ns(start_ns, t), COVERAGE_TOPIC, COVERAGE, coverage_message(
        problem, float(t), float(fleet_fraction[k]),
        {name: float(arr[k]) for name, arr in per_vehicle_fraction.items()}))
        for k, t in enumerate(times_s)]
    if not trajectories:
        return out
    idx = footprint_indices(len(times_s), footprint_every)
    snaps = (list(snapshots) if snapshots is not None
             else coverage_snapshots(problem, trajectories, [float(times_s[k]) for k in idx]))
    f = problem.frame
    radius = {v.name: v.footprint_radius_m for v in problem.vehicles}
    fleet_tol = min(radius[tr.vehicle] for tr in trajectories) / 100
    for s in snaps:
        ns = _ns(start_ns, s.t_s)
        out.append(Event(ns, COVERAGE_AREA, GEOJSON, fx.geojson_message([fx.feature(
            fx.geometry_lonlat(f, simplified(s.fleet, fleet_tol)),
            {"name": "fleet coverage", "t_s": s.t_s, "fraction": round(s.fleet.area / problem.area_m2, 6)})])))
        for name, g in s.per_vehicle.items():
            out.append(Event(ns, footprint_topic(name), GEOJSON, fx.geojson_message([fx.feature(
                fx.geometry_lonlat(f, simplified(g, radius[name] / 100)),
                {"name": f"{name} seen", "vehicle": name, "t_s": s.t_s,
                 "fraction": round(g.area / problem.area_m2, 6)})])))
    return out


def ordered(events: Sequence[Event]) -> list[Event]:
    """Events in log-time order (stable: same-time events keep their order), as readers play them."""
    return sorted(events, key=lambda e: e.ns)
