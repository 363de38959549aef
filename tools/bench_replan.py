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


def _run(folder: Path, faults: list[str], *, closed: bool, work: float, budget: float, every: float
         ) -> dict[str, Any]:
    args = ["simulate", str(folder), "--no-mcap", "--quiet", "--wall-limit", "3600", *faults]
    if closed:
        args += ["--replan", "--replan-budget", str(budget), "--replan-work", str(work), "--replan-every", str(every)]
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


def main_(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", choices=("all", "paper", "small"), default="all")
    ap.add_argument("--plan-work", type=float, default=10.0, help="tic3 plan --work for both plans (default 10)")
    ap.add_argument("--replan-work", type=float, default=3.0, help="work per re-plan (default 3)")
    ap.add_argument("--replan-budget", type=float, default=10.0, help="wall budget per re-plan (default 10)")
    ap.add_argument("--replan-every", type=float, default=1800.0, help="--replan-every of the closed loop (1800)")
    ap.add_argument("--only", default=None, help="only the cases whose name contains this text")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "replan_bench.md")
    a = ap.parse_args(argv)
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
             "(sent/kept, max wall s) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        ex = ", ".join(f"{k} {v if isinstance(v, str) else f'{v:+.0f}'}" for k, v in r["exits_s"].items())
        hard = [n for n, ok in r["checks"].items() if n in ("no_fly", "no_fly_new", "separation") and not ok]
        ok = "exit ok" if r["checks"].get("exit", True) else "**exit FAIL**"
        rp = r["replans"]
        rp_text = "–" if not rp else (f"{sum(x['sent'] for x in rp)}/{sum(not x['sent'] for x in rp)}, "
                                      f"{max(x['wall_s'] for x in rp):.1f}")
        lines.append(f"| {r['scenario']} | {r['case']} | {r['loop']} | {100 * r['coverage']:.2f} % | {ex} | "
                     f"{'violations: ' + ', '.join(hard) if hard else 'none violated'}; {ok} | {rp_text} |")
    machine = (f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python "
               f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f} at the end (shared machine: "
               "wall times are inflated; coverage and exits are deterministic for the same plans and work)")
    text = (f"Measured {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC by tools/bench_replan.py (plans --work "
            f"{a.plan_work:g}, re-plans --replan-work {a.replan_work:g}, budget {a.replan_budget:g} s, --replan-every "
            f"{a.replan_every:g} s (paper) / 300 s (small field)); {machine}.\n\n"
            + "\n".join(lines) + "\n")
    print(text)
    a.out.write_text(text, encoding="utf-8")
    a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1, default=str) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())
