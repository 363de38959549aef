"""Schedule keeping (tic3_mav.fly.schedule): the flight model fitted to flown tracks, predicted flight times, the
speed chosen within the band; and the closed loop keeping a fast vehicle's exit time on the mock fleet."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tic3_mav.cli import main
from tic3_mav.fly.schedule import FlightModel, choose_speed, fit_flight_model, flight_time_s


def _track(factor: float, wind: tuple[float, float], v_cmd: float = 20.0, n: int = 400):
    """A square-ish flown track: heading changes every 100 s, ground velocity = f v h + w."""
    t = np.arange(n, dtype=float)
    h = np.where((t // 100) % 4 == 0, 0.0, np.where((t // 100) % 4 == 1, math.pi / 2,
                                                    np.where((t // 100) % 4 == 2, math.pi, -math.pi / 2)))
    vx = factor * v_cmd * np.cos(h) + wind[0]
    vy = factor * v_cmd * np.sin(h) + wind[1]
    x = np.concatenate([[0.0], np.cumsum(vx[:-1])])
    y = np.concatenate([[0.0], np.cumsum(vy[:-1])])
    return t, x, y, h, np.full(n, v_cmd)


@given(st.floats(0.8, 1.2), st.floats(-8, 8), st.floats(-8, 8))
@settings(max_examples=40, deadline=None)
def test_the_fit_recovers_speed_error_and_wind_from_a_track_with_turns(f: float, we: float, wn: float) -> None:
    m = fit_flight_model(*_track(f, (we, wn)), prior_weight=0.5)
    assert m.factor == pytest.approx(f, abs=0.01)
    assert m.wind_e_m_s == pytest.approx(we, abs=0.3) and m.wind_n_m_s == pytest.approx(wn, abs=0.3)


def test_without_wind_fitting_the_factor_is_the_ground_to_commanded_ratio() -> None:
    t, x, y, h, vc = _track(1.036, (0.0, 0.0))
    m = fit_flight_model(t, x, y, h, vc, fit_wind=False)
    assert m.factor == pytest.approx(1.036, abs=0.002) and m.wind_e_m_s == 0.0


def test_flight_time_with_a_head_and_a_tail_wind() -> None:
    m = FlightModel(1.0, 10.0, 0.0)  # 10 m/s blowing east
    assert flight_time_s([(0, 0), (3000, 0)], 30.0, m) == pytest.approx(3000 / 40)
    assert flight_time_s([(0, 0), (-3000, 0)], 30.0, m) == pytest.approx(3000 / 20)
    assert flight_time_s([(0, 0), (0, 4000)], 50.0, m) == pytest.approx(4000 / math.sqrt(50**2 - 10**2))


def test_the_chosen_speed_arrives_on_time_or_saturates_at_the_band() -> None:
    route = [(0.0, 0.0), (6000.0, 0.0)]
    m = FlightModel(1.036)
    c = choose_speed(route, now_t_s=100.0, exit_t_s=400.0, model=m, band_m_s=(15.0, 25.0))
    assert not c.saturated and c.speed_m_s == pytest.approx(6000 / 300 / 1.036, rel=1e-4)
    assert c.predicted_arrival_t_s == pytest.approx(400.0, abs=0.01)
    late = choose_speed(route, now_t_s=100.0, exit_t_s=250.0, model=m, band_m_s=(15.0, 25.0))
    assert late.saturated and late.speed_m_s == 25.0 and late.predicted_error_s > 0
    early = choose_speed(route, now_t_s=100.0, exit_t_s=1000.0, model=m, band_m_s=(15.0, 25.0))
    assert early.saturated and early.speed_m_s == 15.0 and early.predicted_error_s < 0


@pytest.mark.sim
def test_keep_schedule_brings_a_fast_vehicle_to_its_exit_on_time(mini_plan: Path, tmp_path: Path, capsys) -> None:
    """Open loop, a 15 % fast fixed wing reaches its exit over α_t early; with the controller commanding its
    speed (DO_CHANGE_SPEED over MAVLink) it arrives within α_t, and replay.json records the commands."""
    folder = tmp_path / "p"
    shutil.copytree(mini_plan, folder)
    rc_open = main(["simulate", str(folder), "--no-mcap", "--json", "--speed", "a@1.15"])
    capsys.readouterr()
    open_a = next(v for v in json.loads((folder / "replay.json").read_text())["vehicles"] if v["vehicle"] == "a")
    rc = main(["simulate", str(folder), "--no-mcap", "--json", "--speed", "a@1.15", "--keep-schedule"])
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    a = next(v for v in doc["vehicles"] if v["vehicle"] == "a")
    assert rc_open == 1 and not open_a["within_exit_tolerance"] and open_a["exit_time_error_s"] < -60
    assert rc == 0 and a["within_exit_tolerance"] and abs(a["exit_time_error_s"]) < 30, a["exit_time_error_s"]
    cmds = [e for e in doc["controller"]["events"] if e["kind"] == "speed" and e["vehicle"] == "a"]
    assert cmds and all(e["accepted"] for e in cmds)
    lo, hi = doc["controller"]["speed_bands_m_s"]["a"]
    assert all(lo <= e["to_m_s"] <= hi for e in cmds)
    assert cmds[-1]["model"]["factor"] == pytest.approx(1.1, abs=0.05)


def test_the_scenario_gives_a_speed_band_per_vehicle(write_scenario) -> None:
    from tic3_mav.errors import ScenarioError
    from tic3_mav.scenario import load_scenario

    line = 'speed_m_s = 20\n'
    s = load_scenario(write_scenario(replace=[(line, line + "speed_range_m_s = [16, 26]\n")]))
    assert s.problem.vehicle("a").speed_band_m_s == (16.0, 26.0)
    assert s.problem.vehicle("b").speed_band_m_s == pytest.approx((0.85 * 3, 1.15 * 3))  # the default band
    for bad, msg in (("[26, 16]", "0 < lo <= hi"), ("[21, 26]", "must contain the vehicle's speed 20"),
                     ("[10]", "two numbers")):
        with pytest.raises(ScenarioError, match=msg.replace("[", r"\[")):
            load_scenario(write_scenario(replace=[(line, line + f"speed_range_m_s = {bad}\n")]))


def test_holds_and_loiter_laps_ahead_count_in_the_predicted_arrival() -> None:
    """A hover of 300 s at a waypoint ahead (NAV_WAYPOINT param1) makes the vehicle 300 s later whatever its
    speed; without counting it the controller would think it early and slow it down."""
    route = [(0.0, 0.0), (2000.0, 0.0)]
    m = FlightModel()
    plain = choose_speed(route, now_t_s=0.0, exit_t_s=400.0, model=m, band_m_s=(8.0, 12.0))
    held = choose_speed(route, now_t_s=0.0, exit_t_s=500.0, model=m, band_m_s=(8.0, 12.0), wait_s=300.0)
    assert plain.saturated and plain.predicted_error_s < 0  # 2 km at 8 m/s: 250 s, early for 400 s
    assert not held.saturated and held.speed_m_s == pytest.approx(10.0, rel=1e-3)  # 200 s + 300 s of hold
    laps = choose_speed(route, now_t_s=0.0, exit_t_s=400.0, model=m, band_m_s=(8.0, 12.0), loiter_m=2000.0)
    assert not laps.saturated and laps.speed_m_s == pytest.approx(10.0, rel=1e-3)  # 4 km of flight in 400 s


def test_predicted_track_holds_then_stays_at_its_end() -> None:
    from tic3_mav.fly.schedule import predict_track

    t, x, y = predict_track([(0.0, 0.0), (100.0, 0.0), (100.0, 100.0)], [0.0, 20.0, 0.0], now_t_s=10.0,
                            commanded_m_s=10.0, model=FlightModel(), until_t_s=100.0, dt_s=1.0)
    at = {round(float(a)): (float(b), float(c)) for a, b, c in zip(t, x, y, strict=True)}
    assert at[15] == pytest.approx((50.0, 0.0)) and at[25] == pytest.approx((100.0, 0.0))  # held 20..40 s
    assert at[40] == pytest.approx((100.0, 0.0)) and at[45] == pytest.approx((100.0, 50.0))
    assert at[100] == pytest.approx((100.0, 100.0))
    # asked past its end (a vehicle flying after the last exit the caller looks to): still a track, from now on
    t, x, y = predict_track([(0.0, 0.0), (100.0, 0.0)], [0.0, 0.0], now_t_s=500.0, commanded_m_s=10.0,
                            model=FlightModel(), until_t_s=400.0, dt_s=2.0)
    assert t.tolist() == [500.0, 502.0] and x.tolist() == [0.0, 20.0] and y.tolist() == [0.0, 0.0]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 200.0), min_size=4, max_size=4), st.floats(10.0, 14.0), st.floats(10.0, 14.0),
       st.floats(5.0, 60.0))
def test_a_speed_command_never_brings_a_vehicle_closer_than_flying_on_would(knots, wanted, current, need) -> None:
    """Whatever the predicted separation as a function of the commanded speed, the speed chosen keeps at least
    min(need, separation at the current speed): a command never creates (or worsens) a conflict; and it keeps
    the margin whenever a speed of the band does."""
    from tic3_mav.fly.schedule import separated_speed

    def sep(v: float) -> float:
        return float(np.interp(v, [10.0, 11.0, 13.0, 14.0], knots))

    speed, got = separated_speed(wanted, current, (10.0, 14.0), sep, need_m=need)
    assert 10.0 <= speed <= 14.0 or speed == current
    assert got == pytest.approx(sep(speed))
    assert got >= min(need, sep(current)) - 1e-9
    if sep(wanted) >= need:
        assert speed == wanted  # the schedule's speed whenever it keeps the margin
    if any(sep(c) >= need for c in np.linspace(10.0, 14.0, 13)):
        assert got >= need  # a conflict one speed of the band avoids is avoided
    # the final approach: the widest separation any of them gives when none keeps the need (never less than
    # flying on, nor than the chosen speed above)
    v2, got2 = separated_speed(wanted, current, (10.0, 14.0), sep, need_m=need, widest=True)
    assert got2 == pytest.approx(sep(v2)) and got2 >= min(need, got, sep(current)) - 1e-9
    if got2 < need:
        assert got2 >= max(sep(c) for c in [*np.linspace(10.0, 14.0, 13), wanted, current]) - 1e-9


def test_the_separation_margin_grows_with_the_measured_prediction_error() -> None:
    """Two vehicles on crossing tracks; A is predicted to pass 3 s behind B (25.5 m apart at the crossing, above
    d_safe 20 + 5 m margin), but A really flies 3 % fast and reaches the crossing with B. Its earlier predictions
    drifted 0.36 m/s: with that margin the command keeps d_safe on the true tracks, without it it does not."""
    import numpy as np

    from tic3_mav.fly.schedule import (
        FlightModel,
        error_rate_m_s,
        margined_separation_m,
        predict_track,
        separated_speed,
    )

    d_safe, need, band = 20.0, 25.0, (10.0, 14.0)
    route_a = [(-1236.0, 0.0), (1200.0, 0.0)]
    route_b = [(0.0, -1200.0), (0.0, 1200.0)]
    _tb, xb, yb = predict_track(route_b, [0.0, 0.0], now_t_s=0.0, commanded_m_s=12.0, model=FlightModel(),
                               until_t_s=300.0, dt_s=0.25)

    def distances(speed: float, model: FlightModel) -> tuple[np.ndarray, np.ndarray]:
        t, x, y = predict_track(route_a, [0.0, 0.0], now_t_s=0.0, commanded_m_s=speed, model=model,
                                until_t_s=300.0, dt_s=0.25)
        return t, np.hypot(x - xb, y - yb)

    def chosen(rate_m_s: float) -> float:
        def sep(speed: float) -> float:
            t, d = distances(speed, FlightModel())
            return margined_separation_m(t, d, now_t_s=0.0, rate_m_s=rate_m_s)[0]
        return separated_speed(12.0, 12.0, band, sep, need_m=need)[0]

    truth = FlightModel(factor=1.03)
    # the prediction at 12 m/s keeps the need, the truth at 12 m/s does not
    assert float(np.min(distances(12.0, FlightModel())[1])) >= need
    assert float(np.min(distances(12.0, truth)[1])) < d_safe
    rate = error_rate_m_s([(30.0, 0.03 * 12.0 * 30.0)] * 3, prior_m_s=0.24)
    assert rate == pytest.approx(0.36)
    assert chosen(0.0) == 12.0  # without the margin: the wanted speed, flown into B
    with_margin = chosen(rate)
    assert with_margin != 12.0
    assert float(np.min(distances(with_margin, truth)[1])) >= d_safe


def test_the_error_rate_is_the_prior_until_predictions_are_checked() -> None:
    from tic3_mav.fly.schedule import error_rate_m_s, margined_separation_m

    assert error_rate_m_s([], prior_m_s=0.2) == 0.2
    assert error_rate_m_s([(20.0, 10.0)], prior_m_s=0.2) == 0.5  # a larger drift already seen counts
    assert error_rate_m_s([(20.0, 1.0), (40.0, 2.0), (5.0, 50.0)], prior_m_s=0.2) == 0.2  # 5 s: too short
    assert error_rate_m_s([(20.0, 1.0), (40.0, 2.0), (60.0, 1.2)], prior_m_s=0.2) == pytest.approx(0.05)
    import numpy as np

    t = np.arange(0.0, 1000.0, 1.0)
    d = np.full_like(t, 100.0)
    eff, _k = margined_separation_m(t, d, now_t_s=0.0, rate_m_s=0.1)
    assert eff == pytest.approx(100.0 - 0.1 * 300.0)  # the horizon caps the margin
