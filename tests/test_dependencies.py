"""Every import of the shipped packages is declared in pyproject.toml (issue 16).

``pip install .`` installs only the declared dependencies, so an import of anything else breaks a
fresh machine (``vsis-hil bench`` once failed on ``tqdm``). The shipped packages' sources are read
as ASTs, not imported, so the test also covers modules the other tests never load:

* an import outside a ``try`` that handles ``ImportError`` (at module level or lazily inside a
  function: both fail the user when the package is missing) must be the standard library, one of
  the project's own packages, or a runtime dependency (``[project] dependencies``, extras of those
  requirements included);
* a guarded import (inside such a ``try``, which tells the user what to install) may also name an
  optional extra's requirement, or one of :data:`OPTIONAL_UNDECLARED`; so may an unguarded lazy
  import in a module that guards the same package elsewhere (``hq/distribute.py`` imports
  ``distributed.as_completed`` only after its guarded ``Client`` import has succeeded).

Import names are mapped to distributions with the environment's installed metadata
(``importlib.metadata.packages_distributions``), so ``yaml`` is ``PyYAML`` and ``can`` is
``python-can``.

The test extra is checked the other way round: each of its requirements is imported by a test.
"""

from __future__ import annotations

import ast
import functools
import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("vsis_hil", "servo_emulator", "sim_plant")
OWN = {"vsis_hil", "servo_emulator", "sim_plant", "can_dbc"}

#: guarded imports of packages no extra declares, with why that is right
OPTIONAL_UNDECLARED = {
    # only MATLAB v7.3 (HDF5) files need it; the error names the package and the -v7 alternative
    "h5py": "vsis_hil/replay/inputs.py",
}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement(spec: str) -> tuple[str, set[str]]:
    """(normalised distribution name, extras) of a PEP 508 requirement string."""
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[([^\]]*)\])?", spec)
    extras = {_norm(e) for e in (m.group(2) or "").split(",") if e.strip()}
    return _norm(m.group(1)), extras


def _with_extras(specs: list[str]) -> set[str]:
    """The distributions ``specs`` install directly, the requirements of their named extras included."""
    out = set()
    for spec in specs:
        name, extras = _requirement(spec)
        out.add(name)
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            # not installed here (an optional extra: CI's default tier runs before the dask extra is
            # installed): its extras stand for the distributions of the same name they pull in, as
            # dask[distributed] pulls in distributed
            out |= extras
            continue
        for req in requires:
            marker = re.search(r"extra\s*==\s*[\"']([^\"']+)[\"']", req)
            if marker and _norm(marker.group(1)) in extras:
                out.add(_requirement(req)[0])
    return out


PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
RUNTIME = _with_extras(PROJECT["dependencies"])
OPTIONAL = _with_extras([s for extra, specs in PROJECT["optional-dependencies"].items()
                         if extra != "test" for s in specs])
DISTRIBUTIONS = {top: {_norm(d) for d in dists} for top, dists in metadata.packages_distributions().items()}


def _guards_import_error(node: ast.Try) -> bool:
    for handler in node.handlers:
        names = []
        if handler.type is None:
            return True
        for t in (handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]):
            if isinstance(t, ast.Name):
                names.append(t.id)
        if {"ImportError", "ModuleNotFoundError", "Exception"} & set(names):
            return True
    return False


def _imports(tree: ast.AST):
    """(top-level module name, line, guarded) of every absolute import in ``tree``."""
    def visit(node, guarded):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], node.lineno, guarded
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0], node.lineno, guarded
        if isinstance(node, ast.Try) and _guards_import_error(node):
            for child in node.body:
                yield from visit(child, True)
            for part in (node.handlers, node.orelse, node.finalbody):
                for child in part:
                    yield from visit(child, guarded)
            return
        for child in ast.iter_child_nodes(node):
            yield from visit(child, guarded)

    yield from visit(tree, False)


@functools.lru_cache(maxsize=None)
def _third_party_imports() -> tuple:
    return tuple(_scan())


def _scan():
    for pkg in SHIPPED:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for name, line, guarded in _imports(ast.parse(path.read_text(), str(path))):
                if name in OWN or name in sys.stdlib_module_names or name == "__future__":
                    continue
                yield name, f"{path.relative_to(ROOT)}:{line}", guarded


def test_the_shipped_packages_import_only_what_is_declared():
    imports = list(_third_party_imports())
    guarded_in = {(name, where.split(":")[0]) for name, where, guarded in imports if guarded}
    undeclared = []
    for name, where, guarded in imports:
        dists = DISTRIBUTIONS.get(name, {_norm(name)})
        if dists & RUNTIME:
            continue
        guarded = guarded or (name, where.split(":")[0]) in guarded_in
        if guarded and (dists & OPTIONAL or name in OPTIONAL_UNDECLARED):
            continue
        kind = "guarded import of an undeclared package" if guarded else \
            "import of a package that is not a runtime dependency"
        undeclared.append(f"{where}: {kind}: {name} ({', '.join(sorted(dists))})")
    assert not undeclared, "\n".join(undeclared)


def test_the_scan_sees_the_imports_that_matter():
    """The AST walk finds what the bench needs (tqdm was the undeclared one of issue 16)."""
    found = {name for name, _, _ in _third_party_imports()}
    assert {"can", "cantools", "numpy", "scipy", "mcap", "yaml", "matplotlib", "tqdm"} <= found


def test_guard_detection():
    src = ("import numpy\n"
           "def f():\n    import tqdm\n"
           "try:\n    import h5py\nexcept ImportError:\n    h5py = None\n"
           "try:\n    import lz4\nexcept ValueError:\n    pass\n")
    assert list(_imports(ast.parse(src))) == [("numpy", 1, False), ("tqdm", 3, False),
                                              ("h5py", 5, True), ("lz4", 9, False)]


def test_every_runtime_dependency_is_used():
    used = set()
    for name, _, _ in _third_party_imports():
        used |= DISTRIBUTIONS.get(name, {_norm(name)})
    declared = {_requirement(s)[0] for s in PROJECT["dependencies"]}
    unused = declared - used
    assert not unused, f"declared but never imported by the shipped packages: {sorted(unused)}"


#: distributions whose import name is not their name with "-" as "_"
_IMPORT_NAMES = {"autosar-e2e": "e2e"}


def test_every_test_requirement_is_used_by_the_tests():
    text = "\n".join(p.read_text() for p in (ROOT / "tests").rglob("*.py"))
    for spec in PROJECT["optional-dependencies"]["test"]:
        name = _requirement(spec)[0]
        module = _IMPORT_NAMES.get(name, name.replace("-", "_"))
        assert re.search(rf"^\s*(import|from) {module}\b", text, flags=re.M), \
            f"test extra declares {name}, no test imports it"
