"""The test range's world: the wind the simulated aircraft fly in (a property of the world, not of a vehicle).

Frame: the local east-north frame in metres (as :mod:`sim.vehicle`); wind direction is meteorological: the
direction it blows FROM, degrees clockwise from north (``20@270`` is a 20 m/s west wind, blowing east).
The gust is a seeded 2-D first-order Gauss-Markov process (standard deviation ``gust_m_s`` per axis,
correlation time ``gust_time_s``), one independent stream per vehicle, advanced by the model's fixed step,
so a run is reproducible from its seed.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass


@dataclass(frozen=True)
class Wind:
    """A constant wind plus an optional seeded gust (m/s, degrees from north the wind comes from)."""

    speed_m_s: float = 0.0
    from_deg: float = 0.0
    gust_m_s: float = 0.0
    gust_time_s: float = 20.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s >= 0):
            raise ValueError(f"wind speed must be >= 0 m/s, got {self.speed_m_s}")
        if not math.isfinite(self.from_deg):
            raise ValueError(f"wind direction must be a finite number of degrees, got {self.from_deg}")
        if not (math.isfinite(self.gust_m_s) and self.gust_m_s >= 0):
            raise ValueError(f"gust must be >= 0 m/s, got {self.gust_m_s}")
        if not self.gust_time_s > 0:
            raise ValueError(f"gust correlation time must be > 0 s, got {self.gust_time_s}")

    @property
    def calm(self) -> bool:
        return self.speed_m_s == 0 and self.gust_m_s == 0

    @property
    def velocity_m_s(self) -> tuple[float, float]:
        """The constant wind's (east, north) velocity: it blows towards ``from_deg`` + 180°."""
        to = math.radians(self.from_deg + 180.0)
        return self.speed_m_s * math.sin(to), self.speed_m_s * math.cos(to)

    def describe(self) -> str:
        text = f"{self.speed_m_s:g} m/s from {self.from_deg % 360:g}°"
        return text + (f", gust σ {self.gust_m_s:g} m/s (seed {self.seed})" if self.gust_m_s else "")


class WindField:
    """One vehicle's wind: the constant part plus its own gust stream (seeded by the wind's seed and ``stream``)."""

    def __init__(self, wind: Wind, *, stream: int = 0) -> None:
        self.wind = wind
        self._rng = random.Random(wind.seed * 1_000_003 + 7919 * stream + 17)
        self._gust = [0.0, 0.0]
        if wind.gust_m_s:
            self._gust = [self._rng.gauss(0.0, wind.gust_m_s), self._rng.gauss(0.0, wind.gust_m_s)]

    def step(self, dt_s: float) -> tuple[float, float]:
        """Advance the gust by ``dt_s`` and return the wind (east, north) m/s over that step."""
        wx, wy = self.wind.velocity_m_s
        g = self.wind.gust_m_s
        if g:
            a = math.exp(-dt_s / self.wind.gust_time_s)
            b = g * math.sqrt(max(0.0, 1.0 - a * a))
            self._gust = [a * self._gust[0] + b * self._rng.gauss(0.0, 1.0),
                          a * self._gust[1] + b * self._rng.gauss(0.0, 1.0)]
        return wx + self._gust[0], wy + self._gust[1]
