"""Layers import downward only (docs/dev/architecture.md): a static walk of every import."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# For each layer, the top-level modules it must never import.
FORBIDDEN = {
    "tuner": {
        "app",
        "server",
        "sim",
        "mujoco",
        "fastapi",
        "starlette",
        "uvicorn",
        "sqlite3",
        "sqlite_utils",
        "viser",
        "rerun",
        "socket",
        "asyncio",
        "time",
        "random",
    },
    "plant": {
        "app",
        "server",
        "sim",
        "tuner",
        "mujoco",
        "fastapi",
        "starlette",
        "uvicorn",
        "sqlite3",
        "sqlite_utils",
        "viser",
        "rerun",
    },
    # sim/ keeps its own normative copy and peak finder rather than import tuner/ (both
    # held to tuner's by tests/tuner/test_normative.py and tests/sim/test_peaks.py)
    "sim": {"app", "server", "tuner", "fastapi", "starlette", "uvicorn", "sqlite3", "sqlite_utils"},
    "app": {"server", "fastapi", "starlette"},
}
PRODUCT = ("tuner", "plant", "sim", "app", "server")
"""The product layers: what the image ships (Dockerfile). None of them imports benchmarks/,
where the research harness lives (benchmarks/research); benchmarks/ may import every product
layer, and is held to the mujoco and fastapi rules and the cycle check below."""
for _layer in PRODUCT:
    FORBIDDEN.setdefault(_layer, set()).add("benchmarks")
RESEARCH_BY_NAME = {Path("server/cmd_cohort.py")}
"""`kneetune cohort` imports the research harness by name when it runs (importlib), the one
product module that names it."""
ONLY_SIM_MAY_IMPORT = {"mujoco"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


ENTRY_ALIASES = {Path("app/__main__.py")}
"""`python -m app` is an alias of the one CLI at the edge (server.cli); nothing imports it."""


def _files(layer: str) -> list[Path]:
    return sorted(
        f for f in (ROOT / layer).rglob("*.py") if f.relative_to(ROOT) not in ENTRY_ALIASES
    )


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_point_downward(layer: str) -> None:
    bad = {str(f.relative_to(ROOT)): sorted(_imports(f) & FORBIDDEN[layer]) for f in _files(layer)}
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"{layer}/ reaches upward or outside its layer: {bad}"


def test_no_product_module_names_the_research_harness() -> None:
    """A dynamic import (importlib, __import__) hides from the walk above: no product module
    holds the name of a benchmarks module as a string, but the cohort command's."""
    named = {
        str(f.relative_to(ROOT))
        for layer in PRODUCT
        for f in _files(layer)
        if f.relative_to(ROOT) not in RESEARCH_BY_NAME
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f)))
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and node.value.startswith("benchmarks.")
    }
    assert not named, f"product modules that name benchmarks: {sorted(named)}"
    (allowed,) = RESEARCH_BY_NAME
    assert "benchmarks.research.cohort" in (ROOT / allowed).read_text()


def test_only_sim_imports_mujoco() -> None:
    offenders = [
        str(f.relative_to(ROOT))
        for layer in ("tuner", "plant", "app", "server", "benchmarks")
        for f in _files(layer)
        if _imports(f) & ONLY_SIM_MAY_IMPORT
    ]
    assert not offenders, f"only sim/ may import mujoco: {offenders}"


def test_only_server_imports_fastapi() -> None:
    offenders = [
        str(f.relative_to(ROOT))
        for layer in ("tuner", "plant", "sim", "app", "benchmarks")
        for f in _files(layer)
        if _imports(f) & {"fastapi", "starlette"}
    ]
    assert not offenders, f"only server/ may import fastapi: {offenders}"


KNEETUNE_MODULES = {"app", "server", "tuner", "sim", "plant", "benchmarks", "tests", "kneetune"}
"""Top-level packages of kneetune itself (tests/ included: kneetune's test helpers)."""


def test_agents_never_import_kneetune() -> None:
    """agents/* are separate programs in their own venvs (agents/osl: numpy < 2); they share
    only the protocol document. Their own tests/ packages are theirs (agents/osl/tests)."""
    agents = ROOT / "agents"
    files = [f for f in sorted(agents.rglob("*.py")) if ".venv" not in f.parts]
    assert files, "no agent sources found under agents/"
    bad = {}
    for f in files:
        own_tests = f.relative_to(agents).parts[1] == "tests"
        found = _imports(f) & (KNEETUNE_MODULES - ({"tests"} if own_tests else set()))
        if found:
            bad[str(f.relative_to(ROOT))] = sorted(found)
    assert not bad, f"agents import kneetune: {bad}"


def _module_name(f: Path) -> str:
    parts = list(f.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _module_graph() -> dict[str, set[str]]:
    """Module -> the kneetune modules it imports anywhere in its body (deferred imports in a
    function count: a deferred import is how a cycle usually hides)."""
    files = [f for layer in (*PRODUCT, "benchmarks") for f in _files(layer)]
    mods = {_module_name(f): f for f in files}
    graph: dict[str, set[str]] = {}
    for name, f in mods.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                cands = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                cands = [a.name for a in node.names]
            else:
                continue
            deps |= {c for c in cands if c in mods and c != name}
        graph[name] = deps
    return graph


def test_no_import_cycles_between_modules() -> None:
    """Every module sits strictly above what it imports (Tarjan's strongly connected
    components: each must be a single module). A package importing its own submodules in
    __init__ is the one exception that cannot form a cycle by itself."""
    graph = _module_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_clinic_never_imports_the_session() -> None:
    """app.clinic (the visit, the record, notes, wording) sits beside the tuning loop, not on
    it: app.session may use the clinic's wording and records, the clinic never imports the
    session (docs/dev/architecture.md "Rooms"), so the loop can be read without the clinic."""
    bad = {}
    for f in _files("app"):
        if f.relative_to(ROOT).parts[:2] != ("app", "clinic"):
            continue
        tree = ast.parse(f.read_text(), filename=str(f))
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module)
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
        found = {m for m in found if m == "app.session" or m.startswith("app.session.")}
        if found:
            bad[str(f.relative_to(ROOT))] = sorted(found)
    assert not bad, f"app/clinic/ imports the session: {bad}"
