"""Shared fixtures: scenario texts (valid and degenerate) and small problems built in code."""

from __future__ import annotations

import contextlib
import os
import textwrap
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

#: The environment variable choosing the Hypothesis profile: unset = ``ci``, ``explore`` = random examples.
HYPOTHESIS_PROFILE_ENV = "TIC3_HYPOTHESIS_PROFILE"
# By default (CI, and any plain `pytest`) the property tests run a fixed set of examples (derandomized: seeded
# from each test's own source, no example database), so a run's pass/fail does not depend on luck or on what an
# earlier run stored in .hypothesis/; no deadline and no too-slow health check (both are wall-clock checks, and
# the machine is shared). Tests' own @settings(max_examples=...) still apply. `TIC3_HYPOTHESIS_PROFILE=explore`
# (or `pytest --hypothesis-profile=explore`) draws new random examples each run and keeps failures in the
# database, to look for new edge cases locally; the CI variable forces the fixed profile.
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=100, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", derandomize=False, deadline=None, max_examples=100, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get(HYPOTHESIS_PROFILE_ENV) or "ci")

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "missions"

#: ``[*CTRL_C_ABLE, "tic3_mav.cli", ARGS...]`` runs ``python -m tic3_mav.cli ARGS`` with Ctrl-C (SIGINT) raising
#: KeyboardInterrupt even when the test run inherited SIGINT ignored: a shell starts background jobs (``pytest
#: &``, nohup, some CI runners) with SIGINT ignored, and Python then never installs its handler, so a test that
#: stops a child with SIGINT would wait for nothing.
CTRL_C_ABLE = ["-c", "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
               "m = sys.argv.pop(1); runpy.run_module(m, run_name='__main__', alter_sys=True)"]

#: A small valid scenario (metres) that tests can edit line by line to provoke one problem at a time.
MINIMAL_SCENARIO = textwrap.dedent(
    """\
    name = "mini"

    [frame]
    origin_lat_deg = 47.0
    origin_lon_deg = 8.0
    length_unit = "m"

    [area]
    polygon = [[0, 0], [2000, 0], [2000, 1000], [0, 1000]]

    [[no_fly]]
    name = "tower"
    polygon = [[900, 400], [1100, 400], [1100, 600], [900, 600]]

    [fleet]
    d_safe_m = 30

    [[vehicles]]
    name = "a"
    type = "fixed_wing"
    speed_m_s = 20
    turn_radius_m = 50
    altitude_m = 100
    footprint = { type = "disk", radius_m = 60 }
    entry = { xy = [100, 0], heading_deg = 0, t_s = 0 }
    exit = { xy = [1900, 1000], t_min = 10 }

    [[vehicles]]
    name = "b"
    type = "surface"
    speed_m_s = 3
    turn_radius_m = 10
    footprint = { type = "disk", radius_m = 100 }
    entry = { xy = [1900, 0], heading_deg = 0, t_s = 0 }
    exit = { xy = [1900, 900], t_min = 30 }
    """
)


@pytest.fixture
def write_scenario(tmp_path: Path):
    """Write scenario text to a file and return its path; ``replace`` pairs edit MINIMAL_SCENARIO."""

    def _write(text: str | None = None, *, replace: list[tuple[str, str]] | None = None, name: str = "s.toml") -> Path:
        body = MINIMAL_SCENARIO if text is None else text
        for old, new in replace or []:
            assert old in body, f"fixture edit: {old!r} not in scenario text"
            body = body.replace(old, new)
        p = tmp_path / name
        p.write_text(body, encoding="utf-8")
        return p

    return _write


@pytest.fixture(scope="session")
def paper_scenario():
    from tic3_mav.scenario import load_scenario

    return load_scenario(MISSIONS / "tic3_paper.toml")


@pytest.fixture(scope="session")
def small_field_scenario():
    from tic3_mav.scenario import load_scenario

    return load_scenario(MISSIONS / "small_field.toml")


def make_plan_folder(scenario_path: Path, out: Path, *, method: str = "lawnmower", time_limit_s: float = 3.0,
                     work: bool = True) -> Path:
    """A plan folder as ``tic3 plan`` writes it (planner, evaluation, missions, summary.json), planned with a
    fixed amount of work (``work_s = time_limit_s``: the same plan under any load; ``work=False``: the clock)."""
    from dataclasses import replace

    from tic3_mav.evaluate import evaluate
    from tic3_mav.export.folder import write_plan_folder
    from tic3_mav.plan import plan
    from tic3_mav.scenario import load_scenario

    s = load_scenario(scenario_path)
    p = s.problem.with_planner(method=method)
    s = replace(s, problem=p)
    pl = plan(p, work_s=time_limit_s) if work else plan(p, time_limit_s=time_limit_s)
    write_plan_folder(out, s, pl, evaluate(p, pl.trajectories), force=True)
    return out


@pytest.fixture(scope="module")
def mini_plan(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("mini")
    (d / "mini.toml").write_text(MINIMAL_SCENARIO, encoding="utf-8")
    return make_plan_folder(d / "mini.toml", d / "plan")


@pytest.fixture(scope="session")
def small_field_mapping():
    """missions/small_field_mapping.toml, loaded once."""
    from tic3_mav.scenario import load_scenario

    return load_scenario(MISSIONS / "small_field_mapping.toml")


@pytest.fixture(scope="session")
def mixed_fleet_mapping():
    """missions/mixed_fleet_mapping.toml, loaded once."""
    from tic3_mav.scenario import load_scenario

    return load_scenario(MISSIONS / "mixed_fleet_mapping.toml")


@pytest.fixture
def write_study(tmp_path: Path):
    """Write a study (beside a copy of the tiny scenario) and return its path."""
    (tmp_path / "tiny.toml").write_text((REPO / "tests" / "fixtures" / "batch" / "tiny.toml").read_text())

    def _write(body: str, name: str = "study.toml") -> Path:
        p = tmp_path / name
        p.write_text(textwrap.dedent(body))
        return p

    return _write


# --- MAVLink links: the autopilot test double and the sim's mock fleet -----------------------------------------


@pytest.fixture
def quiet_mavsdk():
    """MAVSDK's own log silenced for the test (it floods the output when a transfer is meant to fail)."""
    from mavsdk import log_subscribe, log_unsubscribe

    log_subscribe(lambda *a: True)
    yield
    log_unsubscribe()


@pytest.fixture
def autopilot_double():
    """``make(behaviour=None, **kw) -> DoubleAutopilot`` (tests/link_double.py); every double made is closed
    after the test."""
    from tests.link_double import DoubleAutopilot

    made: list[DoubleAutopilot] = []

    def make(behaviour=None, **kw) -> DoubleAutopilot:
        d = DoubleAutopilot(behaviour, **kw)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


def sim_spec(m, *, sysid: int | None = None, turn_radius_m: float = 80.0, altitude_m: float | None = 120.0):
    """A sim VehicleSpec flying mission ``m`` (its vehicle, sysid, kind, home, speed, firmware); altitude None:
    the mission's."""
    from sim.vehicle import VehicleSpec

    return VehicleSpec(name=m.vehicle, sysid=m.sysid if sysid is None else sysid, kind=m.kind,
                       home_lat_deg=m.home_lat_deg, home_lon_deg=m.home_lon_deg, home_alt_amsl_m=m.home_alt_amsl_m,
                       cruise_speed_m_s=m.cruise_speed_m_s, turn_radius_m=turn_radius_m,
                       altitude_m=m.altitude_m if altitude_m is None else altitude_m, firmware=m.firmware)


@contextlib.contextmanager
def sim_fleet(specs, options=None, **kw):
    """A started sim Fleet of ``specs`` in real time, closed after; no thread is left behind."""
    from sim.fleet import Fleet

    before = threading.active_count()
    f = Fleet(specs, options=options, speedup=1.0, **kw)
    try:
        f.start()
        yield f
    finally:
        f.close()
    assert threading.active_count() <= before
