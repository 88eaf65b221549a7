"""Where each customer joins the feeder, and the check that the lumped model fits.

The paper's subsystem ``k`` is customer ``k`` with its *segment* (from its parent's
connection point, or the supply, to its own connection point ``c_k``) and its *branch*
(``c_k`` to the DG bus). A segment must carry the power of ``k`` and of every customer
below it, a branch that of ``k`` only: every bus where DG paths branch must be some
customer's connection point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..exceptions import BadInputError
from .operation import PpcTree, bus_index, bus_name, ppc_bus_names

__all__ = ["Layout", "customer_layout"]


@dataclass
class Layout:
    """Customer order (supply outwards), parents, ports ``u``, ``conn``, ``d`` (ppc buses)
    and ppc bus names."""

    order: list[int]
    parent: dict[int, int | None]
    u: dict[int, int]
    conn: list[int]
    d: list[int]
    names: dict[int, str]


def _dg_ppc_buses(work: Any, tree: PpcTree, dgs: Sequence[int]
                  ) -> tuple[dict[int, str], int, list[int]]:
    """ppc bus names, the root and the DGs' ppc buses (each must be on the tree)."""
    names = ppc_bus_names(work, tree)
    root = tree.root
    d = [tree.ppc_bus(b) for b in dgs]
    for k, b in enumerate(d):
        if b != root and b not in tree.parent:
            raise BadInputError(f"DG bus {bus_name(work, dgs[k])} is not on the feeder "
                                f"supplied from {names.get(root, root)} (no path in "
                                "pandapower's model)")
    return names, root, d


def customer_layout(work: Any, tree: PpcTree, dgs: Sequence[int],
                    connections: Sequence[str | int] | None) -> Layout:
    """Connection points, the customer tree, and the lumping check (on ppc buses)."""
    names, root, d = _dg_ppc_buses(work, tree, dgs)
    paths = {k: tree.path(root, d[k]) for k in range(len(d))}
    if connections is not None:
        if len(connections) != len(dgs):
            raise BadInputError(f"connections: expected {len(dgs)} buses, got "
                                f"{len(connections)}")
        conn = [tree.ppc_bus(bus_index(work, c)) for c in connections]
        for k, c in enumerate(conn):
            if c not in paths[k]:
                raise BadInputError(f"connection point {names.get(c, c)} is not on the path "
                                    f"from {names.get(root, root)} to {bus_name(work, dgs[k])}")
    else:
        conn = []
        for k in range(len(d)):
            others = [set(paths[o]) for o in range(len(d)) if o != k]
            shared = [v for v in paths[k] if any(v in s for s in others)]
            conn.append(shared[-1] if shared else paths[k][1])
    depth = {k: len(tree.path(root, conn[k])) for k in range(len(d))}
    order = sorted(range(len(d)), key=lambda k: (depth[k], k))
    parent: dict[int, int | None] = {}
    placed: list[int] = []
    for k in order:
        cpath = set(tree.path(root, conn[k]))
        best, par = -1, None
        for j in placed:
            if conn[j] in cpath and depth[j] > best:
                par, best = j, depth[j]
        parent[k] = par
        placed.append(k)
    u = {k: root if parent[k] is None else conn[parent[k]] for k in order}  # type: ignore[index]
    lay = Layout(order, parent, u, conn, d, names)
    _check_lumping(work, tree, lay, dgs)
    return lay


def _check_lumping(work: Any, tree: PpcTree, lay: Layout, dgs: Sequence[int]) -> None:
    """Every branch must carry exactly what the paper's model says it carries.

    A branch on customer ``k``'s segment carries the injections of ``k`` and of every
    customer below ``k`` in the customer tree; a branch on ``k``'s branch carries
    ``k``'s injection only. Otherwise (the DG paths branch at a bus that is no
    customer's connection point, or a branch passes another connection point) the
    lumped model would be wrong, so the layout is rejected.
    """
    below: dict[int, set[int]] = {k: {k} for k in lay.order}
    for k in reversed(lay.order):
        p = lay.parent[k]
        if p is not None:
            below[p] |= below[k]
    down: dict[int, set[int]] = {}
    for k, b in enumerate(lay.d):
        for v in tree.path(tree.root, b):
            down.setdefault(v, set()).add(k)
    for k in lay.order:
        for path, want, what in ((tree.path(lay.u[k], lay.conn[k]), below[k], "segment"),
                                 (tree.path(lay.conn[k], lay.d[k]), {k}, "branch")):
            for a, b in zip(path[:-1], path[1:], strict=True):
                got = down.get(b, set())
                if got != want:
                    extra = sorted(got - want) or sorted(want - got)
                    others = sorted(bus_name(work, dgs[j]) for j in got - want)
                    on_k = set(tree.path(tree.root, lay.conn[k]))
                    fork = [v for v in tree.path(tree.root, lay.d[extra[0]]) if v in on_k][-1]
                    raise BadInputError(
                        f"the line {lay.names.get(a, a)} - {lay.names.get(b, b)} on the {what}"
                        f" of the customer at {bus_name(work, dgs[k])} also carries the power "
                        f"of {', '.join(others) or 'no other customer'}: the DG paths branch "
                        f"at {lay.names.get(fork, fork)}, which is no customer's connection "
                        "point; the paper's lumped model needs one there: put a DG at that "
                        "bus, choose other DG buses, or give connection points at the "
                        "branching buses")


@dataclass
class PortLayout:
    """The customer tree found from the DG paths (no connection points given).

    Every branch of the DGs' supply paths belongs to one customer: a branch continues
    the territory of the customer above it while that customer's DG is still below;
    where the paths branch away from it, the branch starts the territory of the DG
    nearest the supply among those below, a child attached at the branching bus.
    Attributes: ``order`` (parents first), ``parent``, ``u`` (attachment bus in the
    parent's territory, or the root), ``ports`` (the buses of a customer's territory
    where its children attach; ``[u]`` for a customer without children), ``attach``
    (index of a customer's ``u`` among its parent's ports), ``territory`` (ppc buses)
    and ``entry`` (first bus of the territory, None when it is empty), ``d``, ``names``.
    """

    order: list[int]
    parent: dict[int, int | None]
    u: dict[int, int]
    ports: dict[int, list[int]]
    attach: dict[int, int]
    territory: dict[int, list[int]]
    entry: dict[int, int | None]
    d: list[int]
    names: dict[int, str]


def port_layout(work: Any, tree: PpcTree, dgs: Sequence[int]) -> PortLayout:
    """The customer tree of :class:`PortLayout` (any radial layout of the DGs)."""
    names, root, d = _dg_ppc_buses(work, tree, dgs)
    below: dict[int, set[int]] = {}
    depth: dict[int, int] = {}
    for k, b in enumerate(d):
        path = tree.path(root, b)
        depth[k] = len(path)
        for v in path[1:]:
            below.setdefault(v, set()).add(k)
    owner: dict[int, int] = {}
    parent: dict[int, int | None] = {}
    u: dict[int, int] = {}
    entry: dict[int, int | None] = {}
    for b in tree.order[1:]:
        if b not in below:
            continue
        p = tree.parent[b]
        if p != root and owner[p] in below[b]:
            owner[b] = owner[p]
            continue
        k = min(below[b], key=lambda j: (depth[j], j))
        owner[b] = k
        parent[k] = None if p == root else owner[p]
        u[k] = p
        entry[k] = b
    for k, b in enumerate(d):  # a DG on another customer's path: a bus of that customer
        if k not in u:
            parent[k], u[k], entry[k] = owner[b], b, None
    territory: dict[int, list[int]] = {k: [] for k in range(len(d))}
    for b in tree.order[1:]:  # laterals belong to the owner of the bus they hang from
        if b in owner:
            territory[owner[b]].append(b)
        else:
            p = tree.parent[b]
            if p in owner:
                owner[b] = owner[p]
                territory[owner[p]].append(b)
    ports: dict[int, list[int]] = {k: [] for k in range(len(d))}
    for k, par in parent.items():
        if par is not None and u[k] not in ports[par]:
            ports[par].append(u[k])
    for k in ports:
        ports[k] = sorted(ports[k], key=lambda v: (tree.depth(v), v)) or [u[k]]
    attach = {k: (0 if parent[k] is None else ports[parent[k]].index(u[k]))  # type: ignore[index]
              for k in parent}
    order = _parents_first(sorted(parent, key=lambda k: (tree.depth(u[k]), k)), parent)
    return PortLayout(order, parent, u, ports, attach, territory, entry, d, names)


def _parents_first(order: list[int], parent: dict[int, int | None]) -> list[int]:
    out: list[int] = []
    placed: set[int] = set()
    pending = list(order)
    while pending:
        rest = []
        for k in pending:
            p = parent[k]
            if p is None or p in placed:
                out.append(k)
                placed.add(k)
            else:
                rest.append(k)
        if len(rest) == len(pending):
            raise BadInputError("internal: the customer tree has a cycle")
        pending = rest
    return out
