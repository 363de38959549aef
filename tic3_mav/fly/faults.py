"""What goes wrong on purpose in a simulated flight: wind, a lost vehicle, a speed error, a pop-up no-fly zone.

Each is a property of the mock world or of one simulated vehicle (:mod:`sim`) except the pop-up zone, which
is airspace news the ground station receives at its time (the closed-loop controller learns it as it would
from ``tic3 fly --no-fly-watch``; the flown check measures intrusion from its appearance on). Parsed from
the ``tic3 simulate`` options here, validated against the scenario (vehicle names), recorded in replay.json.
Frame: zones in the scenario's local metres; times: mission seconds.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shapely.geometry import Polygon

from sim.world import Wind
from tic3_mav.errors import Tic3Error
from tic3_mav.problem import Problem


class FaultOptionError(Tic3Error):
    """A fault option names a vehicle or file that does not fit the plan folder (exit 2)."""

    exit_code = 2


@dataclass(frozen=True)
class PopUpZone:
    """A no-fly zone that appears at ``appears_t_s`` (mission seconds): local-metre polygon, where it came from."""

    name: str
    polygon: Polygon
    appears_t_s: float
    source: str = ""


@dataclass(frozen=True)
class FlightFaults:
    """Every fault of one simulated flight (empty: a fault-free replay)."""

    wind: Wind | None = None
    lost_at_s: Mapping[str, float] = field(default_factory=dict)
    speed_factor: Mapping[str, float] = field(default_factory=dict)
    popups: tuple[PopUpZone, ...] = ()

    @property
    def any(self) -> bool:
        return bool((self.wind is not None and not self.wind.calm) or self.lost_at_s or self.speed_factor
                    or self.popups)

    def to_dict(self) -> dict[str, Any]:
        """The ``faults`` record of replay.json."""
        w = self.wind
        return {
            "wind": None if w is None else {"speed_m_s": w.speed_m_s, "from_deg": w.from_deg, "gust_m_s": w.gust_m_s,
                                            "gust_time_s": w.gust_time_s, "seed": w.seed},
            "lost": [{"vehicle": k, "t_s": v} for k, v in sorted(self.lost_at_s.items())],
            "speed_factor": [{"vehicle": k, "factor": v} for k, v in sorted(self.speed_factor.items())],
            "no_fly_at": [{"name": z.name, "t_s": z.appears_t_s, "source": z.source, "area_km2": z.polygon.area / 1e6,
                           "polygon_xy_m": [list(map(float, p)) for p in z.polygon.exterior.coords]}
                          for z in self.popups],
        }


# ------------------------------------------------------------------------- option syntax (argparse types)


#: Ceilings of the fault options (a number nobody means is refused, not simulated): wind and gusts beyond the
#: strongest measured surface winds, times beyond 30 days of mission time.
MAX_WIND_M_S = 150.0
MAX_T_S = 30 * 86_400.0


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{what} must be finite, got {text!r}")
    return v


def _split_at(text: str, form: str) -> tuple[str, str]:
    left, sep, right = text.rpartition("@")
    if not sep or not left or not right:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {form}")
    return left, right


def wind_arg(text: str) -> tuple[float, float]:
    """``SPEED@FROM_DEG``: wind speed in m/s (≥ 0) and the direction it blows from, degrees from north."""
    speed, frm = _split_at(text, "SPEED@FROM_DEG, e.g. 20@270 (20 m/s from the west)")
    s = _number(speed, "wind speed")
    d = _number(frm, "wind direction")
    if not 0 <= s <= MAX_WIND_M_S:
        raise argparse.ArgumentTypeError(f"wind speed must be in [0, {MAX_WIND_M_S:g}] m/s, got {s:g}")
    if not 0 <= d <= 360:
        raise argparse.ArgumentTypeError(f"wind direction must be in [0, 360] degrees from north, got {d:g}")
    return s, d


def gust_arg(text: str) -> float:
    g = _number(text, "gust")
    if not 0 <= g <= MAX_WIND_M_S:
        raise argparse.ArgumentTypeError(f"gust must be in [0, {MAX_WIND_M_S:g}] m/s, got {g:g}")
    return g


def lose_arg(text: str) -> tuple[str, float]:
    """``NAME@T``: the vehicle stops answering at mission time T seconds (≥ 0)."""
    name, t = _split_at(text, "NAME@T, e.g. uav2@3000 (lost at t = 3000 s)")
    v = _number(t, "loss time")
    if not 0 <= v <= MAX_T_S:
        raise argparse.ArgumentTypeError(f"loss time must be in [0, {MAX_T_S:g}] s, got {v:g}")
    return name, v


def speed_arg(text: str) -> tuple[str, float]:
    """``NAME@FACTOR``: the vehicle flies FACTOR x its commanded speed (0.2 .. 3)."""
    name, f = _split_at(text, "NAME@FACTOR, e.g. tactical@1.036")
    v = _number(f, "speed factor")
    if not 0.2 <= v <= 3.0:
        raise argparse.ArgumentTypeError(f"speed factor must be in [0.2, 3], got {v:g}")
    return name, v


def no_fly_at_arg(text: str) -> tuple[str, float]:
    """``FILE.geojson@T``: a no-fly zone (GeoJSON or QGC .plan polygons) appearing at mission time T."""
    path, t = _split_at(text, "FILE.geojson@T, e.g. zone.geojson@2400")
    v = _number(t, "appearance time")
    if not 0 <= v <= MAX_T_S:
        raise argparse.ArgumentTypeError(f"appearance time must be in [0, {MAX_T_S:g}] s, got {v:g}")
    return path, v


# --------------------------------------------------------------------------- checked against the scenario


def read_zones(path: str | Path, problem: Problem, *, appears_t_s: float, what: str) -> tuple[PopUpZone, ...]:
    """The polygons of a GeoJSON / QGC .plan file as zones in ``problem``'s local frame; FaultOptionError
    naming the option and file when it cannot be read or holds no valid polygon."""
    from tic3_mav.area_import import read_polygons

    p = Path(path)
    kind = "qgc_plan" if p.suffix.lower() == ".plan" else "geojson"
    try:
        polys = read_polygons(p, kind=kind, layer="exclusion" if kind == "qgc_plan" else None)
    except (OSError, ValueError) as e:
        raise FaultOptionError(f"{what} {p}: {e}") from None
    zones = []
    for i, (ext, holes) in enumerate(polys):
        def local(ring: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
            return [problem.frame.point_to_local(lat, lon) for lat, lon in ring]
        poly = Polygon(local(ext), [local(h) for h in holes])
        if not poly.is_valid or poly.area <= 0:
            raise FaultOptionError(f"{what} {p}: polygon {i + 1} is not a valid polygon (self-crossing or empty)")
        zones.append(PopUpZone(f"{p.stem}" + (f"#{i + 1}" if len(polys) > 1 else ""), poly, appears_t_s, str(p)))
    if not zones:
        raise FaultOptionError(f"{what} {p}: no polygon in the file")
    return tuple(zones)


def faults_from_options(problem: Problem | None, *, wind: tuple[float, float] | None = None, gust_m_s: float = 0.0,
                        lose: Sequence[tuple[str, float]] = (), speed: Sequence[tuple[str, float]] = (),
                        no_fly_at: Sequence[tuple[str, float]] = (), seed: int = 0,
                        vehicles: Sequence[str] = ()) -> FlightFaults:
    """The faults of ``tic3 simulate``'s options, checked: vehicle names must be the plan's (``vehicles``),
    each named once per option; pop-up zones need the scenario's frame."""
    known = list(vehicles)

    def check_names(pairs: Sequence[tuple[str, float]], option: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, v in pairs:
            if name not in known:
                raise FaultOptionError(f"{option} {name}@{v:g}: no vehicle {name!r} in the plan folder "
                                       f"(vehicles: {', '.join(known) or 'none'})")
            if name in out:
                raise FaultOptionError(f"{option}: vehicle {name!r} given twice")
            out[name] = v
        return out

    lost = check_names(lose, "--lose")
    factors = check_names(speed, "--speed")
    w = None
    if wind is not None or gust_m_s:
        s, d = wind if wind is not None else (0.0, 0.0)
        w = Wind(speed_m_s=s, from_deg=d, gust_m_s=gust_m_s, seed=seed)
    zones: list[PopUpZone] = []
    for path, t in no_fly_at:
        if problem is None:
            raise FaultOptionError(f"--no-fly-at {path}@{t:g}: the plan folder has no scenario to place the zone in")
        zones.extend(read_zones(path, problem, appears_t_s=t, what="--no-fly-at"))
    return FlightFaults(wind=w, lost_at_s=lost, speed_factor=factors, popups=tuple(zones))
