"""Case expansion: ``expand_cases(study) -> tuple[Case, ...]`` (a product of the axes or seeded random draws).

A case is one scenario with one value per axis, turned into the exact ``tic3 plan`` (and ``tic3 simulate``)
options it runs with. Its key is a hash of the scenario file's bytes and those options, so it names the
same case in every run of the study (``--resume`` finds finished cases by it).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tic3_mav.batch.study import Axis, Study, Value, option_argv


@dataclass(frozen=True)
class Case:
    """One plan (+ simulate) run of a study.

    ``axes`` holds (axis name, value) in the study's axis order; ``plan_argv``/``simulate_argv`` are the
    options after ``tic3 plan SCENARIO --out DIR`` / ``tic3 simulate DIR`` (None: plan only).
    """

    number: int
    key: str
    scenario: Path
    scenario_label: str
    axes: tuple[tuple[str, Value], ...]
    plan_argv: tuple[str, ...]
    simulate_argv: tuple[str, ...] | None
    timeout_s: float

    @property
    def folder_name(self) -> str:
        """The case's folder under DIR/cases/ (scenario stem and key: stable across runs of the study)."""
        return f"{self.scenario.stem}-{self.key}"


def _draw(rng: np.random.Generator, axis: Axis) -> Value:
    d = axis.distribution
    if d is None:
        return axis.values[int(rng.integers(len(axis.values)))]
    if d.kind == "integers":
        return int(rng.integers(int(d.low), int(d.high) + 1))
    return round(float(rng.uniform(d.low, d.high)), 6)


def axis_points(study: Study) -> list[tuple[Value, ...]]:
    """One tuple of axis values per case of a scenario: the product of the axes, or ``draws`` seeded draws
    (numpy PCG64 seeded with ``draw_seed``, axes drawn in file order; the same draws for every scenario)."""
    if study.sweep == "random":
        rng = np.random.Generator(np.random.PCG64(study.draw_seed))
        return [tuple(_draw(rng, a) for a in study.axes) for _ in range(study.draws)]
    return list(itertools.product(*(a.values for a in study.axes)))


def _label(study: Study, scenario: Path) -> str:
    try:
        return scenario.resolve().relative_to(study.path.resolve().parent).as_posix()
    except ValueError:
        return str(scenario)


def expand_cases(study: Study) -> tuple[Case, ...]:
    """Every case of the study, scenario-major, numbered from 1."""
    points = axis_points(study)
    cases: list[Case] = []
    for scenario in study.scenarios:
        digest = hashlib.sha256(scenario.read_bytes()).hexdigest()
        for i, point in enumerate(points):
            plan_argv: list[str] = []
            for opt, v in study.plan_options:
                plan_argv += option_argv("plan", opt, v)
            sim_argv: list[str] | None = None
            if study.simulates:
                sim_argv = []
                for opt, v in study.simulate_options:
                    sim_argv += option_argv("simulate", opt, v)
            for axis, v in zip(study.axes, point, strict=True):
                words = option_argv(axis.command, axis.option, v)
                if axis.command == "plan":
                    plan_argv += words
                elif sim_argv is not None:
                    sim_argv += words
            ident: dict[str, object] = {"scenario": scenario.name, "scenario_sha256": digest, "plan": plan_argv,
                     "simulate": sim_argv}
            if study.sweep == "random":
                ident["draw"] = i
            key = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:12]
            cases.append(Case(number=len(cases) + 1, key=key, scenario=scenario,
                              scenario_label=_label(study, scenario),
                              axes=tuple((a.name, v) for a, v in zip(study.axes, point, strict=True)),
                              plan_argv=tuple(plan_argv), simulate_argv=None if sim_argv is None else tuple(sim_argv),
                              timeout_s=study.case_timeout_s))
    return tuple(cases)
