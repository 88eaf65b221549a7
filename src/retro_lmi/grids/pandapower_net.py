"""Build the paper's inverter network from a pandapower net as it is saved.

Units: pandapower gives three-phase powers in MW / Mvar and bus voltages in p.u. of the
line-to-line ``vn_kv``; the model is per phase (``P_phase = 1e6 * p_mw / 3`` W, phase
voltage ``1000 * vn_kv / sqrt(3)`` V per p.u., i.e. 230.94 V on a 0.4 kV bus).

The network is the one pandapower's power flow solves (:mod:`.operation`): the supply
(``ext_grid``) is the root, transformers and switches as pandapower models them, other
generation kept. Each customer's map of the paper's interconnection signals comes from
pandapower's bus-branch model (:mod:`.linearise`): LinDistFlow with the transformers'
ratios (``model="lindistflow"``, the paper's model), or the AC power flow linearised at
the operating point (``model="ac"``, the default: it matches ``runpp``, see
:func:`validate_against_runpp`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import BadInputError
from ..system import Network
from .layout import Layout, PortLayout, customer_layout, port_layout
from .lindistflow import (
    Customer,
    FeederModel,
    _couplings,
    _customer_v2,
    _subsystem,
    build_feeder_model,
)
from .linearise import (
    _branch_stamps,
    lindistflow_path,
    port_hybrid,
    port_to_si,
    power_base,
    territories,
    voltage_bases,
)
from .operation import (
    PpcTree,
    above_root,
    bus_index,
    bus_name,
    element_label,
    operated_net,
    ppc_tree,
    run_power_flow,
    supply_component,
    transformer_lv_impedance,
)

__all__ = ["cigre_lv_five", "feeder_from_pandapower"]

FloatArray = NDArray[np.float64]

CIGRE_CUSTOMERS = ("Bus R11", "Bus R15", "Bus R16", "Bus R17", "Bus R18")
CIGRE_CONNECTIONS = ("Bus R3", "Bus R4", "Bus R6", "Bus R9", "Bus R10")


def _dg_set(op: Any, dg_buses: Sequence[str | int] | None,
            dg_params: Sequence[Mapping[str, Any]] | None, dg_from_sgen: bool,
            notes: list[str]) -> tuple[list[int], dict[str, list[Any]]]:
    """The DG buses and the per-DG values given by a parameter file or the sgen table."""
    work = op.net
    given: dict[str, list[Any]] = {}
    if dg_params is not None:
        if dg_buses or dg_from_sgen:
            raise BadInputError("give the DG buses once: dg_params=, dg_buses= or "
                                "dg_from_sgen=True")
        rows = list(dg_params)
        dgs = [bus_index(work, r["bus"]) for r in rows]
        for key in ("id", "tau_s", "kappa_var_per_v2", "rating_var", "p_dg_w", "v_ref_v"):
            if any(key in r for r in rows):
                given[key] = [r.get(key) for r in rows]
        return dgs, given
    if dg_from_sgen:
        if dg_buses:
            raise BadInputError("give the DG buses once: dg_buses= or dg_from_sgen=True")
        sg = work.sgen[work.sgen.in_service.astype(bool)] if len(work.sgen) else work.sgen
        if not len(sg):
            raise BadInputError("dg_from_sgen=True: the net has no in-service sgen")
        by_bus: dict[int, list[int]] = {}
        for idx, row in sg.iterrows():
            by_bus.setdefault(int(row.bus), []).append(int(idx))
        dgs = sorted(by_bus)
        p, rating = [], []
        for b in dgs:
            rows = work.sgen.loc[by_bus[b]]
            sc = rows.scaling.astype(float) if "scaling" in rows.columns else 1.0
            p.append(float((rows.p_mw.astype(float) * sc).sum()) * 1e6 / 3)
            sn = rows.sn_mva.astype(float) if "sn_mva" in rows.columns else None
            if sn is not None and np.all(np.isfinite(sn.to_numpy())) and float(sn.sum()) > 0:
                rating.append(float(sn.sum()) * 1e6 / 3)
            else:
                rating.append(max(abs(p[-1]), 1e-9))
            work.sgen.loc[by_bus[b], "in_service"] = False
        given["p_dg_w"] = p
        given["rating_var"] = rating
        notes.append(f"DGs at the {len(dgs)} buses of the in-service sgens (dg_from_sgen=True): "
                     "their active power kept, their reactive power given to the droop, "
                     "rating = sgen sn_mva per phase (|P| where sn_mva is missing)")
        return dgs, given
    if not dg_buses:
        raise BadInputError("at least one DG bus is needed")
    return [bus_index(work, b) for b in dg_buses], given


def feeder_from_pandapower(
    net: Any,
    dg_buses: Sequence[str | int] | None = None,
    *,
    root: str | int | None = None,
    connections: Sequence[str | int] | None = None,
    ids: Sequence[str] | None = None,
    tau_s: float | Sequence[float] = 1.0,
    rating_var: float | Sequence[float] | None = None,
    kappa_var_per_v2: float | Sequence[float] | None = None,
    p_dg_w: float | Sequence[float] | None = None,
    v_ref_v: float | Sequence[float] | None = None,
    v_substation_v: float | None = None,
    deviation_at_rating: float = 0.05,
    name: str | None = None,
    model: str = "ac",
    dg_from_sgen: bool = False,
    asymmetric: str = "refuse",
    dg_params: Sequence[Mapping[str, Any]] | None = None,
) -> FeederModel:
    """The paper's inverter network on a pandapower net as it is saved.

    The whole path from the supply is modelled: the ``ext_grid`` is the root, the
    transformers on the way are pandapower's own (impedance and ratio from
    ``vk_percent``, ``vkr_percent``, ``sn_mva`` and the tap position, three-winding
    ones as pandapower's star), switches are applied as pandapower applies them
    (``pandapower.topology``: open line switches cut, closed bus-bus switches fuse),
    and the other loads and generation (``sgen``, ``gen``) stay at their set-points in
    the operating point. Every DG ``k`` obeys ``tau_k q_k' = -q_k + kappa_k (vbar_k^2 -
    v_k^2)`` with ``v_k`` its bus's phase voltage.

    Parameters
    ----------
    net : pandapower net
        Not changed (a working copy is used).
    dg_buses : sequence of bus names or indices, optional
        Customers with a DG inverter (or ``dg_params``, or ``dg_from_sgen``).
    root : bus name or index, optional
        Hold this bus at a fixed voltage instead of modelling the supply (the paper's
        convention). What is upstream of the root, on its side away from the DG buses
        (its transformer, the other feeders, a meshed transmission ring), is left out
        of the working copy and a note counts it; the feeder below the root must be
        radial. Default: the ``ext_grid`` supplying the DG buses.
    connections : sequence of bus names or indices, optional
        Connection point of each customer (default: the deepest bus of its supply path
        that another customer's path shares, or the DG bus itself when it lies on
        another customer's path).
    ids : sequence of str, optional
        Subsystem ids (default ``dg1, dg2, ...`` in the order of the DG buses).
    tau_s, rating_var, kappa_var_per_v2, p_dg_w, v_ref_v : float or sequence, optional
        Inverter time constants [s]; reactive ratings per phase [var] (default: the
        customer's load apparent power per phase); droop gains [var/V^2] (default
        ``rating / (2 v_ref * deviation_at_rating * v_ref)``); DG active power per
        phase [W] (default 0); voltage references [V] (default the DG bus's nominal
        phase voltage).
    v_substation_v : float, optional
        Voltage of a given ``root`` [V] (default its nominal phase voltage); with the
        ``ext_grid`` as root, its ``vm_pu`` as saved.
    deviation_at_rating : float
    name : str, optional
    model : {"ac", "lindistflow"}
        ``ac``: the AC power flow linearised at the operating point (default; it matches
        pandapower's power flow, see ``validate_against_runpp``); ``lindistflow``: the
        paper's LinDistFlow (losses neglected), with transformer ratios.
    dg_from_sgen : bool
        Put the DGs at the in-service ``sgen`` buses (their active power kept, their
        reactive power given to the droop).
    asymmetric : {"refuse", "average"}
        Asymmetric loads/sgens: refuse, or replace each by its balanced sum (noted).
    dg_params : sequence of dict, optional
        Per-DG parameters (see :func:`retro_lmi.grids.params.read_dg_params`).

    Returns
    -------
    FeederModel
        ``notes`` say what was modelled and how, ``warnings`` what to look at (a DG
        whose nominal reactive output exceeds its rating).

    Raises
    ------
    BadInputError
        Unknown buses, elements the model cannot represent, asymmetric elements, a net
        meshed in operation (with ``root``: a feeder below the root meshed in
        operation), a DG bus with no path to the supply (or above the root), a layout
        the lumped model cannot represent (every line must belong to one customer's
        segment or branch), a power flow that does not converge. Each message names the
        element, and the options as this function's parameters (``root=``,
        ``dg_params=``, ``model='ac'``).

    Notes
    -----
    The subsystems are ordered from the supply outwards (parents before children),
    which can differ from the order of ``dg_buses``; ``ids`` are assigned in the order
    of ``dg_buses`` and ``model.meta["dg_bus_index"]`` maps ids to buses.
    """
    import pandapower as pp

    if model not in ("ac", "lindistflow"):
        raise BadInputError(f"model must be 'ac' or 'lindistflow', not {model!r}")
    op = operated_net(net, asymmetric=asymmetric)
    work = op.net
    notes = list(op.notes)
    dgs, given = _dg_set(op, dg_buses, dg_params, dg_from_sgen, notes)
    if len(set(dgs)) != len(dgs):
        raise BadInputError("a DG bus is given twice")
    nodes = [op.node(b) for b in dgs]
    if len(set(nodes)) != len(nodes):
        raise BadInputError("two DG buses are joined by closed bus-bus switches (one bus "
                            "in operation): give one of them")
    n = len(dgs)
    ids = given.get("id") if ids is None and "id" in given else ids
    names = [str(i) if i is not None else f"dg{k + 1}" for k, i in enumerate(ids)] \
        if ids is not None else [f"dg{k + 1}" for k in range(n)]
    if len(names) != n or len(set(names)) != n:
        raise BadInputError("ids must be unique, one per DG bus")
    r_given = root is not None
    r, feeder = supply_component(op, dgs, None if root is None else bus_index(work, root))
    for b in dgs:
        if op.node(b) == op.node(r):
            raise BadInputError(f"DG bus {bus_name(work, b)} is the substation bus")
    grids = work.ext_grid[work.ext_grid.in_service.astype(bool)]
    v_base_root = float(work.bus.vn_kv[r]) * 1000 / math.sqrt(3)
    if r_given:
        v_sub = v_base_root if v_substation_v is None else float(v_substation_v)
        dropped = above_root(op, r, feeder)
        work.ext_grid["in_service"] = False
        pp.create_ext_grid(work, r, vm_pu=v_sub / v_base_root)
        notes.append(f"root {bus_name(work, r)} held at {v_sub:g} V" + (
            f" (what is upstream of it is left out: {_counted(dropped)})" if dropped
            else " (nothing is upstream of it: no supply in its part of the net)"))
    else:
        eg_idx = grids.index[grids.bus.map(op.node) == op.node(r)][0]
        if v_substation_v is not None:
            work.ext_grid.loc[eg_idx, "vm_pu"] = float(v_substation_v) / v_base_root
        vm = float(work.ext_grid.vm_pu[eg_idx])
        v_sub = vm * v_base_root
        notes.append(f"supply: ext_grid at {bus_name(work, r)}, {vm:g} p.u. ({v_sub:.2f} V "
                     "phase" + (", given" if v_substation_v is not None else "")
                     + "); the whole path from it is modelled")
    _check_generators(work, dgs, model, notes)
    # per-DG parameters
    vec_tau = _pick(given, "tau_s", tau_s, n)
    p_dg = _pick(given, "p_dg_w", 0.0 if p_dg_w is None else p_dg_w, n)
    vbase_dg = [float(work.bus.vn_kv[b]) * 1000 / math.sqrt(3) for b in dgs]
    if r_given and v_ref_v is None and "v_ref_v" not in given:
        vref = [v_sub if abs(vb - v_base_root) < 1e-9 * vb else vb for vb in vbase_dg]
    else:
        vref = _pick(given, "v_ref_v", vbase_dg if v_ref_v is None else v_ref_v, n)
    loads = _loads_per_phase(work, op)
    s_load = [abs(loads.get(op.node(b), 0)) for b in dgs]
    rating = _pick(given, "rating_var", s_load if rating_var is None else rating_var, n)
    kap_given = given.get("kappa_var_per_v2")
    if kappa_var_per_v2 is not None and kap_given is None:
        kap = _per_customer(kappa_var_per_v2, n, "kappa_var_per_v2")
    else:
        kap = [(float(kap_given[k]) if kap_given is not None and kap_given[k] is not None
                else rating[k] / (2 * vref[k] * deviation_at_rating * vref[k]))
               for k in range(n)]
    for k, b in enumerate(dgs):
        if not kap[k] > 0:
            raise BadInputError(f"customer at {bus_name(work, b)}: droop gain must be > 0 "
                                "(a DG without load gets no default rating: give rating_var "
                                "or kappa_var_per_v2, e.g. in dg_params=)")
    src = ("given" if rating_var is not None
           else "rating_var of dg_params=" if "rating_var" in given and dg_params is not None
           else "sgen sn_mva" if dg_from_sgen else "load apparent power")
    notes.append(f"DG reactive rating = {src} per phase; kappa = rating / (2 v_ref * "
                 f"{deviation_at_rating:g} v_ref) unless given; DG active power "
                 + ("given" if p_dg_w is not None or "p_dg_w" in given else "0"))
    # the DGs as sgens, q = 0 for now; the power flow builds pandapower's ppc
    dg_sgen = [pp.create_sgen(work, b, p_mw=3 * p_dg[k] / 1e6, q_mvar=0.0,
                              name=f"retro_lmi DG {names[k]}") for k, b in enumerate(dgs)]
    run_power_flow(work, "the net with the DGs at q = 0")
    tree = ppc_tree(work, r)
    explicit = connections is not None
    if explicit:  # the paper's layout, connection points given
        plan = _explicit_plan(tree, customer_layout(work, tree, dgs, connections))
    else:
        plan = port_layout(work, tree, dgs)
    vb2 = voltage_bases(tree) ** 2
    s_pu = power_base(tree)
    customers: list[Customer] = []
    for k in plan.order:
        u, c, d = plan.u[k], plan.ports[k][0], plan.d[k]
        if explicit:
            rs, r_s, x_s = lindistflow_path(tree, u, c)
            rb, r_b, x_b = lindistflow_path(tree, c, d)
        else:  # informational: the whole path from the attachment to the DG
            rs, r_s, x_s = lindistflow_path(tree, u, d)
            rb, r_b, x_b, c = 1.0, 0.0, 0.0, d
        ld = loads.get(op.node(dgs[k]), 0)
        parent = plan.parent[k]
        where = plan.ports[k][0] if explicit else plan.u[k]
        customers.append(Customer(
            names[k], bus_name(work, dgs[k]), plan.names[where],
            None if parent is None else names[parent],
            r_s * vb2[c] / s_pu, x_s * vb2[c] / s_pu, r_b * vb2[d] / s_pu, x_b * vb2[d] / s_pu,
            p_dg[k] - ld.real, ld.imag, float(vec_tau[k]), float(kap[k]), float(rating[k]),
            float(vref[k]), rho_seg=rs * vb2[c] / vb2[u], rho_branch=rb * vb2[d] / vb2[c],
            ports=len(plan.ports[k]), attach=plan.attach[k]))
    notes += _element_notes(work, tree, plan, model)
    dg_index = {names[k]: dgs[k] for k in range(n)}
    d_order = [plan.d[k] for k in plan.order]
    if model == "lindistflow" and explicit:
        v2_full = _lindistflow_sweep(tree, v_sub**2 / vb2[tree.root])
        p = np.array([c.p_w for c in customers])
        qc = np.array([c.qc_var for c in customers])
        bg = v2_full[d_order] * vb2[d_order] - _customer_v2(customers, v_sub, p, -qc)
        fm = build_feeder_model(customers, v_substation_v=v_sub,
                                name=name or "pandapower feeder", notes=notes,
                                background_v2=bg.tolist())
    elif model == "lindistflow":
        cs = _with_maps(tree, plan, customers, set(), "lindistflow")
        v2_0 = _lindistflow_sweep(tree, v_sub**2 / vb2[tree.root])[d_order] * vb2[d_order]
        fm = _steady_state(cs, v_sub, v2_0, name, notes)
    else:
        fm = _ac_model(work, tree, plan, customers, dg_sgen, v_sub, name, notes)
    if not explicit and any(c.ports > 1 for c in fm.customers):
        fm.notes.append("customers with several ports (DG paths that branch inside a "
                        "customer's part of the feeder): " + ", ".join(
                            f"{c.id} ({c.ports})" for c in fm.customers if c.ports > 1))
    fm.meta.update({"model": model, "root": bus_name(work, r), "root_index": r,
                    "root_held": r_given, "dg_buses": [c.bus for c in customers],
                    "dg_bus_index": dg_index, "asymmetric": asymmetric,
                    "replaced_sgens": _replaced_sgens(net, work),
                    "p_dg_w": {names[k]: float(p_dg[k]) for k in range(n)},
                    "ports": {names[k]: [plan.names[b] for b in plan.ports[k]]
                              for k in plan.order},
                    "background_loads": {}})
    fm.warnings += _rating_warnings(fm)
    return fm


_ELEMENT_WORDS = {"bus": ("bus", "buses"), "line": ("line", "lines"),
                  "trafo": ("transformer", "transformers"),
                  "trafo3w": ("three-winding transformer", "three-winding transformers")}


def _counted(dropped: Mapping[str, Sequence[int]]) -> str:
    """``"3 buses, 3 lines, 1 transformer, 1 ext_grid, 1 load"`` (buses, branches, then
    the other elements as pandapower names their tables)."""
    first = [t for t in ("bus", "line", "trafo", "trafo3w", "impedance")
             if t in dropped]
    order = first + sorted(t for t in dropped if t not in first)
    words = []
    for t in order:
        k = len(dropped[t])
        one, many = _ELEMENT_WORDS.get(t, (t, t + "s"))
        words.append(f"{k} {one if k == 1 else many}")
    return ", ".join(words)


def _replaced_sgens(net: Any, work: Any) -> list[int]:
    """sgens of the user's net that the working copy switched off (they became DGs)."""
    if not len(net.sgen):
        return []
    was = net.sgen.in_service.astype(bool)
    now = work.sgen.in_service.reindex(net.sgen.index).astype(bool)
    return [int(i) for i in net.sgen.index[was & ~now]]


def _rating_warnings(fm: FeederModel) -> list[str]:
    out = []
    for c, q in zip(fm.customers, fm.q_g_nominal, strict=True):
        if c.rating_var > 0 and abs(q) > c.rating_var:
            out.append(f"{c.id} at {c.bus}: nominal reactive output {q:.1f} var per phase is "
                       f"{abs(q) / c.rating_var:.2f} x its rating {c.rating_var:.1f} var: the "
                       "inverter would saturate; raise rating_var or lower kappa "
                       "(dg_params=)")
    return out


def _pick(given: Mapping[str, list[Any]], key: str, default: Any, n: int) -> list[float]:
    base = _per_customer(default, n, key)
    vals = given.get(key)
    if vals is None:
        return base
    return [float(v) if v is not None else base[k] for k, v in enumerate(vals)]


def _check_generators(work: Any, dgs: Sequence[int], model: str, notes: list[str]) -> None:
    if len(work.gen):
        live = work.gen[work.gen.in_service.astype(bool)]
        for idx, g in live.iterrows():
            if int(g.bus) in dgs:
                raise BadInputError(f"{element_label(work, 'gen', int(idx))} holds the voltage "
                                    "of a DG bus: a droop DG there has no effect; choose "
                                    "another bus or set the gen out of service")
        if len(live) and model == "lindistflow":
            idx = int(live.index[0])
            raise BadInputError(f"{element_label(work, 'gen', idx)} holds its bus voltage, "
                                "which LinDistFlow cannot represent: use model='ac'")
        if len(live):
            notes.append(f"{len(live)} gen(s) hold their bus voltage at vm_pu (PV buses of "
                         "the power flow)")
    if len(work.sgen):
        live = work.sgen[work.sgen.in_service.astype(bool)]
        if len(live):
            p = float((live.p_mw * live.get("scaling", 1.0)).sum())
            q = float((live.q_mvar * live.get("scaling", 1.0)).sum())
            notes.append(f"{len(live)} sgen(s) kept at their set-points in the operating "
                         f"point ({p:.4g} MW, {q:.4g} Mvar in total, three-phase)")


def _loads_per_phase(work: Any, op: Any) -> dict[int, complex]:
    out: dict[int, complex] = {}
    for _, ld in work.load.iterrows():
        if not bool(ld.get("in_service", True)):
            continue
        sc = float(ld.get("scaling", 1.0))
        s = complex(float(ld.p_mw), float(ld.q_mvar)) * sc * 1e6 / 3.0
        b = op.node(int(ld.bus))
        out[b] = out.get(b, 0) + s
    return out


def _lindistflow_sweep(tree: PpcTree, v2_root: float) -> FloatArray:
    """Squared voltages [p.u.] of every ppc bus of the tree in LinDistFlow (all loads,
    sgens and shunts at 1 p.u.; transformer ratios included)."""
    from pandapower.pypower.idx_brch import BR_R, BR_X, F_BUS, TAP
    from pandapower.pypower.idx_bus import BS, GS, PD, QD

    bus, br = tree.ppc["bus"], tree.ppc["branch"]
    base = float(tree.ppc["baseMVA"])
    P = (bus[:, PD].real + bus[:, GS].real) / base
    Q = (bus[:, QD].real - bus[:, BS].real) / base
    for b in reversed(tree.order[1:]):
        P[tree.parent[b]] += P[b]
        Q[tree.parent[b]] += Q[b]
    v2 = np.zeros(bus.shape[0])
    v2[tree.root] = v2_root
    for b in tree.order[1:]:
        up, row = tree.parent[b], tree.branch_of[b]
        t = float(br[row, TAP].real) or 1.0
        alpha, beta = (1 / t**2, 1.0) if int(br[row, F_BUS].real) == up else (t**2, t**2)
        v2[b] = alpha * v2[up] - 2 * beta * (br[row, BR_R].real * P[b] + br[row, BR_X].real * Q[b])
    return v2


def _element_notes(work: Any, tree: PpcTree, lay: PortLayout, model: str) -> list[str]:
    """Which transformers are on the DGs' supply paths, as modelled."""
    lo, hi = work._pd2ppc_lookups["branch"].get("trafo", (0, 0))
    on_path = {tree.branch_of[b] for k in lay.order for b in tree.path(tree.root, lay.d[k])[1:]}
    out = []
    for row in sorted(on_path):
        if lo <= row < hi:
            idx = int(work.trafo.index[row - lo])
            z = transformer_lv_impedance(work, idx)
            table = bool(work.trafo.get("tap_dependency_table", {}).get(idx, False))
            out.append(f"{element_label(work, 'trafo', idx)} on the supply path: "
                       f"{z['r_ohm']:.4g} + j{z['x_ohm']:.4g} ohm referred to "
                       f"{z['vn_lv_kv']:g} kV, ratio {z['ratio']:.4g} at its tap position"
                       + (" (its tap dependency table, applied by pandapower in the model, "
                          "is not in these figures)" if table else ""))
    if "trafo3w" in work._pd2ppc_lookups["branch"]:
        out.append("three-winding transformers as pandapower's star equivalent")
    if model == "lindistflow":
        out.append("LinDistFlow (losses, line charging and magnetising branches neglected; "
                   "loads at their nominal power); deviation model around the operating point")
    else:
        out.append("AC power flow linearised at the operating point (pandapower's model: "
                   "losses, line charging, magnetising branches, voltage-dependent loads); "
                   "deviation model around it")
    out.append("per-phase quantities: P = 1e6 p_mw / 3, Q = 1e6 q_mvar / 3; voltages in "
               "phase volts of each DG bus")
    return out


def _explicit_plan(tree: PpcTree, lay: Layout) -> PortLayout:
    """The paper's single-port layout as a :class:`PortLayout`."""
    ports = {k: [lay.conn[k]] for k in lay.order}
    terr = territories(tree, {k: (lay.u[k], lay.conn[k], lay.d[k]) for k in lay.order})
    return PortLayout(lay.order, lay.parent, lay.u, ports, {k: 0 for k in lay.order},
                      {k: terr[k][0] for k in lay.order}, {k: terr[k][1] for k in lay.order},
                      lay.d, lay.names)


def _with_maps(tree: PpcTree, plan: PortLayout, lin: list[Customer], pv: set[int],
               model: str) -> list[Customer]:
    """The customers with their port maps (per-phase SI) at the ppc's operating point."""
    stamps = _branch_stamps(tree)
    vb2 = voltage_bases(tree) ** 2
    out = []
    for k, c in zip(plan.order, lin, strict=True):
        H = port_hybrid(tree, plan.territory[k], plan.u[k], plan.ports[k], plan.d[k],
                        plan.entry[k], pv, stamps, model=model)
        H = port_to_si(H, vb2, plan.u[k], plan.ports[k], plan.d[k], power_base(tree))
        out.append(dataclasses.replace(c, hybrid=tuple(map(tuple, H.tolist()))))
    return out


def _steady_state(cs: list[Customer], v_sub: float, v2_0: FloatArray, name: str | None,
                  notes: list[str]) -> FeederModel:
    """LinDistFlow's droop steady state ``(I + K S) q = K (vbar^2 - v^2(0))``."""
    net = Network(tuple(_subsystem(c) for c in cs), _couplings(cs),
                  name=name or "pandapower feeder")
    n = len(cs)
    fm = FeederModel(net, cs, float(v_sub), np.zeros(n), np.zeros(n), list(notes))
    kap = np.array([c.kappa_var_per_v2 for c in cs])
    vbar2 = np.array([c.v_ref_v**2 for c in cs])
    S = fm.sensitivity()
    fm.q_g_nominal = np.asarray(np.linalg.solve(np.eye(n) + kap[:, None] * S,
                                                kap * (vbar2 - v2_0)), dtype=float)
    q = fm.q_g_nominal
    fm.v_nominal = np.asarray(np.sqrt(np.maximum(v2_0 + S @ q, 0.0)), dtype=float)
    fm.meta["background_v2"] = np.zeros(n)
    return fm


def _ac_model(work: Any, tree: PpcTree, plan: PortLayout, lin: list[Customer],
              dg_sgen: list[int], v_sub: float, name: str | None,
              notes: list[str]) -> FeederModel:
    """The AC operating point of the droops (Newton on ``q`` with runpp) and the
    linearised model there."""
    from pandapower.pypower.idx_bus import BUS_TYPE, PV, VM

    n = len(lin)
    kap = np.array([c.kappa_var_per_v2 for c in lin])
    vbar2 = np.array([c.v_ref_v**2 for c in lin])
    vb = voltage_bases(tree)
    d_order = [plan.d[k] for k in plan.order]
    sgen_of = [dg_sgen[k] for k in plan.order]
    q = np.zeros(n)
    scale = max(float(np.max(np.abs(kap * vbar2))), 1.0)

    def build() -> FeederModel:
        pv = {int(b) for b in np.flatnonzero(tree.ppc["bus"][:, BUS_TYPE].real == PV)}
        cs = _with_maps(tree, plan, lin, pv, "ac")
        v = tree.ppc["bus"][d_order, VM].real * vb[d_order]
        net = Network(tuple(_subsystem(c) for c in cs), _couplings(cs),
                      name=name or "pandapower feeder")
        fm = FeederModel(net, cs, float(v_sub), q.copy(), np.asarray(v, dtype=float),
                         list(notes))
        fm.meta["background_v2"] = np.zeros(n)
        return fm

    for it in range(40):
        for s, qk in zip(sgen_of, q, strict=True):
            work.sgen.loc[s, "q_mvar"] = 3 * qk / 1e6
        run_power_flow(work, "the net with the DGs at their droop operating point")
        tree.ppc = work._ppc
        fm = build()
        resid = q - kap * (vbar2 - fm.v_nominal**2)
        if np.max(np.abs(resid)) <= 1e-10 * scale:
            fm.notes.append(f"AC operating point of the droops: {it} Newton step(s), "
                            f"residual {np.max(np.abs(resid)):.2e} var")
            return fm
        J = np.eye(n) + kap[:, None] * fm.sensitivity()
        q = q - np.linalg.solve(J, resid)
    raise BadInputError("the AC operating point of the DG droops did not converge in 40 "
                        "Newton steps; check kappa (dg_params=) or use "
                        "model='lindistflow'")


def _per_customer(value: float | Sequence[float] | None, n: int, name: str) -> list[float]:
    if value is None:
        raise BadInputError(f"{name} is required")
    if isinstance(value, int | float):
        return [float(value)] * n
    vals = [float(v) for v in value]
    if len(vals) != n:
        raise BadInputError(f"{name}: expected {n} values, got {len(vals)}")
    return vals


def cigre_lv_five(*, tau_s: float | Sequence[float] = 1.0,
                  transformer: bool = False) -> FeederModel:
    """The paper's example: the CIGRE LV residential feeder with five customers.

    Customers R11, R15, R16, R17, R18 (subsystems ``dg1`` ... ``dg5``) joined to the
    feeder at R3, R4, R6, R9, R10; LinDistFlow. By default, as in the paper, the
    substation bus R1 is held at 230 V (the MV/LV transformer is left out); with
    ``transformer=True`` the supply is the net's ``ext_grid`` on the 20 kV side and the
    transformer (pandapower's data) is modelled. The paper gives no inverter
    parameters; the defaults are ``tau_k = 1 s``, a DG reactive rating per phase equal
    to the customer's load apparent power per phase, ``kappa_k = rating / (2 * 230 V *
    11.5 V)`` (rated output at a 5 % voltage deviation), voltage reference 230 V and DG
    active power 0. Line data: pandapower's ``create_cigre_network_lv()`` (Strunz et
    al., CIGRE TF C6.04.02).

    Parameters
    ----------
    tau_s : float or sequence of float
        Inverter time constants.
    transformer : bool
        Model the MV/LV transformer and the supply instead of holding R1.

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
    held = {} if transformer else {"root": "Bus R1", "v_substation_v": 230.0}
    model = feeder_from_pandapower(net, list(CIGRE_CUSTOMERS),
                                   connections=list(CIGRE_CONNECTIONS),
                                   ids=[f"dg{k}" for k in range(1, 6)], tau_s=tau_s,
                                   v_ref_v=230.0, model="lindistflow",
                                   name="CIGRE LV residential feeder, five customers"
                                   + (" (with its transformer)" if transformer else ""),
                                   **held)  # type: ignore[arg-type]
    model.meta["source"] = "pandapower.networks.create_cigre_network_lv()"
    return model


