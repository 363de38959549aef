"""tic3_mav.checks and bad input everywhere: numbers finite and in range, and a property test that mutates
valid scenarios, area files and plan folders and gets exit 0 or 2 with a message, never a traceback.

Runs the command functions in-process (``tic3_mav.cli.main``) and never plans: a plan folder is written once
from a synthetic plan. Mutations come from tools/fuzz_inputs.py (the fuzzer these properties generalise).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tests.conftest import MINIMAL_SCENARIO, MISSIONS, REPO
from tests.mission_fixtures import mixed_scenario, synthetic_plan
from tic3_mav.checks import Reader, number_arg, number_problem
from tic3_mav.cli import main
from tic3_mav.errors import ExportError


def _load_fuzzer():
    spec = importlib.util.spec_from_file_location("fuzz_inputs", REPO / "tools" / "fuzz_inputs.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["fuzz_inputs"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


F = _load_fuzzer()

# ------------------------------------------------------------------------------------------ number checks


@pytest.mark.parametrize(("value", "kw", "why"), [
    (math.nan, {}, "must be a finite number, got nan"),
    (math.inf, {"lo": 0}, "must be a finite number, got inf"),
    (-math.inf, {}, "must be a finite number, got -inf"),
    (True, {}, "must be a number, got boolean True"),
    ("3", {}, "must be a number, got string '3'"),
    (2.5, {"integer": True}, "must be an integer, got number 2.5"),
    (0, {"lo": 0, "lo_open": True}, "must be > 0, got 0"),
    (11, {"lo": 0, "hi": 10}, "must be between 0 and 10, got 11"),
    (1e300, {"hi": 1000}, "must be <= 1,000, got 1e+300"),
])
def test_number_problem_names_the_reason(value, kw, why):
    assert number_problem(value, **kw) == why


@pytest.mark.parametrize(("value", "kw"), [(0, {}), (3, {"integer": True}), (1e-9, {"lo": 0, "lo_open": True}),
                                            (10, {"lo": 0, "hi": 10}), (-360.0, {"lo": -360, "hi": 360})])
def test_number_problem_accepts_good_numbers(value, kw):
    assert number_problem(value, **kw) is None


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_number_problem_refuses_exactly_the_non_finite(x):
    assert (number_problem(x) is None) == math.isfinite(x)


def test_reader_quantity_is_finite_in_range_and_si(tmp_path):
    r = Reader(tmp_path / "f.toml")
    d = {"speed_kn": 10, "alt_m": math.nan, "t_min": 1e300, "d_m": -1}
    assert r.quantity(d, "vehicles[0] 'a'", "speed", "speed") == pytest.approx(10 * 1852 / 3600)
    assert r.quantity(d, "vehicles[0] 'a'", "alt", "length") is None
    assert r.quantity(d, "vehicles[0] 'a': exit", "t", "time") is None
    assert r.quantity(d, "fleet", "d", "length", nonneg=True) is None
    assert r.problems == [
        f"{tmp_path / 'f.toml'}: vehicles[0] 'a': 'alt_m' must be a finite number, got nan",
        f"{tmp_path / 'f.toml'}: vehicles[0] 'a': exit: 't_min' must be <= 43,200, got 1e+300",
        f"{tmp_path / 'f.toml'}: fleet: 'd_m' must not be negative, got -1",
    ]


def test_number_arg_gives_argparse_exit_2_with_the_reason(capsys):
    p = argparse.ArgumentParser(prog="x")
    p.add_argument("--speedup", type=number_arg(lo=0, lo_open=True))
    assert p.parse_args(["--speedup", "2.5"]).speedup == 2.5
    for bad, why in (("nan", "must be a finite number, got nan"), ("0", "must be > 0, got 0"),
                     ("fast", "must be a number")):
        with pytest.raises(SystemExit) as e:
            p.parse_args(["--speedup", bad])
        assert e.value.code == 2 and why in capsys.readouterr().err


# ------------------------------------------------------------------------- the issue's cases, pinned


def _validate(path: Path, capsys) -> tuple[int, str]:
    code = main(["validate", str(path), "--quiet"])
    return code, capsys.readouterr().err


def _mutated(tmp_path: Path, source: Path, path: tuple, value) -> Path:
    doc = tomllib.loads(source.read_text(encoding="utf-8"))
    out = tmp_path / source.name
    out.write_text(F.dumps_toml(F.apply_mutation(doc, F.Mutation(path, "set", "x", value))), encoding="utf-8")
    return out


@pytest.mark.parametrize(("path", "value", "message"), [
    (("frame", "origin_lat_deg"), math.nan, "frame: 'origin_lat_deg' must be a finite number, got nan"),
    (("frame", "origin_lon_deg"), math.nan, "frame: 'origin_lon_deg' must be a finite number, got nan"),
    (("area", "polygon", 0, 0), math.nan, "area: 'polygon' point 0 [nan, -150] has a coordinate that is not a "
                                          "finite number (nan)"),
    (("area", "polygon", 2, 1), math.inf, "area: 'polygon' point 2 [200, inf] has a coordinate"),
    (("no_fly", 0, "polygon", 1, 0), -math.inf, "no_fly[0] 'restricted': 'polygon' point 1 [-inf, -89.5]"),
    (("vehicles", 0, "entry", "heading_deg"), math.nan,
     "vehicles[0] 'uav1': entry: 'heading_deg' must be a finite number, got nan"),
    (("vehicles", 2, "speed_m_s"), 1e300, "vehicles[2] 'usv': 'speed_m_s' must be > 0 and <= 1,000, got 1e+300"),
    (("area", "polygon", 1, 0), 1e300,
     "area: 'polygon' point 1 [1e+300, -150] lies 1e+300 km from the frame origin; the local frame reaches 1,000 km"),
    (("planner", "time_limit_s"), math.nan, "planner: 'time_limit_s' must be a finite number, got nan"),
])
def test_issue_cases_on_the_paper_scenario_exit_2_naming_file_key_vehicle(tmp_path, capsys, path, value, message):
    f = _mutated(tmp_path, MISSIONS / "tic3_paper.toml", path, value)
    code, err = _validate(f, capsys)
    assert code == 2 and f"{f}: {message}" in err and "Traceback" not in err, err


def test_camera_footprint_nan_and_inf_refused_on_small_field(tmp_path, capsys):
    f = _mutated(tmp_path, MISSIONS / "small_field.toml", ("vehicles", 0, "footprint", "focal_length_mm"), math.inf)
    code, err = _validate(f, capsys)
    assert code == 2 and "vehicles[0] 'quad1': footprint: 'focal_length_mm' must be a finite number, got inf" in err


def test_every_problem_is_listed_at_once(tmp_path, capsys):
    doc = tomllib.loads((MISSIONS / "tic3_paper.toml").read_text(encoding="utf-8"))
    doc["vehicles"][0]["entry"]["heading_deg"] = math.nan
    doc["vehicles"][3]["speed_m_s"] = math.inf
    doc["no_fly"][0]["polygon"][0][0] = math.nan
    f = tmp_path / "three.toml"
    f.write_text(F.dumps_toml(doc), encoding="utf-8")
    code, err = _validate(f, capsys)
    assert code == 2 and "3 problems found" in err
    assert "'uav1'" in err and "'tactical'" in err and "'restricted'" in err


def test_geojson_polygon_with_an_empty_hole_is_a_message_not_a_crash(tmp_path, capsys):
    """An empty ring reached shapely/GEOS and crashed the interpreter (segfault) in Polygon.intersects."""
    target = F.make_area_files_scenario(MISSIONS / "small_field.toml", tmp_path)
    gj = json.loads((tmp_path / "area.geojson").read_text(encoding="utf-8"))
    gj["features"][0]["geometry"]["coordinates"][1] = []
    (tmp_path / "area.geojson").write_text(json.dumps(gj), encoding="utf-8")
    code, err = _validate(target, capsys)
    assert code == 2 and "features[0]: a polygon ring needs at least 3 distinct points, got 0" in err


# ------------------------------------------------------------------------------- mutation properties

#: Values a mutation may put anywhere: NaN/inf, extreme and ordinary numbers, wrong types, odd strings.
VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0, -1, 1e300, -1e300, 2**63 - 1, True, "", [], {}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.text(max_size=20),
    st.lists(st.floats(allow_nan=True), max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)

SCENARIO_TEXTS = {
    "mini.toml": MINIMAL_SCENARIO,
    "small_field.toml": (MISSIONS / "small_field.toml").read_text(encoding="utf-8"),
    "tic3_paper.toml": (MISSIONS / "tic3_paper.toml").read_text(encoding="utf-8"),
}
SCENARIO_DOCS = {k: tomllib.loads(v) for k, v in SCENARIO_TEXTS.items()}
SCENARIO_PATHS = {k: [p for p, _ in F._walk(d) if p] for k, d in SCENARIO_DOCS.items()}


def _is_nonfinite(v) -> bool:
    return isinstance(v, float) and not math.isfinite(v)


def _contains_nonfinite(v) -> bool:
    if isinstance(v, list):
        return any(_contains_nonfinite(x) for x in v)
    if isinstance(v, dict):
        return any(_contains_nonfinite(x) for x in v.values())
    return _is_nonfinite(v)


@st.composite
def scenario_mutations(draw):
    name = draw(st.sampled_from(sorted(SCENARIO_DOCS)))
    path = draw(st.sampled_from(SCENARIO_PATHS[name]))
    op = draw(st.sampled_from(["set", "set", "set", "delete", "add_key"]))
    value = draw(st.text(min_size=1, max_size=10)) if op == "add_key" else draw(VALUES)
    return name, F.Mutation(path, op, "hypothesis", value)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(scenario_mutations())
@example(("tic3_paper.toml", F.Mutation(("frame", "origin_lat_deg"), "set", "nan", math.nan)))
@example(("tic3_paper.toml", F.Mutation(("area", "polygon", 0, 1), "set", "inf", math.inf)))
@example(("tic3_paper.toml", F.Mutation(("no_fly", 0, "polygon", 2, 0), "set", "nan", math.nan)))
@example(("tic3_paper.toml", F.Mutation(("vehicles", 1, "entry", "heading_deg"), "set", "nan", math.nan)))
@example(("small_field.toml", F.Mutation(("area", "holes", 0, 0, 0), "set", "nan", math.nan)))
@example(("small_field.toml", F.Mutation(("vehicles", 0, "footprint", "sensor_width_mm"), "set", "inf", math.inf)))
def test_a_mutated_scenario_is_accepted_or_refused_with_a_message(tmp_path, capsys, case):
    name, m = case
    doc = F.apply_mutation(SCENARIO_DOCS[name], m) if m.op != "add_key" else _add_key(SCENARIO_DOCS[name], m)
    f = tmp_path / name
    f.write_text(F.dumps_toml(doc), encoding="utf-8")
    code = main(["validate", str(f), "--quiet"])  # an exception escaping here fails the test: a traceback
    err = capsys.readouterr().err
    assert code in (0, 2), (code, err)
    if code == 2:
        assert err.strip() and "Traceback" not in err
    if m.op == "set" and _contains_nonfinite(m.value):
        assert code == 2, f"{m.describe()} = {m.value!r} was accepted"


def _add_key(doc, m):
    parent = F.apply_mutation(doc, F.Mutation((), "add_key", "x", "zzz"))  # a deep copy
    del parent["zzz"]
    node = parent
    for p in m.path:
        node = node[p]
    if isinstance(node, dict):
        node[m.value] = 1
    return parent


# ---------------------------------------------------------------------------------- plan folders


@pytest.fixture(scope="module")
def plan_folder(tmp_path_factory):
    """A plan folder written once from a synthetic plan (no planning)."""
    from tic3_mav.export.folder import write_plan_folder

    base = tmp_path_factory.mktemp("pf")
    s = mixed_scenario(base)
    return write_plan_folder(base / "out", s, synthetic_plan(s.problem)).path


def test_a_good_plan_folder_validates(plan_folder, capsys):
    assert main(["validate", str(plan_folder)]) == 0
    out = capsys.readouterr().out
    assert "plan folder of 'mixed'" in out and "ok: no problems found" in out


PLAN_FILES = ("plan.json", "summary.json", "wing.plan")
BIG = 123456789.125


@pytest.fixture(scope="module")
def plan_docs(plan_folder):
    docs = {n: json.loads((plan_folder / n).read_text(encoding="utf-8")) for n in PLAN_FILES}
    paths = {n: [p for p, _ in F._walk(F._opaque_view(F._trimmed_view(d, 2), n)) if p] for n, d in docs.items()}
    return docs, paths


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_mutated_plan_folder_is_accepted_or_refused_with_a_message(tmp_path, capsys, plan_folder, plan_docs,
                                                                      data):
    import shutil

    docs, paths = plan_docs
    name = data.draw(st.sampled_from(PLAN_FILES))
    path = data.draw(st.sampled_from(paths[name]))
    op = data.draw(st.sampled_from(["set", "set", "delete"]))
    value = data.draw(VALUES) if op == "set" else None
    work = tmp_path / "pf"
    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(plan_folder, work)
    (work / name).write_text(json.dumps(F.apply_mutation(docs[name], F.Mutation(path, op, "h", value))),
                             encoding="utf-8")
    code = main(["validate", str(work), "--quiet"])
    err = capsys.readouterr().err
    assert code in (0, 2), (code, err)
    if code == 2:
        assert err.strip() and "Traceback" not in err
    if op == "set" and _contains_nonfinite(value):  # json.dumps writes NaN/Infinity: not JSON, refused
        assert code == 2


@pytest.mark.parametrize(("name", "edit", "message"), [
    ("plan.json", lambda d: d["trajectories"][0]["x_m"].__setitem__(3, BIG),
     "plan.json: trajectories[0] 'wing': 'x_m'[3] must be a finite number, got inf"),
    ("plan.json", lambda d: d.__setitem__("status", 5), "plan.json: 'status' must be a string, got integer 5"),
    ("plan.json", lambda d: d["trajectories"][1].pop("t_s"), "trajectories[1] 'quad': missing required key 't_s'"),
    ("plan.json", lambda d: d["settings"].__setitem__("horizon_steps", "3"),
     "plan.json: settings: 'horizon_steps' must be an integer, got string '3'"),
    ("plan.json", lambda d: d.__setitem__("mission_start_unix_ns", 10**30),
     "'mission_start_unix_ns' must be between 0 and"),
    ("plan.json", lambda d: d["diagnostics"].__setitem__("exact_coverage", "high"),
     "plan.json: diagnostics: 'exact_coverage' must be a number, got string 'high'"),
    ("plan.json", lambda d: d["diagnostics"].__setitem__("clock_cut", 3),
     "plan.json: diagnostics: 'clock_cut' must be an array of strings, got integer"),
    ("summary.json", lambda d: d.__setitem__("format", "x"), "summary.json: not a tic3-plan-summary file"),
    ("wing.plan", lambda d: d["mission"]["items"][0]["params"].__setitem__(4, BIG),
     "wing.plan: mission.items[0]: frame (0..255) and command (0..65535) must be integers, params finite"),
    ("wing.plan", lambda d: d["mission"].__setitem__("cruiseSpeed", "fast"),
     "wing.plan: mission.cruiseSpeed must be a number of m/s between 0 and 1000, got 'fast'"),
    ("wing.plan", lambda d: d["mission"].__setitem__("plannedHomePosition", [float("nan"), 8, 0]),
     "wing.plan: not valid JSON (NaN is not a JSON number"),
])
def test_hand_edited_plan_folder_files_are_named_with_the_key(tmp_path, capsys, plan_folder, name, edit, message):
    import shutil

    work = tmp_path / "pf"
    shutil.copytree(plan_folder, work)
    doc = json.loads((work / name).read_text(encoding="utf-8"))
    edit(doc)
    # BIG is written as 1e400: valid JSON that Python's reader turns into inf
    (work / name).write_text(json.dumps(doc).replace(repr(BIG), "1e400"), encoding="utf-8")
    assert main(["validate", str(work), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_the_commands_that_read_a_folder_refuse_the_same_files(tmp_path, plan_folder):
    import shutil

    from tic3_mav.export.folder import load_missions, read_plan_folder

    work = tmp_path / "pf"
    shutil.copytree(plan_folder, work)
    doc = json.loads((work / "plan.json").read_text(encoding="utf-8"))
    doc["trajectories"][0]["heading_rad"][0] = None
    (work / "plan.json").write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(ExportError, match=r"'heading_rad'\[0\] must be a number, got null None"):
        read_plan_folder(work)
    with pytest.raises(ExportError):
        load_missions(work)


# ------------------------------------------------------------------------------------ command-line numbers


@pytest.mark.parametrize("argv", [
    ["simulate", "{missing}", "--speedup", "inf"], ["simulate", "{missing}", "--wall-limit", "nan"],
    ["simulate", "{missing}", "--packet-loss", "nan"], ["simulate", "{missing}", "--base-port", "99999"],
    ["upload", "{missing}", "--connect", "tcpout://127.0.0.1:1", "--timeout", "nan"],
    ["upload", "{missing}", "--connect", "tcpout://127.0.0.1:1", "--sysid", "300"],
    ["plan", "{scenario}", "--out", "{out}", "--seed", "-1"],
    ["plan", "{scenario}", "--out", "{out}", "--time-limit", "nan"],
    ["plan", "{scenario}", "--out", "{out}", "--work", "inf"],
])
def test_number_flags_refuse_nan_inf_and_out_of_range_with_exit_2(tmp_path, capsys, write_scenario, argv):
    fill = {"missing": str(tmp_path / "none"), "scenario": str(write_scenario()), "out": str(tmp_path / "out")}
    argv = [a.format(**fill) for a in argv]
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own refusal
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and argv[-2] in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()  # refused before any work


@pytest.mark.parametrize("argv", [
    ["simulate", "{folder}", "--wind", "1e300@270"], ["simulate", "{folder}", "--gust", "1e300"],
    ["simulate", "{folder}", "--lose", "{vehicle}@1e300"], ["simulate", "{folder}", "--speedup", "1e300"],
    ["simulate", "{folder}", "--replan-budget", "1e300"], ["simulate", "{folder}", "--control-period", "1e300"],
    ["fly", "{folder}", "{connect_all}", "--duration", "0"],
    ["fly", "{folder}", "{connect_all}", "--timeout", "1e300"],
    ["fly", "{folder}", "{connect_all}", "--no-fly-watch", ""],
    ["upload", "{folder}", "--connect", "{vehicle}=tcpout://127.0.0.1:9", "--signing-key", ""],
    ["plan", "{scenario}", "--out", "{out}", "--vehicles", ""],
    ["plan", "{scenario}", "--out", "{out}", "--tolerance", "1e300"],
    ["plan", "{scenario}", "--out", "{out}", "--time-limit", "1e300"],
])
def test_option_values_nobody_means_are_refused_not_run(tmp_path, capsys, write_scenario, plan_folder, argv):
    """What tools/fuzz_inputs.py's option fuzz found accepted: a 1e300 m/s wind or gust, a 1e300 s budget,
    --duration 0 read as 'no duration', an empty --signing-key / --no-fly-watch / --vehicles read as not given."""
    vehicle = sorted(p.stem for p in plan_folder.glob("*.plan"))[0]
    fill = {"folder": str(plan_folder), "vehicle": vehicle, "scenario": str(write_scenario()),
            "out": str(tmp_path / "out")}
    connect_all = [a for k, p in enumerate(sorted(plan_folder.glob("*.plan")))
                   for a in ("--connect", f"{p.stem}=tcpout://127.0.0.1:{9 + k}")]
    argv = [b for a in argv for b in (connect_all if a == "{connect_all}" else [a.format(**fill)])]
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own refusal
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.strip(), err
    assert argv[-2] in err or "signing key file" in err or "no vehicle named" in err, err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------- URLs and signing keys


@given(st.one_of(st.text(max_size=40), st.from_regex(r"(udpin|udpout|tcp|tcpout|tcpin|serial|udp)(://|:)[^\s]{0,25}",
                                                       fullmatch=True)))
def test_any_connect_url_parses_or_is_a_link_error(text):
    from tic3_mav.errors import LinkError
    from tic3_mav.link import parse_url

    try:
        ep = parse_url(text)
    except LinkError as e:
        assert e.exit_code in (1, 2) and str(e)
        return
    assert ep.scheme in ("udpin", "udpout", "tcpout", "tcpin", "serial")
    assert (0 < ep.port < 65536 and ep.port == int(str(ep.port))) if ep.scheme != "serial" else ep.baud > 0


@pytest.mark.parametrize("url", ["tcp://host:٣٣", "udpin://127.0.0.1:５７６０", "serial:///dev/ttyUSB0:５７６００"])
def test_non_ascii_digits_are_not_a_port(url):
    from tic3_mav.errors import LinkError
    from tic3_mav.link import parse_url

    with pytest.raises(LinkError):
        parse_url(url)


@given(st.binary(max_size=80))
def test_any_signing_key_file_loads_or_is_a_link_error(tmp_path_factory, data):
    from tic3_mav.errors import LinkError
    from tic3_mav.link import load_signing_key

    f = tmp_path_factory.mktemp("key") / "k"
    f.write_bytes(data)
    try:
        key = load_signing_key(f)
    except LinkError as e:
        assert str(f) in str(e)
        return
    assert isinstance(key, bytes) and len(key) == 32


@pytest.mark.parametrize("argv", [["validate", "{long}"], ["export", "{long}", "--format", "plan"],
                                  ["simulate", "{long}"], ["report", "{long}"],
                                  ["plan", "{scenario}", "--out", "{tmp}/{long}"],
                                  ["batch", "{long}", "--out", "{tmp}/o", "--dry-run"]])
def test_a_path_the_os_refuses_is_a_message_not_a_traceback(tmp_path, capsys, write_scenario, argv):
    """A 5,000-character name: ENAMETOOLONG from deep inside pathlib reaches the user as one line, exit 2."""
    fill = {"long": "x" * 5000, "scenario": str(write_scenario()), "tmp": str(tmp_path)}
    code = main([a.format(**fill) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and err.strip() and "Traceback" not in err , err[:300]


@pytest.mark.parametrize(("line", "message"), [
    ("speed_range_m_s = [10, 1e300]", "'speed_range_m_s' must satisfy 0 < lo <= hi <= 1,000"),
    ("speed_range_m_s = [nan, 30]", "'speed_range_m_s' must be two numbers"),
    ("launch = 7", "'launch' must be a string"),
])
def test_other_engineers_new_vehicle_keys_are_checked_too(write_scenario, capsys, line, message):
    f = write_scenario(replace=[("speed_m_s = 20\n", f"speed_m_s = 20\n{line}\n")])
    code, err = _validate(f, capsys)
    assert code == 2 and "vehicles[0] 'a'" in err and message in err, err
