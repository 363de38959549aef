"""tic3_mav/plan/rhc/variants.py: the settings variants the receding-horizon search and the refinement try."""

from __future__ import annotations

from tic3_mav.plan.rhc.variants import LOCAL_SPACE, VARIANT_SPACE, variants
from tic3_mav.problem import PLANNER_KEYS, PlannerSettings


def test_variants_start_with_the_settings_themselves_and_are_seeded():
    s = PlannerSettings()
    got = variants(s, 12)
    assert got[0] == {} and len(got) == 12
    assert got == variants(s, 12) and got != variants(s.changed(seed=1), 12)
    assert variants(s, 5) == got[:5]
    keys = {k for ch in got for k in ch}
    assert keys <= set(VARIANT_SPACE) | set(LOCAL_SPACE) and keys <= set(PLANNER_KEYS)
    assert len({tuple(sorted(ch.items())) for ch in got}) == len(got)  # no variant twice
    for ch in got:  # every variant is a valid change of the settings
        s.changed(**ch)
        for k, v in ch.items():
            if k in ("intent_weight", "thin_target"):
                assert 0 <= float(v) <= 1.0  # type: ignore[arg-type]
