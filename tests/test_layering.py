"""The package's layering (docs/architecture.md), read from the source: stages import only stages below them,
the import graph has no loop (function-level imports included, so none can hide one), and no module imports
another module's private name. sim/'s own rules: tests/test_sim_layering.py."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: tic3_mav's layers, bottom first (a module belongs to the first prefix it matches, longest prefix first).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("base", ("tic3_mav", "tic3_mav.errors", "tic3_mav.geo", "tic3_mav.fileio", "tic3_mav.checks",
              "tic3_mav.copter_timing",
              "tic3_mav.lifetime")),
    ("values", ("tic3_mav.problem", "tic3_mav.trajectory")),
    ("measure", ("tic3_mav.evaluate", "tic3_mav.overlap")),
    ("plan", ("tic3_mav.plan",)),
    ("missions", ("tic3_mav.waypoints", "tic3_mav.mission", "tic3_mav.flown_track")),
    # reading a scenario file into a Problem checks mission rules too (launch, capacity)
    ("input", ("tic3_mav.scenario", "tic3_mav.area_import")),
    ("outputs", ("tic3_mav.export", "tic3_mav.log", "tic3_mav.report", "tic3_mav.link")),
    ("flight", ("tic3_mav.fly",)),
    ("edges", ("tic3_mav.commands", "tic3_mav.cli", "tic3_mav.__main__", "tic3_mav.batch")),
)

#: Inside plan/: shared geometry and budget first, then the planners, then the pipeline and the entry.
PLAN_LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("shared", ("tic3_mav.plan.termination", "tic3_mav.plan.dubins", "tic3_mav.plan.transit", "tic3_mav.plan.milp",
                "tic3_mav.plan.primitives", "tic3_mav.plan.grid", "tic3_mav.plan.raster",
                "tic3_mav.plan.terminal", "tic3_mav.plan.safety")),
    ("planners", ("tic3_mav.plan.lawnmower", "tic3_mav.plan.rhc", "tic3_mav.plan.mapping")),
    ("layout", ("tic3_mav.plan.layout",)),
    ("pipelines", ("tic3_mav.plan.tic3", "tic3_mav.plan.paper")),
    ("entry", ("tic3_mav.plan.__init__",)),
)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1 and parts[:2] != ["tic3_mav", "plan"]:
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for d in ("tic3_mav", "sim") for p in sorted((ROOT / d).rglob("*.py"))}


def _type_checking_nodes(tree: ast.Module) -> set[int]:
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            out |= {id(n) for b in node.body for n in ast.walk(b)}
    return out


def _imports(path: Path) -> list[tuple[int, str, tuple[str, ...]]]:
    """(line, module, names) for every import that runs (module level and in functions; not TYPE_CHECKING)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name, ()) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module, tuple(a.name for a in node.names)))
    return out


def _rank(module: str, layers: tuple[tuple[str, tuple[str, ...]], ...]) -> int | None:
    best: tuple[int, int] | None = None
    for k, (_, prefixes) in enumerate(layers):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[1]):
                best = (k, len(p))
    return None if best is None else best[0]


def _targets(module: str, names: tuple[str, ...], known: set[str]) -> list[str]:
    """The tic3_mav/sim modules an import statement loads (``from pkg import submodule`` counts the submodule)."""
    subs = [f"{module}.{n}" for n in names if f"{module}.{n}" in known]
    whole = module in known and (not names or len(subs) < len(names))
    return ([module] if whole else []) + subs


def test_layer_table_covers_every_module() -> None:
    missing = [m for m in _modules() if m.startswith("tic3_mav") and _rank(m, LAYERS) is None]
    assert not missing, f"modules in no layer of LAYERS (add them, and to docs/architecture.md): {missing}"


def test_no_stage_imports_a_stage_above_it() -> None:
    mods = _modules()
    known = set(mods) | {m.removesuffix(".__init__") for m in mods}
    bad = []
    for m, path in mods.items():
        if not m.startswith("tic3_mav"):
            continue
        me = _rank(m, LAYERS)
        assert me is not None
        for line, target, names in _imports(path):
            for t in _targets(target, names, known):
                if not t.startswith("tic3_mav"):
                    continue
                them = _rank(t, LAYERS)
                if them is not None and them > me:
                    bad.append(f"{path.relative_to(ROOT)}:{line}: {LAYERS[me][0]} imports {t} ({LAYERS[them][0]})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_planners_import_only_what_is_below_them_in_plan() -> None:
    mods = _modules()
    known = set(mods) | {m.removesuffix(".__init__") for m in mods}
    bad = []
    for m, path in mods.items():
        if not m.startswith("tic3_mav.plan"):
            continue
        me = _rank(m, PLAN_LAYERS)
        assert me is not None, f"{m} is in no layer of PLAN_LAYERS"
        for line, target, names in _imports(path):
            for t in _targets(target, names, known):
                them = _rank(t, PLAN_LAYERS) if t.startswith("tic3_mav.plan") else None
                if them is not None and them > me:
                    bad.append(f"{path.relative_to(ROOT)}:{line}: imports {t}")
    assert not bad, "upward imports inside plan/:\n" + "\n".join(bad)


#: Loops allowed, each with its reason: `tic3 batch` runs the CLI's own commands (study options are parsed with
#: the CLI's parser, each case is ``tic3_mav.cli.main`` in a child process), and the CLI registers `tic3 batch`.
ALLOWED_LOOP_EDGES = {("tic3_mav.batch.study", "tic3_mav.cli"), ("tic3_mav.batch.child", "tic3_mav.cli")}


def test_import_graph_has_no_loop() -> None:
    """Function-level imports included: none may close a loop that a module-level one would show."""
    mods = _modules()
    known = set(mods)
    graph: dict[str, set[str]] = {}
    for m, path in mods.items():
        deps: set[str] = set()
        for _, target, names in _imports(path):
            for t in _targets(target, names, known | {k.removesuffix(".__init__") for k in known}):
                t = t if t in known else t + ".__init__"
                # importing a submodule also runs its package's __init__, which is not a dependency we model
                if t in known and t != m and (m, t) not in ALLOWED_LOOP_EDGES:
                    deps.add(t)
        graph[m] = deps
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                loop = [*stack[stack.index(d):], d]
                pytest.fail("import loop: " + " -> ".join(loop))
            if d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def _private_uses(path: Path, module_aliases: set[str]) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and (
                node.module.startswith(("tic3_mav", "sim"))):
            out += [f"{node.lineno}: from {node.module} import {a.name}" for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            base = node.value
            if isinstance(base, ast.Name) and base.id in module_aliases:
                out.append(f"{node.lineno}: {base.id}.{node.attr}")
            elif isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name) and base.value.id == "self":
                # self.<component>._private: reaching into another object's internals
                out.append(f"{node.lineno}: self.{base.attr}.{node.attr}")
    return out


def test_no_private_name_crosses_a_module() -> None:
    bad = []
    for path in _modules().values():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                aliases |= {(a.asname or a.name).split(".")[0] for a in node.names
                            if a.name.startswith(("tic3_mav", "sim"))}
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(("tic3_mav", "sim")):
                aliases |= {a.asname or a.name for a in node.names}
        bad += [f"{path.relative_to(ROOT)}:{u}" for u in _private_uses(path, aliases)]
    assert not bad, "private names used across modules:\n" + "\n".join(bad)


def test_no_test_module_imports_another() -> None:
    """Shared helpers live in support modules (tests/*_fixtures.py, conftest.py), never in a test module."""
    bad = []
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        bad += [f"{path.name}:{line}: imports {mod}" for line, mod, _ in _imports(path)
                if mod.startswith("tests.test_")]
    assert not bad, "\n".join(bad)
