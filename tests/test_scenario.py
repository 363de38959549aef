"""Scenario loading and validation: every kind of bad input gets its own message naming file, key, vehicle."""

from __future__ import annotations

import json
import math

import pytest

from tests.conftest import MISSIONS
from tic3_mav.errors import ScenarioError
from tic3_mav.problem import CameraFootprint, VehicleKind
from tic3_mav.scenario import load_scenario


def problems_of(path) -> list[str]:
    with pytest.raises(ScenarioError) as ei:
        load_scenario(path)
    return ei.value.problems


def only_problem(path) -> str:
    probs = problems_of(path)
    assert len(probs) == 1, probs
    return probs[0]


def test_minimal_scenario_loads(write_scenario):
    s = load_scenario(write_scenario())
    p = s.problem
    assert [v.name for v in p.vehicles] == ["a", "b"]
    a, b = p.vehicles
    assert a.kind is VehicleKind.FIXED_WING and b.kind is VehicleKind.SURFACE
    assert a.sysid == 1 and b.sysid == 2  # default: 1-based position in the fleet
    assert b.altitude_m == 0.0
    assert a.entry.heading_rad == pytest.approx(math.pi / 2)  # compass 0° = north = +y
    assert a.exit.t_s == 600.0
    assert a.exit.distance_tolerance_m == 100.0 and a.exit.time_tolerance_s == 60.0  # documented defaults
    assert p.area_m2 == pytest.approx(2e6)
    assert p.d_safe_m == 30.0


def test_units_are_converted(write_scenario):
    s = load_scenario(write_scenario(replace=[("speed_m_s = 20", "speed_km_h = 72"),
                                              ("turn_radius_m = 50", "turn_radius_km = 0.05"),
                                              ("t_min = 10", "t_h = 0.5")]))
    a = s.problem.vehicles[0]
    assert a.speed_m_s == pytest.approx(20.0)
    assert a.turn_radius_m == pytest.approx(50.0)
    assert a.exit.t_s == pytest.approx(1800.0)


def test_latlon_positions_and_polygons(write_scenario):
    s = load_scenario(write_scenario())
    lat, lon = s.frame.point_to_wgs84(1900.0, 900.0)
    s2 = load_scenario(write_scenario(replace=[("exit = { xy = [1900, 900], t_min = 30 }",
                                                f"exit = {{ lat_deg = {lat!r}, lon_deg = {lon!r}, t_min = 30 }}")]))
    b = s2.problem.vehicles[1]
    assert b.exit.x_m == pytest.approx(1900.0, abs=1e-6) and b.exit.y_m == pytest.approx(900.0, abs=1e-6)


def test_paper_scenario_is_the_papers(paper_scenario):
    p = paper_scenario.problem
    assert p.area_m2 == pytest.approx(400e3 * 300e3)
    assert p.no_fly[0].polygon.area == pytest.approx(34e3 * 179e3)
    assert p.d_safe_m == 2000.0
    v = {x.name: x for x in p.vehicles}
    assert v["uav1"].speed_m_s == 111 and v["uav1"].footprint_radius_m == 15e3 and v["uav1"].task_s == 129 * 60
    assert v["usv"].footprint_radius_m == 70e3 and v["usv"].task_s == 445 * 60 and v["usv"].turn_radius_m == 300
    assert v["tactical"].exit.x_m == -114e3 and v["tactical"].exit.y_m == 150e3
    assert all(x.exit.distance_tolerance_m == 1000 and x.exit.time_tolerance_s == 60 for x in p.vehicles)
    assert p.sweep_ceiling_fraction == pytest.approx(0.959, abs=5e-4)


def test_camera_footprint_from_qgc_style_settings(small_field_scenario):
    q1 = small_field_scenario.problem.vehicle("quad1")
    assert isinstance(q1.footprint, CameraFootprint)
    assert q1.footprint.ground_width_m == pytest.approx(120.0)
    assert q1.footprint.ground_height_m == pytest.approx(80.0)
    assert q1.footprint_radius_m == pytest.approx(40.0)


def _is_study(path) -> bool:
    """A tic3 batch study file (top-level ``scenarios``), not a scenario: tests/test_batch_* check those."""
    import tomllib

    return "scenarios" in tomllib.loads(path.read_text(encoding="utf-8"))


@pytest.mark.parametrize("path", [p for p in sorted(MISSIONS.glob("*.toml")) if not _is_study(p)],
                         ids=lambda p: p.name)
def test_every_shipped_mission_validates(path):
    from tic3_mav.cli import main

    assert main(["validate", str(path), "--quiet"]) == 0


# ---------------------------------------------------------------------------------- one test per bad input


def test_toml_syntax_error_names_line(write_scenario):
    msg = only_problem(write_scenario(replace=[("d_safe_m = 30", "d_safe_m = = 30")]))
    assert "TOML syntax error" in msg and "line 16" in msg and "s.toml" in msg


def test_unknown_key_with_did_you_mean(write_scenario):
    msg = only_problem(write_scenario(replace=[("speed_m_s = 20", "sped_m_s = 20\nspeed_m_s = 20")]))
    assert "vehicles[0] 'a'" in msg and "unknown key 'sped_m_s'" in msg and "did you mean 'speed_m_s'" in msg


def test_unknown_top_level_table(write_scenario):
    msg = only_problem(write_scenario(replace=[("[fleet]", "[fleeet]\nx = 1\n[fleet]")]))
    assert "unknown key 'fleeet'" in msg and "did you mean 'fleet'" in msg


def test_missing_required_key(write_scenario):
    msg = only_problem(write_scenario(replace=[("turn_radius_m = 50\n", "")]))
    assert "vehicles[0] 'a'" in msg and "missing required key 'turn_radius'" in msg and "turn_radius_m" in msg


def test_wrong_type(write_scenario):
    msg = only_problem(write_scenario(replace=[("speed_m_s = 20", 'speed_m_s = "fast"')]))
    assert "vehicles[0] 'a'" in msg and "'speed_m_s' must be a number, got string 'fast'" in msg


@pytest.mark.parametrize("edit,key", [
    (("speed_m_s = 20", "speed_m_s = -5"), "speed_m_s"),
    (("turn_radius_m = 50", "turn_radius_m = 0"), "turn_radius_m"),
    (("radius_m = 60", "radius_m = 0"), "radius_m"),
    (("t_min = 10", "t_min = 0"), "t_min"),
])
def test_non_positive_quantities(write_scenario, edit, key):
    msg = only_problem(write_scenario(replace=[edit]))
    assert "vehicles[0] 'a'" in msg and f"'{key}' must be positive" in msg


def test_self_intersecting_polygon(write_scenario):
    msg = only_problem(write_scenario(replace=[("[[0, 0], [2000, 0], [2000, 1000], [0, 1000]]",
                                                "[[0, 0], [2000, 1000], [2000, 0], [0, 1000]]")]))
    assert "area" in msg and "self-intersecting" in msg and "(1000 m, 500 m)" in msg


def test_degenerate_polygon(write_scenario):
    msg = only_problem(write_scenario(replace=[("[[900, 400], [1100, 400], [1100, 600], [900, 600]]",
                                                "[[900, 400], [1000, 400], [1100, 400]]")]))
    assert "no_fly[0] 'tower'" in msg and "degenerate" in msg


def test_too_few_points(write_scenario):
    msg = only_problem(write_scenario(replace=[("[[900, 400], [1100, 400], [1100, 600], [900, 600]]",
                                                "[[900, 400], [1100, 400]]")]))
    assert "no_fly[0] 'tower'" in msg and "at least 3 distinct points" in msg


def test_exit_outside_area(write_scenario):
    msg = only_problem(write_scenario(replace=[("exit = { xy = [1900, 900], t_min = 30 }",
                                                "exit = { xy = [2500, 900], t_min = 30 }")]))
    assert "vehicles[1] 'b'" in msg and "exit (2500 m, 900 m) lies outside the area" in msg
    msg = only_problem(write_scenario(replace=[("exit = { xy = [1900, 900], t_min = 30 }",
                                                "exit = { xy = [5000, 900], t_min = 30 }")]))
    assert "lies outside the area (3,000 m away)" in msg and "e+0" not in msg


def test_entry_outside_area_in_km(paper_scenario, write_scenario):
    text = paper_scenario.text.replace("xy = [-100, -150]", "xy = [-250, -150]")
    msg = only_problem(write_scenario(text))
    assert "vehicles[2] 'usv'" in msg and "entry (-250 km, -150 km) lies outside the area" in msg


def test_entry_inside_no_fly(write_scenario):
    msg = only_problem(write_scenario(replace=[("entry = { xy = [100, 0], heading_deg = 0, t_s = 0 }",
                                                "entry = { xy = [1000, 500], heading_deg = 0, t_s = 0 }")]))
    assert "vehicles[0] 'a'" in msg and "entry (1000 m, 500 m) lies inside no-fly zone 'tower'" in msg


def test_duplicate_vehicle_names(write_scenario):
    msg = only_problem(write_scenario(replace=[('name = "b"', 'name = "a"')]))
    assert "vehicles[1] 'a'" in msg and "duplicate vehicle name (also vehicles[0])" in msg


def test_exit_unreachable_in_time_says_by_how_much(write_scenario):
    # b: 900 m at 3 m/s = 5 min, minus the 100 m tolerance -> 4.4 min; give it 2 min (+60 s tolerance).
    msg = only_problem(write_scenario(replace=[("exit = { xy = [1900, 900], t_min = 30 }",
                                                "exit = { xy = [1900, 900], t_min = 2 }")]))
    assert "vehicles[1] 'b'" in msg and "exit unreachable in time" in msg and "short by 1.4 min" in msg


def test_all_problems_are_listed_at_once(write_scenario):
    probs = problems_of(write_scenario(replace=[("speed_m_s = 20", "speed_m_s = -1"), ('name = "b"', 'name = "a"'),
                                                ("d_safe_m = 30", "d_safe_mm = 30")]))
    assert len(probs) >= 3
    assert all(p.startswith(str(probs[0]).split(":")[0]) for p in probs)  # every line names the file


def test_quantity_given_twice(write_scenario):
    msg = only_problem(write_scenario(replace=[("speed_m_s = 20", "speed_m_s = 20\nspeed_km_h = 72")]))
    assert "'speed' is given twice" in msg


def test_bad_choice_suggests(write_scenario):
    msg = only_problem(write_scenario(replace=[('type = "fixed_wing"', 'type = "fixedwing"')]))
    assert "'type' must be one of fixed_wing, multirotor, surface" in msg and "did you mean 'fixed_wing'" in msg


def test_surface_vehicle_in_the_air(write_scenario):
    msg = only_problem(write_scenario(replace=[('footprint = { type = "disk", radius_m = 100 }',
                                                'altitude_m = 50\nfootprint = { type = "disk", radius_m = 100 }')]))
    assert "vehicles[1] 'b'" in msg and "surface vehicle sails at altitude 0" in msg


def test_missing_file():
    with pytest.raises(ScenarioError) as ei:
        load_scenario("does/not/exist.toml")
    assert "no such file" in ei.value.problems[0]


def test_planner_settings_are_read_and_checked(write_scenario):
    s = load_scenario(write_scenario(replace=[("[fleet]", "[planner]\nhorizon_steps = 5\nstep_s = 30\n"
                                                          "time_limit_min = 2\n"
                                                          "solver = \"highs\"\n\n[fleet]")]))
    assert s.problem.planner.horizon.horizon_steps == 5 and s.problem.planner.horizon.step_s == 30.0
    assert s.problem.planner.budget.time_limit_s == 120.0 and s.problem.planner.horizon.solver == "highs"
    msg = only_problem(write_scenario(replace=[("[fleet]", "[planner]\nhorizon = 5\n\n[fleet]")]))
    assert "planner" in msg and "unknown key 'planner.horizon'" in msg and "horizon_steps" in msg


def test_area_from_geojson(tmp_path, write_scenario):
    s = load_scenario(write_scenario())
    ring = [list(s.frame.point_to_wgs84(x, y))[::-1] for x, y in [(0, 0), (2000, 0), (2000, 1000), (0, 1000), (0, 0)]]
    gj = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "field"}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    (tmp_path / "field.geojson").write_text(json.dumps(gj))
    s2 = load_scenario(write_scenario(replace=[("polygon = [[0, 0], [2000, 0], [2000, 1000], [0, 1000]]",
                                                'geojson = "field.geojson"')]))
    assert s2.problem.area.area == pytest.approx(2e6, rel=1e-6)
    msg = only_problem(write_scenario(replace=[("polygon = [[0, 0], [2000, 0], [2000, 1000], [0, 1000]]",
                                                'geojson = "missing.geojson"')]))
    assert "area.geojson 'missing.geojson'" in msg


def test_area_file_with_swapped_coordinates_says_so_once(tmp_path, write_scenario):
    s = load_scenario(write_scenario())
    ring = [list(s.frame.point_to_wgs84(x, y)) for x, y in [(0, 0), (2000, 0), (2000, 1000), (0, 1000), (0, 0)]]
    gj = {"type": "Polygon", "coordinates": [ring]}  # [lat, lon]: the classic GeoJSON mistake
    (tmp_path / "swapped.geojson").write_text(json.dumps(gj))
    msg = only_problem(write_scenario(replace=[("polygon = [[0, 0], [2000, 0], [2000, 1000], [0, 1000]]",
                                                'geojson = "swapped.geojson"')]))
    assert "area.geojson 'swapped.geojson'" in msg and "km from the frame origin" in msg
    assert "look swapped" in msg  # one root cause, not every entry and exit "outside the area"


def test_same_altitude_entries_closer_than_d_safe(write_scenario):
    # two surface vessels leaving the same jetty at the same time, 10 m apart, d_safe 30 m
    second = ('[[vehicles]]\nname = "c"\ntype = "surface"\nspeed_m_s = 3\nturn_radius_m = 10\n'
              'footprint = { type = "disk", radius_m = 100 }\nentry = { xy = [1890, 0], heading_deg = 0, t_s = 0 }\n'
              'exit = { xy = [1800, 900], t_min = 30 }\n')
    base = write_scenario().read_text()
    msg = only_problem(write_scenario(base + second))
    assert "vehicles[2] 'c'" in msg and "entry is 10 m from the entry of 'b'" in msg and "d_safe 30 m" in msg
    # the same jetty, but leaving ten minutes later: fine
    later = second.replace("[1890, 0], heading_deg = 0, t_s = 0", "[1890, 0], heading_deg = 0, t_min = 10")
    assert "t_min = 10" in later
    load_scenario(write_scenario(base + later.replace("t_min = 30", "t_min = 40")))


def test_planner_safety_margins_are_read(write_scenario):
    table = "[planner]\nseparation_margin_m = 15\nno_fly_margin_km = 0.01\n\n[fleet]"
    s = load_scenario(write_scenario(replace=[("[fleet]", table)]))
    safety = s.problem.planner.safety
    assert safety.separation_margin_m == 15.0 and safety.no_fly_margin_m == pytest.approx(10.0)
    s0 = load_scenario(write_scenario(replace=[("[fleet]", "[planner]\nseparation_margin_m = 0\n\n[fleet]")]))
    assert s0.problem.planner.safety.separation_margin_m == 0.0
    msg = only_problem(write_scenario(replace=[("[fleet]", "[planner]\nno_fly_margin_m = -1\n\n[fleet]")]))
    assert "'no_fly_margin_m' must not be negative" in msg
