"""The settings variants the receding-horizon search and the refinement try (seeded, deterministic).
"""

from __future__ import annotations

import math

import numpy as np

from tic3_mav.problem import PlannerSettings

#: Settings the variant search draws from (each a flat PlannerSettings name, PLANNER_KEYS, and its candidate values).
VARIANT_SPACE: dict[str, tuple] = {
    "resolution": (0.3, 0.35, 0.4),
    "curvature_levels": (1, 1, 2),
    "horizon_steps": (3, 4),
    "allocation": ("corridor", "corridor", "lp", "power"),
    "heading_value": (0.0, 0.5),
    "thin_target": (0.5, 0.7),
    "intent_weight": (0.0, 0.3, 1.0),
    "planning_radius_factor": (0.8, 1.0, 1.2),
    "cell_inset": (1.0, 1.0, 1.5),
    "turn_per_step_rad": (math.pi / 2, math.pi / 3),
}


#: Local perturbations (multiplicative factors) of continuous settings around the given ones.
LOCAL_SPACE: dict[str, tuple[float, ...]] = {
    "resolution": (0.9, 0.95, 1.05, 1.1),
    "heading_value": (0.6, 0.8, 1.25, 1.5),
    "intent_weight": (0.5, 0.75, 1.33, 1.67),
    "thin_target": (0.85, 0.93, 1.08, 1.15),
    "planning_radius_factor": (0.9, 0.95, 1.05, 1.1),
    "cost_to_go": (0.8, 1.25),
}


def variants(settings: PlannerSettings, n: int) -> list[dict[str, object]]:
    """The first ``n`` settings variants tried by the search (seeded, deterministic).

    The given settings first; then alternately a local perturbation (two or three continuous settings of
    :data:`LOCAL_SPACE` scaled a little: the outcome of a receding-horizon plan is sensitive to them, so the
    best of several close variants beats any single one) and a broad draw from :data:`VARIANT_SPACE`.
    """
    rng = np.random.default_rng(settings.seed)
    out: list[dict[str, object]] = [{}]
    seen_keys: set[tuple[tuple[str, object], ...]] = {()}
    tries = 0
    local_keys = list(LOCAL_SPACE)
    while len(out) < n and tries < 50 * n:
        tries += 1
        if len(out) % 3 != 0:
            ch: dict[str, object] = {}
            for k in rng.choice(local_keys, size=int(rng.integers(2, 4)), replace=False).tolist():
                f = LOCAL_SPACE[k][int(rng.integers(len(LOCAL_SPACE[k])))]
                val = float(settings.value(k)) * f
                if k in ("intent_weight", "thin_target"):
                    val = min(val, 1.0)
                ch[k] = round(val, 4)
        else:
            ch = {k: vals[int(rng.integers(len(vals)))] for k, vals in VARIANT_SPACE.items()}
        key = tuple(sorted(ch.items()))
        if key in seen_keys:
            continue
        seen_keys.add(key)
        out.append(ch)
    return out
