"""``tic3 upload``: put a plan's missions (with geofence and rally points) onto vehicles, verified.

    tic3 upload DIR/uav1.plan --connect udpin://127.0.0.1:14550 [--sysid N]
    tic3 upload DIR --connect uav1=tcpout://127.0.0.1:5760 --connect uav2=tcpout://127.0.0.1:5770 ...

Vehicles are uploaded in parallel, each over its own connection; each gets a progress line and the
run ends with a table. ``--start`` arms and starts every vehicle, only after all uploads verified, and
only after a confirmation (or ``--yes``).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tic3_mav.checks import number_arg
from tic3_mav.commands import add_output_flags
from tic3_mav.errors import ExportError, LinkError, Tic3Error
from tic3_mav.link import TransferProgress, TransferResult, load_signing_key, parse_url
from tic3_mav.link import start as link_start
from tic3_mav.link import upload as link_upload
from tic3_mav.link import verify as link_verify
from tic3_mav.link.types import VIAS, FirmwareMismatchError, SysidMismatchError
from tic3_mav.link.url import Endpoint
from tic3_mav.mission import Mission

CONNECT_HELP = """\
connection URLs (MAVSDK form; pymavlink/MAVProxy strings like tcp:HOST:PORT work too):
  udpin://127.0.0.1:14550      listen on UDP; the vehicle sends here (SITL, telemetry radios)
  udpout://192.168.1.10:14550  send to the vehicle's UDP port
  tcpout://127.0.0.1:5760      connect to a TCP server (ArduPilot SITL: 5760 + 10*i)
  tcpin://0.0.0.0:5760         accept one TCP connection
  serial:///dev/ttyUSB0:57600  serial port and baud rate

signing key file (--signing-key, --via pymavlink only): exactly 32 raw bytes, or a text file whose first
line is a passphrase; the key is then SHA-256(passphrase), as MAVProxy's 'signing setup' uses.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "upload", help="upload missions, geofence and rally points to vehicles over MAVLink, verified",
        description="Upload a plan's missions to vehicles over MAVLink: geofence (area as inclusion fence, "
        "no-fly zones as exclusion polygons), rally points, then the mission; download everything back and "
        "compare item by item. A failed transfer clears what it left on the vehicle, or says it could not.",
        epilog=CONNECT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("target", help="a plan folder (DIR, uploads DIR/<vehicle>.plan) or one .plan file")
    p.add_argument("--connect", "-c", action="append", default=[], metavar="[VEHICLE=]URL",
                   help="vehicle endpoint; repeat per vehicle as VEHICLE=URL for a folder")
    p.add_argument("--sysid", type=number_arg(integer=True, lo=1, hi=255), default=None,
                   help="the system id the vehicle must have (single-file upload only; default: the "
                   "scenario's sysid for that vehicle, or 1 for a lone .plan file)")
    p.add_argument("--via", choices=VIAS, default="mavsdk", help="transport (default: mavsdk)")
    p.add_argument("--timeout", type=number_arg(lo=0, lo_open=True, hi=3600), default=10.0, metavar="S",
                   help="seconds to wait for each vehicle's heartbeat (default 10)")
    p.add_argument("--signing-key", metavar="FILE", help="sign MAVLink 2 traffic with this key (pymavlink)")
    p.add_argument("--no-fence", action="store_true", help="do not upload the geofence")
    p.add_argument("--no-rally", action="store_true", help="do not upload rally points")
    p.add_argument("--no-verify", action="store_true", help="skip the download-and-compare check")
    p.add_argument("--verify-only", action="store_true",
                   help="upload nothing: download from each vehicle and compare with the plan")
    p.add_argument("--start", action="store_true",
                   help="arm and start every mission after all uploads verified (asks first)")
    p.add_argument("--yes", "-y", action="store_true", help="do not ask before --start")
    p.add_argument("--force", action="store_true",
                   help="upload even when the vehicle's HEARTBEAT names another firmware (ArduPilot / PX4) "
                   "than the mission was exported for")
    add_output_flags(p)
    p.set_defaults(func=run)


@dataclass(frozen=True)
class Job:
    mission: Mission
    endpoint: Endpoint
    sysid: int


# ---- reading the target ---------------------------------------------------------------------------------

def _load(target: Path) -> tuple[list[Mission], bool]:
    """The missions of a folder or file; the flag says whether sysids came from a scenario."""
    if target.is_dir():
        from tic3_mav.export.folder import load_missions
        return list(load_missions(target)), True
    if not target.is_file():
        raise ExportError(f"{target}: no such file or folder")
    if target.suffix.lower() != ".plan":
        raise ExportError(f"{target}: not a .plan file (give a plan folder or DIR/<vehicle>.plan)")
    if (target.parent / "plan.json").is_file():
        from tic3_mav.export.folder import load_missions
        for m in load_missions(target.parent):
            if m.vehicle == target.stem:
                return [m], True
    from tic3_mav.export.qgc_plan import read_plan
    return [read_plan(target)], False


def _jobs(args: argparse.Namespace) -> list[Job]:
    target = Path(args.target)
    missions, from_scenario = _load(target)
    if not missions:
        raise ExportError(f"{target}: holds no missions")
    if not args.connect:
        names = ", ".join(m.vehicle for m in missions)
        raise Tic3Error(f"no --connect given; say where each vehicle is, e.g. --connect {missions[0].vehicle}="
                        f"udpin://127.0.0.1:14550 (vehicles: {names})")
    if args.sysid is not None and len(missions) > 1:
        raise Tic3Error("--sysid is for a single-file upload; for a folder each vehicle's sysid comes from the "
                        "scenario (vehicles.sysid)")
    by_name = {m.vehicle: m for m in missions}
    pairs: list[tuple[str | None, str]] = []
    for c in args.connect:
        head, eq, tail = c.partition("=")
        pairs.append((head, tail) if eq and ":" not in head else (None, c))
    jobs: list[Job] = []
    for name, url in pairs:
        if name is None:
            if len(missions) != 1:
                raise Tic3Error(f"--connect {url}: name the vehicle (VEHICLE=URL); {target} holds "
                                f"{len(missions)} missions: {', '.join(by_name)}")
            name = missions[0].vehicle
        if name not in by_name:
            raise Tic3Error(f"--connect {name}=...: no mission for vehicle {name!r} in {target} "
                            f"(vehicles: {', '.join(by_name)})")
        m = by_name[name]
        sysid = args.sysid if args.sysid is not None else (m.sysid if from_scenario else 1)
        try:
            endpoint = parse_url(url)
        except LinkError as e:  # name the vehicle the bad URL was for, as tic3 fly does
            raise Tic3Error(f"--connect {name}={url}: {e}") from None
        jobs.append(Job(replace(m, sysid=sysid), endpoint, sysid))
    vehicles = [j.mission.vehicle for j in jobs]
    dup = sorted({n for n in vehicles if vehicles.count(n) > 1})
    if dup:
        raise Tic3Error(f"--connect names {', '.join(dup)} more than once")
    eps = [j.endpoint.mavsdk_url for j in jobs]
    dup_ep = sorted({e for e in eps if eps.count(e) > 1})
    if dup_ep:
        raise Tic3Error(f"--connect uses {', '.join(dup_ep)} for more than one vehicle; each vehicle needs "
                        "its own endpoint")
    return jobs


# ---- progress -------------------------------------------------------------------------------------------

class ProgressBoard:
    """One line per vehicle on stderr: redrawn in place on a terminal, printed per stage otherwise."""

    def __init__(self, jobs: list[Job], *, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = enabled and sys.stderr.isatty()
        self.names = [j.mission.vehicle for j in jobs]
        self.width = max(len(n) for n in self.names)
        self.lines = {j.mission.vehicle: f"connecting to {j.endpoint}" for j in jobs}
        self._lock = threading.Lock()
        self._drawn = False
        self._last_draw_s = 0.0

    def _draw(self) -> None:
        if self._drawn:
            sys.stderr.write(f"\x1b[{len(self.names)}F")
        for n in self.names:
            sys.stderr.write(f"\x1b[2K{n:<{self.width}}  {self.lines[n]}\n")
        sys.stderr.flush()
        self._drawn = True

    def set(self, vehicle: str, text: str, *, milestone: bool) -> None:
        if not self.enabled:
            return
        with self._lock:
            self.lines[vehicle] = text
            now = time.monotonic()
            if self.tty and (milestone or now - self._last_draw_s >= 0.1):  # at most 10 redraws a second
                self._last_draw_s = now
                self._draw()
            elif milestone:
                print(f"{vehicle:<{self.width}}  {text}", file=sys.stderr, flush=True)

    def progress(self, p: TransferProgress) -> None:
        if p.stage == "verify":
            text = f"verifying {p.done}/{p.total}"
        elif p.stage == "start":
            text = "arming and starting" if p.done < p.total else "started"
        else:
            text = f"{p.stage} {p.done}/{p.total} items sent"
        self.set(p.vehicle, text, milestone=p.done == p.total and p.stage not in ("verify", "start"))

    def finish(self) -> None:
        """Draw the final state (the last update may have been throttled)."""
        if self.tty:
            with self._lock:
                self._draw()


# ---- running --------------------------------------------------------------------------------------------

def _confirm(jobs: list[Job]) -> bool:
    if not sys.stdin.isatty():
        raise Tic3Error("--start arms the vehicles and needs a confirmation, but stdin is not a terminal; "
                        "nothing was uploaded. Pass --yes to start without asking.")
    who = ", ".join(f"{j.mission.vehicle} ({j.endpoint})" for j in jobs)
    print(f"After a verified upload, ARM and START the mission on: {who}.\n"
          "Motors will run and the vehicles will move. Type 'yes' to continue: ", end="", file=sys.stderr,
          flush=True)
    try:
        answer = sys.stdin.readline().strip().lower()
    except (OSError, KeyboardInterrupt):
        return False
    return answer in ("yes", "y")


def _quiet_mavsdk_logs(show_errors: bool) -> None:
    try:
        from mavsdk import LogLevel, log_subscribe
    except ImportError:  # pragma: no cover
        return

    def handler(level: Any, message: str, _file: Any, _line: int) -> bool:
        if show_errors and level >= LogLevel.ERROR:
            print(f"mavsdk: {message}", file=sys.stderr)
        return True

    log_subscribe(handler)


class UploadInputError(Tic3Error):
    """Bad arguments or input of ``tic3 upload`` (target, --connect, --signing-key, option combination): exit 2.
    Failures on the link stay :class:`LinkError` (exit 1)."""

    exit_code = 2


def _checked_input(args: argparse.Namespace) -> tuple[list[Job], bytes | None]:
    """The jobs and signing key from the arguments; every problem with them is an :class:`UploadInputError`
    (parse_url and load_signing_key raise LinkError for a bad URL or key file: here that is bad input)."""
    try:
        jobs = _jobs(args)
        key = load_signing_key(args.signing_key) if args.signing_key is not None else None
        if key is not None and args.via == "mavsdk":
            from tic3_mav.link.mavsdk_transport import MAVSDK_SIGNING_MESSAGE
            raise Tic3Error(MAVSDK_SIGNING_MESSAGE)
        if args.start and args.no_verify:
            raise Tic3Error("--start needs the verification: drop --no-verify")
        if args.verify_only and (args.start or args.no_verify):
            raise Tic3Error("--verify-only uploads and starts nothing: drop --start / --no-verify")
    except UploadInputError:
        raise
    except Tic3Error as e:
        raise UploadInputError(str(e)) from None
    return jobs, key


def run(args: argparse.Namespace) -> int:
    jobs, key = _checked_input(args)
    if args.start and not args.yes and not _confirm(jobs):
        print("tic3 upload: not confirmed; nothing was uploaded", file=sys.stderr)
        return 1
    if args.via == "mavsdk":
        _quiet_mavsdk_logs(show_errors=not args.quiet)
    board = ProgressBoard(jobs, enabled=not args.quiet)
    results: dict[str, TransferResult] = {}
    errors: dict[str, str] = {}
    input_errors: set[str] = set()  # vehicles refused for bad input (a mission exported for other firmware)

    def one(job: Job) -> None:
        name = job.mission.vehicle
        try:
            if args.verify_only:
                r = link_verify(job.mission, job.endpoint, via=args.via, timeout_s=args.timeout, sysid=job.sysid,
                                signing_key=key, fence=not args.no_fence, rally=not args.no_rally)
                if not r.verified:
                    errors[name] = f"{job.endpoint}: the vehicle's items differ from the plan: {r.difference}"
            else:
                r = link_upload(job.mission, job.endpoint, via=args.via, timeout_s=args.timeout,
                                verify=not args.no_verify, sysid=job.sysid, signing_key=key,
                                progress=board.progress, fence=not args.no_fence, rally=not args.no_rally,
                                force_firmware=args.force)
            results[name] = r
            board.set(name, _done_text(r), milestone=True)
        except LinkError as e:
            if isinstance(e, FirmwareMismatchError):
                input_errors.add(name)
            errors[name] = (fleet_sysid_hint(e, job, Path(args.target))
                            if isinstance(e, SysidMismatchError) and Path(args.target).is_dir() else str(e))
            board.set(name, "FAILED", milestone=True)

    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=len(jobs), thread_name_prefix="tic3-upload") as pool:
        list(pool.map(one, jobs))
    started: dict[str, bool] = {}
    start_errors: dict[str, str] = {}
    if args.start:
        if errors:
            print(f"tic3 upload: not starting any vehicle: {len(errors)} of {len(jobs)} uploads failed",
                  file=sys.stderr)
        else:
            def go(job: Job) -> None:
                name = job.mission.vehicle
                try:
                    board.set(name, "arming and starting", milestone=False)
                    link_start(job.endpoint, via=args.via, sysid=job.sysid, timeout_s=args.timeout,
                               signing_key=key)
                    started[name] = True
                    board.set(name, "started", milestone=True)
                except LinkError as e:
                    start_errors[name] = str(e)
                    board.set(name, "START FAILED", milestone=True)
            with ThreadPoolExecutor(max_workers=len(jobs), thread_name_prefix="tic3-start") as pool:
                list(pool.map(go, jobs))
    board.finish()
    wall_s = time.monotonic() - t0
    ok = not errors and not start_errors
    if args.json:
        out = {"ok": ok, "via": args.via, "wall_s": round(wall_s, 3), "vehicles": []}
        for j in jobs:
            n = j.mission.vehicle
            row: dict[str, Any] = results[n].to_dict() if n in results else {
                "vehicle": n, "endpoint": str(j.endpoint), "via": args.via, "sysid": j.sysid}
            row["error"] = errors.get(n) or start_errors.get(n)
            row["started"] = started.get(n, False)
            out["vehicles"].append(row)
        print(json.dumps(out, indent=2))
    elif not args.quiet:
        print(_table(jobs, results, errors, started if args.start else None, wall_s=wall_s))
    if not args.quiet:
        for n, r in results.items():
            for w in r.warnings:
                print(f"tic3 upload: {n}: warning: {w}", file=sys.stderr)
    for n, msg in {**errors, **start_errors}.items():
        print(f"tic3 upload: {n}: {msg}", file=sys.stderr)
    if ok:
        return 0
    return 2 if input_errors and set(errors) == input_errors and not start_errors else 1


def fleet_sysid_hint(e: SysidMismatchError, job: Job, folder: Path) -> str:
    """The sysid-mismatch message for a folder upload, where --sysid is refused: fix the scenario's sysid,
    or upload that vehicle's .plan alone with --sysid."""
    name = job.mission.vehicle
    if not e.heard:
        return str(e)
    heard = ", ".join(map(str, e.heard))
    n = e.heard[0]
    return (f"{job.endpoint}: the autopilot here has system id {heard}, but the scenario gives {name} sysid "
            f"{job.sysid}. Check the connection; if this is {name}, set sysid = {n} for vehicle '{name}' in the "
            f"scenario and write the plan folder again (tic3 plan / tic3 export), or upload its mission alone: "
            f"tic3 upload {folder / (name + '.plan')} --connect {job.endpoint} --sysid {n}")


def _done_text(r: TransferResult) -> str:
    v = "verified" if r.verified else ("not verified" if r.verified is None else "MISMATCH")
    return f"done: {r.mission_items} items, fence {r.fence_items}, rally {r.rally_items}, {v} ({r.elapsed_s:.1f} s)"


def _table(jobs: list[Job], results: dict[str, TransferResult], errors: dict[str, str],
           started: dict[str, bool] | None, *, wall_s: float | None = None) -> str:
    head = ["vehicle", "endpoint", "items", "fence", "verified", "time"]
    if started is not None:
        head.append("started")
    rows = [head]
    notes: list[str] = []
    for j in jobs:
        n = j.mission.vehicle
        r = results.get(n)
        if r is None:
            row = [n, str(j.endpoint), "-", "-", "FAILED", "-"]
        else:
            ver = "yes" if r.verified else ("skipped" if r.verified is None else "NO")
            row = [n, r.endpoint, str(r.mission_items), str(r.fence_items), ver, f"{r.elapsed_s:.2f} s"]
            if r.verify_note and r.verify_note not in notes:
                notes.append(r.verify_note)
        if started is not None:
            row.append("yes" if started.get(n) else "no")
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.extend(f"note: {n}" for n in notes)
    if wall_s is not None and len(jobs) > 1:
        lines.append(f"fleet: {len(jobs)} vehicles side by side in {wall_s:.2f} s")
    return "\n".join(lines)
