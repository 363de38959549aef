"""The mapping planner (tic3_mav/plan/mapping) end to end: constraints, overlap measured independently from the
missions' photos (tic3_mav/overlap.py), lanes straight and parallel per cell, capacity shortfalls named."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tic3_mav.errors import ScenarioError
from tic3_mav.evaluate import evaluate
from tic3_mav.export.bundle import prepare_export
from tic3_mav.export.mapping import mapping_figures
from tic3_mav.plan import plan
from tic3_mav.plan.mapping.baseline import qgc_photos, qgc_survey
from tic3_mav.scenario import load_scenario
from tic3_mav.trajectory import PlanStatus

CAM = ('{ type = "camera", sensor_width_mm = 13.2, sensor_height_mm = 8.8, focal_length_mm = 6.6, '
       'image_width_px = 5472, image_height_px = 3648 }')


def tiny(tmp_path: Path, *, t_min: float = 15, extra: str = "") -> Path:
    """A 500 x 300 m field with a 200 x 150 m hole, one camera quad at 60 m (120 x 80 m footprint)."""
    text = textwrap.dedent(f"""\
        name = "tiny"
        [frame]
        origin_lat_deg = 52.0
        origin_lon_deg = 5.6
        length_unit = "m"
        [area]
        polygon = [[0, 0], [500, 0], [500, 300], [0, 300]]
        [fleet]
        d_safe_m = 20
        exit_distance_tolerance_m = 10
        [planner]
        objective = "mapping"
        {extra}
        [[vehicles]]
        name = "q"
        type = "multirotor"
        speed_m_s = 10
        turn_radius_m = 8
        altitude_m = 60
        footprint = {CAM}
        entry = {{ xy = [20, 20], heading_deg = 0, t_s = 0 }}
        exit = {{ xy = [20, 20], t_min = {t_min} }}
        """)
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def field_plan(small_field_mapping):
    p = small_field_mapping.problem
    pl = plan(p)
    return p, pl, prepare_export(p, pl)


def test_small_field_mapping_reaches_full_overlap_and_keeps_every_constraint(field_plan) -> None:
    problem, pl, export = field_plan
    assert pl.status == PlanStatus.EXACT
    ev = evaluate(problem, pl.trajectories)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert export.waypoint_evaluation.check("no_fly").ok
    fig = mapping_figures(problem, pl, [ve.waypoints for ve in export.vehicles])
    o = fig.overlap
    assert o.fraction_at_overlap == 1.0 and o.overlap_met
    assert o.min_front_overlap >= 0.75 and o.min_side_overlap >= 0.70
    from tic3_mav.mission import MAV_CMD_DO_SET_CAM_TRIGG_DIST, mission_capacity

    for ve in export.vehicles:  # within the firmware's item capacity, the camera switched on and off per stretch
        assert len(ve.mission.items) <= mission_capacity(problem.mission.firmware, ve.vehicle.kind.value)
        trig = [it for it in ve.mission.items if it.command == MAV_CMD_DO_SET_CAM_TRIGG_DIST]
        assert trig and len(trig) % 2 == 0 and trig[-1].param1 == 0 and trig[0].param1 > 0
    # every vehicle flies lanes, and shares follow capacity (equal quads: similar lane km)
    km = [v["lane_km"] for v in fig.vehicles.values()]
    assert all(k > 5 for k in km) and max(km) / min(km) < 1.5
    # the QGC single-vehicle baseline: about twice the time, and below the overlap at the edges
    b = fig.summary()["qgc_baseline"]
    assert b["time_to_finish_s"] > 1.5 * fig.survey_done_s and b["fraction_at_overlap"] < 0.95


def test_lanes_are_straight_and_parallel_within_each_cell(field_plan) -> None:
    _problem, pl, _ = field_plan
    for name, v in pl.diagnostics.mapping["vehicles"].items():
        tr = pl.trajectory(name)
        headings = {round(h % 180.0, 6) for h in v["lane_headings_deg"]}
        assert len(headings) <= 2  # one heading per region (at most a second region)
        for (t_on, t_off), pts in zip(v["triggers"], v["trigger_points"], strict=True):
            mask = (tr.t_s >= t_on) & (tr.t_s <= t_off)
            assert mask.sum() >= 2
            assert abs(tr.curvature_1_m[mask][:-1]).max() == 0.0  # straight while photographing
            x0, y0, x1, y1 = pts
            seg = math.hypot(x1 - x0, y1 - y0)
            d = abs((x1 - x0) * (tr.y_m[mask] - y0) - (y1 - y0) * (tr.x_m[mask] - x0)) / seg
            assert d.max() < 1e-6


def test_mixed_fleet_with_hole_and_no_fly_zone(mixed_fleet_mapping) -> None:
    problem = mixed_fleet_mapping.problem
    pl = plan(problem)
    assert pl.status == PlanStatus.EXACT
    ev = evaluate(problem, pl.trajectories)
    assert ev.all_ok
    export = prepare_export(problem, pl)
    fig = mapping_figures(problem, pl, [ve.waypoints for ve in export.vehicles])
    assert fig.overlap.overlap_met and fig.overlap.fraction_at_overlap == 1.0
    spacing = {n: v["spacing_m"] for n, v in pl.diagnostics.mapping["vehicles"].items()}
    assert spacing["fast"] != pytest.approx(spacing["slow"])  # each camera its own lanes


def test_mapping_is_deterministic(tmp_path: Path) -> None:
    p = load_scenario(tiny(tmp_path)).problem
    a, b = plan(p), plan(p)
    assert all((ta.x_m == tb.x_m).all() and (ta.t_s == tb.t_s).all()
               for ta, tb in zip(a.trajectories, b.trajectories, strict=True))


def test_a_vehicle_that_cannot_finish_says_so_before_flight(tmp_path: Path) -> None:
    p = load_scenario(tiny(tmp_path, t_min=3)).problem
    pl = plan(p)
    assert pl.status == PlanStatus.APPROXIMATE
    assert "q cannot finish its" in pl.diagnostics.reason
    assert pl.diagnostics.mapping["vehicles"]["q"]["can_finish"] is False


def test_given_heading_and_crosshatch(tmp_path: Path) -> None:
    p = load_scenario(tiny(tmp_path, t_min=30, extra="lane_heading_deg = 0\ncrosshatch = true")).problem
    pl = plan(p)
    heads = {round(h % 180) for h in pl.diagnostics.mapping["vehicles"]["q"]["lane_headings_deg"]}
    assert heads == {0, 90}  # north-south lanes and the cross pass east-west


def test_scenario_checks_for_mapping(tmp_path: Path) -> None:
    path = tiny(tmp_path)
    path.write_text(path.read_text().replace(CAM, '{ type = "disk", radius_m = 40 }'))
    with pytest.raises(ScenarioError, match=r"planner.*needs at least one vehicle with a camera"):
        load_scenario(path)
    path = tiny(tmp_path, extra="crosshatch = 1")
    with pytest.raises(ScenarioError, match="crosshatch"):
        load_scenario(path)
    path.write_text(tiny(tmp_path).read_text() + "[mission]\nside_overlap = 0.99\n")
    with pytest.raises(ScenarioError, match="side_overlap"):
        load_scenario(path)


def test_qgc_baseline_follows_qgc_rules(tmp_path: Path) -> None:
    p = load_scenario(tiny(tmp_path)).problem
    v = p.vehicles[0]
    s = qgc_survey(p, v, math.pi / 2)  # north-south transects over a 500 m wide field
    assert s.spacing_m == pytest.approx(120 * 0.3) and s.trigger_m == pytest.approx(80 * 0.25)
    # lines every spacing from the centre of a square grown by 2 km: those crossing x in [0, 500]
    half = 0.5 * (500 + 2000)
    xs = [250 - half + k * s.spacing_m for k in range(int(2 * half / s.spacing_m) + 1)]
    assert s.lanes == sum(1 for x in xs if 0 <= x <= 500)
    assert s.photos == math.ceil(s.survey_m / s.trigger_m)
    assert len(qgc_photos(s, v.footprint)) == pytest.approx(s.photos, abs=s.lanes + 1)  # type: ignore[arg-type]


def test_validate_says_when_the_fleet_lacks_the_capacity(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tic3_mav.cli import main

    text = (Path(__file__).parent.parent / "missions" / "small_field.toml").read_text()
    path = tmp_path / "small_field_mapping60.toml"
    path.write_text(text.replace('method = "tic3"', 'objective = "mapping"'))
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "NOT ENOUGH" in out and "28.8 km flyable" in out and "quad3      has no camera" in out
    assert "area / lane spacing: 39.9 km" in out  # 1.4375 km² / 36 m
    assert main(["validate", str(Path(__file__).parent.parent / "missions" / "small_field_mapping.toml")]) == 0
    assert ": enough" in capsys.readouterr().out


@pytest.mark.slow
def test_plan_and_report_a_mapping_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from tic3_mav.cli import main

    out = tmp_path / "plan"
    assert main(["plan", str(tiny(tmp_path, t_min=20)), "--out", str(out), "--no-mcap"]) == 0
    text = capsys.readouterr().out
    assert "mapping: 100.00 %" in text and "QGC Survey baseline" in text
    summary = json.loads((out / "summary.json").read_text())
    m = summary["mapping"]
    assert m["overlap"]["overlap_met"] and m["photos"] == sum(v["photos"] for v in m["vehicles"].values())
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mapping: 100.00 %" in text
    png = (out / "overlap_map.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "report.html").read_text()
    assert "Mapping: photogrammetric overlap" in page and "QGC Survey" in page


@settings(max_examples=6, deadline=None)
@given(st.floats(100, 350), st.floats(80, 200), st.floats(0, 180))
def test_no_path_enters_a_no_fly_zone_and_the_rest_is_mapped(zx: float, zy: float, heading: float) -> None:
    """Random no-fly zones and lane headings on a 500 x 300 m field: the paths keep out, the ground to map is mapped."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        zone = (f"[[no_fly]]\nname = \"z\"\npolygon = [[{zx}, {zy}], [{zx + 40}, {zy}], [{zx + 40}, {zy + 30}], "
                f"[{zx}, {zy + 30}]]\n")
        path = tiny(Path(d), t_min=30, extra=f"lane_heading_deg = {heading}")
        path.write_text(path.read_text().replace("[fleet]", zone + "[fleet]"))
        p = load_scenario(path).problem
    pl = plan(p)
    ev = evaluate(p, pl.trajectories)
    assert ev.check("no_fly").ok and ev.check("exit").ok, [c.line() for c in ev.checks]
    export = prepare_export(p, pl)
    assert export.waypoint_evaluation.check("no_fly").ok
    fig = mapping_figures(p, pl, [ve.waypoints for ve in export.vehicles], resolution_m=4.0)
    assert fig.overlap.fraction_at_overlap == 1.0


def test_the_camera_switches_on_and_off_at_the_planned_photo_stretches(field_plan) -> None:
    """The missions' DO_SET_CAM_TRIGG_DIST sit right after waypoints at the lanes' first photo and trigger-off
    points (added on the straight, with_points_at), so the first photo is taken on the lane's heading."""
    _, pl, export = field_plan
    for ve in export.vehicles:
        d = pl.diagnostics.mapping["vehicles"][ve.name]
        wp = ve.waypoints
        ons = [c.index for c in wp.camera if c.on]
        offs = [c.index for c in wp.camera if not c.on]
        assert len(ons) == len(d["trigger_points"]) == len(offs)
        for i_on, i_off, (x0, y0, x1, y1) in zip(ons, offs, d["trigger_points"], strict=True):
            assert math.hypot(wp.x_m[i_on] - x0, wp.y_m[i_on] - y0) < 1e-6
            assert math.hypot(wp.x_m[i_off] - x1, wp.y_m[i_off] - y1) < 1e-6
        assert ve.waypoints.expected_photos() == d["photos_expected"]


@pytest.mark.slow
@pytest.mark.sim
def test_the_flown_replay_confirms_the_planned_overlap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Mixed fleet: planned, flown on the mock autopilots (photos from their CAMERA_FEEDBACK), measured: within
    0.5 points of the plan, every flown check kept but one exit time. The multirotor 'fast' flies ArduCopter's
    S-curve timing (tic3_mav/copter_timing.py): its mission of 79 legs, median 15 m (U-turn vertices, photo-run
    ends), cannot keep the plan's constant speed, and it reaches its exit about 2 min late, as tic3 plan predicts
    and warns (ArduCopter 4.5.6 SITL flew this mission in 1,444 s against 1,320 s planned and 1,449 s predicted,
    docs/sitl.md): the planner's multirotor time model is what misses, not the missions."""
    import json

    from tic3_mav.cli import main

    out = tmp_path / "plan"
    scenario = Path(__file__).parent.parent / "missions" / "mixed_fleet_mapping.toml"
    assert main(["plan", str(scenario), "--out", str(out), "--no-mcap"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    late = [w for w in summary["warnings"] if w.startswith("fast: flown open loop by ArduCopter")]
    assert len(late) == 1
    predicted_late_s = float(late[0].split("predicted to reach the exit +")[1].split(" s")[0])
    main(["simulate", str(out)])
    capsys.readouterr()
    doc = json.loads((out / "replay.json").read_text())
    m = doc["mapping"]
    assert m["overlap"]["photos"] > 500
    assert abs(m["difference_points"]) <= 0.5 and m["overlap"]["fraction_at_overlap"] >= 0.995
    assert all(c["ok"] for c in doc["checks"] if c["name"] != "exit")
    flown = {v["vehicle"]: v for v in doc["vehicles"]}
    assert flown["slow"]["within_exit_tolerance"] and flown["fast"]["exit_error_m"] < 5.0
    assert flown["fast"]["exit_time_error_s"] == pytest.approx(predicted_late_s, abs=30.0)
