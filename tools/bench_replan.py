#!/usr/bin/env python3
"""Open loop beside closed loop on the mock fleet: the rows of issue 17, same faults and seed, one run each.

Plans the paper scenario and the small field once (``tic3 plan --work``: the same plans on any machine), then
for each row runs ``tic3 simulate`` without and with ``--replan`` and reads replay.json: flown coverage, every
vehicle's exit time error, the flown checks, the re-plans (trigger, predicted coverage before/after, wall time
against the budget, sent/kept). Prints a markdown table and writes it with the machine to docs/replan_bench.md
(included by docs/replanning.md) and the raw rows to docs/replan_bench.json.

    python tools/bench_replan.py                 # every row (long: the paper plan flies 7.4 h of mission time)
    python tools/bench_replan.py --rows small    # only the small-field rows
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import io
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tic3_mav.cli import main  # noqa: E402


def _tic3(*args: str) -> int:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        return main(list(args))


def _zone_file(folder: Path, vehicle: str, t_s: float, side_m: float, out: Path) -> Path:
    """A side x side square centred on where ``vehicle``'s plan has it at ``t_s`` (across its path)."""
    import numpy as np

    from tic3_mav.export.folder import read_plan_folder

    scenario, plan = read_plan_folder(folder)
    tr = next(t for t in plan.trajectories if t.vehicle == vehicle)
    x, y = float(np.interp(t_s, tr.t_s, tr.x_m)), float(np.interp(t_s, tr.t_s, tr.y_m))
    h = side_m / 2
    ring = [scenario.frame.point_to_wgs84(x + dx, y + dy) for dx, dy in ((-h, -h), (h, -h), (h, h), (-h, h), (-h, -h))]
    doc = {"type": "Feature", "properties": {"name": "popup"},
           "geometry": {"type": "Polygon", "coordinates": [[[lon, lat] for lat, lon in ring]]}}
    out.write_text(json.dumps(doc), encoding="utf-8")
    return out


def _run(folder: Path, faults: list[str], *, closed: bool, work: float | None, budget: float, every: float
         ) -> dict[str, Any]:
    args = ["simulate", str(folder), "--no-mcap", "--quiet", "--wall-limit", "3600", *faults]
    if closed:
        args += ["--replan", "--replan-budget", str(budget), "--replan-every", str(every)]
        if work is not None:
            args += ["--replan-work", str(work)]
    t0 = time.monotonic()
    rc = _tic3(*args)
    doc = json.loads((folder / "replay.json").read_text())
    exits = {v["vehicle"]: ("lost" if v.get("lost_t_s") is not None else v["exit_time_error_s"])
             for v in doc["vehicles"]}
    return {"rc": rc, "wall_s": time.monotonic() - t0, "coverage": doc["fleet"]["coverage_fraction"],
            "exits_s": exits, "checks": {c["name"]: c["ok"] for c in doc["checks"]},
            "failed": [f"{c['name']}: {c['detail']}" for c in doc["checks"] if not c["ok"]],
            "replans": doc.get("replans") or [],
            "speed_commands": (doc.get("controller") or {}).get("speed_commands", 0)}


def lost_bound_table(folder: Path, lost: str, t_s: float) -> str:
    """What the survivors could still add after ``lost`` drops out at ``t_s`` (markdown), from the plan alone:
    each survivor's swept-area capacity from t (2 r v_max (T + α_t − t) + π r², v_max its band's top), the
    unseen ground it can reach at all (an ellipse with foci its position and its exit, grown by r), what its
    current plan adds, and the bound on any re-plan's gain: Σ min(capacity, reachable) − what the plans add."""
    import math

    import numpy as np
    from shapely import affinity
    from shapely.geometry import Point

    from tic3_mav.evaluate import covered_geometry
    from tic3_mav.export.folder import read_plan_folder
    from tic3_mav.trajectory import Trajectory

    scenario, plan = read_plan_folder(folder)
    pb = scenario.problem
    area = pb.area_m2
    trs = {tr.vehicle: tr for tr in plan.trajectories}

    def cut(tr: Trajectory, a: float, b: float) -> Trajectory:
        k = (tr.t_s >= a) & (tr.t_s <= b)
        return Trajectory(tr.vehicle, tr.t_s[k], tr.x_m[k], tr.y_m[k], tr.heading_rad[k], tr.curvature_1_m[k])

    seen = covered_geometry(pb, [cut(tr, -math.inf, t_s) for tr in trs.values()])
    surv = [n for n in trs if n != lost]
    full = covered_geometry(pb, list(trs.values())).area / area
    keep = covered_geometry(pb, [cut(trs[n], t_s, math.inf) for n in surv], already_covered=seen).area / area
    unseen = pb.area.difference(seen)
    lost_share = full - keep
    rows = ["| survivor | capacity from t (% of Ω) | reachable unseen (% of Ω) | of it the lost one's ground | "
            "its plan adds (points) |", "|---|---|---|---|---|"]
    bound = 0.0
    lost_ground = covered_geometry(pb, [cut(trs[lost], t_s, math.inf)]).difference(
        covered_geometry(pb, [cut(trs[n], t_s, math.inf) for n in surv], already_covered=seen))
    for n in surv:
        v, tr = pb.vehicle(n), trs[n]
        r = v.footprint_radius_m
        i = min(int(np.searchsorted(tr.t_s, t_s)), len(tr.t_s) - 1)
        sx, sy, ex, ey = float(tr.x_m[i]), float(tr.y_m[i]), v.exit.x_m, v.exit.y_m
        left = max(0.0, v.exit.t_s + v.exit.time_tolerance_s - t_s)
        length = v.speed_band_m_s[1] * left + v.exit.distance_tolerance_m
        c = 0.5 * math.hypot(ex - sx, ey - sy)
        ax = max(0.5 * length, c)
        ell = affinity.scale(Point(0, 0).buffer(1.0, quad_segs=64), max(ax, 1e-3),
                             max(math.sqrt(ax * ax - c * c), 1e-3))
        ell = affinity.rotate(ell, math.atan2(ey - sy, ex - sx), origin=(0, 0), use_radians=True)
        reach = affinity.translate(ell, 0.5 * (sx + ex), 0.5 * (sy + ey)).buffer(r, quad_segs=32).intersection(unseen)
        cap = (2 * r * v.speed_band_m_s[1] * left + math.pi * r * r) / area
        own = covered_geometry(pb, [cut(tr, t_s, math.inf)], already_covered=seen).area / area - seen.area / area
        bound += min(cap, reach.area / area)
        rows.append(f"| {n} | {100 * cap:.2f} | {100 * reach.area / area:.2f} | "
                    f"{100 * reach.intersection(lost_ground).area / area:.2f} | {100 * own:.2f} |")
    adds = keep - seen.area / area
    return (f"**{lost} lost at t = {t_s:.0f} s — what the survivors could add** (from the plan: planned "
            f"{100 * full:.2f} %, seen by t {100 * seen.area / area:.2f} %; {lost} would have added "
            f"{100 * lost_share:.2f} points after t, half of it is {50 * lost_share:.2f}):\n\n" + "\n".join(rows)
            + "\n\n"
            f"Bound on the survivors' new coverage after t: Σ min(capacity, reachable) = {100 * bound:.2f} points; "
            f"their current plans add {100 * adds:.2f}, so no re-plan can win back more than "
            f"{100 * (bound - adds):.2f} points. "
            f"Winning back half of {lost}'s share needs {100 * (adds + lost_share / 2):.2f} points, "
            f"{100 * (adds + lost_share / 2) / bound:.0f} % of that bound, where the current plans reach "
            f"{100 * adds / bound:.0f} %.")


def main_(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", choices=("all", "paper", "small"), default="all")
    ap.add_argument("--plan-work", type=float, default=10.0, help="tic3 plan --work for both plans (default 10)")
    ap.add_argument("--replan-work", type=float, default=None,
                    help="a fixed work per re-plan (default: none, the planner gets the wall-time budget)")
    ap.add_argument("--replan-budget", type=float, default=10.0, help="wall budget per re-plan (default 10)")
    ap.add_argument("--replan-every", type=float, default=1800.0, help="--replan-every of the closed loop (1800)")
    ap.add_argument("--only", default=None, help="only the cases whose name contains this text")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "replan_bench.md")
    a = ap.parse_args(argv)
    start_load = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="bench_replan_"))
    rows: list[dict[str, Any]] = []
    folders = {}
    for key, scen in (("paper", "tic3_paper.toml"), ("small", "small_field.toml")):
        if a.rows in ("all", key):
            folders[key] = tmp / key
            assert _tic3("plan", str(ROOT / "missions" / scen), "--out", str(folders[key]), "--work",
                         str(a.plan_work), "--no-mcap", "--quiet") == 0
    cases: list[tuple[str, str, list[str]]] = []
    if "paper" in folders:
        zone = _zone_file(folders["paper"], "uav1", 2700.0, 30_000.0, tmp / "popup.geojson")
        cases += [("paper", "no fault", []), ("paper", "uav2 lost at 3000 s", ["--lose", "uav2@3000"]),
                  ("paper", "wind 20 m/s from 270°", ["--wind", "20@270"]),
                  ("paper", "tactical 1.036x", ["--speed", "tactical@1.036"]),
                  ("paper", "30x30 km no-fly at 2400 s across uav1", ["--no-fly-at", f"{zone}@2400"])]
    if "small" in folders:
        cases += [("small", "no fault", []), ("small", "quad2 lost at 480 s", ["--lose", "quad2@480"]),
                  ("small", "quad1 slow 0.8x", ["--speed", "quad1@0.8"]),
                  ("small", "quad3 fast 1.036x", ["--speed", "quad3@1.036"])]
    for key, name, faults in cases:
        if a.only and a.only not in name:
            continue
        for closed in (False, True):
            if not faults and closed:
                continue
            r = _run(folders[key], faults, closed=closed, work=a.replan_work, budget=a.replan_budget,
                     every=a.replan_every if key == "paper" else 300.0)
            r.update(scenario=key, case=name, loop="closed" if closed else "open")
            rows.append(r)
            print(f"{key:6} {name:38} {r['loop']:6} coverage {100 * r['coverage']:6.2f} %  exits {r['exits_s']}  "
                  f"failed {r['failed']}  replans {len(r['replans'])}", flush=True)
    lines = ["| scenario | fault | loop | flown coverage | exit time errors (s) | hard-constraint checks | re-plans "
             "(sent/kept, stopped at the budget; max wall s; all within budget) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        ex = ", ".join(f"{k} {v if isinstance(v, str) else f'{v:+.0f}'}" for k, v in r["exits_s"].items())
        hard = [n for n, ok in r["checks"].items() if n in ("no_fly", "no_fly_new", "separation") and not ok]
        ok = "exit ok" if r["checks"].get("exit", True) else "**exit FAIL**"
        rp = r["replans"]
        stopped = sum(1 for x in rp if (x.get("kept") or "").startswith("current missions kept: no plan within"))
        rp_text = "–" if not rp else (f"{sum(x['sent'] for x in rp)}/{sum(not x['sent'] for x in rp)}, {stopped} "
                                      f"stopped; {max(x['wall_s'] for x in rp):.1f} s; "
                                      f"{'yes' if all(x['within_budget'] for x in rp) else '**no**'}")
        lines.append(f"| {r['scenario']} | {r['case']} | {r['loop']} | {100 * r['coverage']:.2f} % | {ex} | "
                     f"{'violations: ' + ', '.join(hard) if hard else 'none violated'}; {ok} | {rp_text} |")
    machine = (f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python "
               f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f} at the end (shared machine: "
               "wall times are inflated; coverage and exits are deterministic for the same plans and work)")
    work = f"--replan-work {a.replan_work:g}" if a.replan_work is not None else "the planner on the wall clock"
    load0 = os.getloadavg()
    text = (f"Measured {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC by tools/bench_replan.py (plans --work "
            f"{a.plan_work:g}, re-plans: {work}, budget {a.replan_budget:g} s, --replan-every "
            f"{a.replan_every:g} s (paper) / 300 s (small field)); {machine}; load average at the start "
            f"{start_load:.1f}.\n\n" + "\n".join(lines) + "\n")
    if "paper" in folders and (not a.only or "lost" in a.only):
        text += "\n" + lost_bound_table(folders["paper"], "uav2", 3000.0) + "\n"
    del load0
    print(text)
    a.out.write_text(text, encoding="utf-8")
    a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1, default=str) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())
