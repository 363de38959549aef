"""Case expansion: the product or seeded random draws of the axes, the options each case runs with, keys."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tic3_mav.batch import expand_cases, load_study
from tic3_mav.batch.cases import axis_points
from tic3_mav.batch.study import option_argv

FIXTURES = Path(__file__).parent / "fixtures" / "batch"


def test_case_keys_are_stable_and_follow_the_scenario_bytes(write_study, tmp_path):
    p = write_study("""\
        scenarios = ["tiny.toml"]
        [axes]
        plan.seed = [0, 1]
        """)
    keys = [c.key for c in expand_cases(load_study(p))]
    assert keys == [c.key for c in expand_cases(load_study(p))]
    scen = tmp_path / "tiny.toml"
    scen.write_text(scen.read_text().replace("time_limit_s = 3", "time_limit_s = 4"))
    assert not set(keys) & {c.key for c in expand_cases(load_study(p))}


def test_flags_and_fault_options_are_just_command_options(write_study):
    p = write_study("""\
        scenarios = ["tiny.toml"]
        run = ["plan", "simulate"]
        [simulate]
        no-mcap = true
        [axes]
        plan.no-mcap = [true, false]
        simulate.packet-loss = [0.0, 0.05]
        simulate.lose = [[], "quad@60", ["quad@60", "quad@90"]]
        simulate.replan = [false, true]
        """)
    cases = expand_cases(load_study(p))
    assert len(cases) == 2 * 2 * 3 * 2
    assert {c.plan_argv for c in cases} == {("--no-mcap",), ()}
    sims = {c.simulate_argv for c in cases}
    assert ("--no-mcap", "--packet-loss", "0.0") in sims  # nobody lost, no re-planning
    assert ("--no-mcap", "--packet-loss", "0.05", "--lose", "quad@60", "--lose", "quad@90", "--replan") in sims
    assert option_argv("plan", "no-mcap", False) == []


def test_random_draws_are_seeded_in_range_and_shared_by_the_scenarios(write_study, tmp_path):
    (tmp_path / "tiny2.toml").write_text((FIXTURES / "tiny.toml").read_text().replace("400, 300", "410, 300"))
    body = """\
        scenarios = ["tiny.toml", "tiny2.toml"]
        sweep = "random"
        draws = 25
        draw_seed = {seed}
        run = ["plan", "simulate"]
        [axes]
        plan.seed = {{integers = [0, 3]}}
        plan.method = ["tic3", "lawnmower"]
        simulate.packet-loss = {{uniform = [0.0, 0.2]}}
        """
    a = load_study(write_study(body.format(seed=7)))
    pts = axis_points(a)
    assert pts == axis_points(load_study(write_study(body.format(seed=7), "again.toml")))
    assert pts != axis_points(load_study(write_study(body.format(seed=8), "other.toml")))
    assert len(pts) == 25
    assert all(s in range(4) and m in ("tic3", "lawnmower") and 0.0 <= f <= 0.2 for s, m, f in pts)
    assert {s for s, _, _ in pts} == set(range(4))  # both ends of integers included
    cases = expand_cases(a)
    assert len(cases) == 50
    assert [c.axes for c in cases[:25]] == [c.axes for c in cases[25:]]
    assert len({c.key for c in cases}) == 50


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seeds=st.lists(st.integers(0, 10**6), min_size=1, max_size=5, unique=True),
       budgets=st.lists(st.floats(0.5, 100, allow_nan=False), min_size=1, max_size=4, unique=True),
       lo=st.integers(0, 50), span=st.integers(0, 50), draws=st.integers(1, 30), draw_seed=st.integers(0, 2**31))
def test_a_product_has_every_combination_once_and_draws_stay_in_range(write_study, seeds, budgets, lo, span, draws,
                                                                       draw_seed):
    product = load_study(write_study(f'scenarios = ["tiny.toml"]\n[axes]\nplan.seed = {seeds}\n'
                                     f'plan.time-limit = {budgets}\n', "p.toml"))
    cases = expand_cases(product)
    assert sorted(c.axes for c in cases) == sorted((("plan.seed", s), ("plan.time-limit", b))
                                                   for s in seeds for b in budgets)
    assert len({c.key for c in cases}) == len(cases)
    rnd = load_study(write_study(f'scenarios = ["tiny.toml"]\nsweep = "random"\ndraws = {draws}\n'
                                 f'draw_seed = {draw_seed}\n[axes]\nplan.seed = {{integers = [{lo}, {lo + span}]}}\n'
                                 f'plan.time-limit = {{uniform = [{lo + 0.5}, {lo + span + 0.5}]}}\n', "r.toml"))
    pts = axis_points(rnd)
    assert len(pts) == draws and pts == axis_points(rnd)
    assert all(lo <= s <= lo + span and isinstance(s, int) for s, _ in pts)
    assert all(lo + 0.5 <= t <= lo + span + 0.5 for _, t in pts)
