"""``tic3 simulate DIR``: fly a plan folder's missions on mock autopilots over real MAVLink and measure them.

Default: start one mock vehicle per mission (loopback TCP, free ports), upload every mission with the same
code ``tic3 upload`` uses (tic3_mav.link), start them all at simulated t = 0, record telemetry until every
mission is complete, write DIR/replay.json (flown tracks, completion and exit errors, no-fly intrusion,
exact flown coverage, separation, difference from the plan) and DIR/replay.mcap.

``--serve``: start the fleet on ArduPilot SITL's ports (TCP 5760 + 10·i) and keep it running until Ctrl-C,
for QGroundControl, MAVProxy or a MAVSDK script (missions uploaded beforehand with ``--preload``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from tic3_mav.commands import add_output_flags
from tic3_mav.errors import OptionError, Tic3Error
from tic3_mav.fileio import write_text_atomic
from tic3_mav.fly.faults import (
    MAX_T_S,
    FaultOptionError,
    faults_from_options,
    gust_arg,
    lose_arg,
    no_fly_at_arg,
    speed_arg,
    wind_arg,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="fly a plan folder on mock MAVLink autopilots and measure what was covered",
        description="Fly the missions of a plan folder (written by 'tic3 plan') on simulated vehicles behind "
        "real MAVLink endpoints: upload, start, record, and write DIR/replay.json and DIR/replay.mcap. "
        "With --serve, start the simulated fleet and keep it running for a ground station.")
    p.add_argument("plan_dir", metavar="DIR", help="plan folder written by 'tic3 plan'")
    p.add_argument("--speedup", type=float, default=None, metavar="N",
                   help="simulated time runs N times faster than wall time (default: as fast as possible; "
                   "with --serve: 1)")
    p.add_argument("--serve", action="store_true",
                   help="start the fleet on TCP 127.0.0.1:5760+10·i and run until Ctrl-C (no replay)")
    p.add_argument("--preload", action="store_true", help="with --serve: upload the missions before serving")
    p.add_argument("--base-port", type=int, default=5760, metavar="PORT",
                   help="with --serve: vehicle i serves TCP PORT + 10·i (default 5760, ArduPilot SITL's; "
                   "0 picks free ports)")
    p.add_argument("--udp-gcs", metavar="HOST:PORT", default=None,
                   help="with --serve: also send each vehicle's MAVLink to a ground station's UDP port "
                   "(QGroundControl listens on 127.0.0.1:14550)")
    p.add_argument("--via", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="upload transport of tic3_mav.link (default pymavlink: its traffic goes into the MCAP)")
    p.add_argument("--step", type=float, default=None, metavar="S",
                   help="simulation step in seconds (default: chosen from the vehicles' speeds and radii)")
    p.add_argument("--packet-loss", type=float, default=0.0, metavar="F",
                   help="drop this fraction of MAVLink packets in each direction on every vehicle's link "
                   "(seeded; tests the upload and the recording against a bad link)")
    p.add_argument("--seed", type=int, default=0, help="seed of the packet-loss draws (default 0)")
    p.add_argument("--no-mcap", action="store_true", help="do not write DIR/replay.mcap")
    p.add_argument("--log-telemetry", action="store_true",
                   help="log every telemetry message in replay.mcap (large), not only positions and the "
                   "mission/command traffic")
    p.add_argument("--wall-limit", type=float, default=600.0, metavar="S",
                   help="stop the flight once S seconds of wall time have passed since the replay began "
                   "(fleet start and uploads count; a running upload is finished first; measuring and writing "
                   "the files afterwards are not limited) (default 600)")
    fl = p.add_argument_group("faults (properties of the simulated world and vehicles; see docs/replanning.md)")
    fl.add_argument("--wind", type=wind_arg, default=None, metavar="SPEED@FROM_DEG",
                    help="constant wind, m/s and the direction it blows from (degrees from north): fixed wings "
                    "fly air-relative at their airspeed, so ground speed and turns change (e.g. 20@270)")
    fl.add_argument("--gust", type=gust_arg, default=0.0, metavar="SPEED",
                    help="add a random gust of this standard deviation (m/s per axis, seeded by --seed)")
    fl.add_argument("--lose", type=lose_arg, action="append", default=[], metavar="NAME@T",
                    help="the vehicle stops answering (and flying) at mission time T seconds; repeatable")
    fl.add_argument("--speed", type=speed_arg, action="append", default=[], metavar="NAME@FACTOR",
                    help="the vehicle flies FACTOR x its commanded speed (0.8 slow; 1.036 what ArduPlane SITL "
                    "flew); repeatable")
    fl.add_argument("--no-fly-at", type=no_fly_at_arg, action="append", default=[], metavar="FILE.geojson@T",
                    help="a no-fly zone (GeoJSON or QGC .plan polygons) that appears at mission time T; the "
                    "flown check counts any flight inside it afterwards; repeatable")
    fl.add_argument("--lost-after", type=float, default=10.0, metavar="S",
                    help="a vehicle silent this many seconds of mission time is lost (default 10)")
    cl = p.add_argument_group("closed loop (the in-flight controller of tic3 fly against the mock fleet; "
                              "docs/replanning.md)")
    cl.add_argument("--keep-schedule", action="store_true",
                    help="follow every vehicle's live state and command its speed (MAV_CMD_DO_CHANGE_SPEED, within "
                    "its speed_range_m_s) so it reaches its exit on time; routes are not changed")
    cl.add_argument("--replan", action="store_true",
                    help="keep the schedule and re-plan the remaining missions in flight from the live state when "
                    "reality departs from the plan (lost vehicle, exit miss, off track, a pop-up no-fly zone)")
    cl.add_argument("--no-sprint", action="store_true",
                    help="with --replan: re-plan the survivors of a lost vehicle at their planned speed (default: at "
                    "the top of their speed band, to win back the lost vehicle's ground)")
    cl.add_argument("--replan-every", type=float, default=600.0, metavar="S",
                    help="with --replan: re-plan at most every S seconds of mission time while drifted (events "
                    "re-plan at once) (default 600)")
    cl.add_argument("--replan-budget", type=float, default=5.0, metavar="S",
                    help="with --replan: wall-time budget of each re-plan (default 5)")
    cl.add_argument("--replan-work", type=float, default=None, metavar="S",
                    help="with --replan: plan each re-plan with a fixed amount of work (tic3 plan --work) instead "
                    "of the clock, so runs repeat exactly under any load; its wall time is still reported")
    cl.add_argument("--control-period", type=float, default=30.0, metavar="S",
                    help="the controller looks every S seconds of mission time (default 30)")
    add_output_flags(p)
    p.set_defaults(func=run)


def load_for_simulation(plan_dir: Path):
    from tic3_mav.export.folder import load_missions, read_plan_folder, read_summary

    if not plan_dir.is_dir():
        raise Tic3Error(f"{plan_dir}: no such plan folder (write one with: tic3 plan SCENARIO --out {plan_dir})")
    scenario, plan = read_plan_folder(plan_dir)
    missions = load_missions(plan_dir)
    if (plan_dir / "summary.json").is_file():  # its planned figures go into replay.json
        read_summary(plan_dir)
    return scenario, plan, missions


def run(args: argparse.Namespace) -> int:
    plan_dir = Path(args.plan_dir)
    if args.speedup is not None and not 0 < args.speedup <= 1e6:
        raise OptionError(f"--speedup must be a finite number in (0, 1e6], got {args.speedup:g}")
    if args.step is not None and not 0 < args.step <= 10:
        raise OptionError(f"--step must be in (0, 10] seconds, got {args.step:g}")
    if not 0 < args.wall_limit <= MAX_T_S:
        raise OptionError(f"--wall-limit must be in (0, {MAX_T_S:g}] seconds, got {args.wall_limit:g}")
    if not 0 <= args.base_port <= 65535 - 10 * 64:
        raise OptionError(f"--base-port must be a TCP port (0 picks free ports), got {args.base_port}")
    if args.udp_gcs is not None:
        host, _, port = args.udp_gcs.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise OptionError(f"--udp-gcs {args.udp_gcs!r}: expected HOST:PORT, e.g. 127.0.0.1:14550")
    if not 0.0 <= args.packet_loss < 1.0:
        raise OptionError(f"--packet-loss must be in [0, 1), got {args.packet_loss:g}")
    if not 0 < args.lost_after <= MAX_T_S:
        raise FaultOptionError(f"--lost-after must be in (0, {MAX_T_S:g}] seconds, got {args.lost_after:g}")
    if args.serve and (args.wind or args.gust or args.lose or args.speed or args.no_fly_at):
        raise FaultOptionError("the fault options (--wind, --gust, --lose, --speed, --no-fly-at) apply to a replay, "
                               "not to --serve")
    for opt, v in (("--control-period", args.control_period), ("--replan-every", args.replan_every),
                   ("--replan-budget", args.replan_budget),
                   ("--replan-work", args.replan_work if args.replan_work is not None else 1.0)):
        if not 0 < v <= MAX_T_S:
            raise FaultOptionError(f"{opt} must be in (0, {MAX_T_S:g}] seconds, got {v:g}")
    if args.serve and (args.keep_schedule or args.replan):
        raise FaultOptionError("--keep-schedule / --replan drive a replay; with --serve run 'tic3 fly' against the "
                               "fleet")
    if args.preload and not args.serve:
        raise OptionError("--preload only makes sense with --serve (the default run always uploads)")
    scenario, plan, missions = load_for_simulation(plan_dir)
    args.flight_faults = faults_from_options(
        scenario.problem if scenario is not None else None, wind=args.wind, gust_m_s=args.gust, lose=args.lose,
        speed=args.speed, no_fly_at=args.no_fly_at, seed=args.seed, vehicles=[m.vehicle for m in missions])
    if args.serve:
        return _serve(args, scenario, missions)
    return _replay(args, plan_dir, scenario, plan, missions)


def _serve(args: argparse.Namespace, scenario, missions) -> int:
    from sim.autopilot import AutopilotOptions, LinkFaults
    from sim.fleet import Fleet, endpoints_for
    from tic3_mav.fly.specs import choose_step_s, spec_from
    from tic3_mav.link.fleet import FleetTransferError, upload_fleet

    problem = scenario.problem
    # Planes wait in the air circling their entry point, as real ones would, until a ground station starts them.
    specs = [replace(spec_from(m, problem.vehicle(m.vehicle), problem), circle_before_start=True) for m in missions]
    eps = endpoints_for(len(specs), base_port=args.base_port, udp_gcs=args.udp_gcs)
    faults = LinkFaults(args.packet_loss, args.packet_loss, seed=args.seed)
    opts = [AutopilotOptions(endpoints=e, faults=faults) for e in eps]
    step = args.step or choose_step_s(specs, missions)
    with Fleet(specs, options=opts, step_s=step, speedup=args.speedup or 1.0) as fleet:
        urls = fleet.urls()
        if args.preload:
            try:
                upload_fleet(missions, urls, via=args.via, timeout_s=15.0)
            except FleetTransferError as e:
                raise Tic3Error(f"--preload: upload to the simulated {e.vehicle} failed: {e.cause}") from None
        rows: list[dict[str, Any]] = [{"vehicle": ap.spec.name, "sysid": ap.spec.sysid, "endpoints": ap.urls,
                 "connect": connect_arg(ap.spec.name, ap.urls),
                 "mission_items": len(ap.mission_items)} for ap in fleet.autopilots]
        try:  # from the first line printed on: a Ctrl-C may follow at once (a script waiting for the lines)
            if args.json:
                print(json.dumps({"serving": rows, "speedup": args.speedup or 1.0, "step_s": step}, indent=2),
                      flush=True)
            elif not args.quiet:
                for line in serve_lines(rows, args.plan_dir):
                    print(line, flush=True)
                print(f"serving {len(rows)} simulated vehicle{'s' if len(rows) != 1 else ''} "
                      f"({'missions preloaded' if args.preload else 'no missions loaded'}); Ctrl-C stops", flush=True)
            while fleet.running:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        if fleet.error is not None:
            raise Tic3Error(f"the simulator failed: {fleet.error!r}")
    return 0


def connect_arg(vehicle: str, endpoints: list[str] | tuple[str, ...]) -> str | None:
    """The ready-to-paste ``--connect VEHICLE=tcpout://HOST:PORT`` of ``tic3 upload`` for a served vehicle
    (its first TCP endpoint, ``tcp:HOST:PORT``); None when it has none."""
    for e in endpoints:
        if e.startswith("tcp:"):
            return f"--connect {vehicle}=tcpout://{e.removeprefix('tcp:')}"
    return None


def serve_lines(rows: list[dict[str, Any]], plan_dir: str) -> list[str]:
    """What ``--serve`` prints per vehicle (name, sysid, endpoints, its --connect form) and the whole
    ``tic3 upload`` command for the fleet."""
    lines = []
    for r in rows:
        line = f"{r['vehicle']:<8} sysid {r['sysid']:<3} " + "  ".join(r["endpoints"])
        if r.get("connect"):
            line += f"   {r['connect']}"
        lines.append(line)
    connects = [r["connect"] for r in rows if r.get("connect")]
    if connects:
        lines.append(f"upload with: tic3 upload {plan_dir} " + " ".join(connects))
    return lines


class _Bar:
    """One progress line on a TTY (stderr): simulated time and every vehicle's mission item."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.last = ""

    def __call__(self, t_s: float, expected_s: float, vehicles: dict[str, tuple[int, int, bool]]) -> None:
        if not self.enabled:
            return
        frac = min(1.0, t_s / expected_s) if expected_s > 0 else 0.0
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        parts = [f"{n} {'done' if done else f'{cur}/{tot}'}" for n, (cur, tot, done) in vehicles.items()]
        line = f"\r[{bar}] t {t_s / 60:6.1f} min  " + "  ".join(parts)
        sys.stderr.write(line.ljust(len(self.last)))
        sys.stderr.flush()
        self.last = line

    def end(self) -> None:
        if self.enabled and self.last:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _replay(args: argparse.Namespace, plan_dir: Path, scenario, plan, missions) -> int:
    from sim.autopilot import LinkFaults
    from tic3_mav.fly.document import planned_figures, replay_document
    from tic3_mav.fly.replay import run_replay

    bar = _Bar(sys.stderr.isatty() and not args.quiet and not args.json)
    planned = planned_figures(plan_dir)
    start_ns = None
    if not args.no_mcap:
        from tic3_mav.log.recover import recover_folder
        from tic3_mav.log.summary import mission_start_for_folder

        for r in recover_folder(plan_dir):  # the partial log of a run that was killed
            if not args.quiet:
                print(f"tic3 simulate: {r.describe()}", file=sys.stderr)

        start_ns = mission_start_for_folder(plan_dir)  # replay.mcap on plan.mcap's clock
    controller = None
    if args.keep_schedule or args.replan:
        from tic3_mav.fly.closed_loop import ClosedLoop, ControlSettings

        if scenario is None:
            raise FaultOptionError("the closed loop needs the plan folder's scenario (scenario.toml)")
        controller = ClosedLoop(scenario.problem, plan, missions,
                                settings=ControlSettings(period_s=args.control_period, lost_after_s=args.lost_after,
                                                         replan=args.replan, replan_every_s=args.replan_every,
                                                         replan_budget_s=args.replan_budget, via=args.via,
                                                         replan_work_s=args.replan_work,
                                                         sprint_after_loss=not args.no_sprint))
    try:
        faults = LinkFaults(args.packet_loss, args.packet_loss, seed=args.seed) if args.packet_loss else None
        result = run_replay(scenario, plan, missions, speedup=args.speedup, via=args.via, step_s=args.step,
                            faults=faults,
                            progress=bar, mcap_path=None if args.no_mcap else plan_dir / "replay.mcap",
                            log_telemetry=args.log_telemetry, wall_time_limit_s=args.wall_limit, planned=planned,
                            mission_start_unix_ns=start_ns, flight_faults=args.flight_faults,
                            lost_after_s=args.lost_after, controller=controller)
    finally:
        bar.end()
    doc = replay_document(result, plan_dir=str(plan_dir))
    mcap = plan_dir / "replay.mcap"
    if scenario is not None and scenario.problem.planner.objective == "mapping" and not args.no_mcap and mcap.is_file():
        doc["mapping"] = flown_mapping(scenario.problem, plan_dir, mcap)
    if scenario is not None and not args.no_mcap and mcap.is_file():
        photos = flown_photos(scenario.problem, missions, mcap, doc)
        if photos:
            doc["photos"] = photos
    write_text_atomic(plan_dir / "replay.json", json.dumps(doc, allow_nan=False) + "\n")
    if args.json:
        brief = {k: v for k, v in doc.items() if k != "vehicles"}
        brief["vehicles"] = [{k: v for k, v in d.items() if k not in ("track", "upload")} for d in doc["vehicles"]]
        print(json.dumps(brief, indent=2))
    elif not args.quiet:
        _print_summary(doc, plan_dir)
    if args.quiet and not args.json:
        for c in result.failed_checks:
            print(f"tic3 simulate: flown check failed: {c.name}: {c.detail}", file=sys.stderr)
    return 0 if result.all_complete and not result.failed_checks else 1


def flown_mapping(problem: Any, plan_dir: Path, mcap: Path) -> dict[str, Any]:
    """replay.json's ``"mapping"``: the overlap the photos the vehicles reported (CAMERA_FEEDBACK in replay.mcap)
    achieve, against the plan's (summary.json)."""
    from tic3_mav.export.mapping import flown_overlap

    planned = None
    try:
        planned = (json.loads((plan_dir / "summary.json").read_text(encoding="utf-8")) or {}).get("mapping")
    except (OSError, ValueError):
        planned = None
    _, mdoc = flown_overlap(problem, mcap, planned=planned)
    return mdoc


def flown_photos(problem: Any, missions: Any, mcap: Path, doc: dict[str, Any]) -> dict[str, Any] | None:
    """replay.json's ``"photos"`` for a plan with camera vehicles: per vehicle the photos it reported
    (CAMERA_FEEDBACK in replay.mcap) against the mission's expected count, and the exact share of Ω the photos'
    own rectangles cover (camera footprint at the reported position and heading), beside the disk-footprint
    coverage of the flown tracks. None when no vehicle has a camera footprint."""
    import shapely

    from tic3_mav.log.photos import read_camera_feedback
    from tic3_mav.mission import camera_plan_figures
    from tic3_mav.overlap import photos_from_feedback
    from tic3_mav.problem import CameraFootprint

    cams = [v.name for v in problem.vehicles if isinstance(v.footprint, CameraFootprint)]
    if not cams:
        return None
    feedback = read_camera_feedback(mcap)
    expected = {m.vehicle: camera_plan_figures(m)[0] for m in missions}
    rects = []
    per: dict[str, Any] = {}
    for name in cams:
        msgs = list({int(m.get("img_idx", k)): m for k, m in enumerate(feedback.get(name, []))}.values())
        ph = photos_from_feedback(problem, name, msgs)
        rects += [p.rectangle() for p in ph]
        per[name] = {"photos": len(ph), "expected": expected.get(name)}
    seen = shapely.union_all(rects).intersection(problem.area) if rects else None
    frac = float(seen.area) / problem.area_m2 if seen is not None else 0.0
    disk = (doc.get("fleet") or {}).get("coverage_fraction")
    return {"vehicles": per, "photo_coverage_fraction": frac, "disk_coverage_fraction": disk}


def photos_line(doc: dict) -> str | None:
    """The flown photos in one line (None without camera vehicles)."""
    p = doc.get("photos")
    if not p:
        return None
    counts = ", ".join(f"{k} {v['photos']:,}" + (f"/{v['expected']:,}" if v.get("expected") is not None else "")
                       for k, v in p["vehicles"].items())
    disk = p.get("disk_coverage_fraction")
    return (f"flown photos (CAMERA_FEEDBACK, taken/expected): {counts}; the photos' rectangles cover "
            f"{100 * p['photo_coverage_fraction']:.2f} % of Ω" +
            (f" (disk footprints along the flown tracks: {100 * disk:.2f} %)" if disk is not None else ""))


def mapping_line(doc: dict) -> str | None:
    """The flown overlap in one line (None when the replay has no mapping figures)."""
    m = doc.get("mapping")
    if not m:
        return None
    o = m["overlap"]
    if not o["photos"]:
        return "flown photos: none reported (no CAMERA_FEEDBACK in replay.mcap): the flown overlap is not measured"
    line = (f"flown overlap (photos from CAMERA_FEEDBACK): {100 * o['fraction_at_overlap']:.2f} % at side "
            f"{o['side_overlap']:.2f} / front {o['front_overlap']:.2f}, {o['photos']} photos")
    if m.get("planned_fraction_at_overlap") is not None:
        line += (f" (plan: {100 * m['planned_fraction_at_overlap']:.2f} %, {m.get('planned_photos')} photos; "
                 f"{m['difference_points']:+.2f} points)")
    return line


def fault_text(faults: dict) -> str:
    """replay.json's ``faults`` in one line."""
    parts = []
    w = faults.get("wind")
    if w:
        parts.append(f"wind {w['speed_m_s']:g} m/s from {w['from_deg']:g}°" +
                     (f" gust {w['gust_m_s']:g} m/s" if w.get("gust_m_s") else ""))
    parts += [f"{x['vehicle']} lost at {x['t_s']:g} s" for x in faults.get("lost") or []]
    parts += [f"{x['vehicle']} flies {x['factor']:g}x its speed" for x in faults.get("speed_factor") or []]
    parts += [f"no-fly {z['name']} ({z['area_km2']:,.0f} km²) at {z['t_s']:g} s" for z in faults.get("no_fly_at") or []]
    return "; ".join(parts)


def check_lines(doc: dict) -> list[str]:
    """replay.json's flown constraint checks, one line each as ``tic3 plan`` prints its own."""
    from tic3_mav.evaluate import Check

    checks = doc.get("checks") or (doc.get("fleet") or {}).get("checks") or []
    return ["  " + Check(c["name"], c["ok"], math.inf if c["margin"] is None else c["margin"], c["unit"],
                         c.get("detail") or "").line() for c in checks]


def _print_summary(doc: dict, plan_dir: Path) -> None:
    speed = "as fast as possible" if doc["speedup"] is None else f"{doc['speedup']:g}x"
    print(f"simulated {doc['sim_s'] / 60:.1f} min in {doc['wall_s']:.1f} s wall ({speed}, step {doc['step_s']:g} s, "
          f"upload via {doc['via']} {doc['upload_wall_s']:.1f} s)")
    faults = doc.get("faults") or {}
    if faults:
        print("faults: " + fault_text(faults))
    ctl = doc.get("controller") or {}
    if ctl:
        print(f"closed loop: looked {ctl['looks']} times every {ctl['period_s']:g} s, {ctl['speed_commands']} speed "
              f"commands, {len(doc.get('replans') or [])} re-plans ({ctl['wall_s']:.1f} s wall)")
    for v in doc["vehicles"]:
        if v.get("lost_t_s") is not None:
            print(f"  LOST {v['vehicle']:<10} silent from {v['lost_t_s'] / 60:.1f} min (its flight ends there)")
            continue
        if not v["completed"]:
            print(f"  {v['vehicle']:<10} INCOMPLETE: reached {v['reached_items']} of {v['mission_items']} items")
            continue
        mark = "ok  " if v["within_exit_tolerance"] else "FAIL"
        print(f"  {mark} {v['vehicle']:<10} at its exit {v['exit_arrival_t_s'] / 60:7.1f} min (error "
              f"{v['exit_error_m']:,.0f} m / {v['exit_time_error_s']:+.0f} s), mission complete "
              f"{v['completion_t_s'] / 60:.1f} min, no-fly {v['no_fly_intrusion_m']:.0f} m")
    f = doc.get("fleet") or {}
    if f:
        line = f"flown coverage {100 * f['coverage_fraction']:.2f} %"
        p = doc.get("planned") or {}
        if p.get("coverage_waypoints") is not None:
            line += (f" (plan: waypoint path {100 * p['coverage_waypoints']:.2f} %, trajectory "
                     f"{100 * p['coverage_trajectory']:.2f} %; "
                     f"{doc['difference']['coverage_points_vs_waypoints']:+.2f} points)")
        print(line)
        sep = f.get("min_same_altitude_separation_m")
        print("min same-altitude separation " + ("n/a" if sep is None else f"{sep:,.0f} m"))
    mline = mapping_line(doc)
    if mline:
        print(mline)
    pline = photos_line(doc)
    if pline:
        print(pline)
    if check_lines(doc):
        print("constraints (flown tracks):")
        for line in check_lines(doc):
            print(line)
    print(f"wrote {plan_dir / 'replay.json'}" + (f" and {doc['mcap']}" if doc.get("mcap") else ""))
    for w in doc.get("sim_warnings") or []:
        print(f"warning: the simulator met a bad packet: {w}")
