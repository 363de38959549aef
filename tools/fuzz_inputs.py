"""Mutation fuzzer for the inputs a user hands tic3: scenarios and plan folders.

Every single mutation of a valid input (a key deleted, a value of the wrong type, NaN/inf, zero, negative,
huge, unicode, a very long string, an unknown key added) is fed to tic3 and the outcome classified:

* ``ok`` (exit 0) or ``rejected`` (exit 2 with a message) are the two acceptable answers;
* ``traceback``: an exception escaped the command (the user would see a Python traceback);
* ``accepted_nonfinite``: NaN or inf was put in and the command still said ok (a silently wrong input);
* ``other_exit``: any other exit code, or exit 2 without a message.

Scenarios go through ``tic3 validate FILE``; plan folders (one planned once with the lawnmower, then
``plan.json``, ``summary.json`` and each ``<vehicle>.plan`` mutated in turn) through ``tic3 validate DIR``,
which loads a plan folder the way ``tic3 export/simulate/upload/report`` do. Commands run in-process
(``tic3_mav.cli.main``), so an escaping exception is caught and counted; ``--subprocess`` runs the real
``tic3`` executable instead and counts "Traceback" on stderr.

    python tools/fuzz_inputs.py                      # both shipped scenarios + a plan folder of small_field
    python tools/fuzz_inputs.py missions/tic3_paper.toml --no-plan-folder -v
    python tools/fuzz_inputs.py --json                # counts as JSON

Exit 0 when no traceback, no accepted non-finite number and no other exit was found, else 1.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import faulthandler
import io
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(os.environ.get("TIC3_FUZZ_ROOT") or Path(__file__).resolve().parents[1])
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

Path_ = tuple[str | int, ...]

NONFINITE = ("nan", "inf", "-inf")

#: (label, value) replacing a leaf. The special floats are kept as labels so results can say what went in.
LEAF_MUTATIONS: tuple[tuple[str, Any], ...] = (
    ("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf), ("zero", 0), ("negative", -1.5),
    ("huge", 1e300), ("string", "abc"), ("bool", True), ("array", []), ("table", {}),
    ("unicode", "ünï✈ 𝔘"), ("long_string", "x" * 5000),
)
TABLE_MUTATIONS: tuple[tuple[str, Any], ...] = (("string", "abc"), ("number", 1), ("array", []))


# ------------------------------------------------------------------------------------------------ TOML


def _toml_key(k: str) -> str:
    return k if k and all(ch.isalnum() or ch in "_-" for ch in k) else json.dumps(k)


def toml_value(v: Any) -> str:
    """One TOML value on one line (tables inline); NaN and inf as TOML spells them."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {type(v).__name__}")


def dumps_toml(doc: dict[str, Any]) -> str:
    """A TOML document: every top-level key on its own line, nested values inline."""
    return "".join(f"{_toml_key(k)} = {toml_value(v)}\n" for k, v in doc.items())


# ------------------------------------------------------------------------------------------- mutations


@dataclass(frozen=True)
class Mutation:
    """One single change of a document: ``op`` at key ``path`` (``label`` names the value put in)."""

    path: Path_
    op: str  # "delete", "set", "add_key"
    label: str
    value: Any = None

    def describe(self) -> str:
        where = ".".join(str(p) if isinstance(p, str) else f"[{p}]" for p in self.path).replace(".[", "[")
        return f"{where or '<root>'}: {self.op} {self.label}"

    @property
    def nonfinite(self) -> bool:
        return self.label in NONFINITE


def _walk(node: Any, path: Path_ = ()) -> Iterator[tuple[Path_, Any]]:
    yield path, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _walk(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _walk(v, (*path, i))


def mutations_of(doc: Any) -> list[Mutation]:
    """Every single mutation of a parsed document (deterministic order)."""
    out: list[Mutation] = []
    for path, node in _walk(doc):
        if isinstance(node, dict):
            out.append(Mutation(path, "add_key", "unknown_key", "zzz_unknown"))
            if path:
                out.append(Mutation(path, "delete", "delete"))
                out.extend(Mutation(path, "set", lab, val) for lab, val in TABLE_MUTATIONS)
            continue
        if not path:
            continue
        out.append(Mutation(path, "delete", "delete"))
        if isinstance(node, list):
            out.extend(Mutation(path, "set", lab, val) for lab, val in (("empty", []), ("string", "abc"),
                                                                         ("number", 1)))
            continue
        out.extend(Mutation(path, "set", lab, val) for lab, val in LEAF_MUTATIONS)
    return out


def apply_mutation(doc: Any, m: Mutation) -> Any:
    """A deep copy of ``doc`` with ``m`` applied."""
    new = copy.deepcopy(doc)
    if m.op == "add_key":
        node = new
        for p in m.path:
            node = node[p]
        node[m.value] = 1
        return new
    parent = new
    for p in m.path[:-1]:
        parent = parent[p]
    last = m.path[-1]
    if m.op == "delete":
        del parent[last]
    else:
        parent[last] = copy.deepcopy(m.value)
    return new


# ---------------------------------------------------------------------------------------------- running


@dataclass
class Outcome:
    exit_code: int | None
    stderr: str
    traceback: str | None = None


def run_tic3(argv: list[str], *, subprocess_mode: bool = False) -> Outcome:
    """Run ``tic3 ARGV``; in-process by default (an escaping exception is recorded as a traceback)."""
    if _TRACE:
        print("  case:", " ".join(argv), file=sys.stderr, flush=True)
    if subprocess_mode:
        exe = shutil.which("tic3") or str(Path(sys.executable).with_name("tic3"))
        cp = subprocess.run([exe, *argv], capture_output=True, text=True, timeout=120, check=False,
                            stdin=subprocess.DEVNULL)
        tb = cp.stderr if "Traceback (most recent call last)" in cp.stderr else None
        return Outcome(cp.returncode, cp.stderr, tb)
    from tic3_mav.cli import main

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as e:  # argparse
        return Outcome(e.code if isinstance(e.code, int) else 2, err.getvalue())
    except Exception:
        return Outcome(None, err.getvalue(), traceback.format_exc())
    return Outcome(code, err.getvalue())


_TRACE = False


def classify(m: Mutation, o: Outcome) -> str:
    if o.traceback is not None:
        return "traceback"
    if o.exit_code == 0:
        return "accepted_nonfinite" if m.nonfinite else "ok"
    if o.exit_code == 2 and o.stderr.strip():
        return "rejected"
    return "other_exit"


BAD = ("traceback", "accepted_nonfinite", "other_exit")


@dataclass
class Report:
    target: str
    counts: Counter[str] = field(default_factory=Counter)
    bad: list[tuple[str, str, str]] = field(default_factory=list)  # (class, mutation, detail)

    def add(self, m: Mutation, o: Outcome, where: str = "") -> str:
        cls = classify(m, o)
        self.counts[cls] += 1
        if cls in BAD:
            detail = (o.traceback or "").strip().splitlines()[-1:] if o.traceback else [f"exit {o.exit_code}"]
            self.bad.append((cls, (where + " " if where else "") + m.describe(), detail[0] if detail else ""))
        return cls

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, Any]:
        return {"target": self.target, "mutations": self.total, **{k: self.counts.get(k, 0) for k in
                ("ok", "rejected", *BAD)}, "bad": [list(b) for b in self.bad]}


def referenced_files(doc: dict[str, Any]) -> list[str]:
    out = []
    for t in [doc.get("area"), *(doc.get("no_fly") or [])]:
        if isinstance(t, dict):
            out += [t[k] for k in ("geojson", "qgc_plan") if isinstance(t.get(k), str)]
    return out


def fuzz_scenario(path: Path, *, subprocess_mode: bool = False, limit: int | None = None,
                  progress: Callable[[str], None] | None = None) -> Report:
    """Every single mutation of the scenario at ``path`` through ``tic3 validate``."""
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    rep = Report(str(path))
    muts = mutations_of(doc)[:limit]
    with tempfile.TemporaryDirectory(prefix="tic3-fuzz-") as tmp:
        for rel in referenced_files(doc):
            src = path.parent / rel
            if src.is_file():
                (Path(tmp) / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(src, Path(tmp) / rel)
        target = Path(tmp) / path.name
        for m in muts:
            target.write_text(dumps_toml(apply_mutation(doc, m)), encoding="utf-8")
            cls = rep.add(m, run_tic3(["validate", str(target), "--quiet"], subprocess_mode=subprocess_mode))
            if progress and cls in BAD:
                progress(f"{cls}: {m.describe()}")
    return rep


def fuzz_study(path: Path, *, subprocess_mode: bool = False, limit: int | None = None,
               progress: Callable[[str], None] | None = None) -> Report:
    """Every single mutation of a ``tic3 batch`` study file through ``tic3 batch FILE --dry-run`` (which checks
    the study and lists its cases without running any); the scenarios it names are copied beside it."""
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    rep = Report(f"study {path}")
    with tempfile.TemporaryDirectory(prefix="tic3-fuzz-") as tmp:
        names = doc.get("scenarios") or []
        for pattern in names if isinstance(names, list) else []:
            for src in path.parent.glob(str(pattern)):
                shutil.copy(src, Path(tmp) / src.name)
        target = Path(tmp) / path.name
        for m in mutations_of(doc)[:limit]:
            target.write_text(dumps_toml(apply_mutation(doc, m)), encoding="utf-8")
            cls = rep.add(m, run_tic3(["batch", str(target), "--out", str(Path(tmp) / "out"), "--dry-run",
                                       "--quiet"], subprocess_mode=subprocess_mode))
            if progress and cls in BAD:
                progress(f"{cls}: {m.describe()}")
    return rep


def make_area_files_scenario(base: Path, out_dir: Path) -> Path:
    """A copy of scenario ``base`` whose area is read from a GeoJSON file and whose first no-fly zone from a
    QGroundControl .plan geofence (both written here from the scenario's own polygons), in ``out_dir``."""
    from tic3_mav.scenario import load_scenario

    sc = load_scenario(base)
    fr, p = sc.frame, sc.problem
    ll = [list(fr.point_to_wgs84(x, y)) for x, y in p.area.exterior.coords]
    holes = [[list(fr.point_to_wgs84(x, y)) for x, y in h.coords] for h in p.area.interiors]
    gj = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "field"},
         "geometry": {"type": "Polygon", "coordinates": [[[b, a] for a, b in r] for r in [ll, *holes]]}}]}
    (out_dir / "area.geojson").write_text(json.dumps(gj, indent=1), encoding="utf-8")
    doc = tomllib.loads(sc.text)
    doc["area"] = {"geojson": "area.geojson", "layer": "field"}
    if p.no_fly:
        z = p.no_fly[0]
        ring = [[*fr.point_to_wgs84(x, y)] for x, y in z.polygon.exterior.coords]
        plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
                "mission": {"items": [], "version": 2, "firmwareType": 3, "vehicleType": 2,
                            "plannedHomePosition": [*ring[0], 0], "cruiseSpeed": 15, "hoverSpeed": 5},
                "geoFence": {"circles": [], "version": 2,
                             "polygons": [{"inclusion": False, "polygon": ring[:-1], "version": 1}]},
                "rallyPoints": {"points": [], "version": 2}}
        (out_dir / "nofly.plan").write_text(json.dumps(plan, indent=1), encoding="utf-8")
        doc["no_fly"][0] = {"name": z.name, "qgc_plan": "nofly.plan", "layer": "exclusion"}
    target = out_dir / "area_files.toml"
    target.write_text(dumps_toml(doc), encoding="utf-8")
    return target


def fuzz_area_files(base: Path, *, subprocess_mode: bool = False, limit: int | None = None,
                    progress: Callable[[str], None] | None = None) -> Report:
    """Single mutations of the GeoJSON area and the .plan no-fly file a scenario imports, through
    ``tic3 validate``."""
    rep = Report(f"area files of {base}")
    with tempfile.TemporaryDirectory(prefix="tic3-fuzz-") as tmp:
        target = make_area_files_scenario(base, Path(tmp))
        o = run_tic3(["validate", str(target), "--quiet"])
        if o.exit_code != 0:
            raise SystemExit(f"the area-files scenario does not validate: {o.stderr or o.traceback}")
        for name in ("area.geojson", "nofly.plan"):
            f = Path(tmp) / name
            if not f.is_file():
                continue
            original = f.read_text(encoding="utf-8")
            doc = json.loads(original)
            for m in mutations_of(doc)[:limit]:
                f.write_text(json.dumps(apply_mutation(doc, m)), encoding="utf-8")
                cls = rep.add(m, run_tic3(["validate", str(target), "--quiet"], subprocess_mode=subprocess_mode),
                              where=name)
                if progress and cls in BAD:
                    progress(f"{cls}: {name} {m.describe()}")
            for lab, text in (("truncated", original[: len(original) // 2]), ("empty", ""), ("json_list", "[]"),
                              ("nan_literal", original.replace("5", "NaN", 1))):
                f.write_text(text, encoding="utf-8")
                rep.add(Mutation((), "set", lab), run_tic3(["validate", str(target), "--quiet"],
                                                           subprocess_mode=subprocess_mode), where=name)
            f.write_text(original, encoding="utf-8")
    return rep


def make_plan_folder(scenario: Path, out: Path) -> Path:
    """Plan ``scenario`` once with the lawnmower (fast) into ``out``."""
    o = run_tic3(["plan", str(scenario), "--out", str(out), "--method", "lawnmower", "--quiet", "--force"])
    if o.exit_code not in (0, 1) or o.traceback:
        raise SystemExit(f"could not plan {scenario} for the plan-folder fuzz: {o.traceback or o.stderr}")
    return out


def plan_folder_files(folder: Path) -> list[str]:
    """plan.json, summary.json and the first vehicle's .plan (the others are alike)."""
    return ["plan.json", "summary.json", *sorted(p.name for p in folder.glob("*.plan"))[:1]]


#: Subtrees whose keys are not walked (only the key itself is mutated): free-form diagnostics, and the
#: parts of summary.json no command reads back.
_OPAQUE = {"plan.json": ("diagnostics",),
           "summary.json": ("vehicles", "waypoint_checks", "warnings", "geofence", "planner_settings",
                            "mission_settings", "description")}


def _opaque_view(doc: Any, name: str) -> Any:
    """The paths worth mutating: opaque subtrees cut, one trajectory of plan.json (the others are alike)."""
    if not isinstance(doc, dict):
        return doc
    out = {k: (None if k in _OPAQUE.get(name, ()) else v) for k, v in doc.items()}
    if isinstance(out.get("trajectories"), list):
        out["trajectories"] = out["trajectories"][:1]
    return out


def load_plan_folder_directly(folder: Path) -> Outcome:
    """Without ``tic3 validate DIR`` (older trees): what export/simulate/upload/report call to read a folder."""
    import io as _io

    from tic3_mav.errors import Tic3Error
    from tic3_mav.export import folder as fmod

    err = _io.StringIO()
    try:
        fmod.read_plan_folder(folder)
        fmod.plan_folder_settings(folder)
        fmod.load_missions(folder)
        fmod._read_json(folder / "summary.json", fmod.SUMMARY_FORMAT)
        from sim.replay import planned_figures

        planned_figures(folder)
    except Tic3Error as e:
        err.write(str(e))
        return Outcome(2 if e.exit_code == 2 else e.exit_code, err.getvalue())
    except Exception:
        return Outcome(None, "", traceback.format_exc())
    return Outcome(0, "")


def fuzz_plan_folder(folder: Path, *, subprocess_mode: bool = False, limit: int | None = None,
                     progress: Callable[[str], None] | None = None, max_array: int = 2,
                     direct: bool = False) -> Report:
    """Single mutations of plan.json, summary.json and each .plan (arrays beyond ``max_array`` elements
    are not walked: the trajectories' thousands of samples all behave alike) through ``tic3 validate DIR``."""
    rep = Report(str(folder))

    def check(work: Path) -> Outcome:
        if direct:
            return load_plan_folder_directly(work)
        return run_tic3(["validate", str(work), "--quiet"], subprocess_mode=subprocess_mode)

    with tempfile.TemporaryDirectory(prefix="tic3-fuzz-") as tmp:
        work = Path(tmp) / folder.name
        shutil.copytree(folder, work)
        for name in plan_folder_files(folder):
            original = (folder / name).read_text(encoding="utf-8")
            doc = json.loads(original)
            muts = mutations_of(_opaque_view(_trimmed_view(doc, max_array), name))[:limit]
            for m in muts:
                (work / name).write_text(json.dumps(apply_mutation(doc, m)), encoding="utf-8")
                cls = rep.add(m, check(work), where=name)
                if progress and cls in BAD:
                    progress(f"{cls}: {name} {m.describe()}")
            (work / name).write_text(original, encoding="utf-8")
            for lab, text in (("truncated", original[: len(original) // 2]), ("empty", ""), ("json_list", "[]"),
                              ("nan_literal", original.replace("0.", "NaN", 1) if "0." in original else "NaN")):
                (work / name).write_text(text, encoding="utf-8")
                rep.add(Mutation((), "set", lab), check(work), where=name)
            (work / name).write_text(original, encoding="utf-8")
    return rep


#: Values put into every value option, alone and inside compound values (NAME@T, SPEED@FROM, FILE@T).
OPTION_VALUES: tuple[tuple[str, str], ...] = (
    ("nan", "nan"), ("inf", "inf"), ("-inf", "-inf"), ("zero", "0"), ("negative", "-1.5"), ("huge", "1e300"),
    ("string", "abc"), ("empty", ""), ("unicode", "ünï✈"), ("long_string", "x" * 5000),
)

#: (command, option, how a value is written into it): {v} is the mutated value, {name} a vehicle of the folder,
#: {zone} a valid GeoJSON zone file. Each command also gets its required options (see fuzz_options).
OPTION_TEMPLATES: tuple[tuple[str, str, str], ...] = tuple(
    [("simulate", o, "{v}") for o in ("--speedup", "--step", "--packet-loss", "--seed", "--wall-limit",
                                     "--gust", "--lost-after", "--replan-every", "--replan-budget",
                                     "--replan-work", "--control-period", "--base-port")]
    + [("simulate", "--wind", "{v}@270"), ("simulate", "--wind", "10@{v}"), ("simulate", "--wind", "{v}"),
       ("simulate", "--lose", "{name}@{v}"), ("simulate", "--lose", "{v}@600"), ("simulate", "--lose", "{v}"),
       ("simulate", "--speed", "{name}@{v}"), ("simulate", "--speed", "{v}@0.8"),
       ("simulate", "--no-fly-at", "{zone}@{v}"), ("simulate", "--no-fly-at", "{v}@600"),
       ("simulate", "--udp-gcs", "{v}"), ("simulate", "--udp-gcs", "127.0.0.1:{v}")]
    + [("fly", o, "{v}") for o in ("--replan-every", "--replan-budget", "--replan-work", "--lost-after",
                                   "--control-period", "--duration", "--timeout")]
    + [("fly", "--connect", "{name}={v}"), ("fly", "--connect", "{name}=tcpout://127.0.0.1:{v}"),
       ("fly", "--no-fly-watch", "{v}")]
    + [("upload", o, "{v}") for o in ("--timeout", "--sysid", "--signing-key")]
    + [("upload", "--connect", "{name}={v}"), ("upload", "--connect", "{name}=tcpout://127.0.0.1:{v}"),
       ("upload", "--connect", "{v}=tcpout://127.0.0.1:5760")]
    + [("plan", o, "{v}") for o in ("--time-limit", "--work", "--seed", "--tolerance", "--vehicles")]
    + [("export", o, "{v}") for o in ("--tolerance", "--max-items")]
)


class _Accepted(Exception):
    """Raised where a command would start its real work: the options were all accepted."""


def fuzz_options(folder: Path, scenario: Path, *, progress: Callable[[str], None] | None = None) -> Report:
    """Every value option of simulate / fly / upload / plan / export given each of OPTION_VALUES (alone and
    inside compound values), in-process; the commands' real work (a replay, a flight, an upload, planning) is
    replaced by a stop once the options are accepted, so an accepted NaN is caught where it would be used."""
    from unittest import mock

    from tic3_mav.cli import build_parser

    rep = Report(f"option values ({folder.name})")
    known = {c: _options_of(build_parser(), c) for c in {t[0] for t in OPTION_TEMPLATES}}
    stops = ["tic3_mav.commands.simulate._replay", "tic3_mav.commands.simulate._serve",
             "tic3_mav.commands.fly.fly", "tic3_mav.commands.upload.ProgressBoard", "tic3_mav.plan.plan",
             "tic3_mav.commands.export.write_exports"]
    with tempfile.TemporaryDirectory(prefix="tic3-fuzz-opt-") as tmp:
        zone = Path(tmp) / "zone.geojson"
        zone.write_text(json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [0.001, 0], [0.001, 0.001],
                                                                       [0, 0.001], [0, 0]]]}), encoding="utf-8")
        names = sorted(p.stem for p in folder.glob("*.plan"))  # the folder's vehicles
        name = names[0]
        others = [a for k, n in enumerate(names[1:], 1) for a in ("--connect", f"{n}=tcpout://127.0.0.1:{9 + k}")]
        with contextlib.ExitStack() as stack:
            for target in stops:
                mod, _, attr = target.rpartition(".")
                try:
                    module = __import__(mod, fromlist=[attr])
                except ImportError:
                    continue
                if hasattr(module, attr):
                    stack.enter_context(mock.patch(target, side_effect=_Accepted(target)))
            for cmd, opt, tmpl in OPTION_TEMPLATES:
                if opt not in known[cmd]:
                    continue  # this tree's command has no such option
                for label, v in OPTION_VALUES:
                    value = tmpl.format(v=v, name=name, zone=zone)
                    base = {"simulate": [str(folder), "--quiet"],
                            "fly": [str(folder), "--quiet", *others] + (
                                [] if opt == "--connect" else ["--connect", f"{name}=tcpout://127.0.0.1:9"]),
                            "upload": [str(folder), "--quiet"] + ([] if opt == "--connect" else
                                                                  ["--connect", f"{name}=tcpout://127.0.0.1:9"]),
                            "plan": [str(scenario), "--out", str(Path(tmp) / "out"), "--quiet"],
                            "export": [str(folder), "--quiet"]}[cmd]
                    argv = [cmd, *base, f"{opt}={value}"]
                    o = _run_stopped(argv)
                    m = Mutation((cmd, opt), "set", label if tmpl == "{v}" else f"{label} in {tmpl}")
                    cls = rep.add(_OptMutation(m, label in NONFINITE), o)  # type: ignore[arg-type]
                    if progress and cls in BAD:
                        progress(f"{cls}: {' '.join(argv)[:200]}")
    return rep


@dataclass(frozen=True)
class _OptMutation:
    inner: Mutation
    nonfinite: bool

    def describe(self) -> str:
        return self.inner.describe()


def _options_of(parser: Any, command: str) -> set[str]:
    import argparse as _argparse

    for a in parser._actions:
        if isinstance(a, _argparse._SubParsersAction) and command in a.choices:
            return {s for act in a.choices[command]._actions for s in act.option_strings}
    return set()


def _run_stopped(argv: list[str]) -> Outcome:
    """run_tic3, where reaching a command's real work (the _Accepted stop) counts as exit 0."""
    if _TRACE:
        print("  case:", " ".join(argv)[:300], file=sys.stderr, flush=True)
    from tic3_mav.cli import main

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as e:
        return Outcome(e.code if isinstance(e.code, int) else 2, err.getvalue())
    except _Accepted:
        return Outcome(0, err.getvalue())
    except Exception as e:  # the stop may arrive wrapped by the command
        if isinstance(e.__cause__, _Accepted) or isinstance(e.__context__, _Accepted):
            return Outcome(0, err.getvalue())
        return Outcome(None, err.getvalue(), traceback.format_exc())
    return Outcome(code, err.getvalue())


def _trimmed_view(doc: Any, max_array: int) -> Any:
    """The document with long arrays cut to their first elements (only for choosing mutation paths)."""
    if isinstance(doc, dict):
        return {k: _trimmed_view(v, max_array) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_trimmed_view(v, max_array) for v in doc[:max_array]]
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="*", type=Path,
                    default=[ROOT / "missions" / "tic3_paper.toml", ROOT / "missions" / "small_field.toml"])
    ap.add_argument("--no-scenarios", action="store_true", help="do not fuzz the scenario files themselves")
    ap.add_argument("--study", type=Path, action="append", default=[],
                    help="also fuzz this tic3 batch study file (through tic3 batch FILE --dry-run)")
    ap.add_argument("--no-plan-folder", action="store_true", help="do not fuzz a plan folder")
    ap.add_argument("--no-area-files", action="store_true",
                    help="do not fuzz the GeoJSON / .plan area imports (of --plan-folder-of's scenario)")
    ap.add_argument("--plan-folder-of", type=Path, default=ROOT / "missions" / "small_field.toml",
                    help="scenario planned (lawnmower) for the plan-folder fuzz (default small_field)")
    ap.add_argument("--plan-folder", type=Path, default=None,
                    help="fuzz this existing plan folder instead of planning one")
    ap.add_argument("--no-options", action="store_true",
                    help="do not fuzz the command-line option values (simulate, fly, upload, plan, export)")
    ap.add_argument("--subprocess", action="store_true", help="run the tic3 executable for every case (slow)")
    ap.add_argument("--limit", type=int, default=None, help="at most N mutations per file")
    ap.add_argument("--direct", action="store_true",
                    help="plan folders: call the loaders export/simulate/upload/report use instead of "
                    "'tic3 validate DIR' (for trees that do not have it)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("-v", "--verbose", action="store_true", help="print each bad case as it is found")
    ap.add_argument("--trace", action="store_true",
                    help="print every case before it runs (to find a case that crashes the interpreter: "
                    "a segfault in a C extension cannot be caught in-process)")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    faulthandler.enable()
    global _TRACE
    _TRACE = args.trace
    progress = (lambda s: print("  " + s, file=sys.stderr)) if args.verbose else None
    reports = [] if args.no_scenarios else [
        fuzz_scenario(p, subprocess_mode=args.subprocess, limit=args.limit, progress=progress)
        for p in args.scenarios]
    for st in args.study:
        reports.append(fuzz_study(st, subprocess_mode=args.subprocess, limit=args.limit, progress=progress))
    if not args.no_area_files:
        reports.append(fuzz_area_files(args.plan_folder_of, subprocess_mode=args.subprocess, limit=args.limit,
                                       progress=progress))
    if not args.no_plan_folder:
        with tempfile.TemporaryDirectory(prefix="tic3-fuzz-plan-") as tmp:
            folder = args.plan_folder or make_plan_folder(args.plan_folder_of, Path(tmp) / "plan")
            reports.append(fuzz_plan_folder(folder, subprocess_mode=args.subprocess, limit=args.limit,
                                            progress=progress, direct=args.direct))
            reports[-1].target = f"plan folder {args.plan_folder}" if args.plan_folder else \
                f"plan folder of {args.plan_folder_of}"
            if not args.no_options:
                reports.append(fuzz_options(folder, args.plan_folder_of, progress=progress))
    if args.json:
        print(json.dumps([r.as_dict() for r in reports], indent=2))
    else:
        for r in reports:
            c = r.counts
            print(f"{r.target}: {r.total} mutations: {c['ok']} ok, {c['rejected']} rejected (exit 2), "
                  f"{c['traceback']} tracebacks, {c['accepted_nonfinite']} accepted NaN/inf, "
                  f"{c['other_exit']} other exits")
            for cls, what, detail in r.bad:
                print(f"  {cls:<18} {what}  -> {detail[:160]}")
    return 1 if any(r.counts[k] for r in reports for k in BAD) else 0


if __name__ == "__main__":
    sys.exit(main())
