"""Flown tracks from a replay (``DIR/replay.json`` written by ``tic3 simulate``) as local-frame Trajectories.

Accepts each vehicle's track either in local metres (``t_s``, ``x_m``, ``y_m``) or in WGS84
(``t_s``, ``lat_deg``, ``lon_deg``; converted with the problem's frame), given as arrays of columns or
as a list of samples. Headings are taken from the track when present, else from the motion.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tic3_mav.errors import ExportError
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Trajectory


def _columns(track: Any) -> dict[str, np.ndarray]:
    if isinstance(track, dict):
        return {k: np.asarray(v, dtype=float) for k, v in track.items() if isinstance(v, list)}
    if isinstance(track, list) and track and isinstance(track[0], dict):
        keys = set(track[0])
        return {k: np.asarray([s.get(k, np.nan) for s in track], dtype=float) for k in keys
                if isinstance(track[0][k], int | float) and not isinstance(track[0][k], bool)}
    raise ValueError("track must be a table of arrays or a list of samples")


def _vehicle_entries(doc: dict[str, Any]) -> list[tuple[str, Any]]:
    vs = doc.get("vehicles")
    if isinstance(vs, dict):
        return [(str(k), v) for k, v in vs.items()]
    if isinstance(vs, list):
        return [(str(v.get("vehicle", v.get("name", ""))), v) for v in vs if isinstance(v, dict)]
    raise ValueError("no 'vehicles' table or array")


def flown_tracks(doc: dict[str, Any], problem: Problem, *, source: str = "replay.json",
                 notes: list[str] | None = None) -> tuple[Trajectory, ...]:
    """The flown tracks of a replay document, one Trajectory per vehicle of ``problem`` found in it.

    A vehicle whose track is empty (it never flew) or that did not complete is reported in ``notes``."""
    notes = notes if notes is not None else []
    out: list[Trajectory] = []
    try:
        entries = _vehicle_entries(doc)
    except ValueError as e:
        raise ExportError(f"{source}: {e}") from None
    known = {v.name for v in problem.vehicles}
    for name, v in entries:
        if name not in known:
            continue
        track = v.get("track", v.get("flown", v.get("samples")))
        if track is None:
            raise ExportError(f"{source}: vehicle '{name}' has no 'track'")
        try:
            c = _columns(track)
        except ValueError as e:
            raise ExportError(f"{source}: vehicle '{name}': {e}") from None
        if "t_s" not in c:
            raise ExportError(f"{source}: vehicle '{name}': track has no 't_s'")
        if "x_m" in c and "y_m" in c:
            x, y = c["x_m"], c["y_m"]
        elif "lat_deg" in c and "lon_deg" in c:
            x, y = problem.frame.to_local(c["lat_deg"], c["lon_deg"])
        else:
            raise ExportError(f"{source}: vehicle '{name}': track needs x_m/y_m or lat_deg/lon_deg")
        t = c["t_s"]
        if not len(t) == len(x) == len(y):
            raise ExportError(f"{source}: vehicle '{name}': track columns differ in length "
                              f"(t_s {len(t)}, x {len(x)}, y {len(y)})")
        if len(t) < 2:
            notes.append(f"{source}: vehicle '{name}' has no flown track (fewer than 2 samples); left out")
            continue
        ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
        t, x, y = t[ok], np.asarray(x)[ok], np.asarray(y)[ok]
        order = np.argsort(t, kind="stable")
        t, x, y = t[order], x[order], y[order]
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, x, y = t[keep], x[keep], y[keep]
        if len(t) < 2:
            notes.append(f"{source}: vehicle '{name}' has no flown track (fewer than 2 samples); left out")
            continue
        breaches = v.get("fence_breaches")
        if isinstance(breaches, list) and breaches:
            notes.append(f"{source}: vehicle '{name}' breached its geofence {len(breaches)} time(s) in the replay")
        if v.get("completed") is False:
            notes.append(f"{source}: vehicle '{name}' did not complete its mission in the replay")
        if "heading_rad" in c and len(c["heading_rad"]) == len(ok):
            h = c["heading_rad"][ok][order][keep]
        else:
            h = np.arctan2(np.gradient(y), np.gradient(x))
        out.append(Trajectory(name, t, x, y, h, np.zeros(len(t))))
    return tuple(out)


def flown_exit_errors(doc: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """Per vehicle, the replay's own flown exit error (``exit_error_m``, ``exit_time_error_s``: arrival within
    α_d minus the exit time, as ``tic3 simulate`` measures it); vehicles without both numbers are left out."""
    out: dict[str, tuple[float, float]] = {}
    try:
        entries = _vehicle_entries(doc)
    except ValueError:
        return out
    for name, v in entries:
        d, t = v.get("exit_error_m"), v.get("exit_time_error_s")
        if isinstance(d, int | float) and isinstance(t, int | float) and not isinstance(d, bool):
            out[name] = (float(d), float(t))
    return out
