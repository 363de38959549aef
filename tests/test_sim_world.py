"""The test range's faults on the vehicle model: wind (air-relative fixed wings, seeded gusts), speed errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.testing import sample_mission, spec_for
from sim.vehicle import VehicleModel
from sim.world import Wind, WindField

pytestmark = pytest.mark.sim


def test_wind_blows_from_its_meteorological_direction() -> None:
    ve, vn = Wind(20.0, 270.0).velocity_m_s  # from the west: blows east
    assert ve == pytest.approx(20.0) and vn == pytest.approx(0.0, abs=1e-9)
    ve, vn = Wind(10.0, 0.0).velocity_m_s  # from the north: blows south
    assert ve == pytest.approx(0.0, abs=1e-9) and vn == pytest.approx(-10.0)
    with pytest.raises(ValueError, match="wind speed"):
        Wind(-1.0, 0.0)


def test_gusts_are_seeded_and_have_their_standard_deviation() -> None:
    def series(seed: int, stream: int) -> np.ndarray:
        f = WindField(Wind(0.0, 0.0, gust_m_s=3.0, gust_time_s=5.0, seed=seed), stream=stream)
        return np.array([f.step(0.5) for _ in range(20000)])

    a, b, c = series(1, 1), series(1, 1), series(2, 1)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert not np.array_equal(a, series(1, 2))  # one stream per vehicle
    assert np.std(a[:, 0]) == pytest.approx(3.0, rel=0.15) and abs(np.mean(a[:, 1])) < 0.6


def _fly(model: VehicleModel, dt_s: float = 0.1, limit_s: float = 2000.0) -> list[tuple[float, float, float]]:
    out = []
    while not model.mission_complete and model.state.t_s < limit_s:
        model.step(dt_s)
        out.append((model.state.t_s, model.state.x_m, model.state.y_m))
    return out


def test_a_fixed_wing_in_wind_keeps_its_airspeed_so_its_ground_speed_changes_and_it_still_flies_the_mission() -> None:
    m = sample_mission(kind="fixed_wing", speed_m_s=20.0, legs=4, leg_m=1200.0)
    calm = VehicleModel(spec_for(m))
    windy = VehicleModel(spec_for(m), wind=Wind(8.0, 180.0))  # from the south: a tail wind on northbound legs
    for model in (calm, windy):
        model.set_mission(m.items)
        model.start_mission()
    t_calm = _fly(calm)[-1][0]
    track = _fly(windy)
    assert windy.mission_complete, "the wind must not stop the vehicle reaching its waypoints"
    assert abs(track[-1][0] - t_calm) > 5.0  # the flight time changes
    # on a northbound leg the ground speed is airspeed + wind; the model reports airspeed unchanged
    w = VehicleModel(spec_for(m, heading_rad=math.pi / 2), wind=Wind(8.0, 180.0))
    w.set_mission(m.items)
    w.start_mission()
    w.step(0.1)
    assert w.state.speed_m_s == pytest.approx(20.0)
    assert w.state.ground_speed_m_s == pytest.approx(28.0, abs=1.0)


def test_wind_does_not_drift_multirotors_their_position_controller_holds_ground_speed() -> None:
    m = sample_mission(kind="multirotor", speed_m_s=8.0)
    a = VehicleModel(spec_for(m))
    b = VehicleModel(spec_for(m), wind=Wind(10.0, 90.0))
    for model in (a, b):
        model.set_mission(m.items)
        model.start_mission()
    assert _fly(a) == _fly(b)


@pytest.mark.parametrize("factor", [0.8, 1.036])
def test_a_speed_error_flies_that_multiple_of_the_commanded_speed(factor: float) -> None:
    from dataclasses import replace

    m = sample_mission(kind="surface", speed_m_s=5.0, legs=2)
    base = VehicleModel(spec_for(m))
    off = VehicleModel(replace(spec_for(m), speed_factor=factor))
    for model in (base, off):
        model.set_mission(m.items)
        model.start_mission()
    t0, t1 = _fly(base)[-1][0], _fly(off)[-1][0]
    assert t1 == pytest.approx(t0 / factor, rel=0.03)
    assert off.state.speed_m_s == pytest.approx(5.0)  # what the vehicle believes it flies
