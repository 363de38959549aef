"""tic3_mav/plan/lawnmower/partition.py: cutting Ω by area into the vehicles' regions."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import box

from tic3_mav.plan.lawnmower.partition import Cut, guillotine_regions, split_by_area


def test_split_by_area_and_guillotine_cuts():
    sq = box(0, 0, 10, 10)
    a, b = split_by_area(sq, 0.3, 0.0)
    assert a.area == pytest.approx(30.0, rel=1e-6) and b.area == pytest.approx(70.0, rel=1e-6)
    assert a.bounds[3] == pytest.approx(3.0, rel=1e-5)  # a horizontal cut: the lower 30 %
    regions = guillotine_regions(sq, ["x", "y", "z"], {"x": 1.0, "y": 2.0, "z": 1.0}, [Cut(1, math.pi / 2)] * 2)
    assert [round(regions[n].area, 4) for n in "xyz"] == [25.0, 50.0, 25.0]
