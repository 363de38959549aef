"""tic3_mav.report and ``tic3 report``: pictures render and are not blank, the page is self-contained."""

from __future__ import annotations

import io
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.image import imread

from tests.report_fixtures import mission_from_trajectory, small_field_plan, synthetic_plan, wobble
from tic3_mav.cli import main
from tic3_mav.evaluate import coverage_fraction
from tic3_mav.report import ReportInput, format_table, render_report, summarise, waypoint_path
from tic3_mav.report.figures import UNCOVERED_COLOUR, nice_length_km
from tic3_mav.report.flown import flown_tracks
from tic3_mav.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "missions" / "small_field.toml")


@pytest.fixture(scope="module")
def report_input(scenario):
    p = scenario.problem
    plan = small_field_plan(p)
    missions = tuple(mission_from_trajectory(p, tr) for tr in plan.trajectories)
    return ReportInput(scenario.name, p, plan, missions, (), scenario.description)


@pytest.fixture(scope="module")
def replay_input(report_input):
    flown = tuple(wobble(tr, 8.0, seed=i) for i, tr in enumerate(report_input.plan.trajectories))
    r = report_input
    return ReportInput(r.name, r.problem, r.plan, r.missions, flown, r.description, "replay.json")


@pytest.fixture(scope="module")
def rendered(report_input):
    return render_report(report_input)


def _pixels(png: bytes) -> np.ndarray:
    return imread(io.BytesIO(png), format="png")


def _blend(hex_colour: str, alpha: float, under: str = "#F7F7F7") -> np.ndarray:
    def rgb(h: str) -> np.ndarray:
        return np.array([int(h[i:i + 2], 16) / 255 for i in (1, 3, 5)])

    return alpha * rgb(hex_colour) + (1 - alpha) * rgb(under)


@pytest.mark.parametrize("name", ["coverage_map.png", "coverage_time.png"])
def test_pictures_are_real_pngs_and_not_blank(rendered, name):
    png = rendered.files[name]
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(png) > 20_000
    img = _pixels(png)
    h, w = img.shape[:2]
    assert w >= 800 and h >= 450
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.05  # not a flat canvas
    colours = {tuple(c) for c in (rgb[::3, ::3].reshape(-1, 3) * 32).astype(int)}
    assert len(colours) >= 12  # several distinct colours: lines, fills, text


def test_map_highlights_the_uncovered_part(scenario, report_input):
    """A plan that skips the east arm leaves a large amber region; the full plan leaves almost none."""
    p = scenario.problem
    half = synthetic_plan(p.with_vehicles(["quad1"]), {"quad1": (40, 660, 40, 1360, True)})
    inp_half = ReportInput("half", p, half)
    amber = _blend(UNCOVERED_COLOUR, 0.45)

    def amber_share(inp: ReportInput) -> float:
        from tic3_mav.report import coverage_map_png

        rgb = _pixels(coverage_map_png(inp))[..., :3]
        return float(np.mean(np.all(np.abs(rgb - amber) < 0.03, axis=-1)))

    assert amber_share(inp_half) > 4 * amber_share(report_input)
    assert amber_share(inp_half) > 0.05


def test_html_is_self_contained_and_has_the_table(rendered, report_input):
    page = rendered.files["report.html"].decode("utf-8")
    assert page.startswith("<!DOCTYPE html>")
    assert "http://" not in page and "https://" not in page
    assert "<link" not in page and "src=\"//" not in page
    assert page.count("data:image/png;base64,") == 2
    assert "<table class=\"summary\">" in page and "<svg id=\"map\"" in page
    for tr in report_input.plan.trajectories:
        assert f">{tr.vehicle}<" in page
    for c in rendered.summary.evaluation.checks:
        assert f"<td>{c.name}</td>" in page
    assert "no basemap" in page
    embedded = page.split('id="report-data">', 1)[1].split("</script>", 1)[0]
    assert json.loads(embedded)["coverage_fraction"] == pytest.approx(rendered.summary.coverage_fraction)
    assert page.count("class=\"L-wp V-quad1 wpt\"") == len(waypoint_path(report_input.problem,
                                                                           report_input.missions[0]))


def test_summary_numbers_are_the_exact_ones(report_input, rendered):
    s = rendered.summary
    p = report_input.problem
    exact = coverage_fraction(p, report_input.plan.trajectories)
    assert s.coverage_fraction == pytest.approx(exact, abs=1e-12)
    assert 0.5 < exact <= 1.0
    assert s.timeline is not None
    assert np.all(np.diff(s.timeline.fleet) >= -1e-9)
    assert s.timeline.fleet[-1] == pytest.approx(exact, abs=1e-3)
    for r, m, tr in zip(s.rows, report_input.missions, report_input.plan.trajectories, strict=True):
        assert r.vehicle == m.vehicle == tr.vehicle
        assert r.waypoints == len(m.items) - 1  # everything but ArduPilot's home at seq 0
        assert r.path_length_m == pytest.approx(tr.length_m)
        assert r.task_s == pytest.approx(1200.0)
        assert r.exit_error_m == pytest.approx(0.0, abs=1e-6)
    assert s.waypoint_coverage_fraction is not None and s.waypoint_coverage_fraction <= exact + 0.01


def test_terminal_table(rendered):
    text = format_table(rendered.summary)
    lines = text.splitlines()
    header = next(line for line in lines if line.startswith("vehicle"))
    for col in ("type", "waypoints", "path km", "flight/task min", "exit error", "coverage %"):
        assert col in header
    for name in ("quad1", "quad2", "quad3"):
        assert any(line.startswith(name) for line in lines)
    for label in ("fleet coverage", "min separation", "no-fly intrusion", "planner"):
        assert any(line.startswith(label) for line in lines)
    # the synthetic plan crosses the farmyard: the check must say so
    assert any("FAIL no_fly" in line for line in lines)
    assert f"{100 * rendered.summary.coverage_fraction:.1f} % of Ω" in text


def test_replay_adds_flown_tracks(replay_input):
    out = render_report(replay_input)
    s = out.summary
    assert s.flown_evaluation is not None and s.flown_timeline is not None
    assert all(r.flown_coverage_fraction is not None for r in s.rows)
    text = format_table(s)
    assert "flown %" in text and "constraint checks (flown tracks)" in text
    page = out.files["report.html"].decode()
    assert "L-flown" in page and "Flown tracks (replay)" in page
    assert np.asarray(_pixels(out.files["coverage_time.png"])).std() > 0.05
    json.dumps(s.to_dict())  # serialisable, no NaN/inf surprises
    assert "Infinity" not in json.dumps(s.to_dict())


def test_flown_tracks_from_local_and_wgs84(scenario):
    p = scenario.problem
    t = [0.0, 10.0, 20.0, 30.0]
    x = [30.0, 30.0, 130.0, 130.0]
    y = [30.0, 150.0, 150.0, 30.0]
    lat, lon = p.frame.to_wgs84(np.array(x), np.array(y))
    doc = {"vehicles": {
        "quad1": {"track": {"t_s": t, "x_m": x, "y_m": y}},
        "quad2": {"track": [{"t_s": a, "lat_deg": b, "lon_deg": c} for a, b, c in zip(t, lat, lon, strict=True)]},
        "stranger": {"track": {"t_s": t, "x_m": x, "y_m": y}},
    }}
    trs = flown_tracks(doc, p)
    assert [tr.vehicle for tr in trs] == ["quad1", "quad2"]
    for tr in trs:
        assert np.allclose(tr.x_m, x, atol=1e-6) and np.allclose(tr.y_m, y, atol=1e-6)
    from tic3_mav.errors import ExportError

    with pytest.raises(ExportError, match=r"quad1.*t_s"):
        flown_tracks({"vehicles": {"quad1": {"track": {"x_m": x, "y_m": y}}}}, p)
    # the sim's replay.json shape: a list of vehicles, one never flew, one did not finish
    notes: list[str] = []
    trs = flown_tracks({"vehicles": [
        {"vehicle": "quad1", "completed": False, "track": {"t_s": t, "x_m": x, "y_m": y, "heading_rad": [0.0] * 4},
         "fence_breaches": [{"polygon": 1}]},
        {"vehicle": "quad2", "completed": False, "track": {"t_s": [], "x_m": [], "y_m": [], "heading_rad": []}},
    ]}, p, notes=notes)
    assert [tr.vehicle for tr in trs] == ["quad1"] and np.all(trs[0].heading_rad == 0.0)
    assert any("quad2" in n and "no flown track" in n for n in notes)
    assert any("quad1" in n and "did not complete" in n for n in notes)
    assert any("quad1" in n and "geofence 1 time" in n for n in notes)


def test_waypoints_in_local_frame_round_trip(report_input):
    p = report_input.problem
    tr = report_input.plan.trajectories[0]
    wp = waypoint_path(p, report_input.missions[0])
    assert math.hypot(wp.x_m[0] - tr.x_m[0], wp.y_m[0] - tr.y_m[0]) < 0.05  # 1e-7 degree rounding
    assert math.hypot(wp.x_m[-1] - tr.x_m[-1], wp.y_m[-1] - tr.y_m[-1]) < 0.05


def test_nice_scale_bar_lengths():
    assert nice_length_km(400) == 50
    assert nice_length_km(1.5) == 0.2
    assert nice_length_km(12) == 2
    for span in np.geomspace(0.01, 5000, 40):
        v = nice_length_km(float(span))
        assert span / 12.5 - 1e-9 <= v <= span / 5 + 1e-9


def test_summarise_handles_vehicle_without_mission(scenario):
    p = scenario.problem
    plan = small_field_plan(p)
    missions = (mission_from_trajectory(p, plan.trajectories[0]),)
    s = summarise(ReportInput("x", p, plan, missions))
    assert s.rows[0].waypoints is not None and s.rows[1].waypoints is None


def test_report_command_rejects_a_non_plan_folder(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) != 0
    err = capsys.readouterr().err
    assert "missing" in err and "Traceback" not in err
    assert main(["report", str(tmp_path)]) != 0
    assert "plan.json" in capsys.readouterr().err


def test_mcap_summary_uses_a_real_reader(tmp_path):
    from mcap.writer import Writer

    from tic3_mav.commands.report import mcap_summaries

    with (tmp_path / "plan.mcap").open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("foxglove.LocationFix", "jsonschema", b"{}")
        cid = w.register_channel("/uav1/fix", "json", sid)
        for k in range(5):
            w.add_message(cid, log_time=1_000_000_000 * (k + 1), data=b"{}", publish_time=1_000_000_000 * (k + 1))
        w.finish()
    ((s, text),) = mcap_summaries(tmp_path)
    assert s["message_count"] == 5
    assert any(c["topic"] == "/uav1/fix" and c["message_count"] == 5 for c in s["channels"])
    assert s["duration_s"] == pytest.approx(4.0)
    assert "/uav1/fix" in text
    (tmp_path / "broken.mcap").write_bytes(b"\x89MCAP0\r\nnot really")
    from tic3_mav.errors import ExportError

    with pytest.raises(ExportError, match=r"broken\.mcap"):
        mcap_summaries(tmp_path)




@pytest.fixture
def plan_folder(tmp_path, scenario):
    from tic3_mav.evaluate import evaluate
    from tic3_mav.export.folder import write_plan_folder

    plan = small_field_plan(scenario.problem)
    out = tmp_path / "small"
    write_plan_folder(out, scenario, plan, evaluate(scenario.problem, plan.trajectories))
    return out


@pytest.mark.slow
def test_report_command_on_a_plan_folder(plan_folder, capsys):
    assert main(["report", str(plan_folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for name in ("coverage_map.png", "coverage_time.png", "report.html"):
        f = plan_folder / name
        assert f.is_file() and f.stat().st_size > 10_000
        assert str(f) in doc["files"]
    assert doc["replay"] is None and doc["flown_coverage_fraction"] is None
    assert [v["vehicle"] for v in doc["vehicles"]] == ["quad1", "quad2", "quad3"]
    assert all(v["waypoints"] and v["waypoints"] > 2 for v in doc["vehicles"])  # read from DIR/<vehicle>.plan
    assert 0.5 < doc["coverage_fraction"] <= 1.0
    assert doc["waypoint_coverage_fraction"] == pytest.approx(doc["coverage_fraction"], abs=0.02)
    page = (plan_folder / "report.html").read_text(encoding="utf-8")
    assert "https://" not in page and "http://" not in page

    assert main(["report", str(plan_folder), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    (plan_folder / "quad2.plan").rename(plan_folder / "quad2.plan.bak")
    assert main(["report", str(plan_folder), "--json"]) == 0
    cap = capsys.readouterr()
    assert "quad2.plan" in cap.err and all(v["waypoints"] is None for v in json.loads(cap.out)["vehicles"])
    (plan_folder / "quad2.plan.bak").rename(plan_folder / "quad2.plan")
    assert main(["report", str(plan_folder)]) == 0
    out = capsys.readouterr().out
    assert "fleet coverage" in out and "quad2" in out and "wrote" in out


@pytest.mark.slow
def test_report_command_adds_the_replay(plan_folder, scenario, capsys):
    from tic3_mav.export.folder import read_plan_folder

    _, plan = read_plan_folder(plan_folder)
    vehicles = {}
    for i, tr in enumerate(plan.trajectories):
        f = wobble(tr, 6.0, seed=i)
        lat, lon = scenario.problem.frame.to_wgs84(f.x_m, f.y_m)
        vehicles[tr.vehicle] = {"track": {"t_s": f.t_s.tolist(), "lat_deg": lat.tolist(), "lon_deg": lon.tolist()}}
    (plan_folder / "replay.json").write_text(json.dumps({"vehicles": vehicles}))
    assert main(["report", str(plan_folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["replay"].endswith("replay.json")
    assert doc["flown_coverage_fraction"] == pytest.approx(doc["coverage_fraction"], abs=0.05)
    assert all(v["flown_coverage_fraction"] is not None for v in doc["vehicles"])
    assert main(["report", str(plan_folder), "--json", "--no-replay"]) == 0
    assert json.loads(capsys.readouterr().out)["replay"] is None

    (plan_folder / "replay.json").write_text("{not json")
    assert main(["report", str(plan_folder)]) != 0
    err = capsys.readouterr().err
    assert "replay.json" in err and "Traceback" not in err


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x_split=st.floats(300, 1200), spacing=st.floats(1.2, 3.0), vertical=st.booleans())
def test_summary_invariants_for_random_lawnmowers(scenario, x_split, spacing, vertical):
    """Fleet coverage lies between the best single vehicle and the sum of all; the timeline ends on it."""
    p = scenario.problem
    plan = synthetic_plan(p, {"quad1": (40, x_split, 40, 560, vertical), "quad2": (x_split, 1460, 40, 560, vertical),
                              "quad3": (40, 660, 600, 1360, vertical)}, spacing_factor=spacing)
    s = summarise(ReportInput("r", p, plan), timeline_points=12)
    per = [r.coverage_fraction for r in s.rows]
    assert max(per) - 1e-9 <= s.coverage_fraction <= min(1.0, sum(per)) + 1e-9
    assert s.timeline is not None
    assert s.timeline.fleet[-1] == pytest.approx(s.coverage_fraction, abs=2e-3)
    for name, series in s.timeline.per_vehicle.items():
        assert np.all(np.diff(series) >= -1e-9)
        assert series[-1] == pytest.approx(next(r.coverage_fraction for r in s.rows if r.vehicle == name), abs=2e-3)


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_html_map_script_runs_and_zooms_pans_toggles(tmp_path, rendered):
    """Run the page's own script in node against a minimal DOM stand-in and drive its handlers."""
    page = tmp_path / "report.html"
    page.write_bytes(rendered.files["report.html"])
    out = subprocess.run(["node", str(ROOT / "tests" / "report_dom_stub.js"), str(page)], capture_output=True,
                         text=True, timeout=60, check=True).stdout
    r = json.loads(out)
    vb0, vb1, vb2, vb3 = ([float(v) for v in r[k].split()] for k in ("vb0", "vb1", "vb2", "vb3"))
    assert vb1[2] < vb0[2] and vb1[3] < vb0[3]  # wheel up zooms in
    assert vb2[2] == pytest.approx(vb1[2]) and vb2[0] < vb1[0]  # dragging right pans without zooming
    assert vb3 == pytest.approx(vb0)  # double-click resets
    assert "km east" in r["readout"] and r["hidden"] > 0 and r["hidden_vehicle"] == "V-quad1"
    assert float(r["wp_r"]) > 0 and float(r["sw"]) > 0
