"""sim.replay without a plan folder: missions flown, recorded and measured; incomplete runs reported."""

from __future__ import annotations

import pytest

from sim.replay import choose_step_s, exit_arrival_t_s, replay_document, run_replay
from sim.testing import sample_mission, spec_for

pytestmark = pytest.mark.sim


def test_two_vehicles_recorded_to_completion_without_a_scenario() -> None:
    ms = [sample_mission(vehicle="p", sysid=1), sample_mission(vehicle="q", sysid=2, kind="surface",
                                                                  speed_m_s=6.0)]
    r = run_replay(None, None, ms, sim_time_limit_s=3000.0, wall_time_limit_s=60.0)
    assert r.all_complete
    doc = replay_document(r)
    assert [v["vehicle"] for v in doc["vehicles"]] == ["p", "q"]
    for v, m in zip(r.vehicles, ms, strict=True):
        assert v.track is not None and v.track.t_s[0] < 1.0
        assert v.completion_t_s is not None and v.track.end_t_s <= v.completion_t_s + 1e-6
        assert v.upload["verified"] is True and v.mission_items == len(m.items)
        assert v.exit_arrival_t_s is not None and v.exit_arrival_t_s <= v.completion_t_s


def test_a_run_cut_short_is_reported_incomplete() -> None:
    m = sample_mission(legs=6)
    r = run_replay(None, None, [m], sim_time_limit_s=30.0, wall_time_limit_s=30.0)
    assert not r.all_complete
    v = r.vehicles[0]
    assert not v.completed and v.completion_t_s is None and v.reached_items < len(m.items) - 1
    assert replay_document(r)["all_complete"] is False


def test_step_is_fine_enough_for_the_tightest_vehicle() -> None:
    slow = sample_mission(kind="multirotor", speed_m_s=5.0)
    fast = sample_mission(kind="fixed_wing", speed_m_s=30.0)
    dt = choose_step_s([spec_for(slow), spec_for(fast, turn_radius_m=60.0)], [slow, fast])
    assert dt <= 0.1 * 60.0 / 30.0 + 1e-9 and dt >= 0.02
    assert exit_arrival_t_s(slow, type("R", (), {"reached_t_s": {}})()) is None
