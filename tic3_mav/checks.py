"""Checks for what users hand tic3 (scenario keys, plan-folder JSON, command-line values): every number
finite and in range, every problem one sentence naming the file, the key path and the vehicle.

The rule for every input: collect every problem at once, report each as ``FILE: WHERE: message`` and exit 2
(:class:`~tic3_mav.errors.ScenarioError` / :class:`~tic3_mav.errors.ExportError`), never a traceback and
never a NaN let through. Three entry points:

* :func:`number_problem` — why a value is not an acceptable number (or None): not a number (booleans are
  not numbers), NaN, ±inf, not an integer, outside ``lo``/``hi``. Everything below uses it.
* :class:`Reader` — reads keys of one parsed file (TOML or JSON tables), collecting problems:
  ``r.number(d, where, key, lo=, hi=)``, ``r.quantity(d, where, base, "length", hi=)`` (unit-suffixed keys),
  ``r.string``, ``r.boolean``, ``r.table``, ``r.unknown``. ``where`` is the key path with the vehicle, as
  messages show it: ``"vehicles[2] 'usv': entry"``.
* :func:`number_arg` — an ``argparse`` ``type=`` for a command-line number (``--speedup``,
  ``--wind``-style values): finite and in range, or argparse's own "invalid value" message and exit 2.
"""

from __future__ import annotations

import argparse
import difflib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: Units accepted as key suffixes, with the factor to SI (m, m/s, s).
UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "km": 1000.0},
    "speed": {"m_s": 1.0, "km_h": 1000.0 / 3600.0, "kn": 1852.0 / 3600.0},
    "time": {"s": 1.0, "min": 60.0, "h": 3600.0},
}

#: Ceilings (SI) for any quantity of a dimension unless the key has its own: far past anything a real
#: mission has, low enough that an absurd value (1e300) is refused before it reaches the planner.
#: length: a quarter of the Earth's circumference; speed: Mach 3; time: 30 days.
MAX_QUANTITY_SI: dict[str, float] = {"length": 10_000_000.0, "speed": 1_000.0, "time": 30 * 86_400.0}

#: Ceiling for integer settings without their own (a loop count or a size nobody means).
MAX_INTEGER = 1_000_000


def type_name(v: Any) -> str:
    """The TOML/JSON name of a value's type, for messages ("string", "array", "table", ...)."""
    return {str: "string", int: "integer", float: "number", bool: "boolean", list: "array", dict: "table",
            type(None): "null"}.get(type(v), type(v).__name__)


def is_number(v: Any) -> bool:
    """An int or float that is not a bool (JSON/TOML ``true`` is not a number)."""
    return isinstance(v, int | float) and not isinstance(v, bool)


def is_finite_number(v: Any) -> bool:
    """A number that is neither NaN nor ±inf."""
    return is_number(v) and math.isfinite(v)


def _g(v: float) -> str:
    return f"{v:,g}" if abs(v) < 1e15 else f"{v:g}"


def range_text(lo: float | None, hi: float | None, *, lo_open: bool = False, hi_open: bool = False) -> str:
    """"between 0 and 10", "> 0", "<= 5" — the range a value must be in, as a message says it."""
    if lo is not None and hi is not None and not lo_open and not hi_open:
        return f"between {_g(lo)} and {_g(hi)}"
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {_g(lo)}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {_g(hi)}")
    return " and ".join(parts)


def number_problem(v: Any, *, integer: bool = False, lo: float | None = None, hi: float | None = None,
                   lo_open: bool = False, hi_open: bool = False) -> str | None:
    """Why ``v`` is not an acceptable number, as the end of a sentence ("must be finite, got nan"), or None.

    NaN and ±inf are never acceptable; ``integer`` also refuses floats; ``lo``/``hi`` bound it (inclusive
    unless ``lo_open``/``hi_open``)."""
    if integer:
        if not isinstance(v, int) or isinstance(v, bool):
            return f"must be an integer, got {type_name(v)} {_short_repr(v)}"
    elif not is_number(v):
        return f"must be a number, got {type_name(v)} {_short_repr(v)}"
    if not math.isfinite(v):
        return f"must be a finite number, got {v}"
    if ((lo is not None and (v < lo or (lo_open and v == lo)))
            or (hi is not None and (v > hi or (hi_open and v == hi)))):
        return f"must be {range_text(lo, hi, lo_open=lo_open, hi_open=hi_open)}, got {_g(v)}"
    return None


def _short_repr(v: Any, limit: int = 60) -> str:
    s = repr(v)
    return s if len(s) <= limit else s[: limit - 5] + "...'" if isinstance(v, str) else s[: limit - 3] + "..."


def join_key(where: str, key: str) -> str:
    """Key path for messages: the table part of ``where`` (after a vehicle label) joined with ``key``."""
    if "'" in where:  # "vehicles[2] 'usv'" or "vehicles[2] 'usv': exit"
        rest = where.split(": ", 1)[1] if ": " in where else ""
        return f"{rest}.{key}" if rest else key
    return f"{where}.{key}" if where else key


def quantity_keys(base: str, dim: str) -> set[str]:
    """Every key a quantity may be given as: ``base`` with each unit suffix of ``dim``."""
    return {base + "_" + u for u in UNITS[dim]}


class Reader:
    """Reads the keys of one parsed file, collecting problems; every message names the file, key path and
    vehicle (``where``). A failed read returns the ``default`` and leaves a problem in :attr:`problems`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.problems: list[str] = []

    def err(self, where: str, msg: str) -> None:
        self.problems.append(f"{self.path}: {where}: {msg}" if where else f"{self.path}: {msg}")

    def table(self, d: Any, where: str, key: str, *, required: bool = True) -> dict[str, Any] | None:
        v = d.get(key) if isinstance(d, dict) else None
        if v is None:
            if required:
                self.err(where, f"missing required table '{key}'")
            return None
        if not isinstance(v, dict):
            self.err(where, f"'{key}' must be a table, got {type_name(v)}")
            return None
        return v

    def unknown(self, d: dict[str, Any], where: str, allowed: set[str]) -> None:
        for k in d:
            if k not in allowed:
                close = difflib.get_close_matches(k, sorted(allowed), n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else f" (allowed: {', '.join(sorted(allowed))})"
                self.err(where, f"unknown key '{join_key(where, _short(k))}'{hint}")

    def quantity(self, d: dict[str, Any], where: str, base: str, dim: str, *, required: bool = False,
                 default: float | None = None, positive: bool = False, nonneg: bool = False,
                 lo: float | None = None, hi: float | None = None) -> float | None:
        """A quantity given with a unit suffix (``speed_m_s``, ``speed_kn``...), in SI. ``lo``/``hi`` are SI
        (inclusive); ``hi`` defaults to :data:`MAX_QUANTITY_SI` of the dimension."""
        found = [(base + "_" + u, f) for u, f in UNITS[dim].items() if base + "_" + u in d]
        if not found:
            if required:
                variants = ", ".join(base + "_" + u for u in UNITS[dim])
                self.err(where, f"missing required key '{base}' (give it as one of {variants})")
            return default
        if len(found) > 1:
            self.err(where, f"'{base}' is given twice ({' and '.join(k for k, _ in found)}); keep one")
        key, factor = found[0]
        val = d[key]
        hi_si = MAX_QUANTITY_SI[dim] if hi is None else hi
        lo_si = 0.0 if (positive or nonneg) and lo is None else lo
        why = number_problem(val, lo=None if lo_si is None else lo_si / factor, hi=hi_si / factor,
                             lo_open=positive and lo is None)
        if why is not None:
            if positive and lo is None and is_finite_number(val) and val <= 0:
                why = f"must be positive, got {_g(val)}"
            elif nonneg and lo is None and is_finite_number(val) and val < 0:
                why = f"must not be negative, got {_g(val)}"
            self.err(where, f"'{key}' {why}")
            return default
        return float(val) * factor

    def number(self, d: dict[str, Any], where: str, key: str, *, required: bool = False,
               default: Any = None, integer: bool = False, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> Any:
        """A plain number (``heading_deg``, ``sensor_width_mm``, ``seed``): finite, in range (integers also
        at most :data:`MAX_INTEGER` unless ``hi`` says otherwise)."""
        if key not in d:
            if required:
                self.err(where, f"missing required key '{key}'")
            return default
        val = d[key]
        why = number_problem(val, integer=integer, lo=lo, hi=MAX_INTEGER if integer and hi is None else hi,
                             lo_open=lo_open, hi_open=hi_open)
        if why is not None:
            self.err(where, f"'{key}' {why}")
            return default
        return val

    def string(self, d: dict[str, Any], where: str, key: str, *, required: bool = False,
               default: str | None = None, choices: tuple[str, ...] | None = None) -> str | None:
        if key not in d:
            if required:
                extra = f" (one of {', '.join(choices)})" if choices else ""
                self.err(where, f"missing required key '{key}'{extra}")
            return default
        val = d[key]
        if not isinstance(val, str):
            self.err(where, f"'{key}' must be a string, got {type_name(val)} {_short_repr(val)}")
            return default
        if choices and val not in choices:
            close = difflib.get_close_matches(val, choices, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            self.err(where, f"'{key}' must be one of {', '.join(choices)}, got '{_short(val)}'{hint}")
            return default
        return val

    def boolean(self, d: dict[str, Any], where: str, key: str, *, default: bool) -> bool:
        if key not in d:
            return default
        if not isinstance(d[key], bool):
            self.err(where, f"'{key}' must be true or false, got {type_name(d[key])} {_short_repr(d[key])}")
            return default
        return bool(d[key])


def _short(s: str, limit: int = 60) -> str:
    return s if len(s) <= limit else s[: limit - 3] + "..."


def number_arg(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
               hi_open: bool = False, integer: bool = False) -> Callable[[str], float]:
    """An argparse ``type=`` for a number flag: finite, in range; otherwise argparse prints
    ``argument --speedup: invalid value: must be > 0, got nan`` and exits 2.

        p.add_argument("--speedup", type=number_arg(lo=0, lo_open=True))"""

    def convert(text: str) -> float:
        try:
            v: Any = int(text, 10) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"invalid value {text!r}: must be {'an integer' if integer else 'a number'}") from None
        why = number_problem(v, integer=integer, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
        if why is not None:
            raise argparse.ArgumentTypeError(f"invalid value {text!r}: {why}")
        return v

    convert.__name__ = "int" if integer else "float"  # what argparse and tic3 batch's checks call the type
    return convert


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number (strict JSON has no NaN or Infinity; write null)")


def loads_strict_json(text: str) -> Any:
    """``json.loads`` that refuses the NaN/Infinity literals Python's reader accepts (tic3 writes strict
    JSON, and so do QGroundControl and Foxglove). Raises ValueError with the line of a syntax error."""
    import json

    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as e:
        raise ValueError(f"line {e.lineno}: {e.msg}") from None
