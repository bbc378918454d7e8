"""The package's shape: imports go one way, from higher layers to lower ones, and never in a cycle.

Every ``import`` and ``from ... import`` in every module is read with :mod:`ast`, at module
level and inside functions alike (a deferred import is still a dependency).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "fts_mj"

# The layer order, declared once, lowest first. A module belongs to the layer of the longest
# prefix that names it. A module may import from its own layer or any lower one.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("base", ("fts_mj.errors", "fts_mj.atomic", "fts_mj.runfolder", "fts_mj.version", "fts_mj.interrupts", "fts_mj.workers",
              "fts_mj.stl", "fts_mj.parts", "fts_mj.jitcache", "fts_mj.borrow")),
    ("network", ("fts_mj.network",)),
    ("scenario", ("fts_mj.scenario",)),
    ("model", ("fts_mj.model",)),
    ("control", ("fts_mj.control",)),
    ("simulation", ("fts_mj.trajectory", "fts_mj.simulation", "fts_mj.fused")),
    ("analysis", ("fts_mj.analysis",)),
    ("media", ("fts_mj.media",)),
    ("api", ("fts_mj.api", "fts_mj.outputs")),
    ("envs", ("fts_mj.envs",)),  # PettingZoo / Gymnasium environments on the run's stages
    ("studies", ("fts_mj.studies",)),
    ("package", ("fts_mj",)),  # fts_mj/__init__.py re-exports the api and the studies (sweep, compare, study)
    ("cli", ("fts_mj.cli", "fts_mj.__main__")),
]


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """fts_mj modules that ``path`` imports anywhere in its body (resolved to known modules)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    here = name if is_pkg else name.rpartition(".")[0]
    found: set[str] = set()

    def add(target: str) -> None:
        # ``from a.b import c``: c may be a module (a.b.c) or a name in a.b
        while target and target not in known:
            target = target.rpartition(".")[0]
        if target:
            found.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "fts_mj":
                    add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "fts_mj":
                continue
            for alias in node.names:
                full = f"{mod}.{alias.name}"
                add(full if full in known else mod)
    found.discard(name)
    return found


def layer_of(name: str) -> int:
    best, best_len = None, -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    if best is None:
        raise AssertionError(f"module {name} is in no layer: add it to LAYERS")
    return best


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(path, name, known) for name, path in mods.items()}


def test_every_module_has_a_layer():
    for name in modules():
        layer_of(name)


def test_no_import_reaches_up():
    graph = import_graph()
    bad = [f"{a} ({LAYERS[layer_of(a)][0]}) imports {b} ({LAYERS[layer_of(b)][0]})"
           for a, targets in graph.items() for b in sorted(targets) if layer_of(b) > layer_of(a)]
    assert not bad, "imports from a lower layer into a higher one:\n" + "\n".join(bad)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph, as a list of nodes, or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_no_import_cycle():
    # the package root only re-exports; a submodule reaching it would be an edge upward anyway
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_checks_catch_what_they_claim(tmp_path):
    """The cycle finder and the resolver work on a small made-up graph and on real source."""
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from fts_mj.studies import sweep\n    import fts_mj.analysis.metrics\n")
    known = {"fts_mj.studies", "fts_mj.studies.sweep", "fts_mj.analysis", "fts_mj.analysis.metrics"}
    assert imports_of(src, "fts_mj.network.m", known) == {"fts_mj.studies.sweep", "fts_mj.analysis.metrics"}
    assert layer_of("fts_mj.network.gate") < layer_of("fts_mj.control.compiled") < layer_of("fts_mj.cli.run")


@pytest.mark.parametrize("sub", ["model", "network", "control", "analysis", "media", "studies", "cli"])
def test_subpackage_exists(sub):
    assert (PACKAGE / sub / "__init__.py").exists()


def test_plug_in_law_modules_sit_in_their_layers():
    """The law interface, its runtime and the baselines are control (below the loop that runs
    them); the comparison is a study, its command a cli module."""
    for name in ("fts_mj.control.law", "fts_mj.control.runtime", "fts_mj.control.baselines"):
        assert name in modules() and LAYERS[layer_of(name)][0] == "control"
    assert LAYERS[layer_of("fts_mj.studies.compare")][0] == "studies"
    assert LAYERS[layer_of("fts_mj.cli.compare")][0] == "cli"
