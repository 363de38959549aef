"""Study files: ``load_study(path) -> Study`` (read, resolve and validate; every message names file and key).

A study is a set of scenarios and the options of ``tic3 plan`` (and optionally ``tic3 simulate``) to sweep.
Axes are command options, named as on the command line without the dashes (``plan.time-limit``,
``simulate.packet-loss``), so every option a command has — including the faults ``tic3 simulate`` gains —
is an axis without any code here knowing it. Options are checked against the commands' own argument parsers
(name, type, choices) when the study is loaded, before any case runs. See docs/batch.md for the format.
"""

from __future__ import annotations

import argparse
import difflib
import glob
import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from tic3_mav.errors import ScenarioError

#: A value an option takes in a study file (TOML scalars; a list for options given several times).
Value = bool | int | float | str | tuple[bool | int | float | str, ...]

COMMANDS = ("plan", "simulate")

#: Options the batch runner sets itself (or that make no sense in a study): refused in study files.
MANAGED_OPTIONS = {
    "plan": {"out", "o", "json", "quiet", "q", "force", "covered-from", "help", "h"},
    "simulate": {"serve", "preload", "base-port", "udp-gcs", "no-fly-at", "json", "quiet", "q", "help", "h"},
}

_TOP_KEYS = {"name", "description", "scenarios", "run", "sweep", "draws", "draw_seed", "case_timeout_s",
             "plan", "simulate", "axes"}

DEFAULT_CASE_TIMEOUT_S = 900.0


class StudyError(ScenarioError):
    """A study file could not be loaded; ``problems`` lists every problem (exit 2, like a bad scenario)."""


@dataclass(frozen=True)
class Distribution:
    """A random axis of a ``sweep = "random"`` study: ``uniform`` floats in [low, high] or ``integers``
    in [low, high] (both ends included)."""

    kind: str
    low: float
    high: float


@dataclass(frozen=True)
class Axis:
    """One swept command option: ``values`` (product or uniform choice) or a ``distribution`` (random)."""

    command: str
    option: str
    values: tuple[Value, ...] = ()
    distribution: Distribution | None = None

    @property
    def name(self) -> str:
        """The axis' column name in results: ``<command>.<option>``."""
        return f"{self.command}.{self.option}"


@dataclass(frozen=True)
class Study:
    """A validated study file. Paths are resolved; options are (name, value) pairs in file order."""

    path: Path
    text: str
    name: str
    description: str
    scenarios: tuple[Path, ...]
    run: tuple[str, ...]
    plan_options: tuple[tuple[str, Value], ...]
    simulate_options: tuple[tuple[str, Value], ...]
    axes: tuple[Axis, ...]
    sweep: str = "product"
    draws: int = 0
    draw_seed: int = 0
    case_timeout_s: float = DEFAULT_CASE_TIMEOUT_S

    @property
    def simulates(self) -> bool:
        return "simulate" in self.run


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.problems: list[str] = []

    def err(self, where: str, msg: str) -> None:
        self.problems.append(f"{self.path}: {where}: {msg}" if where else f"{self.path}: {msg}")


def _tname(v: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


def _unknown(r: _Reader, d: dict[str, Any], where: str, allowed: set[str]) -> None:
    for k in d:
        if k not in allowed:
            close = difflib.get_close_matches(k, sorted(allowed), n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (allowed: {', '.join(sorted(allowed))})"
            r.err(where, f"unknown key '{k}'{hint}")


@lru_cache(maxsize=4)
def command_actions(command: str) -> dict[str, argparse.Action]:
    """The long options of ``tic3 COMMAND`` (name without dashes -> argparse action), from the CLI's parser."""
    from tic3_mav.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    p = sub.choices[command]
    out: dict[str, argparse.Action] = {}
    for a in p._actions:
        for s in a.option_strings:
            if s.startswith("--"):
                out[s[2:]] = a
    return out


def _is_flag(a: argparse.Action) -> bool:
    return isinstance(a, argparse._StoreTrueAction | argparse._StoreFalseAction)


def _check_scalar(r: _Reader, where: str, command: str, option: str, a: argparse.Action, v: Any) -> bool:
    if _is_flag(a):
        if not isinstance(v, bool):
            r.err(where, f"'tic3 {command} --{option}' is an on/off flag: give true or false, got {_tname(v)} {v!r}")
            return False
        return True
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        r.err(where, f"'tic3 {command} --{option}' takes a value: give a number or a string, got {_tname(v)}")
        return False
    if isinstance(v, float) and not math.isfinite(v):
        r.err(where, f"must be finite, got {v}")
        return False
    text = format_value(v)
    conv: Any = a.type
    try:
        got = conv(text) if callable(conv) else text
    except (TypeError, ValueError, argparse.ArgumentTypeError):
        kind = {"int": "an integer", "float": "a number"}.get(getattr(conv, "__name__", ""), "another value")
        r.err(where, f"'tic3 {command} --{option}' takes {kind}, got {v!r}")
        return False
    if a.choices is not None and got not in a.choices:
        r.err(where, f"{v!r} is not a choice of 'tic3 {command} --{option}' ({', '.join(map(str, a.choices))})")
        return False
    return True


def _check_value(r: _Reader, where: str, command: str, option: str, v: Any) -> Value | None:
    """Check one option value against the command's parser; returns it as a study Value or None."""
    actions = command_actions(command)
    a = actions[option]
    if isinstance(v, list):
        repeatable = isinstance(a, argparse._AppendAction) or a.nargs in ("+", "*") or isinstance(a.nargs, int)
        if not repeatable:
            r.err(where, f"'tic3 {command} --{option}' takes one value, got a list")
            return None
        if not all(_check_scalar(r, where, command, option, a, x) for x in v):
            return None
        return tuple(v)
    if not _check_scalar(r, where, command, option, a, v):
        return None
    return v


def _check_option(r: _Reader, where: str, command: str, option: str) -> bool:
    actions = command_actions(command)
    if option in MANAGED_OPTIONS[command]:
        r.err(where, f"'--{option}' of 'tic3 {command}' is set by tic3 batch itself (or not available in studies)")
        return False
    if option not in actions:
        allowed = sorted(k for k in actions if k not in MANAGED_OPTIONS[command])
        close = difflib.get_close_matches(option, allowed, n=1, cutoff=0.6)
        hint = f" (did you mean '{close[0]}'?)" if close else f" (it has: {', '.join(allowed)})"
        r.err(where, f"'tic3 {command}' has no option '--{option}'{hint}")
        return False
    return True


def format_value(v: Value) -> str:
    """An option value as it goes on the command line (floats keep full precision)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def show_value(v: Value) -> str:
    """An axis value for people: a list as its items, an empty list (option not given) as "none"."""
    if isinstance(v, tuple):
        return ",".join(map(format_value, v)) if v else "none"
    return format_value(v)


def option_argv(command: str, option: str, value: Value) -> list[str]:
    """The command-line words for ``--option value`` (a flag: present when true; a list: repeated or nargs)."""
    a = command_actions(command)[option]
    flag = f"--{option}"
    if _is_flag(a):
        return [flag] if value else []
    if isinstance(value, tuple):
        if isinstance(a, argparse._AppendAction):
            return [w for x in value for w in (flag, format_value(x))]
        return [flag, *map(format_value, value)]
    return [flag, format_value(value)]


def _options(r: _Reader, doc: dict[str, Any], command: str) -> tuple[tuple[str, Value], ...]:
    t = doc.get(command)
    if t is None:
        return ()
    if not isinstance(t, dict):
        r.err("", f"'{command}' must be a table of 'tic3 {command}' options, got {_tname(t)}")
        return ()
    out: list[tuple[str, Value]] = []
    for opt, v in t.items():
        where = f"{command}.{opt}"
        if isinstance(v, dict):
            r.err(where, "must be an option value, got a table")
            continue
        if _check_option(r, where, command, opt):
            val = _check_value(r, where, command, opt, v)
            if val is not None:
                out.append((opt, val))
    return tuple(out)


def _axis(r: _Reader, command: str, opt: str, v: Any, sweep: str) -> Axis | None:
    where = f"axes.{command}.{opt}"
    if not _check_option(r, where, command, opt):
        return None
    if isinstance(v, dict):
        if sweep != "random":
            r.err(where, "a distribution ({uniform = [...]} or {integers = [...]}) needs sweep = \"random\"; "
                  "a product sweep takes a list of values")
            return None
        kinds = [k for k in ("uniform", "integers") if k in v]
        if len(kinds) != 1 or len(v) != 1:
            r.err(where, "a distribution is {uniform = [low, high]} or {integers = [low, high]}")
            return None
        kind = kinds[0]
        lo_hi = v[kind]
        ok_num = (isinstance(lo_hi, list) and len(lo_hi) == 2
                  and all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in lo_hi))
        if not ok_num or lo_hi[0] > lo_hi[1]:
            r.err(where, f"{kind} must be [low, high] with low <= high, got {lo_hi!r}")
            return None
        if kind == "integers" and not all(isinstance(x, int) for x in lo_hi):
            r.err(where, f"integers takes two integers, got {lo_hi!r}")
            return None
        sample = lo_hi[0] if kind == "integers" else float(lo_hi[0])
        if _check_value(r, where, command, opt, sample) is None:
            return None
        return Axis(command, opt, distribution=Distribution(kind, lo_hi[0], lo_hi[1]))
    if not isinstance(v, list) or not v:
        r.err(where, f"an axis is a non-empty list of values, got {_tname(v)}")
        return None
    values: list[Value] = []
    for i, x in enumerate(v):
        val = _check_value(r, f"{where}[{i}]", command, opt, x)
        if val is None:
            return None
        values.append(val)
    if len(set(values)) != len(values):
        r.err(where, "a value is listed twice")
        return None
    return Axis(command, opt, values=tuple(values))


def _is_file(p: Path) -> bool:
    """Path.is_file that answers False for a name the OS refuses (too long, ...) instead of raising."""
    try:
        return p.is_file()
    except OSError:
        return False


def _scenarios(r: _Reader, doc: dict[str, Any], base: Path) -> tuple[Path, ...]:
    v = doc.get("scenarios")
    if v is None:
        r.err("", "missing required key 'scenarios' (a list of scenario files or globs, relative to the study file)")
        return ()
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        r.err("scenarios", "must be a non-empty list of file names or globs")
        return ()
    out: list[Path] = []
    for i, pat in enumerate(v):
        p = Path(pat).expanduser()
        full = p if p.is_absolute() else base / p
        if glob.has_magic(pat):
            hits = sorted(Path(h) for h in glob.glob(str(full), recursive=True) if _is_file(Path(h)))
            if not hits:
                r.err(f"scenarios[{i}]", f"the glob '{pat}' matches no file (relative to {base})")
            out += hits
        elif not _is_file(full):
            r.err(f"scenarios[{i}]", f"no such file: {str(full)[:300]}")
        else:
            out.append(full)
    seen: set[Path] = set()
    uniq = []
    for p in out:
        rp = p.resolve()
        if rp not in seen:
            seen.add(rp)
            uniq.append(p)
    return tuple(uniq)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; raise :class:`StudyError` listing every problem found."""
    path = Path(path)
    r = _Reader(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyError([f"{path}: no such file"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError([f"{path}: cannot read: {e}"]) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise StudyError([f"{path}: TOML syntax error: {e}"]) from None
    _unknown(r, doc, "", _TOP_KEYS)
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name:
        r.err("name", f"must be a non-empty string, got {_tname(name)}")
        name = path.stem
    description = doc.get("description", "")
    if not isinstance(description, str):
        r.err("description", f"must be a string, got {_tname(description)}")
        description = ""
    scenarios = _scenarios(r, doc, path.parent)

    run = doc.get("run", ["plan"])
    if isinstance(run, str):
        run = [run]
    if run not in (["plan"], ["plan", "simulate"]):
        r.err("run", f"must be [\"plan\"] or [\"plan\", \"simulate\"], got {run!r}")
        run = ["plan"]

    sweep = doc.get("sweep", "product")
    if sweep not in ("product", "random"):
        r.err("sweep", f"must be \"product\" or \"random\", got {sweep!r}")
        sweep = "product"
    draws = doc.get("draws", 0)
    draw_seed = doc.get("draw_seed", 0)
    if sweep == "random":
        if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
            r.err("draws", f"sweep = \"random\" needs draws = N (cases per scenario, N >= 1), got {draws!r}")
            draws = 0
        if isinstance(draw_seed, bool) or not isinstance(draw_seed, int) or draw_seed < 0:
            r.err("draw_seed", f"must be a non-negative integer, got {draw_seed!r}")
            draw_seed = 0
    else:
        for k in ("draws", "draw_seed"):
            if k in doc:
                r.err(k, "only used with sweep = \"random\"")
    timeout = doc.get("case_timeout_s", DEFAULT_CASE_TIMEOUT_S)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not (math.isfinite(timeout)
                                                                                 and timeout > 0):
        r.err("case_timeout_s", f"must be a positive number of seconds, got {timeout!r}")
        timeout = DEFAULT_CASE_TIMEOUT_S

    plan_options = _options(r, doc, "plan")
    simulate_options = _options(r, doc, "simulate")
    if simulate_options and "simulate" not in run:
        r.err("simulate", "simulate options are given but run does not include \"simulate\"")

    axes: list[Axis] = []
    t = doc.get("axes", {})
    if not isinstance(t, dict):
        r.err("", f"'axes' must be a table (axes.plan.OPTION = [values]), got {_tname(t)}")
        t = {}
    for command, opts in t.items():
        if command not in COMMANDS:
            r.err(f"axes.{command}", "an axis is 'plan.OPTION' or 'simulate.OPTION' (an option of that command)")
            continue
        if command == "simulate" and "simulate" not in run:
            r.err(f"axes.{command}", "simulate axes need run = [\"plan\", \"simulate\"]")
            continue
        if not isinstance(opts, dict):
            r.err(f"axes.{command}", f"must be a table of options, got {_tname(opts)}")
            continue
        fixed = dict(plan_options if command == "plan" else simulate_options)
        for opt, v in opts.items():
            if opt in fixed:
                r.err(f"axes.{command}.{opt}", f"also fixed in [{command}]; keep one")
                continue
            a = _axis(r, command, opt, v, sweep)
            if a is not None:
                axes.append(a)
    if r.problems:
        raise StudyError(r.problems)
    return Study(path=path, text=text, name=name, description=description, scenarios=scenarios,
                 run=tuple(run), plan_options=plan_options, simulate_options=simulate_options, axes=tuple(axes),
                 sweep=sweep, draws=int(draws), draw_seed=int(draw_seed), case_timeout_s=float(timeout))
