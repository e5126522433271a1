"""The architecture holds: no import cycle among the project's modules (function-level imports
included), and no layer imports one above it (topology < agent < sim, and inside sim the order of
LAYERS).  Every module is parsed with `ast`; nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("topology", "agent", "sim")
# lowest first: a module may import its own layer's modules and those of layers below it, never above
# ("sim" is the package's own __init__ only: every module under sim/ belongs to one of the layers after it)
LAYERS = ("topology", "agent", "sim", "sim.args", "sim.scenario", "sim.results", "sim.engine", "sim.runs", "sim.fleet",
          "sim.docker", "sim.sweep", "sim.chaos", "sim.cli")


def module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Every project module `name` imports, wherever the import statement stands."""
    deps: set[str] = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            deps.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            deps.add(mod)
            deps.update(f"{mod}.{a.name}" for a in node.names)  # `from sim.docker import compose`
    return {d for d in deps if d in known and d != name}


def graph() -> dict[str, set[str]]:
    files = module_files()
    return {name: imports_of(name, path, set(files)) for name, path in files.items()}


def layer_of(module: str) -> int:
    best = max((layer for layer in LAYERS if module == layer or module.startswith(layer + ".")), key=len)
    return LAYERS.index(best)


def find_cycle(g: dict[str, set[str]]) -> list[str]:
    """One import cycle of g, as the list of its modules, or []."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(m: str) -> list[str]:
        state[m] = 1
        stack.append(m)
        for d in sorted(g[m]):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return []

    for m in sorted(g):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return []


def upward_imports(g: dict[str, set[str]]) -> list[tuple[str, str]]:
    return sorted((m, d) for m, deps in g.items() for d in deps if layer_of(d) > layer_of(m))


def test_every_module_has_a_layer():
    for m in graph():
        assert m.split(".")[0] in PACKAGES
        layer = LAYERS[layer_of(m)]  # ValueError (max of nothing) if a module is in no layer
        assert layer != "sim" or m == "sim", f"{m} is in none of sim's layers: add it to LAYERS"


def test_no_import_cycle():
    assert find_cycle(graph()) == []


def test_no_upward_import():
    assert upward_imports(graph()) == []


def test_agent_and_topology_import_nothing_from_sim():
    g = graph()
    assert [(m, d) for m, deps in g.items() if m.split(".")[0] in ("agent", "topology")
            for d in deps if d.split(".")[0] == "sim"] == []


@pytest.mark.parametrize("g, cycle", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
    ({"a": {"b"}, "b": set(), "c": {"c2"}, "c2": {"c"}}, ["c", "c2", "c"]),
    ({"a": {"b", "c"}, "b": {"c"}, "c": set()}, []),
])
def test_the_cycle_finder_finds_cycles(g, cycle):
    assert find_cycle(g) == cycle


def test_the_checks_see_function_level_and_upward_imports(tmp_path):
    """A lazy import inside a function counts, and an agent module importing sim is upward."""
    lazy = tmp_path / "m.py"
    lazy.write_text("def f():\n    from sim.cli import main\n    import sim.engine.kernel\n")
    known = {"sim.cli", "sim.engine.kernel", "agent.m"}
    deps = imports_of("agent.m", lazy, known)
    assert deps == {"sim.cli", "sim.engine.kernel"}
    assert upward_imports({"agent.m": deps}) == [("agent.m", "sim.cli"), ("agent.m", "sim.engine.kernel")]
