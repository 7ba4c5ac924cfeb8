"""The packages' import graph, read statically from the source: every import points down the layer
order (or sideways within a layer), and no modules import each other in a circle at module level.

The order, lowest first (``docs/architecture.md`` describes each room):

0. the floor every package may use: ``vsis_hil.errors``, ``vsis_hil.schema``, ``can_dbc``
1. ``sim_plant``: the aircraft
2. ``servo_emulator``: the servos and their interlock
3. the cores above them: ``vsis_hil.protocol`` (the DBC contract, codec, buses), ``vsis_hil.control``
   (the law), ``vsis_hil.loes``, ``vsis_hil.stick``, ``vsis_hil.task``, ``vsis_hil.authority``,
   ``vsis_hil.vcan``
4. ``vsis_hil.config`` (one configuration of all of them), ``vsis_hil.jitcache``
5. ``vsis_hil.mcaplog``: the log
6. ``vsis_hil.nodes``: the bus adapters around the cores, and the offline router
7. ``vsis_hil.runtime``: the schedulers that run node logics on buses, one per time mode
8. ``vsis_hil.bench``: a run's world, its run, its measures
9. what is built on bench runs: ``vsis_hil.hq``, ``vsis_hil.replay``, ``vsis_hil.verify``,
   ``vsis_hil.console``, ``vsis_hil.reproduce``
10. ``vsis_hil.cli``: the command line

Imports inside functions count for the order (a lazy import is still a dependency); only imports
at module level count for circles (they are the ones that run while a module is half built).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("vsis_hil", "servo_emulator", "sim_plant", "can_dbc")

#: module prefix -> layer (the longest prefix of a module names its layer)
LAYERS: dict[str, int] = {
    "vsis_hil.errors": 0, "vsis_hil.schema": 0, "can_dbc": 0,
    "sim_plant": 1,
    "servo_emulator": 2,
    "vsis_hil.protocol": 3, "vsis_hil.control": 3, "vsis_hil.loes": 3, "vsis_hil.stick": 3, "vsis_hil.task": 3,
    "vsis_hil.authority": 3, "vsis_hil.vcan": 3,
    "vsis_hil.config": 4, "vsis_hil.jitcache": 4,
    "vsis_hil.mcaplog": 5,
    "vsis_hil.nodes": 6,
    "vsis_hil.runtime": 7,
    "vsis_hil.bench": 8,
    "vsis_hil.hq": 9, "vsis_hil.replay": 9, "vsis_hil.verify": 9, "vsis_hil.console": 9, "vsis_hil.reproduce": 9,
    "vsis_hil.cli": 10, "vsis_hil.__main__": 10,
    "vsis_hil": 10,  # the package itself (empty)
}

#: (importer, imported) pairs allowed against the order, each with its reason
UPWARD_ALLOWED: dict[tuple[str, str], str] = {}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = f
    return mods


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` is, or is in (None: not ours)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or \
        (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def imports_of(module: str) -> list[tuple[str, bool, int]]:
    """(imported project module, at module level, line) of every import in ``module``."""
    path = MODULES[module]
    is_pkg = path.name == "__init__.py"
    out: list[tuple[str, bool, int]] = []

    def targets(node) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        base = node.module or ""
        if node.level:
            pkg = module.split(".") if is_pkg else module.split(".")[:-1]
            pkg = pkg[:len(pkg) - node.level + 1]
            base = ".".join(pkg + ([base] if base else []))
        # ``from pkg import name``: the submodule pkg.name when there is one, else pkg itself
        return [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]

    def walk(node, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for name in targets(child):
                    target = _resolve(name)
                    if target is not None and target != module:
                        out.append((target, top, child.lineno))
            walk(child, top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    walk(ast.parse(path.read_text(), str(path)), True)
    return list(dict.fromkeys(out))  # one entry per statement and module, in source order


def layer_of(module: str) -> int:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in LAYERS:
            return LAYERS[prefix]
    raise KeyError(module)


def test_every_module_has_a_layer():
    missing = []
    for m in MODULES:
        try:
            layer_of(m)
        except KeyError:
            missing.append(m)
    assert not missing, f"modules with no layer in LAYERS (add their room): {missing}"


def test_no_module_imports_upward():
    upward = []
    for m in MODULES:
        for target, _, line in imports_of(m):
            if layer_of(target) > layer_of(m) and (m, target) not in UPWARD_ALLOWED:
                upward.append(f"{MODULES[m].relative_to(ROOT)}:{line}: {m} (layer {layer_of(m)}) imports "
                              f"{target} (layer {layer_of(target)})")
    assert not upward, "imports against the layer order:\n" + "\n".join(upward)


def test_the_allowed_upward_imports_still_exist():
    """An exception that no longer happens is taken out of UPWARD_ALLOWED."""
    present = {(m, t) for m in MODULES for t, _, _ in imports_of(m)}
    assert set(UPWARD_ALLOWED) <= present, sorted(set(UPWARD_ALLOWED) - present)


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return found


def test_no_import_circle_at_module_level():
    graph = {m: {t for t, top, _ in imports_of(m) if top} for m in MODULES}
    found = circles(graph)
    assert not found, "modules importing each other at module level: " + "; ".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize("graph, expected", [
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"}}, [["a", "b", "c"]]),
])
def test_the_circle_finder(graph, expected):
    assert circles(graph) == expected


def test_the_walk_sees_lazy_relative_and_type_checking_imports(tmp_path, monkeypatch):
    """The graph reader on a small package: a lazy import is seen (not at module level), a relative
    one resolves, an import under TYPE_CHECKING is not a dependency."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "low.py").write_text("X = 1\n")
    (pkg / "high.py").write_text("from typing import TYPE_CHECKING\nfrom . import low\n"
                                 "if TYPE_CHECKING:\n    from pkg import other\n"
                                 "def f():\n    from pkg.other import Y\n    return Y\n")
    (pkg / "other.py").write_text("Y = 2\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["MODULES"]), "MODULES",
                        {"pkg": pkg / "__init__.py", "pkg.low": pkg / "low.py", "pkg.high": pkg / "high.py",
                         "pkg.other": pkg / "other.py"})
    assert sorted(imports_of("pkg.high")) == [("pkg.low", True, 2), ("pkg.other", False, 6)]
