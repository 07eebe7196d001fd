"""The layer rule of ARCHITECTURE.md, checked from the source so that it stays true.

    core     swarmd (all but swarmd.cli and swarmd.supervisor): imports only the core
    drivers  imports the core and itself, never sim
    sim      imports the core, drivers and itself
    apps     swarmd.cli, swarmd.supervisor, bench: may import everything

Every import counts, at module level or inside a function, and so does a string handed to
importlib.import_module. No two modules may import each other, directly or through a chain.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarmd", "drivers", "sim", "bench")


def layer(module: str) -> str:
    top = module.split(".")[0]
    if top == "bench" or module.startswith(("swarmd.cli", "swarmd.supervisor")):
        return "apps"
    return {"swarmd": "core", "drivers": "drivers", "sim": "sim"}[top]


ALLOWED = {
    "core": {"core"},
    "drivers": {"core", "drivers"},
    "sim": {"core", "drivers", "sim"},
    "apps": {"core", "drivers", "sim", "apps"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[module_name(path)] = path
    return out


def resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest known module prefix of a dotted name (from a.b import c may name module a.b.c)."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in modules:
            return cand
        parts.pop()
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names = [f"{prefix}.{a.name}" for a in node.names] + [prefix]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
            elif node.args:
                found.add("<dynamic>")
        for n in names:
            target = resolve(n, modules)
            if target is not None and target != module:
                found.add(target)
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = all_modules()
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def test_layers_point_one_way(graph):
    bad = []
    for m, targets in graph.items():
        for t in targets:
            if t == "<dynamic>":
                bad.append(f"{m} imports a module named at run time (importlib with a computed name)")
            elif layer(t) not in ALLOWED[layer(m)]:
                bad.append(f"{m} ({layer(m)}) imports {t} ({layer(t)})")
    assert not bad, "\n".join(sorted(bad))


def _is_ancestor_package(a: str, b: str) -> bool:
    return b.startswith(a + ".")


def test_no_import_cycles(graph):
    """Tarjan's strongly connected components over module imports. A package's __init__ that
    re-exports its own submodules is not a cycle with them (Python imports the package first)."""
    edges = {m: {t for t in ts if t != "<dynamic>" and not _is_ancestor_package(t, m)} for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    import sys

    sys.setrecursionlimit(10000)
    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_checker_sees_a_violation(tmp_path):
    """The checker itself: a core module importing the simulator is reported."""
    modules = {"swarmd.x": tmp_path / "x.py", "sim.world": tmp_path / "w.py"}
    (tmp_path / "x.py").write_text("def f():\n    from sim.world import World\n")
    found = imports_of("swarmd.x", tmp_path / "x.py", modules)
    assert found == {"sim.world"}
    assert layer("sim.world") not in ALLOWED[layer("swarmd.x")]
