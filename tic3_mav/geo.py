"""Geo-referencing: the scenario's local frame (x east, y north, metres) <-> WGS84 latitude/longitude.

The local frame is an azimuthal equidistant projection centred on the scenario origin on the WGS84
ellipsoid. Distances and azimuths from the origin are exact; elsewhere the scale error grows with the
square of the distance from the origin (about 0.05 % at 300 km), which keeps distortion small over the
few hundred kilometres a fleet mission spans. All conversions in tic3-mav go through this module.

Axis order is always stated: local coordinates are (x_m, y_m) = (east, north); geodetic ones are
(lat_deg, lon_deg) in function names and arguments, but GeoJSON writers must emit [lon, lat].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pyproj
from numpy.typing import ArrayLike, NDArray

_GEOD = pyproj.Geod(ellps="WGS84")


@dataclass(frozen=True)
class LocalFrame:
    """A local east-north frame in metres, centred on ``(origin_lat_deg, origin_lon_deg)``.

    Build it with :meth:`at`. ``origin_alt_amsl_m`` is the ground altitude above mean sea level at the
    origin; mission altitudes relative to home add to it when an absolute altitude is needed.
    """

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_amsl_m: float = 0.0
    _fwd: pyproj.Transformer = field(repr=False, compare=False, hash=False, default=None)  # type: ignore[assignment]
    _inv: pyproj.Transformer = field(repr=False, compare=False, hash=False, default=None)  # type: ignore[assignment]

    @classmethod
    def at(cls, lat_deg: float, lon_deg: float, *, alt_amsl_m: float = 0.0) -> LocalFrame:
        """The local frame centred on the given WGS84 point (degrees)."""
        if not (-90.0 < lat_deg < 90.0) or not (-180.0 <= lon_deg <= 180.0):
            raise ValueError(f"origin ({lat_deg}, {lon_deg}) is not a valid latitude/longitude")
        crs = pyproj.CRS.from_proj4(
            f"+proj=aeqd +lat_0={lat_deg!r} +lon_0={lon_deg!r} +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"
        )
        wgs84 = pyproj.CRS.from_epsg(4326)
        fwd = pyproj.Transformer.from_crs(wgs84, crs, always_xy=True)
        inv = pyproj.Transformer.from_crs(crs, wgs84, always_xy=True)
        return cls(lat_deg, lon_deg, alt_amsl_m, fwd, inv)

    def to_local(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """WGS84 degrees -> local (x_m east, y_m north). Scalars or arrays; always returns arrays."""
        x, y = self._fwd.transform(np.asarray(lon_deg, dtype=float), np.asarray(lat_deg, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_wgs84(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Local (x_m east, y_m north) -> WGS84 (lat_deg, lon_deg). Scalars or arrays; always returns arrays."""
        lon, lat = self._inv.transform(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)

    def point_to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """One WGS84 point -> (x_m, y_m) as floats."""
        x, y = self.to_local(lat_deg, lon_deg)
        return float(x), float(y)

    def point_to_wgs84(self, x_m: float, y_m: float) -> tuple[float, float]:
        """One local point -> (lat_deg, lon_deg) as floats."""
        lat, lon = self.to_wgs84(x_m, y_m)
        return float(lat), float(lon)


def geodesic_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Distance along the WGS84 ellipsoid between two points, in metres."""
    _, _, dist = _GEOD.inv(lon1_deg, lat1_deg, lon2_deg, lat2_deg)
    return float(dist)


def compass_deg_to_math_rad(heading_deg: float) -> float:
    """A compass heading (degrees clockwise from north) -> the local frame's angle (radians CCW from east)."""
    return math.remainder(math.radians(90.0 - heading_deg), 2 * math.pi)


def math_rad_to_compass_deg(heading_rad: float) -> float:
    """The local frame's angle (radians CCW from east) -> compass heading in [0, 360) degrees."""
    return (90.0 - math.degrees(heading_rad)) % 360.0
