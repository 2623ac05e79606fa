"""The layers import one way: configs/ nothing of the library, algorithms no config parser, no import cycle.

configs/ (settings, tasks, presets, experiments, recipes) is plain data and its validation: it
imports neither dlsrl_jax nor envs, so it loads without jax's library code, and a setting's
default is declared in configs/ once. The algorithms (dlsrl_jax/algos/) read a run's config but
call none of configs' parsers (parse_*): parsing is the config's job. And no module imports,
directly or through others, a module that imports it back. The import graph is read from the
source (every import statement, also those inside functions), not from what one run imports.
"""

from __future__ import annotations

import ast
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("dlsrl_jax", "configs", "envs")


def _modules() -> dict[str, pathlib.Path]:
    """Dotted name -> file of every library module (a package is its __init__)."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    out["train"] = ROOT / "train.py"
    return out


def _imports(path: pathlib.Path) -> list[tuple[str, str | None]]:
    """(module, imported name or None) of every import statement in a file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found += [(node.module, alias.name) for alias in node.names]
    return found


def _import_graph() -> dict[str, set[str]]:
    """module -> the library modules it imports (`from a import b` names a.b when that is a module)."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        edges = set()
        for module, imported in _imports(path):
            target = f"{module}.{imported}" if imported and f"{module}.{imported}" in modules else module
            if target in modules and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_configs_import_nothing_of_the_library():
    imported = {
        (path.relative_to(ROOT).as_posix(), module)
        for path in sorted((ROOT / "configs").rglob("*.py"))
        for module, _ in _imports(path)
        if module.split(".")[0] in ("dlsrl_jax", "envs")
    }
    assert not imported, f"configs/ imports the library: {sorted(imported)}"


def test_configs_load_with_the_library_blocked():
    """Every configs module imports in a fresh process in which dlsrl_jax and envs cannot be imported."""
    names = sorted(n for n in _modules() if n.split(".")[0] == "configs")
    code = (
        "import sys\n"
        "class Blocked:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('dlsrl_jax', 'envs'):\n"
        "            raise ImportError('configs/ imported ' + name)\n"
        "sys.meta_path.insert(0, Blocked())\n"
        f"import {', '.join(names)}\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def test_algorithms_call_no_config_parser():
    calls = []
    for path in sorted((ROOT / "dlsrl_jax" / "algos").rglob("*.py")):
        tree = ast.parse(path.read_text())
        aliases = {
            alias.asname or alias.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "configs"
            for alias in node.names
        }
        for node in ast.walk(tree):
            named = node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")
            base = node.value.id if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) else named
            if named.startswith("parse_") and (base in aliases or named in aliases):
                calls.append(f"{path.relative_to(ROOT)}:{node.lineno} {named}")
    assert not calls, f"an algorithm calls configs' parsers: {calls}"


def test_no_import_cycle():
    assert _cycles(_import_graph()) == []


def test_the_graph_sees_a_cycle_and_an_import_inside_a_function(tmp_path):
    """The checks above would fail on a cycle made by imports inside functions, as the earlier
    generator/checkpoint.py <-> obs_range.py one was."""
    graph = _import_graph()
    assert "dlsrl_jax.obs_range" in graph["dlsrl_jax.generator.checkpoint"]
    assert _cycles({**graph, "dlsrl_jax.obs_range": {"dlsrl_jax.generator.checkpoint"}}) == [
        ["dlsrl_jax.generator.checkpoint", "dlsrl_jax.obs_range"]
    ]
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from dlsrl_jax import obs_range\n")
    assert _imports(module) == [("dlsrl_jax", "obs_range")]
