"""tests/conftest.py: the Hypothesis profile every run uses (fixed examples unless asked for random ones)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from tests.conftest import HYPOTHESIS_PROFILE_ENV, REPO

#: Imports the test conftest (which loads the profile), runs a property test decorated as the suite's are
#: (its own max_examples) and prints the examples it drew and the profile's settings.
_DRAW = """
import json
from hypothesis import given, settings, strategies as st
import tests.conftest  # noqa: F401  (loads the profile)

seen = []

@settings(max_examples=15)
@given(st.floats(-1e6, 1e6), st.text(max_size=8))
def prop(x, s):
    seen.append([x, s])

prop()
d = settings.default
print(json.dumps({"seen": seen, "derandomize": d.derandomize, "deadline": d.deadline,
                  "database": d.database is not None}))
"""


def _draw(**env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in ("CI", HYPOTHESIS_PROFILE_ENV)}
    out = subprocess.run([sys.executable, "-c", _DRAW], cwd=REPO, env={**clean, **env}, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    return json.loads(out)


def test_property_tests_draw_the_same_examples_every_run_by_default():
    """.ci/run sets no CI variable: before the default profile, each CI run drew new random examples."""
    a, b = _draw(), _draw()
    assert a["derandomize"] and a["deadline"] is None and not a["database"]
    assert a["seen"] == b["seen"] and len(a["seen"]) >= 10
    assert _draw(CI="true")["seen"] == a["seen"]


def test_the_explore_profile_draws_new_examples():
    a, b = _draw(**{HYPOTHESIS_PROFILE_ENV: "explore"}), _draw(**{HYPOTHESIS_PROFILE_ENV: "explore"})
    assert not a["derandomize"] and a["deadline"] is None and a["database"]
    assert a["seen"] != b["seen"]  # 15 random floats and strings twice alike: never in practice
    assert _draw(CI="1", **{HYPOTHESIS_PROFILE_ENV: "explore"})["derandomize"]  # CI forces the fixed examples
