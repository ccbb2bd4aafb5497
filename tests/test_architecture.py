"""The package's layers, read from its source: no import circle (lazy imports inside
functions count), and the neutral `rllib_roma.core` layer at the bottom.

Edges are the modules an ``import`` statement names; Python's implicit import of a parent
package's ``__init__`` is not an edge (it is how packages work, not a dependency choice).
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Source folder → dotted package (the envs install as `rllib_roma.envs`, pyproject.toml).
SOURCES = {ROOT / "rllib_roma": "rllib_roma", ROOT / "envs": "rllib_roma.envs"}


def module_files() -> dict[str, Path]:
    files = {}
    for folder, package in SOURCES.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            files[".".join((package, *parts))] = path
    return files


def imported_modules(name: str, path: Path, known: set[str]) -> set[str]:
    """Every module of the package that ``path`` imports, at any depth of its code."""
    is_package = path.name == "__init__.py"
    here = name if is_package else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = here.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            # `from pkg import sub` names the submodule when there is one.
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                       for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:      # `import a.b.c` → nearest module
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    return {name: imported_modules(name, path, set(files)) for name, path in files.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def edges_from(graph, source_prefix: str, target_prefix: str) -> list[tuple[str, str]]:
    def under(module, prefix):
        return module == prefix or module.startswith(prefix + ".")

    return sorted((a, b) for a, bs in graph.items() if under(a, source_prefix)
                  for b in bs if under(b, target_prefix))


def test_the_graph_sees_lazy_and_relative_imports():
    graph = import_graph()
    assert "rllib_roma.envs.base" in graph["rllib_roma.envs.finding_home"]   # relative
    assert "rllib_roma.cli.train" in graph["rllib_roma.cli"]                 # inside a function


def test_no_import_circle_anywhere_in_the_package():
    assert cycles(import_graph()) == []


def test_the_cycle_finder_finds_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_algorithms_do_not_import_the_bundled_envs():
    assert edges_from(import_graph(), "rllib_roma.algorithms", "rllib_roma.envs") == []


def test_envs_import_no_algorithm():
    assert edges_from(import_graph(), "rllib_roma.envs", "rllib_roma.algorithms") == []


def test_core_is_the_bottom_layer():
    """`rllib_roma.core` imports nothing else of the package; the envs and the algorithms
    take the token contract, the roster and the schedule from it."""
    graph = import_graph()
    assert "rllib_roma.core" in graph, "the neutral layer exists"
    inside = [(a, b) for a, b in edges_from(graph, "rllib_roma.core", "rllib_roma")
              if not b.startswith("rllib_roma.core")]
    assert inside == []
    assert edges_from(graph, "rllib_roma.envs", "rllib_roma.core")
    assert edges_from(graph, "rllib_roma.algorithms", "rllib_roma.core")


def test_workarounds_cite_rllib_apis_not_source_lines():
    """A citation such as `algorithm.py:2530` rots on every RLlib upgrade; name the API and
    the version (`Algorithm.add_module`, ray 2.60) instead."""
    import re

    cited = [f"{path.relative_to(ROOT)}:{n}" for path in module_files().values()
             for n, line in enumerate(path.read_text().splitlines(), 1)
             if re.search(r"\.py:\d+|`:\d+`", line)]
    assert cited == []


def test_the_04_import_path_of_the_token_contract_still_works_and_warns():
    import importlib
    import sys

    import pytest

    from rllib_roma.core import EntityTokenSpec

    sys.modules.pop("rllib_roma.entity_tokens", None)
    with pytest.warns(DeprecationWarning, match=r"moved to rllib_roma.core"):
        old = importlib.import_module("rllib_roma.entity_tokens")
    assert old.EntityTokenSpec is EntityTokenSpec


def test_a_04_checkpoints_callback_path_still_unpickles():
    """RLlib unpickles the config a checkpoint was built with; 0.4 saved the callback under
    `algorithms/roma/dynamic_agents_callback` (checked once on a real 0.4.0 checkpoint:
    it restores and trains, CHANGELOG 0.5.0)."""
    import pickle

    from rllib_roma.algorithms.roma.roster.dynamic_agents_callback import (
        DynamicAgentsCallback,
    )

    old = b"crllib_roma.algorithms.roma.dynamic_agents_callback\nDynamicAgentsCallback\n."
    assert pickle.loads(old) is DynamicAgentsCallback
