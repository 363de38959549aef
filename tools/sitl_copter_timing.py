"""Fly one small-field multirotor mission of a tic3 plan on ArduCopter SITL and compare the flown time with the
plan's and with tic3's prediction of ArduCopter's timing (tic3_mav.export.flown_timing / copter_timing).

Needs an ArduPilot tree with SITL built (docs/sitl.md): ``TIC3_SITL_DIR=/path/to/ardupilot``. Uses the SITL harness
of tests/test_sitl.py (one instance on a free ``-I``, 127.0.0.1, stopped at the end).

    TIC3_SITL_DIR=... python tools/sitl_copter_timing.py OUT_DIR [--method tic3] [--vehicle 0] [--speedup 20]
        [--param ANGLE_MAX=4500 ...]

Prints one JSON line: items, commanded speed, planned / predicted / flown seconds from the start to the last
waypoint's arrival, and the ground speed (max, mean, median of 1 s samples).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests import test_sitl as harness
from tests.conftest import MISSIONS, make_plan_folder
from tic3_mav.evaluate import evaluate
from tic3_mav.export.bundle import prepare_export
from tic3_mav.export.flown_timing import commanded_speed_m_s, predict_flown
from tic3_mav.export.folder import load_missions, read_plan_folder


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--method", default="tic3")
    ap.add_argument("--vehicle", type=int, default=0, help="index of the mission in the plan folder")
    ap.add_argument("--speedup", type=int, default=20)
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE, an ArduCopter parameter")
    a = ap.parse_args()
    if not harness.SITL_DIR:
        print("TIC3_SITL_DIR is not set (an ArduPilot tree with build/sitl/bin/arducopter)", file=sys.stderr)
        return 2
    params = {k: float(v) for k, v in (p.split("=", 1) for p in a.param)}
    a.out.mkdir(parents=True, exist_ok=True)
    folder = make_plan_folder(MISSIONS / "small_field.toml", a.out / "plan", method=a.method, time_limit_s=3.0)
    m = load_missions(folder)[a.vehicle]
    sc, pl = read_plan_folder(folder)
    ex = prepare_export(sc.problem, pl, evaluate(sc.problem, pl.trajectories))
    ve = next(v for v in ex.vehicles if v.vehicle.name == m.vehicle)
    veh = sc.problem.vehicle(m.vehicle)
    speed = commanded_speed_m_s(m)
    predicted = predict_flown(veh, ve.waypoints, speed).arrival_t_s - veh.entry.t_s
    planned = float(next(t for t in pl.trajectories if t.vehicle == m.vehicle).t_s[-1]) - veh.entry.t_s
    last_nav = max(i.seq for i in m.items if i.command == 16)  # the last NAV_WAYPOINT (the exit)
    samples: list[float] = []
    with harness.sitl("copter", (m.home_lat_deg, m.home_lon_deg, m.home_alt_amsl_m), a.out, speedup=a.speedup,
                      params=params or None) as (mon, url):
        res = harness._upload(m, url, start=True)
        if not (res.verified and res.started):
            print(f"upload failed: {res}", file=sys.stderr)
            return 1
        t0 = mon.boot_s
        last_t = [-1.0]

        def done(mm: harness.Monitor) -> bool:
            vf = mm.get("VFR_HUD")
            if vf is not None and mm.boot_s - last_t[0] >= 1.0:
                samples.append(float(vf.groundspeed))
                last_t[0] = mm.boot_s
            mc = mm.get("MISSION_CURRENT")
            return mc is not None and mc.seq > last_nav

        ok = mon.wait_for(done, sim_s=4 * predicted + 300, wall_s=1800)
        flown = mon.boot_s - t0
    print(json.dumps({"vehicle": m.vehicle, "items": len(m.items), "commanded_m_s": speed,
                      "params": params, "reached_exit": ok, "planned_s": round(planned, 1),
                      "predicted_s": round(predicted, 1), "flown_s": round(flown, 1),
                      "ground_speed_m_s": {"max": round(max(samples), 2), "mean": round(statistics.mean(samples), 2),
                                           "median": round(statistics.median(samples), 2)}}))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
