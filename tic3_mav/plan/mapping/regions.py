"""Which lane heading each part of the ground gets.

The whole ground is tried at every candidate heading (along each edge of its outlines, east, north) and the
one whose lanes need the least flight (straight lanes plus a U-turn per lane: fewer, longer lanes win) is
kept. Then, region by region (the boustrophedon cells of :func:`.cells.decompose` at that heading), a cell is
given another heading when its own lanes would be cheaper that way; cells of one heading form one region (so
lanes continue across cell boundaries). ``lane_heading_deg`` fixes the heading instead; ``crosshatch`` adds the
whole ground once more at 90° to each region's heading.

Frame: local metres (x east, y north); headings in radians CCW from east.
"""

from __future__ import annotations

import math

from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.plan.mapping.cells import candidate_headings, decompose
from tic3_mav.plan.mapping.lanes import Region, lane_grid, make_region
from tic3_mav.plan.mapping.survey import SurveyGeometry


def flight_cost_m(ground: BaseGeometry, heading_rad: float, g: SurveyGeometry) -> float:
    """Flight (m) to map ``ground`` at ``heading_rad`` with geometry ``g``: its lanes straight plus one U-turn
    (half a circle of radius max(ρ, d/2)) per sub-lane."""
    grid = lane_grid(make_region(0, ground, heading_rad), g)
    lanes = [ln for row in grid.lanes for ln in row]
    turn = math.pi * max(g.turn_radius_m, 0.5 * g.spacing_m) + max(0.0, g.spacing_m - 2 * g.turn_radius_m)
    return sum(ln.flown_m for ln in lanes) + len(lanes) * turn


def choose_regions(ground: BaseGeometry, g: SurveyGeometry, *, heading_rad: float | None = None,
                   crosshatch: bool = False) -> tuple[Region, ...]:
    """The regions (ground, heading) to map ``ground`` with (see the module docstring)."""
    if heading_rad is not None:
        parts: dict[float, list[BaseGeometry]] = {heading_rad: [ground]}
    else:
        options = candidate_headings(ground)
        best_h = min(options, key=lambda h: (flight_cost_m(ground, h, g), h))
        single = flight_cost_m(ground, best_h, g)
        parts = {}
        for cell in decompose(ground, best_h, merge=False):
            hs = [best_h] + [h for h in candidate_headings(cell.polygon)
                             if abs(math.remainder(h - best_h, math.pi)) > 1e-6]
            h = min(hs, key=lambda x: (flight_cost_m(cell.polygon, x, g), x != best_h))
            parts.setdefault(h, []).append(cell.polygon)
        if len(parts) > 1:
            split = sum(flight_cost_m(unary_union(ps), h, g) for h, ps in parts.items())
            if split >= single - 1.0:
                parts = {best_h: [ground]}
    regions = [(h, unary_union(ps)) for h, ps in parts.items()]
    if crosshatch:
        regions += [(h + math.pi / 2, gr) for h, gr in list(regions)]
    return tuple(make_region(i, gr, h) for i, (h, gr) in enumerate(regions))
