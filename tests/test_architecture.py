"""The layering rules of docs/pages/architecture.md, checked on the source.

The checker reads the source with ``ast`` and counts every import: at module level and
inside functions, methods, ``if`` and ``try`` blocks (only the imports under
``if TYPE_CHECKING:`` are left out, they never run), relative imports resolved,
``from . import x`` counted as an import of the submodule ``x`` when there is one, and
``importlib.import_module("literal", ...)`` counted like an import statement.

* Every top-level module or package of ``retro_lmi`` is in exactly one layer of
  :data:`LAYERS`, and the table names no module that does not exist.
* No import cycle between retro_lmi modules (a package's ``__init__`` importing its own
  submodules is how packages re-export and is not an edge), and none between its
  top-level packages (so that within a layer the packages import each other one way).
* A lower layer never imports a higher one, not even inside a function.
* No module imports an underscore name (``from x import _foo``, or a module named
  ``_foo``) of another top-level package; a top-level single-file module is its own
  package.
* ``import retro_lmi``, ``retro_lmi.timedomain.simulate``, ``retro_lmi.timedomain.detect``
  and ``retro_lmi.timedomain`` load no solver and no pandapower (a fresh interpreter).
* The audit imports nothing of retro_lmi and no solver.

The checks are functions of a source root, so that the negative tests at the end run
them on small synthetic package trees and see them fail.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "retro_lmi"

#: The layers, lowest first (docs/pages/architecture.md describes each). A module may
#: import its own layer and the layers before it, never a later one; within a layer the
#: top-level packages import each other one way only (no cycle between packages). Each
#: top-level module or package of ``retro_lmi`` is in exactly one layer (the root
#: package itself is ``__init__``).
LAYERS: dict[str, tuple[str, ...]] = {
    "audit": ("auditor",),
    "foundation": ("exceptions", "options", "process_state", "memory", "version"),
    "numerical policy": ("numerics", "exact"),
    "model": ("system", "io", "generators"),
    "sub-networks": ("subsets", "kernels", "parallel"),
    "result objects": ("results",),
    "LMIs": ("sdp", "lmi"),
    "Assumption 1": ("resilience", "evidence"),
    "observers": ("observers",),
    "verification": ("verification",),
    "time domain": ("timedomain", "simulate", "detect"),
    "grids": ("grids",),
    "output": ("plotting", "reporting"),
    "front ends": ("api", "cli", "__init__", "__main__"),
}


# ----------------------------------------------------------------------------------
# The checker: functions of a source root (the directory of the top-level package).
# ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Import:
    """One import of a module of the package: who imports what, and where."""

    source: str  # the importing module
    target: str  # the imported module (the longest known prefix)
    names: tuple[str, ...]  # the names taken from it (``from target import a, b``)
    line: int

    def __str__(self) -> str:
        what = f" ({', '.join(self.names)})" if self.names else ""
        return f"{self.source}:{self.line} imports {self.target}{what}"


def module_files(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file under ``root``."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def top_level_names(root: Path) -> set[str]:
    """The top-level modules and packages of the package at ``root``; the root package
    itself is ``__init__``."""
    names = {p.stem for p in root.glob("*.py")}
    names |= {p.name for p in root.iterdir() if p.is_dir() and any(p.rglob("*.py"))}
    return names


def top_of(module: str) -> str:
    """The top-level name of ``module`` (``__init__`` for the root package)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _walk(node: ast.AST) -> Iterator[ast.AST]:
    """Every node under ``node``, except the bodies of ``if TYPE_CHECKING:`` (their
    ``else`` runs and is kept)."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for sub in child.orelse:
                yield sub
                yield from _walk(sub)
            continue
        yield child
        yield from _walk(child)


def _absolute(module: str | None, level: int, package: str) -> str:
    if not level:
        return module or ""
    base = package.split(".")
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _known(mod: str, known: Mapping[str, Path]) -> str | None:
    """The longest prefix of ``mod`` that is a module of the package."""
    while mod and mod not in known:
        mod = mod.rsplit(".", 1)[0] if "." in mod else ""
    return mod or None


def imports_of(name: str, path: Path, known: Mapping[str, Path]) -> list[Import]:
    """The imports of package modules by the module ``name`` (file ``path``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: list[Import] = []

    def add(mod: str, names: tuple[str, ...], line: int) -> None:
        target = _known(mod, known)
        if target is not None:
            out.append(Import(name, target, names, line))

    for node in _walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, (), node.lineno)
        elif isinstance(node, ast.ImportFrom):
            mod = _absolute(node.module, node.level, package)
            plain = []
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                if sub in known:  # `from . import x`, x a submodule: an import of x
                    add(sub, (), node.lineno)
                else:
                    plain.append(alias.name)
            if plain or not node.names:
                add(mod, tuple(plain), node.lineno)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute | ast.Name)
              and (node.func.attr if isinstance(node.func, ast.Attribute)
                   else node.func.id) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            text = node.args[0].value
            level = len(text) - len(text.lstrip("."))
            # import_module(".x", __package__) or (".x", __name__) of a package
            add(_absolute(text[level:] or None, level, package), (), node.lineno)
    return out


def all_imports(root: Path) -> list[Import]:
    """Every import of a package module by a package module under ``root``."""
    known = module_files(root)
    return [imp for name, path in known.items() for imp in imports_of(name, path, known)]


def import_graph(root: Path) -> nx.DiGraph:
    """The module import graph (a package's ``__init__`` importing its own submodules
    is not an edge)."""
    graph = nx.DiGraph()
    graph.add_nodes_from(module_files(root))
    for imp in all_imports(root):
        if imp.target != imp.source and not imp.target.startswith(imp.source + "."):
            graph.add_edge(imp.source, imp.target, line=imp.line)
    return graph


def import_cycles(root: Path, limit: int = 10) -> list[list[str]]:
    """Up to ``limit`` import cycles between the modules under ``root``."""
    cycles = []
    for cycle in nx.simple_cycles(import_graph(root)):
        cycles.append(cycle)
        if len(cycles) >= limit:
            break
    return cycles


def package_graph(root: Path) -> nx.DiGraph:
    """The import graph of the top-level modules and packages (``__init__``: the root
    package)."""
    graph = nx.DiGraph()
    graph.add_nodes_from(top_level_names(root))
    for imp in all_imports(root):
        src, dst = top_of(imp.source), top_of(imp.target)
        if src != dst:
            graph.add_edge(src, dst)
    return graph


def package_cycles(root: Path, limit: int = 10) -> list[list[str]]:
    """Up to ``limit`` import cycles between the top-level packages under ``root``."""
    cycles = []
    for cycle in nx.simple_cycles(package_graph(root)):
        cycles.append(cycle)
        if len(cycles) >= limit:
            break
    return cycles


def layer_table_problems(root: Path, layers: Mapping[str, tuple[str, ...]]) -> list[str]:
    """What is wrong with the layer table: top-level names in no layer or in two,
    names of no module."""
    real = top_level_names(root)
    seen: dict[str, str] = {}
    problems = []
    for layer, names in layers.items():
        for n in names:
            if n in seen:
                problems.append(f"{n!r} is in two layers: {seen[n]!r} and {layer!r}")
            seen[n] = layer
            if n not in real:
                problems.append(f"unknown layer name {n!r} (layer {layer!r}): no such "
                                "top-level module")
    problems += [f"top-level module {n!r} is in no layer" for n in sorted(real - set(seen))]
    return problems


def upward_imports(root: Path, layers: Mapping[str, tuple[str, ...]]) -> list[str]:
    """The imports of a higher layer by a lower one."""
    rank = {n: i for i, names in enumerate(layers.values()) for n in names}
    names = list(layers)
    out = []
    for imp in all_imports(root):
        src, dst = top_of(imp.source), top_of(imp.target)
        if src in rank and dst in rank and rank[dst] > rank[src]:
            out.append(f"{imp} (layer {names[rank[src]]!r} imports {names[rank[dst]]!r})")
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def underscore_imports(root: Path) -> list[str]:
    """Imports of underscore names or modules of another top-level package."""
    out = []
    for imp in all_imports(root):
        if top_of(imp.source) == top_of(imp.target):
            continue
        private = [n for n in imp.names if _private(n)]
        if private or any(_private(p) for p in imp.target.split(".")[1:]):
            out.append(str(imp))
    return out


# ----------------------------------------------------------------------------------
# The rules on the real source.
# ----------------------------------------------------------------------------------


def test_layer_table_names_every_top_level_module():
    problems = layer_table_problems(SRC, LAYERS)
    assert not problems, "\n".join(problems)


def test_no_import_cycles():
    cycles = import_cycles(SRC)
    assert not cycles, "import cycles (first few):\n" + "\n".join(
        " -> ".join([*c, c[0]]) for c in cycles[:5])


def test_no_import_cycles_between_top_level_packages():
    cycles = package_cycles(SRC)
    assert not cycles, "import cycles between packages (first few):\n" + "\n".join(
        " -> ".join([*c, c[0]]) for c in cycles[:5])


def test_lower_layers_never_import_higher_layers():
    bad = upward_imports(SRC, LAYERS)
    assert not bad, "\n".join(bad)


def test_no_underscore_imports_across_packages():
    bad = underscore_imports(SRC)
    assert not bad, "\n".join(bad)


def test_checker_sees_imports_inside_functions():
    """The checker really reads the tree: the imports it finds include function-level
    ones (a sanity check that the rules above are not passing on an empty graph)."""
    graph = import_graph(SRC)
    assert graph.number_of_nodes() > 100
    assert graph.number_of_edges() > 300
    # inside functions: the exact step of the kernels, the audit of retro_lmi.__getattr__
    assert graph.has_edge("retro_lmi.kernels", "retro_lmi.exact")
    assert package_graph(SRC).has_edge("__init__", "auditor")


@pytest.mark.parametrize("module", ["retro_lmi", "retro_lmi.timedomain.simulate",
                                    "retro_lmi.timedomain.detect", "retro_lmi.timedomain"])
def test_import_loads_no_solver(module):
    code = (f"import sys, {module}; "
            "print(sorted(m for m in ('cvxpy', 'clarabel', 'scs', 'pandapower') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", f"import {module} loads {out}"


def test_audit_imports_nothing_of_the_checker():
    """The audit is the second program of docs/pages/certificates.md: it imports no
    retro_lmi module at all (not even inside functions), and no solver."""
    path = SRC / "auditor.py"
    assert imports_of("retro_lmi.auditor", path, module_files(SRC)) == []
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    names |= {(n.module or "").split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom)}
    assert not names & {"retro_lmi", "", "cvxpy", "clarabel", "scs", "control"}, names


# ----------------------------------------------------------------------------------
# The checker fails where it should: small synthetic trees.
# ----------------------------------------------------------------------------------


def _tree(tmp_path: Path, files: Mapping[str, str]) -> Path:
    """Write the package ``pkg`` with ``files`` (path -> source) under ``tmp_path``."""
    root = tmp_path / "pkg"
    for rel, text in {"__init__.py": "", **files}.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root


def test_checker_finds_a_cycle_through_a_function_level_import(tmp_path):
    root = _tree(tmp_path, {
        "low.py": "def f():\n    from . import high\n    return high.g\n",
        "high.py": "from .low import f\n",
    })
    cycles = import_cycles(root)
    assert len(cycles) == 1 and set(cycles[0]) == {"pkg.low", "pkg.high"}


def test_checker_finds_a_cycle_between_submodules_not_the_package_reexport(tmp_path):
    clean = {"sub/__init__.py": "from .a import x\nfrom .b import y\n",
             "sub/a.py": "x = 1\n", "sub/b.py": "from .a import x\ny = x\n"}
    assert import_cycles(_tree(tmp_path / "clean", clean)) == []
    cyclic = {**clean, "sub/a.py": "x = 1\ndef f():\n    from .b import y\n    return y\n"}
    cycles = import_cycles(_tree(tmp_path / "cyclic", cyclic))
    assert [set(c) for c in cycles] == [{"pkg.sub.a", "pkg.sub.b"}]


def test_checker_finds_a_cycle_between_packages(tmp_path):
    root = _tree(tmp_path, {
        "a/__init__.py": "", "a/x.py": "from ..b.y import f\n", "a/w.py": "g = 1\n",
        "b/__init__.py": "", "b/y.py": "def f():\n    pass\n",
        "b/z.py": "def h():\n    from ..a.w import g\n    return g\n",
    })
    assert import_cycles(root) == []  # no module cycle...
    assert [set(c) for c in package_cycles(root)] == [{"a", "b"}]  # ...but a package one


def test_checker_ignores_type_checking_imports(tmp_path):
    root = _tree(tmp_path, {
        "low.py": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                   "    from .high import g\n"),
        "high.py": "from .low import TYPE_CHECKING as g\n",
    })
    assert import_cycles(root) == []
    assert upward_imports(root, {"one": ("low",), "two": ("high", "__init__")}) == []


def test_checker_finds_a_cross_package_underscore_import(tmp_path):
    root = _tree(tmp_path, {
        "_state.py": "x = 1\n",
        "a/__init__.py": "", "a/inner.py": "def _helper():\n    pass\n",
        "a/user.py": "from .inner import _helper\nfrom .._state import x\n",
        "b.py": "from .a.inner import _helper\nfrom .a import inner\nfrom . import _state\n"
                "def f():\n    import pkg._state\n",
    })
    bad = underscore_imports(root)
    assert bad == ["pkg.a.user:2 imports pkg._state (x)",  # a/inner's _helper: same package
                   "pkg.b:1 imports pkg.a.inner (_helper)",
                   "pkg.b:3 imports pkg._state",
                   "pkg.b:5 imports pkg._state"]


def test_checker_finds_unknown_and_missing_layer_names(tmp_path):
    root = _tree(tmp_path, {"low.py": "", "high/__init__.py": "", "high/x.py": "",
                            "data/file.json": "{}"})
    problems = layer_table_problems(root, {"one": ("low", "nowhere"),
                                           "two": ("__init__",)})
    assert problems == [
        "unknown layer name 'nowhere' (layer 'one'): no such top-level module",
        "top-level module 'high' is in no layer"]
    assert layer_table_problems(root, {"one": ("low",), "two": ("high", "__init__")}) == []


def test_checker_finds_an_upward_import_inside_a_function(tmp_path):
    root = _tree(tmp_path, {
        "low.py": "import os\n\ndef f():\n    if os.sep:\n        from .high import g\n"
                  "        return g\n",
        "high/__init__.py": "from .impl import g\n", "high/impl.py": "def g():\n    pass\n",
    })
    layers = {"one": ("low",), "two": ("high", "__init__")}
    assert upward_imports(root, layers) == [
        "pkg.low:5 imports pkg.high (g) (layer 'one' imports 'two')"]
    assert upward_imports(root, {"one": ("high", "__init__"), "two": ("low",)}) == []


def test_checker_counts_import_module_calls(tmp_path):
    root = _tree(tmp_path, {
        "low.py": "import importlib\n\ndef f():\n"
                  "    return importlib.import_module('.high', __package__)\n",
        "high.py": "from . import low\n",
    })
    assert [set(c) for c in import_cycles(root)] == [{"pkg.low", "pkg.high"}]
