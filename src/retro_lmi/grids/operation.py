"""A pandapower net as it is operated: switches, supply, the elements the model can use.

pandapower's topology utilities build the graph (``pandapower.topology.create_nxgraph``
with ``respect_switches=True``: open line and transformer switches cut their branch,
closed bus-bus switches join their buses), so the network seen here is the one
pandapower's power flow solves. The numbers of the model come from pandapower's own
bus-branch model (its ``ppc``), which holds the transformers' impedances and ratios as
pandapower computes them from ``vk_percent``, ``vkr_percent``, ``sn_mva`` and the tap
position; see :func:`ppc_tree`.

Every refusal names the element and the way out.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np

from ..exceptions import BadInputError
from ..numerics import MAX_INPUT_MAGNITUDE, input_magnitude_problem

__all__ = ["OperatedNet", "PpcTree", "above_root", "bus_label", "element_label",
           "operated_net", "ppc_tree", "run_power_flow", "transformer_lv_impedance"]

# elements pandapower can hold that the feeder models cannot represent
UNSUPPORTED = {
    "dcline": "a DC line", "tcsc": "a series FACTS device (TCSC)", "svc": "an SVC",
    "ssc": "an SSC (STATCOM)", "vsc": "a voltage source converter", "line_dc": "a DC line",
    "xward": "an extended ward (voltage-controlled)",
}

_PHASES = tuple(f"{x}_{ph}_{unit}" for x, unit in (("p", "mw"), ("q", "mvar")) for ph in "abc")
#: The electrical parameters of each element table that the models and the power flow
#: read; those present are checked on the in-service elements (:func:`_check_numbers`).
PARAMETERS = {
    "bus": ("vn_kv",),
    "line": ("length_km", "r_ohm_per_km", "x_ohm_per_km", "c_nf_per_km", "g_us_per_km",
             "parallel"),
    "trafo": ("sn_mva", "vn_hv_kv", "vn_lv_kv", "vk_percent", "vkr_percent", "pfe_kw",
              "i0_percent", "shift_degree", "parallel"),
    "trafo3w": tuple(f"{x}_{w}_{unit}" for x, unit in (("sn", "mva"), ("vn", "kv"),
                                                       ("vk", "percent"), ("vkr", "percent"))
                     for w in ("hv", "mv", "lv")) + ("pfe_kw", "i0_percent"),
    "load": ("p_mw", "q_mvar", "scaling"),
    "sgen": ("p_mw", "q_mvar", "scaling"),
    "gen": ("p_mw", "vm_pu", "scaling"),
    "ext_grid": ("vm_pu", "va_degree"),
    "shunt": ("p_mw", "q_mvar", "vn_kv", "step"),
    "ward": ("ps_mw", "qs_mvar", "pz_mw", "qz_mvar"),
    "impedance": ("rft_pu", "xft_pu", "rtf_pu", "xtf_pu", "sn_mva"),
    "asymmetric_load": (*_PHASES, "scaling"),
    "asymmetric_sgen": (*_PHASES, "scaling"),
}


def _as_float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _check_numbers(net: Any) -> None:
    """Every :data:`PARAMETERS` entry of an in-service element is a finite number of
    magnitude at most :data:`~retro_lmi.numerics.MAX_INPUT_MAGNITUDE` (else
    BadInputError naming the element, the column and the value)."""
    for table, columns in PARAMETERS.items():
        if table not in net or not len(net[table]):
            continue
        live = _in_service(net[table])
        for col in (c for c in columns if c in live.columns):
            values = np.array([_as_float(v) for v in live[col]], dtype=float)
            bad = np.flatnonzero(~(np.abs(values) <= MAX_INPUT_MAGNITUDE))
            if bad.size:
                k = int(bad[0])
                raw = live[col].iloc[k]
                number = isinstance(raw, int | float | np.number) and not isinstance(raw, bool)
                shown, problem = ((f"{values[k]:g}", input_magnitude_problem(values[k]))
                                  if number else (repr(raw), "is not a number"))
                raise BadInputError(f"{element_label(net, table, int(live.index[k]))}: {col} "
                                    f"= {shown} {problem}; correct it (net.{table}) or set "
                                    "the element out of service")


def _name(frame: Any, idx: int) -> str | None:
    if "name" not in frame.columns:
        return None
    name = frame.name.get(idx)
    if name is None or (isinstance(name, float) and math.isnan(name)) or str(name) == "":
        return None
    return str(name)


def bus_label(net: Any, b: int) -> str:
    """``"bus 3 'Bus R3'"`` (index and name) for messages."""
    name = _name(net.bus, int(b))
    return f"bus {int(b)}" + (f" {name!r}" if name else "")


def bus_index(net: Any, key: str | int) -> int:
    """The index of a bus given by name or index (BadInputError if unknown or ambiguous)."""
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


def bus_name(net: Any, b: int) -> str:
    """The bus's name, or ``"bus <index>"`` when it has none."""
    return _name(net.bus, int(b)) or f"bus {int(b)}"


def element_label(net: Any, etype: str, idx: int) -> str:
    """``"line 12 'L12' (bus 3 - bus 4)"`` for messages."""
    frame = net[etype]
    name = _name(frame, int(idx))
    text = f"{etype} {int(idx)}" + (f" {name!r}" if name else "")
    row = frame.loc[int(idx)]
    ends = [c for c in ("from_bus", "to_bus", "hv_bus", "mv_bus", "lv_bus", "bus", "element")
            if c in frame.columns]
    if etype == "switch":
        ends = ["bus"] + (["element"] if row.et == "b" else [])
    buses = [bus_name(net, int(row[c])) for c in ends]
    return text + (f" ({' - '.join(buses)})" if buses else "")


def transformer_lv_impedance(net: Any, index: int) -> dict[str, float]:
    """A two-winding transformer's series impedance referred to its LV side, closed form.

    ``|Z| = vk/100 * vn_lv^2 / sn``, ``R = vkr/100 * vn_lv^2 / sn``,
    ``X = sqrt(|Z|^2 - R^2)`` [ohm, per phase, wye equivalent], divided by ``parallel``;
    the no-load ratio ``n = vn_hv (1 + dt_hv) / (vn_lv (1 + dt_lv))`` with
    ``dt = (tap_pos - tap_neutral) * tap_step_percent / 100`` on the tap side (as in
    pandapower: only with a ``tap_changer_type``; a tap on the LV side refers the
    impedance to the tapped LV voltage, ``R, X`` times ``(1 + dt)^2``). This is
    pandapower's model of the transformer's series branch (its magnetising branch, from
    ``pfe_kw`` and ``i0_percent``, is a shunt and is not part of this impedance; tap
    dependency tables are not applied here).

    Parameters
    ----------
    net : pandapower net
    index : int
        Index in ``net.trafo``.

    Returns
    -------
    dict
        ``r_ohm``, ``x_ohm`` (referred to the LV side), ``ratio`` (HV/LV no-load
        voltage ratio at the tap position), ``vn_lv_kv``.

    Examples
    --------
    >>> import pandapower as pp  # doctest: +SKIP
    >>> net = pp.create_empty_network()  # doctest: +SKIP
    >>> hv, lv = pp.create_bus(net, 20.0), pp.create_bus(net, 0.4)  # doctest: +SKIP
    >>> t = pp.create_transformer_from_parameters(net, hv, lv, 0.4, 20.0, 0.4, 1.2, 4.0,
    ...                                           0.0, 0.0)  # doctest: +SKIP
    >>> round(transformer_lv_impedance(net, t)["x_ohm"], 5)  # doctest: +SKIP
    0.01527
    """
    if int(index) not in net.trafo.index:
        raise BadInputError(f"transformer {index} is not in the net")
    t = net.trafo.loc[int(index)]
    sn, vlv, vhv = float(t.sn_mva), float(t.vn_lv_kv), float(t.vn_hv_kv)
    par = float(t.get("parallel", 1) or 1)
    zb = vlv**2 / sn
    z = float(t.vk_percent) / 100 * zb
    r = float(t.vkr_percent) / 100 * zb
    if not (sn > 0 and z > 0 and 0 <= r <= z):
        raise BadInputError(f"{element_label(net, 'trafo', int(index))}: vk_percent, "
                            "vkr_percent and sn_mva must satisfy 0 <= vkr <= vk, sn > 0")
    x = math.sqrt(max(z * z - r * r, 0.0))
    step = float(t.get("tap_step_percent", float("nan")))
    pos = float(t.get("tap_pos", float("nan")))
    neutral = float(t.get("tap_neutral", float("nan")))
    dt = 0.0
    kind = t.get("tap_changer_type", "Ratio")  # pandapower >= 3: no type, no tap changer
    has_tap = kind is not None and not (isinstance(kind, float) and math.isnan(kind)) \
        and str(kind) != ""
    if has_tap and all(math.isfinite(v) for v in (step, pos, neutral)):
        dt = (pos - neutral) * step / 100
    side = t.get("tap_side")
    hv = vhv * (1 + dt) if side == "hv" else vhv
    lv = vlv * (1 + dt) if side == "lv" else vlv
    if side == "lv":  # pandapower refers the impedance to the tapped LV voltage
        r, x = r * (1 + dt) ** 2, x * (1 + dt) ** 2
    return {"r_ohm": r / par, "x_ohm": x / par, "ratio": hv / lv, "vn_lv_kv": vlv}


def _in_service(frame: Any) -> Any:
    return frame[frame.in_service.astype(bool)] if "in_service" in frame.columns else frame


def _nonzero_power(frame: Any) -> Any:
    cols = [c for c in frame.columns if c.startswith(("p_", "q_")) and c.endswith(("_mw",
                                                                                   "_mvar"))]
    if not cols:
        return frame
    return frame[(frame[cols].abs().to_numpy() > 0).any(axis=1)]


@dataclass
class OperatedNet:
    """A working copy of the user's net, ready for the feeder models.

    Attributes
    ----------
    net : pandapower net
        The working copy (the user's net is never changed).
    graph : networkx.Graph
        Buses (after fusing closed bus-bus switches: one node per group, its smallest
        bus index) and branches as operated; edge attribute ``elements``.
    fused : dict
        Bus index -> representative bus index.
    notes : list of str
    """

    net: Any
    graph: nx.Graph
    fused: dict[int, int]
    notes: list[str] = field(default_factory=list)

    def node(self, b: int) -> int:
        """The graph node of bus ``b``."""
        return self.fused.get(int(b), int(b))


def operated_net(net: Any, *, asymmetric: str = "refuse") -> OperatedNet:
    """Copy the net, check what the models can represent, build the operated graph.

    Parameters
    ----------
    net : pandapower net
    asymmetric : {"refuse", "average"}
        In-service asymmetric loads and generators: refuse (default), or replace each
        by a balanced element carrying the sum of its three phases (noted).

    Returns
    -------
    OperatedNet

    Raises
    ------
    BadInputError
        An element the models cannot represent, a parameter that is not a finite number
        of sane magnitude (:data:`PARAMETERS`), asymmetric elements under ``"refuse"``, a
        network meshed in operation.
    """
    import pandapower as pp
    import pandapower.topology as top

    if asymmetric not in ("refuse", "average"):
        raise BadInputError(f"asymmetric must be 'refuse' or 'average', not {asymmetric!r}")
    work = copy.deepcopy(net)
    notes: list[str] = []
    for table, what in UNSUPPORTED.items():
        if table in work and len(work[table]):
            live = _in_service(work[table])
            if len(live):
                idx = int(live.index[0])
                raise BadInputError(
                    f"{element_label(work, table, idx)} is {what}, which the feeder models "
                    f"cannot represent; set it out of service (net.{table}.in_service) or "
                    "remove it")
    _check_numbers(work)
    for table, kind in (("asymmetric_load", "load"), ("asymmetric_sgen", "sgen")):
        if table not in work or not len(work[table]):
            continue
        live = _nonzero_power(_in_service(work[table]))
        if not len(live):
            continue
        if asymmetric == "refuse":
            idx = int(live.index[0])
            raise BadInputError(
                f"{element_label(work, table, idx)} is unbalanced ({len(live)} such "
                f"element{'s' if len(live) > 1 else ''}); the model is balanced per phase: "
                "pass asymmetric='average' to replace each by a "
                f"balanced {kind} with the sum of its phases, or convert them yourself")
        for idx, row in live.iterrows():
            p = sum(float(row.get(f"p_{ph}_mw", 0.0)) for ph in "abc")
            q = sum(float(row.get(f"q_{ph}_mvar", 0.0)) for ph in "abc")
            sc = float(row.get("scaling", 1.0))
            getattr(pp, f"create_{kind}")(work, int(row.bus), p_mw=p * sc, q_mvar=q * sc,
                                          name=f"balanced {table} {idx}")
        work[table] = work[table].iloc[0:0]
        notes.append(f"{len(live)} {table} element(s) replaced by balanced {kind}s carrying "
                     "the sum of their three phases (asymmetric='average')")
    mg = top.create_nxgraph(work, respect_switches=True, include_out_of_service=False)
    fused = _fuse_switches(mg, work)
    graph = nx.Graph()
    graph.add_nodes_from({fused.get(int(b), int(b)) for b in mg.nodes})
    star: dict[int, list[int]] = {}
    for a, b, key in mg.edges(keys=True):
        etype, idx = str(key[0]), int(key[1])
        if etype == "switch" and _fusing_switch(work, idx):
            continue
        if etype == "trafo3w":
            star.setdefault(idx, [])
            star[idx] += [int(a), int(b)]
            continue
        u, v = fused.get(int(a), int(a)), fused.get(int(b), int(b))
        _add_branch(work, graph, u, v, (etype, idx))
    for idx, ends in star.items():  # a three-winding transformer is a star, not a loop
        centre = -1 - idx
        graph.add_node(centre)
        for b in sorted(set(ends)):
            _add_branch(work, graph, centre, fused.get(b, b), ("trafo3w", idx))
    return OperatedNet(work, graph, fused, notes)


def _fusing_switch(net: Any, idx: int) -> bool:
    sw = net.switch.loc[idx]
    z = float(sw.get("z_ohm", 0.0) or 0.0)
    return bool(sw.et == "b") and z == 0.0


def _fuse_switches(mg: Any, net: Any) -> dict[int, int]:
    g = nx.Graph()
    for a, b, key in mg.edges(keys=True):
        if key[0] == "switch" and _fusing_switch(net, int(key[1])):
            g.add_edge(int(a), int(b))
    out: dict[int, int] = {}
    for comp in nx.connected_components(g):
        rep = min(comp)
        out.update({b: rep for b in comp})
    return out


def _add_branch(net: Any, g: nx.Graph, u: int, v: int, elem: tuple[str, int]) -> None:
    if u == v:
        return  # a branch inside a fused bus group carries nothing the model sees
    if g.has_edge(u, v):
        other = g.edges[u, v]["elements"][0]
        raise BadInputError(
            f"{element_label(net, *elem)} and {element_label(net, *other)} are in parallel "
            "with their switches as saved: the net is not radial in operation; open a switch "
            "on one of them (net.switch) or set one out of service")
    g.add_edge(u, v, elements=[elem])


def supply_component(op: OperatedNet, dg_buses: Sequence[int], root: int | None
                     ) -> tuple[int, set[int]]:
    """The root bus and the set of graph nodes it supplies; checks paths and radiality.

    Without ``root`` the supply is the ``ext_grid`` of the DG buses' component and the
    whole component is returned. With ``root`` the nodes are the feeder below it: the
    root and what stays joined to it, away from every supply, once the root is taken
    out of the graph (:func:`above_root` is the rest of its component, meshed or not).
    Only the returned nodes must form a tree.

    Raises
    ------
    BadInputError
        No supply, a DG bus with no path to it (naming what cuts the path), DG buses
        supplied by different ext_grids, two supplies in one component, a DG bus whose
        path to the supply avoids the given root, or a loop in the feeder.
    """
    net = op.net
    grids = _in_service(net.ext_grid) if len(net.ext_grid) else net.ext_grid
    if root is None:
        if not len(grids):
            raise BadInputError("the net has no in-service ext_grid: give the substation bus "
                                "(root=)")
        supplies = {op.node(int(b)): int(b) for b in grids.bus}
        by_comp: dict[int, list[int]] = {}
        for b in dg_buses:
            comp = nx.node_connected_component(op.graph, op.node(b))
            hit = sorted(s for s in supplies if s in comp)
            if not hit:
                raise BadInputError(_no_path_message(op, b, sorted(supplies.values())))
            if len(hit) > 1:
                raise BadInputError(
                    f"{bus_label(net, b)} is supplied by {len(hit)} ext_grids "
                    f"({', '.join(bus_label(net, supplies[h]) for h in hit)}) with the "
                    "switches as saved; the models need one supply: open a switch between "
                    "them or give root=")
            by_comp.setdefault(hit[0], []).append(b)
        if len(by_comp) > 1:
            a, b = (v[0] for v in list(by_comp.values())[:2])
            raise BadInputError(
                f"the DG buses are supplied by different ext_grids ({bus_label(net, a)} and "
                f"{bus_label(net, b)}): build one model per substation")
        r = supplies[next(iter(by_comp))]
        nodes = set(nx.node_connected_component(op.graph, op.node(r)))
    else:
        r = int(root)
        nodes = _below_root(op, r, grids)
        for b in dg_buses:
            if op.node(b) not in nodes:
                if nx.has_path(op.graph, op.node(b), op.node(r)):
                    raise BadInputError(
                        f"DG {bus_label(net, b)} is not on the feeder rooted at "
                        f"{bus_label(net, r)}: it is joined to the supply (ext_grid) by a "
                        "path that avoids the root; give a root upstream of it, or no root "
                        "to model the whole path from the supply")
                raise BadInputError(_no_path_message(op, b, [r]))
    sub = op.graph.subgraph(nodes)
    if not nx.is_tree(sub):
        cyc = nx.find_cycle(sub)
        elems = [sub.edges[a, b]["elements"][0] for a, b in cyc]
        listed = ", ".join(element_label(net, *e) for e in elems[:4])
        more = f" and {len(elems) - 4} more" if len(elems) > 4 else ""
        where = ("the net is not radial in operation" if root is None else
                 f"the feeder below the root {bus_label(net, r)} is not radial in operation")
        raise BadInputError(
            f"{where}: {listed}{more} form a loop with the switches as saved; open a switch "
            "on the loop (net.switch) or set a line out of service")
    return r, nodes


def _below_root(op: OperatedNet, r: int, grids: Any) -> set[int]:
    """Graph nodes of the feeder below the root: the root and every node that stays
    joined to it, but to no supply, once the root is taken out (the root's whole
    component when it holds no other supply). Whatever is above the root, a meshed
    transmission ring included, is not part of it."""
    g = op.graph
    top = op.node(r)
    if top not in g:
        return {top}
    comp = nx.node_connected_component(g, top)
    supplies = {op.node(int(b)) for b in grids.bus} if len(grids) else set()
    if not (supplies & comp) - {top}:
        return set(comp)
    rest = g.subgraph(comp - {top})
    below = {top}
    for part in nx.connected_components(rest):
        if not part & supplies:
            below |= part
    return below


def above_root(op: OperatedNet, r: int, below: set[int]) -> dict[str, list[int]]:
    """Take out of service what is above the root in the working net.

    Every bus of the root's component whose graph node is not in ``below`` (see
    :func:`supply_component`), and every element at such a bus (branches with one end
    there included, e.g. the transformer feeding the root), is set out of service in
    ``op.net``; the graph is not changed.

    Parameters
    ----------
    op : OperatedNet
        Its working net is changed.
    r : int
        The root bus.
    below : set of int
        Graph nodes of the feeder below the root, the root included.

    Returns
    -------
    dict
        Element table -> indices set out of service (tables with none are left out).
    """
    net = op.net
    comp = nx.node_connected_component(op.graph, op.node(r)) if op.node(r) in op.graph \
        else {op.node(r)}
    up_nodes = set(comp) - set(below)
    buses = {int(b) for b in net.bus.index if op.node(int(b)) in up_nodes}
    stars = {-1 - c for c in up_nodes if c < 0}  # three-winding transformers' centres
    out: dict[str, list[int]] = {}
    if not buses and not stars:
        return out
    for table in net:
        if table.startswith(("res_", "_")) or table == "bus":
            continue
        frame = net[table]
        if not hasattr(frame, "columns") or "in_service" not in frame.columns \
                or not len(frame):
            continue
        ends = [c for c in _BUS_COLUMNS if c in frame.columns]
        if not ends:  # switches have no in_service: their line or bus is what goes
            continue
        hit = np.zeros(len(frame), dtype=bool)
        for c in ends:
            hit |= frame[c].isin(buses).to_numpy()
        if table == "trafo3w":
            hit |= frame.index.isin(sorted(stars))
        hit &= frame.in_service.astype(bool).to_numpy()
        if hit.any():
            out[table] = [int(i) for i in frame.index[hit]]
            net[table].loc[frame.index[hit], "in_service"] = False
    live = [b for b in sorted(buses) if bool(net.bus.in_service.get(b, True))]
    net.bus.loc[live, "in_service"] = False
    if live:
        out = {"bus": live, **out}
    return out


#: Columns naming the bus (or buses) an element is connected to.
_BUS_COLUMNS = ("bus", "from_bus", "to_bus", "hv_bus", "mv_bus", "lv_bus")


def _no_path_message(op: OperatedNet, b: int, supplies: Sequence[int]) -> str:
    """Name what separates bus ``b`` from the supply: the fewest open switches and
    out-of-service elements whose closing would reconnect it."""
    import pandapower.topology as top

    net = op.net
    full = top.create_nxgraph(net, respect_switches=False, include_out_of_service=True)
    live = top.create_nxgraph(net, respect_switches=True, include_out_of_service=False)
    g = nx.Graph()
    for u, v, key in full.edges(keys=True):
        etype, idx = str(key[0]), int(key[1])
        if live.has_edge(u, v, key):
            cut: str | None = None
        elif "in_service" in net[etype].columns and not bool(
                net[etype].in_service.get(idx, True)):
            cut = f"out-of-service {element_label(net, etype, idx)}"
        else:
            opened: list[int] = []
            if etype in ("line", "trafo") and len(net.switch):
                sw = net.switch[(net.switch.et == etype[0]) & (net.switch.element == idx)
                                & ~net.switch.closed.astype(bool)]
                opened = [int(i) for i in sw.index]
            elif etype == "switch":
                opened = [idx]
            cut = (f"open {element_label(net, 'switch', opened[0])}" if opened
                   else f"{element_label(net, etype, idx)}")
        w = 1.0 if cut else 1e-6
        if not g.has_edge(u, v) or g.edges[u, v]["weight"] > w:
            g.add_edge(u, v, weight=w, cut=cut)
    best: list[str] | None = None
    for s_bus in supplies:
        try:
            path = nx.shortest_path(g, int(b), int(s_bus), weight="weight")
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            continue
        cuts = [g.edges[a, c]["cut"] for a, c in zip(path[:-1], path[1:], strict=True)
                if g.edges[a, c]["cut"]]
        if best is None or len(cuts) < len(best):
            best = cuts
    why = f" (switching in {', '.join(dict.fromkeys(best))} would reconnect it)" if best else ""
    return (f"DG {bus_label(net, b)} is not on the feeder supplied from "
            f"{bus_label(net, supplies[0])}: no path with the switches as saved{why}; close a "
            "switch or choose another DG bus")


@dataclass
class PpcTree:
    """pandapower's bus-branch model (``ppc``) of the supplied feeder as a rooted tree.

    Attributes
    ----------
    ppc : dict
        pandapower's ``net._ppc`` after a power flow.
    root : int
        ppc bus of the root.
    parent : dict
        ppc bus -> upstream ppc bus (the root has none).
    branch_of : dict
        ppc bus -> ppc branch row joining it to its parent.
    order : list of int
        ppc buses from the root outwards (breadth first).
    lookup : ndarray
        pandapower bus index -> ppc bus.
    """

    ppc: dict[str, Any]
    root: int
    parent: dict[int, int]
    branch_of: dict[int, int]
    order: list[int]
    lookup: Any
    children: dict[int, list[int]] = field(default_factory=dict)

    def ppc_bus(self, b: int) -> int:
        """The ppc bus of pandapower bus ``b``."""
        return int(self.lookup[int(b)])

    def path(self, a: int, b: int) -> list[int]:
        """ppc buses from ``a`` down to its descendant ``b`` (both included)."""
        out = [b]
        while out[-1] != a:
            if out[-1] not in self.parent:
                raise BadInputError("internal: bus is not below the given upstream bus")
            out.append(self.parent[out[-1]])
        return out[::-1]

    def depth(self, b: int) -> int:
        """Number of branches between the root and ``b``."""
        return len(self.path(self.root, b)) - 1


def ppc_tree(net: Any, root_bus: int) -> PpcTree:
    """The rooted tree of pandapower's ppc after ``pp.runpp(net)`` (in-service branches).

    Raises
    ------
    BadInputError
        When the ppc branches around the root form a loop (pandapower's model is meshed
        where the topology graph was not: should not happen).
    """
    from pandapower.pypower.idx_brch import BR_STATUS, F_BUS, T_BUS

    ppc = net._ppc
    lookup = np.asarray(net._pd2ppc_lookups["bus"])
    br = ppc["branch"]
    g = nx.Graph()
    for row in np.flatnonzero(br[:, BR_STATUS].real > 0):
        f, t = int(br[row, F_BUS].real), int(br[row, T_BUS].real)
        if f == t:
            continue
        if g.has_edge(f, t):
            raise BadInputError("pandapower's model of the feeder has parallel branches "
                                f"(ppc branches {g.edges[f, t]['row']} and {row})")
        g.add_edge(f, t, row=int(row))
    root = int(lookup[int(root_bus)])
    g.add_node(root)
    comp = g.subgraph(nx.node_connected_component(g, root))
    if not nx.is_tree(comp):
        raise BadInputError("pandapower's model of the feeder is meshed (ppc); check the "
                            "switches and the out-of-service elements")
    parent = {v: u for u, v in nx.bfs_edges(comp, root)}
    order = [root] + [v for _, v in nx.bfs_edges(comp, root)]
    children: dict[int, list[int]] = {}
    for v, u in parent.items():
        children.setdefault(u, []).append(v)
    branch_of = {v: int(comp.edges[u, v]["row"]) for v, u in parent.items()}
    return PpcTree(ppc, root, parent, branch_of, order, lookup, children)


def ppc_bus_names(net: Any, tree: PpcTree) -> dict[int, str]:
    """A readable name for every ppc bus (its first pandapower bus, or 'auxiliary')."""
    out: dict[int, str] = {}
    for b in sorted(int(i) for i in net.bus.index):
        if b < len(tree.lookup):
            out.setdefault(int(tree.lookup[b]), bus_name(net, b))
    for b in tree.order:  # pandapower's own buses: transformer star points, open ends
        out.setdefault(b, f"auxiliary bus {b} of pandapower's model")
    return out


def run_power_flow(work: Any, what: str) -> None:
    """``pandapower.runpp`` with a tight tolerance; a failure is the user's input."""
    import pandapower as pp

    try:
        pp.runpp(work, numba=False, tolerance_mva=1e-10, max_iteration=50)
    except pp.LoadflowNotConverged:
        raise BadInputError(f"pandapower's power flow of {what} did not converge; check the "
                            "loads and the DG parameters") from None
