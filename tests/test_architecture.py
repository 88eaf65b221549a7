"""The layering rules of docs/pages/architecture.md, checked on the source.

* No import cycle between retro_lmi modules (module-level imports, parsed with ``ast``;
  imports inside functions are how a lower layer calls on demand and are not edges).
* The numerical layers (model, sub-networks, numerics, kernels, resilience, LMIs,
  observers, verification, time domain) never import the CLI, the report, plotting or
  grids, even inside functions.
* ``import retro_lmi``, ``retro_lmi.timedomain.simulate`` and
  ``retro_lmi.timedomain.detect`` load no solver
  (cvxpy) and no pandapower (checked in a fresh interpreter).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "retro_lmi"
UPPER = ("cli", "cli_report", "report", "reporting", "plotting", "grids")
LOWER = ("system", "numerics", "kernels", "subsets", "resilience", "lmi", "observers",
         "verify", "verification", "simulate", "detect", "attacks", "exceptions",
         "generators", "parallel", "evidence", "exact")


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, *, top_level_only: bool) -> set[str]:
    """retro_lmi modules imported by ``path`` (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    if top_level_only:  # also the bodies of top-level if/try (TYPE_CHECKING is skipped)
        extra = []
        for node in tree.body:
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue
            if isinstance(node, ast.If | ast.Try):
                extra += list(ast.walk(node))
        nodes = list(nodes) + extra
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("retro_lmi"):
                out.add(mod)
                for alias in node.names:  # `from . import cli_report`
                    out.add(f"{mod}.{alias.name}")
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("retro_lmi")}
    return out


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in SRC.rglob("*.py")}


def _resolve(mod: str, known: dict[str, Path]) -> str | None:
    while mod and mod not in known:
        mod = mod.rsplit(".", 1)[0] if "." in mod else ""
    return mod or None


def test_no_import_cycles():
    known = _modules()
    g = nx.DiGraph()
    for name, path in known.items():
        g.add_node(name)
        for imp in _imports(path, top_level_only=True):
            target = _resolve(imp, known)
            # a package importing its own submodules is how packages re-export
            if target and target != name and not target.startswith(name + "."):
                g.add_edge(name, target)
    cycles = list(nx.simple_cycles(g))
    assert not cycles, f"import cycles: {cycles[:5]}"


@pytest.mark.parametrize("layer", LOWER)
def test_numerics_never_import_upper_layers(layer):
    known = _modules()
    for name, path in known.items():
        first = name.split(".")[1] if "." in name else ""
        if first != layer:
            continue
        for imp in _imports(path, top_level_only=False):
            target = _resolve(imp, known) or ""
            top = target.split(".")[1] if target.count(".") else ""
            assert top not in UPPER, f"{name} imports {target} (an upper layer)"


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
    if not path.exists():
        pytest.skip("retro_lmi/auditor.py not present")
    assert _imports(path, top_level_only=False) == set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    names |= {(n.module or "").split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and not n.level}
    assert not names & {"cvxpy", "clarabel", "scs", "control"}, names
