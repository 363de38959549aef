"""``tic3 fly DIR --connect NAME=URL ...``: fly a plan folder's missions on real endpoints with the in-flight
controller (schedule keeping, re-planning from the live state), the same controller ``tic3 simulate --replan``
runs against the mock fleet (docs/replanning.md).

Uploads every mission (verified), starts them, then follows every vehicle over MAVLink until each has completed
its mission or is lost (or ``--duration`` wall seconds pass), and writes DIR/flight.json: the flown tracks, the
flown checks, the controller's speed commands and re-plans.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from tic3_mav.commands import add_output_flags
from tic3_mav.errors import Tic3Error
from tic3_mav.fileio import write_text_atomic
from tic3_mav.fly.faults import MAX_T_S, FaultOptionError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fly", help="fly a plan folder on MAVLink vehicles with the in-flight controller (schedule keeping, "
        "re-planning)",
        description="Upload and start a plan folder's missions on the vehicles given by --connect, then follow "
        "every vehicle's live state and keep the fleet on its plan: speed commands (DO_CHANGE_SPEED within each "
        "vehicle's speed_range_m_s) and, with --replan, new missions uploaded in flight when a vehicle is lost, "
        "misses its exit, leaves its track or a no-fly zone appears (--no-fly-watch). Writes DIR/flight.json.")
    p.add_argument("plan_dir", metavar="DIR", help="plan folder written by 'tic3 plan'")
    p.add_argument("--connect", "-c", action="append", default=[], metavar="VEHICLE=URL",
                   help="one per vehicle: VEHICLE=tcpout://HOST:PORT (TCP; e.g. tic3 simulate --serve)")
    p.add_argument("--replan", action="store_true", help="re-plan the remaining missions in flight")
    p.add_argument("--replan-every", type=float, default=600.0, metavar="S",
                   help="re-plan at most every S s of mission time while drifted (default 600)")
    p.add_argument("--replan-budget", type=float, default=5.0, metavar="S",
                   help="wall-time budget of each re-plan (default 5): a re-plan not done by then is stopped and the "
                   "current missions stay; the new missions start from the state the vehicles are predicted to have "
                   "when they take over (the vehicles keep flying meanwhile)")
    p.add_argument("--replan-work", type=float, default=None, metavar="S",
                   help="plan each re-plan with a fixed amount of work (tic3 plan --work) instead of the clock; "
                   "--replan-budget still stops it")
    p.add_argument("--no-sprint", action="store_true",
                   help="re-plan the survivors of a lost vehicle at their planned speed (default: at the top of "
                   "their speed band, to win back the lost vehicle's ground)")
    p.add_argument("--no-fly-watch", metavar="FILE.geojson", default=None,
                   help="a GeoJSON (or QGC .plan exclusion fence) of no-fly zones read again whenever it changes; "
                   "a new zone re-plans at once and no mission is sent that enters it")
    p.add_argument("--lost-after", type=float, default=10.0, metavar="S",
                   help="a vehicle silent (no HEARTBEAT, no telemetry) this long is lost (default 10)")
    p.add_argument("--control-period", type=float, default=5.0, metavar="S",
                   help="the controller looks every S s of mission time (default 5)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop following after S wall seconds (default: until every mission ends)")
    p.add_argument("--timeout", type=float, default=15.0, metavar="S", help="heartbeat wait per vehicle (default 15)")
    add_output_flags(p)
    p.set_defaults(func=run)


def _urls(args: argparse.Namespace, names: list[str]) -> dict[str, str]:
    from tic3_mav.link.url import parse_url

    out: dict[str, str] = {}
    for c in args.connect:
        name, eq, url = c.partition("=")
        if not eq or name not in names:
            raise FaultOptionError(f"--connect {c}: expected VEHICLE=URL with VEHICLE one of {', '.join(names)}")
        if name in out:
            raise FaultOptionError(f"--connect names {name} twice")
        try:
            ep = parse_url(url)
        except Tic3Error as e:
            raise FaultOptionError(f"--connect {c}: {e}") from None
        if ep.scheme != "tcpout":
            raise FaultOptionError(f"--connect {c}: tic3 fly follows vehicles over TCP (tcpout://HOST:PORT) for now; "
                                   f"{ep.scheme} is not built yet")
        out[name] = f"tcp:{ep.host}:{ep.port}"
    missing = [n for n in names if n not in out]
    if missing:
        raise FaultOptionError(f"no --connect for {', '.join(missing)} (every vehicle of the plan folder needs one)")
    return out


def run(args: argparse.Namespace) -> int:
    from tic3_mav.commands.simulate import load_for_simulation

    for opt, v in (("--replan-every", args.replan_every), ("--replan-budget", args.replan_budget),
                   ("--lost-after", args.lost_after), ("--control-period", args.control_period),
                   ("--timeout", args.timeout), ("--duration", 1.0 if args.duration is None else args.duration),
                   ("--replan-work", 1.0 if args.replan_work is None else args.replan_work)):
        if not 0 < v <= MAX_T_S:
            raise FaultOptionError(f"{opt} must be in (0, {MAX_T_S:g}] seconds, got {v:g}")
    plan_dir = Path(args.plan_dir)
    scenario, plan, missions = load_for_simulation(plan_dir)
    if scenario is None:
        raise FaultOptionError(f"{plan_dir}: no scenario.toml; tic3 fly needs the plan folder tic3 plan wrote")
    urls = _urls(args, [m.vehicle for m in missions])
    watch = Path(args.no_fly_watch) if args.no_fly_watch is not None else None
    if watch is not None and not watch.is_file():
        raise FaultOptionError(f"--no-fly-watch {watch}: no such file")
    doc = fly(scenario, plan, missions, urls, args=args, watch=watch)
    write_text_atomic(plan_dir / "flight.json", json.dumps(doc, allow_nan=False) + "\n")
    if args.json:
        print(json.dumps({k: v for k, v in doc.items() if k != "vehicles"}, indent=2))
    elif not args.quiet:
        from tic3_mav.commands.simulate import check_lines

        for r in doc["replans"]:
            state = "sent" if r["sent"] else r["kept"]
            print(f"re-plan at {r['t_s']:.0f} s ({'; '.join(r['triggers'])}): {state}")
        for line in check_lines(doc):
            print(line)
        print(f"wrote {plan_dir / 'flight.json'}")
    return 0 if doc["all_complete"] and all(c["ok"] for c in doc["checks"]) else 1


def fly(scenario: Any, plan: Any, missions: list, urls: dict[str, str], *, args: argparse.Namespace,
        watch: Path | None) -> dict[str, Any]:
    """Upload, start, follow, control; the flight.json document."""
    from tic3_mav.fly.closed_loop import ClosedLoop, ControlSettings
    from tic3_mav.fly.document import replay_document
    from tic3_mav.fly.faults import read_zones
    from tic3_mav.fly.live import lost_vehicles
    from tic3_mav.fly.measure import measure_flight
    from tic3_mav.fly.specs import spec_from
    from tic3_mav.link.fleet import FleetTransferError, start_fleet, upload_fleet
    from tic3_mav.link.telemetry import MSG_GLOBAL_POSITION_INT, TelemetryRecorder

    problem = scenario.problem
    if args.replan:
        # the planner's imports and compiled kernels, before the vehicles fly (in begin() it would cost flight
        # time: under load tens of seconds, and a fast mock fleet flies on meanwhile)
        from tic3_mav.fly.replan import warm_up_planner

        warm_up_s: float | None = warm_up_planner(problem)
    else:
        warm_up_s = None
    try:
        uploads = upload_fleet(missions, urls, via="pymavlink", timeout_s=args.timeout)
    except FleetTransferError as e:
        raise Tic3Error(f"upload to {e.vehicle} failed: {e.cause}") from None
    settings = ControlSettings(period_s=args.control_period, replan=args.replan, replan_every_s=args.replan_every,
                               replan_budget_s=args.replan_budget, replan_work_s=args.replan_work,
                               lost_after_s=args.lost_after, lead_s=None, upload_timeout_s=args.timeout,
                               sprint_after_loss=not args.no_sprint)
    loop = ClosedLoop(problem, plan, missions, settings=settings)
    loop.warm_up_s = warm_up_s  # done above (None without --replan: nothing to warm up)
    t_wall0 = time.monotonic()
    with TelemetryRecorder([(m.vehicle, m.sysid, urls[m.vehicle]) for m in missions],
                           connect_timeout_s=args.timeout) as rec:
        rec.set_rates({MSG_GLOBAL_POSITION_INT: 2.0, 42: 1.0, 0: 1.0})
        end = time.monotonic() + 3.0
        while time.monotonic() < end and len(rec.raw_time_s) < len(missions):
            rec.poll(0.05)
        try:
            start_fleet(missions, urls, via="pymavlink", timeout_s=args.timeout)
        except FleetTransferError as e:
            raise Tic3Error(f"starting {e.vehicle} failed: {e.cause}") from None
        rec.poll(0.1)
        for m in missions:
            rec.start_mission_clock(m.vehicle)
        loop.while_waiting = rec.poll  # telemetry keeps being read while a re-plan runs (in a child process)
        loop.begin(rec, urls, {m.vehicle: 0.0 for m in missions})
        lost: dict[str, float] = {}
        zones: list = []
        mtime: int | None = None  # the watched file's, when last read
        next_look = settings.period_s
        listening = time.monotonic()
        t_start = time.monotonic()
        stop = t_start + args.duration if args.duration else math.inf
        while time.monotonic() < stop:
            rec.poll(0.05)
            if watch is not None:
                mt: int | None
                try:
                    mt = watch.stat().st_mtime_ns
                except OSError:
                    mt = mtime
                if mt != mtime:
                    mtime = mt
                    t_now = max((r.last_t_s for r in rec.records.values()), default=0.0)
                    try:
                        zones = list(read_zones(watch, problem, appears_t_s=t_now, what="--no-fly-watch"))
                    except FaultOptionError as e:
                        print(f"tic3 fly: warning: {e} (keeping the zones read before)", file=sys.stderr)
            t = max((r.last_t_s for r in rec.records.values() if r.name not in lost), default=0.0)
            rate = max(1e-3, t / max(time.monotonic() - t_start, 1e-3))
            lost.update(lost_vehicles(rec.records.values(), args.lost_after, lost, now_wall_s=time.monotonic(),
                                      sim_rate=rate, listening_since_wall_s=listening))
            if all(r.complete or r.name in lost for r in rec.records.values()):
                break
            loop.mission_rate = rate  # mission seconds per wall second (1 on real vehicles)
            if t >= next_look:
                loop.look(t, lost=dict(lost), news=zones)
                listening = time.monotonic()
                next_look = t + settings.period_s
        records = dict(rec.records)
    specs = [spec_from(m, problem.vehicle(m.vehicle), problem) for m in missions]
    result = measure_flight(scenario, loop.missions_now(), specs, records, urls, uploads,
                            {m.vehicle: 0.0 for m in missions}, None, dt=0.0, speedup=1.0, via="pymavlink",
                            wall_s=time.monotonic() - t_wall0, sim_s=max(r.last_t_s for r in records.values()),
                            upload_wall_s=0.0, planned={}, lost=lost)
    result = loop.finish(result)
    doc = replay_document(result, plan_dir=str(args.plan_dir))
    doc["format"] = "tic3-flight"
    return doc
