"""Build the paper's inverter network from a radial pandapower net.

Units: pandapower gives three-phase powers in MW / Mvar and bus voltages in p.u. of the
line-to-line ``vn_kv``; the model is per phase (``P_phase = 1e6 * p_mw / 3`` W, phase
voltage ``1000 * vn_kv / sqrt(3)`` V per p.u., i.e. 230.94 V on a 0.4 kV bus).

Only lines are followed from the root (transformers are left out: the root bus is held
at the substation voltage). Loads on DG buses are the customers' loads; loads on other
feeder buses shift the operating point (a constant squared-voltage offset per
customer) but not the deviation dynamics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import networkx as nx
import numpy as np

from ..exceptions import BadInputError
from .lindistflow import Customer, FeederModel, build_feeder_model, sweep_voltages

__all__ = ["cigre_lv_five", "feeder_from_pandapower", "validate_against_runpp"]

CIGRE_CUSTOMERS = ("Bus R11", "Bus R15", "Bus R16", "Bus R17", "Bus R18")
CIGRE_CONNECTIONS = ("Bus R3", "Bus R4", "Bus R6", "Bus R9", "Bus R10")


def _bus_index(net: Any, key: str | int) -> int:
    if isinstance(key, int | np.integer):
        if int(key) not in net.bus.index:
            raise BadInputError(f"bus index {key} is not in the net")
        return int(key)
    hits = net.bus.index[net.bus.name == key].tolist()
    if not hits:
        raise BadInputError(f"no bus named {key!r} in the net")
    if len(hits) > 1:
        raise BadInputError(f"bus name {key!r} is not unique")
    return int(hits[0])


def _bus_name(net: Any, b: int) -> str:
    name = net.bus.name.get(b)
    if name is None or (isinstance(name, float) and math.isnan(name)) or name == "":
        return f"bus {b}"
    return str(name)


def _line_graph(net: Any) -> nx.Graph:
    g = nx.Graph()
    g.add_nodes_from(int(b) for b in net.bus.index)
    for _, ln in net.line.iterrows():
        if not bool(ln.get("in_service", True)):
            continue
        a, b = int(ln.from_bus), int(ln.to_bus)
        par = float(ln.get("parallel", 1) or 1)
        r = float(ln.r_ohm_per_km) * float(ln.length_km) / par
        x = float(ln.x_ohm_per_km) * float(ln.length_km) / par
        if g.has_edge(a, b):
            raise BadInputError(f"lines in parallel between {_bus_name(net, a)} and "
                                f"{_bus_name(net, b)}: the net is not radial")
        g.add_edge(a, b, r=r, x=x)
    return g


def _feeder_tree(net: Any, root: int) -> nx.Graph:
    g = _line_graph(net)
    comp = g.subgraph(nx.node_connected_component(g, root)).copy()
    if not nx.is_tree(comp):
        cyc = nx.find_cycle(comp)
        raise BadInputError(f"the feeder rooted at {_bus_name(net, root)} is not radial: lines "
                            f"form a loop through {_bus_name(net, cyc[0][0])}")
    return comp


def _path_z(tree: nx.Graph, path: Sequence[int]) -> tuple[float, float]:
    r = sum(tree.edges[a, b]["r"] for a, b in zip(path[:-1], path[1:], strict=True))
    x = sum(tree.edges[a, b]["x"] for a, b in zip(path[:-1], path[1:], strict=True))
    return float(r), float(x)


def _loads_per_phase(net: Any) -> dict[int, complex]:
    out: dict[int, complex] = {}
    for _, ld in net.load.iterrows():
        if not bool(ld.get("in_service", True)):
            continue
        sc = float(ld.get("scaling", 1.0))
        s = complex(float(ld.p_mw), float(ld.q_mvar)) * sc * 1e6 / 3.0
        out[int(ld.bus)] = out.get(int(ld.bus), 0) + s
    return out


def feeder_from_pandapower(
    net: Any,
    dg_buses: Sequence[str | int],
    *,
    root: str | int | None = None,
    connections: Sequence[str | int] | None = None,
    ids: Sequence[str] | None = None,
    tau_s: float | Sequence[float] = 1.0,
    rating_var: float | Sequence[float] | None = None,
    kappa_var_per_v2: float | Sequence[float] | None = None,
    v_ref_v: float | None = None,
    v_substation_v: float | None = None,
    deviation_at_rating: float = 0.05,
    name: str | None = None,
) -> FeederModel:
    """The paper's inverter network on a radial pandapower feeder.

    Parameters
    ----------
    net : pandapower net
    dg_buses : sequence of bus names or indices
        Customers with a DG inverter, in the order of the subsystems.
    root : bus name or index, optional
        Substation bus (default: the bus of the first ext_grid).
    connections : sequence of bus names or indices, optional
        Connection point of each customer on the feeder (default: the deepest bus on
        the customer's path from the root that another customer's path shares, or the
        customer bus itself when it lies on another customer's path).
    ids : sequence of str, optional
        Subsystem ids (default ``dg1, dg2, ...``).
    tau_s : float or sequence
        Inverter time constants (default 1 s).
    rating_var : float or sequence, optional
        DG reactive ratings per phase [var] (default: the customer's load apparent power
        per phase).
    kappa_var_per_v2 : float or sequence, optional
        Droop gains (default ``rating / (2 v_ref * deviation_at_rating * v_ref)``: rated
        output at a ``deviation_at_rating`` voltage deviation).
    v_ref_v, v_substation_v : float, optional
        Voltage reference and substation voltage (phase, V); default the root bus's
        nominal phase voltage ``1000 vn_kv / sqrt(3)``.
    deviation_at_rating : float
        See ``kappa_var_per_v2``.
    name : str, optional

    Returns
    -------
    FeederModel

    Raises
    ------
    BadInputError
        Unknown buses, a net that is not radial, a DG bus that is not on the feeder,
        a connection point that is not on the customer's path, or a layout the paper's
        lumped model cannot represent: every line must belong to one customer's
        segment (carrying that customer and those below it) or branch (carrying that
        customer only), so the DG paths may branch only at connection points.

    Notes
    -----
    The subsystems are ordered from the substation outwards (parents before
    children), which can differ from the order of ``dg_buses``; ``ids`` are assigned in
    the order of ``dg_buses`` and ``model.meta["dg_bus_index"]`` maps ids to buses.
    """
    if not dg_buses:
        raise BadInputError("at least one DG bus is needed")
    if root is None:
        if len(net.ext_grid) == 0:
            raise BadInputError("the net has no ext_grid: give root=")
        r = int(net.ext_grid.bus.iloc[0])
    else:
        r = _bus_index(net, root)
    tree = _feeder_tree(net, r)
    v_nom = float(net.bus.vn_kv[r]) * 1000 / math.sqrt(3)
    v_ref_v = v_nom if v_ref_v is None else float(v_ref_v)
    v_substation_v = v_nom if v_substation_v is None else float(v_substation_v)
    dgs = [_bus_index(net, b) for b in dg_buses]
    if len(set(dgs)) != len(dgs):
        raise BadInputError("a DG bus is given twice")
    for b in dgs:
        if b not in tree:
            raise BadInputError(f"DG bus {_bus_name(net, b)} is not on the feeder rooted at "
                                f"{_bus_name(net, r)} (no line path)")
        if b == r:
            raise BadInputError(f"DG bus {_bus_name(net, b)} is the substation bus")
    paths = {b: nx.shortest_path(tree, r, b) for b in dgs}
    if connections is not None:
        if len(connections) != len(dgs):
            raise BadInputError(f"connections: expected {len(dgs)} buses, got {len(connections)}")
        conn = [_bus_index(net, c) for c in connections]
        for b, c in zip(dgs, conn, strict=True):
            if c not in paths[b]:
                raise BadInputError(f"connection point {_bus_name(net, c)} is not on the path "
                                    f"from {_bus_name(net, r)} to {_bus_name(net, b)}")
    else:
        conn = []
        for b in dgs:
            others = [set(paths[o]) for o in dgs if o != b]
            shared = [v for v in paths[b] if any(v in s for s in others)]
            conn.append(shared[-1] if shared else paths[b][1])
    n = len(dgs)
    names = list(ids) if ids is not None else [f"dg{k + 1}" for k in range(n)]
    if len(names) != n or len(set(names)) != n:
        raise BadInputError("ids must be unique, one per DG bus")
    depth = {c: len(nx.shortest_path(tree, r, c)) for c in conn}
    order = sorted(range(n), key=lambda k: (depth[conn[k]], k))
    loads = _loads_per_phase(net)
    vec = _per_customer(tau_s, n, "tau_s")
    s_load = [abs(loads.get(b, 0)) for b in dgs]
    rating = _per_customer(rating_var, n, "rating_var") if rating_var is not None else s_load
    if kappa_var_per_v2 is not None:
        kap = _per_customer(kappa_var_per_v2, n, "kappa_var_per_v2")
    else:
        dv2 = 2 * v_ref_v * (deviation_at_rating * v_ref_v)
        kap = [rt / dv2 for rt in rating]
    customers: list[Customer] = []
    placed: list[int] = []
    parents: dict[int, int | None] = {}
    lines_of: dict[int, tuple[list[int], list[int]]] = {}
    for k in order:
        cpath = nx.shortest_path(tree, r, conn[k])
        parent = None
        best = -1
        for j in placed:
            if conn[j] in cpath and depth[conn[j]] > best:
                parent, best = j, depth[conn[j]]
        start = r if parent is None else conn[parent]
        seg = nx.shortest_path(tree, start, conn[k])
        br = nx.shortest_path(tree, conn[k], dgs[k])
        rs, xs = _path_z(tree, seg)
        rb, xb = _path_z(tree, br)
        ld = loads.get(dgs[k], 0)
        if kap[k] <= 0:
            raise BadInputError(f"customer at {_bus_name(net, dgs[k])}: droop gain must be > 0 "
                                "(a DG without load gets no default rating: give rating_var)")
        customers.append(Customer(names[k], _bus_name(net, dgs[k]), _bus_name(net, conn[k]),
                                  None if parent is None else names[parent], rs, xs, rb, xb,
                                  -ld.real, ld.imag, float(vec[k]), float(kap[k]),
                                  float(rating[k]), float(v_ref_v)))
        placed.append(k)
        parents[k] = parent
        lines_of[k] = (seg, br)
    _check_lumping(net, tree, r, dgs, parents, lines_of)
    # loads that are not customers: a constant offset of each customer's v^2
    other: dict[Any, complex] = {b: -s for b, s in loads.items()
                                 if b in tree and b not in dgs and b != r}
    bg: list[float] = [0.0] * n
    if other:
        lines = [(a, b, d["r"], d["x"]) for a, b, d in tree.edges(data=True)]
        v = sweep_voltages(list(tree.nodes), lines, r, v_substation_v, other)
        bg = [float(v[dgs[k]] ** 2 - v_substation_v**2) for k in order]
    notes = [
        f"root {_bus_name(net, r)} held at {v_substation_v:g} V (transformers left out)",
        "per-phase quantities: P = 1e6 p_mw / 3, Q = 1e6 q_mvar / 3",
        "LinDistFlow (losses neglected); deviation model around the nominal operating point",
        f"DG reactive rating = {'given' if rating_var is not None else 'load apparent power'}"
        f" per phase; kappa = rating / (2 * {v_ref_v:g} V * {deviation_at_rating * v_ref_v:g} "
        "V) unless given; DG active power 0",
    ]
    model = build_feeder_model(customers, v_substation_v=v_substation_v,
                               name=name or "pandapower feeder", notes=notes, background_v2=bg)
    model.meta.update({"root": _bus_name(net, r), "root_index": r,
                       "dg_buses": [c.bus for c in customers],
                       "dg_bus_index": {names[k]: dgs[k] for k in range(n)},
                       "background_loads": {_bus_name(net, b): [-s.real, -s.imag]
                                            for b, s in other.items()}})
    return model


def _check_lumping(net: Any, tree: nx.Graph, root: int, dgs: Sequence[int],
                   parents: dict[int, int | None],
                   lines_of: dict[int, tuple[list[int], list[int]]]) -> None:
    """Every line must carry exactly what the paper's model says it carries.

    A line on customer ``k``'s segment carries the injections of ``k`` and of every
    customer below ``k`` in the customer tree; a line on ``k``'s branch carries ``k``'s
    injection only. Otherwise (the DG paths branch at a bus that is no customer's
    connection point, or a branch passes another connection point) the lumped model
    would be wrong, so the layout is rejected.
    """
    below: dict[int, set[int]] = {k: {k} for k in parents}
    for k in reversed(list(parents)):  # children were placed after their parents
        p = parents[k]
        if p is not None:
            below[p] |= below[k]
    # DGs downstream of every bus
    down: dict[int, set[int]] = {}
    bfs_parent = dict(nx.bfs_predecessors(tree, root))
    for k, b in enumerate(dgs):
        v = b
        while True:
            down.setdefault(v, set()).add(k)
            if v == root:
                break
            v = bfs_parent[v]
    for k, (seg, br) in lines_of.items():
        for path, want, what in ((seg, below[k], "segment"), (br, {k}, "branch")):
            for u, v in zip(path[:-1], path[1:], strict=True):
                child = v if bfs_parent.get(v) == u else u
                got = down.get(child, set())
                if got != want:
                    others = sorted(_bus_name(net, dgs[j]) for j in got - want)
                    raise BadInputError(
                        f"the line {_bus_name(net, u)} - {_bus_name(net, v)} on the {what} "
                        f"of the customer at {_bus_name(net, dgs[k])} also carries the power "
                        f"of {', '.join(others) or 'no other customer'}: the DG paths branch "
                        "at a bus that is no customer's connection point; put a DG there or "
                        "give connection points at the branching buses")


def _per_customer(value: float | Sequence[float] | None, n: int, name: str) -> list[float]:
    if value is None:
        raise BadInputError(f"{name} is required")
    if isinstance(value, int | float):
        return [float(value)] * n
    vals = [float(v) for v in value]
    if len(vals) != n:
        raise BadInputError(f"{name}: expected {n} values, got {len(vals)}")
    return vals


def cigre_lv_five(*, tau_s: float | Sequence[float] = 1.0) -> FeederModel:
    """The paper's example: the CIGRE LV residential feeder with five customers.

    Customers R11, R15, R16, R17, R18 (subsystems ``dg1`` ... ``dg5``) joined to the
    feeder at R3, R4, R6, R9, R10; substation voltage 230 V at R1 (the MV/LV
    transformer is left out). The paper gives no inverter parameters; the defaults
    are ``tau_k = 1 s``, a DG reactive rating per phase equal to the customer's load
    apparent power per phase, ``kappa_k = rating / (2 * 230 V * 11.5 V)`` (rated output
    at a 5 % voltage deviation) and DG active power 0. Line data: pandapower's
    ``create_cigre_network_lv()`` (Strunz et al., CIGRE TF C6.04.02).

    Parameters
    ----------
    tau_s : float or sequence of float
        Inverter time constants.

    Returns
    -------
    FeederModel

    Examples
    --------
    >>> m = cigre_lv_five()  # doctest: +SKIP
    >>> m.network.N  # doctest: +SKIP
    5
    """
    import pandapower.networks as pn

    net = pn.create_cigre_network_lv()
    model = feeder_from_pandapower(net, list(CIGRE_CUSTOMERS), root="Bus R1",
                                   connections=list(CIGRE_CONNECTIONS),
                                   ids=[f"dg{k}" for k in range(1, 6)], tau_s=tau_s,
                                   v_ref_v=230.0, v_substation_v=230.0,
                                   name="CIGRE LV residential feeder, five customers")
    model.meta["source"] = "pandapower.networks.create_cigre_network_lv()"
    return model


def validate_against_runpp(model: FeederModel, net: Any, *,
                           q_g: Sequence[float] | None = None) -> dict[str, Any]:
    """Compare the model's LinDistFlow customer voltages with ``pandapower.runpp``.

    The feeder (the line-connected component of the model's root) is copied into a new
    net with an ext_grid at the root at the substation voltage, the loads on it, and
    the DGs as static generators injecting ``q_g`` (default: the nominal steady state).

    Returns
    -------
    dict
        ``max_abs_diff_v``, ``per_customer`` ``{id: (lindistflow V, runpp V)}``.
    """
    import pandapower as pp
    from pandapower.toolbox import select_subnet

    root = int(model.meta["root_index"])
    tree = _feeder_tree(net, root)
    buses = sorted(tree.nodes)
    sub = select_subnet(net, buses, include_switch_buses=False, include_results=False,
                           keep_everything_else=False)
    for tbl in ("ext_grid", "sgen", "trafo", "gen", "storage", "shunt"):
        if tbl in sub and len(sub[tbl]):
            sub[tbl] = sub[tbl].iloc[0:0]
    vbase = float(net.bus.vn_kv[root]) * 1000 / math.sqrt(3)
    pp.create_ext_grid(sub, root, vm_pu=model.v_substation_v / vbase)
    qg = model.q_g_nominal if q_g is None else np.asarray(q_g, dtype=float)
    for c, q in zip(model.customers, qg, strict=True):
        pp.create_sgen(sub, int(model.meta["dg_bus_index"][c.id]), p_mw=0.0,
                       q_mvar=3 * q / 1e6)
    pp.runpp(sub, calculate_voltage_angles=False, numba=False)
    ours = model.squared_voltages(qg) + model.meta.get("background_v2", 0.0)
    out = {}
    worst = 0.0
    for c, v2 in zip(model.customers, ours, strict=True):
        b = int(model.meta["dg_bus_index"][c.id])
        v_pp = float(sub.res_bus.vm_pu[b]) * vbase
        v_ld = math.sqrt(v2)
        out[c.id] = (v_ld, v_pp)
        worst = max(worst, abs(v_ld - v_pp))
    return {"max_abs_diff_v": worst, "per_customer": out}

