"""tools/bench_paper.py: the scaled fleets it builds, and the table it prints for each kind of row."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest
from shapely.geometry import Point

from tic3_mav.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_paper", ROOT / "tools" / "bench_paper.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["bench_paper"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def paper():
    return load_scenario(ROOT / "missions" / "tic3_paper.toml").problem


@pytest.mark.parametrize("copies", [2, 4])
def test_scaled_problem_is_copies_of_the_paper(bench, paper, copies):
    p = bench.scaled_problem(paper, copies)
    assert len(p.vehicles) == 4 * copies and len(p.no_fly) == copies
    assert p.area_m2 == pytest.approx(copies * paper.area_m2)
    assert p.sweep_ceiling_fraction == pytest.approx(paper.sweep_ceiling_fraction)
    names = [v.name for v in p.vehicles]
    assert len(set(names)) == len(names) and len({v.sysid for v in p.vehicles}) == len(names)
    assert max(v.sysid for v in p.vehicles) <= 255
    for v in p.vehicles:
        assert p.area.buffer(1.0).covers(Point(v.entry.x_m, v.entry.y_m))
        assert p.area.buffer(1.0).covers(Point(v.exit.x_m, v.exit.y_m))
        assert not any(z.polygon.contains(Point(v.entry.x_m, v.entry.y_m)) for z in p.no_fly)
    last = p.vehicle(f"uav1_{copies}")
    assert last.entry.x_m - paper.vehicle("uav1").entry.x_m == pytest.approx((copies - 1) * 400_000.0)
    assert bench.scaled_problem(paper, 1) is paper


def test_rows_say_what_happened(bench):
    run = bench.Run("tic3 x", "tic3", {"horizon_steps": 2}, 10.0)
    missing = bench._fmt_row(run, {"missing": "the TIC³ planner is not committed yet", "wall_s": 1.0})
    assert "not run" in missing and "not committed" in missing
    err = bench._fmt_row(run, {"error": "exit 1: boom", "wall_s": 2.0})
    assert "error: exit 1: boom" in err
    ok = bench._fmt_row(run, {"coverage": 0.8, "ceiling": 0.959, "plan_s": 9.5, "wall_s": 11.0,
                              "peak_rss_mb": 300.0, "failed": [], "status": "exact",
                              "stages": "start 77.6 → layout 80.0 → RHC +0.0 (1 re-plans)"})
    cells = [c.strip() for c in ok.strip("|").split("|")]
    assert cells[3] == "80.0" and cells[4] == f"{80 / 0.959:.1f}" and cells[5] == "—"
    assert cells[10] == "all ok (exact)" and cells[11].startswith("start 77.6")
    assert len(cells) == bench.HEADER.splitlines()[0].count("|") - 1
    bad = bench._fmt_row(run, {"coverage": 0.8, "ceiling": 0.959, "plan_s": 9.5, "wall_s": 11.0,
                               "peak_rss_mb": 300.0, "failed": ["separation"], "status": "approximate"})
    assert "FAIL: separation" in bad
    assert not math.isnan(float(cells[9]))
    for row in (missing, err, bad):
        assert row.count("|") == ok.count("|")


def test_worker_runs_the_lawnmower_in_process(bench):
    # The same code path the subprocess runs, on a tiny budget: it plans and measures exactly.
    res = bench.worker({"scenario": str(ROOT / "missions" / "tic3_paper.toml"), "method": "lawnmower",
                        "settings": {}, "time_limit_s": 2.0, "copies": 1})
    assert res["vehicles"] == 4 and res["failed"] == [] and 0.5 < res["coverage"] < res["ceiling"]
    unknown = bench.worker({"scenario": str(ROOT / "missions" / "tic3_paper.toml"), "method": "tic3",
                            "settings": {"no_such_setting": 1}, "time_limit_s": 2.0, "copies": 1})
    assert "not known" in unknown["error"]
