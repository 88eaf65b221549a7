#!/usr/bin/env python
"""The feeder models against pandapower's AC power flow on the nets pandapower ships.

Usage::

    python benchmarks/bench_grid_models.py [--quick] [--out FILE]

For each net (as it ships, saved nothing changed) and a deterministic choice of DG
buses (load buses spread evenly over the sorted load-bus indices of the supplied
component; the paper's five customers on CIGRE LV; the sgen buses with
``--dg-from-sgen`` on the synthetic voltage-control net), the table gives, for the
``ac`` model, LinDistFlow with the supply and transformer, and LinDistFlow with the
root held at the transformer's LV bus (the paper's convention, where there is a
transformer): the relative error of the sensitivity ``d(v^2)/dq_g`` against central
finite differences of ``runpp`` on the net as saved (Frobenius), the largest
voltage-level difference, and the time to build the model and to validate it. The
numbers come from :func:`retro_lmi.grids.validate_against_runpp`; the test suite
checks the same quantities with its own finite differences (``tests/test_grid_nets.py``).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np


def _nets(quick: bool):
    import pandapower.networks as pn

    nets = [
        ("kerber_landnetz_freileitung_1", pn.create_kerber_landnetz_freileitung_1, 4),
        ("dickert_lv", pn.create_dickert_lv_network, 1),
        ("cigre_lv", pn.create_cigre_network_lv, None),
        ("cigre_mv (pv_wind, open switches)",
         lambda: pn.create_cigre_network_mv(with_der="pv_wind"), 4),
        ("synthetic_voltage_control_lv (sgen)",
         pn.create_synthetic_voltage_control_lv_network, "sgen"),
        ("case33bw", pn.case33bw, 6),
    ]
    if not quick:
        nets += [("kerber_dorfnetz", pn.create_kerber_dorfnetz, 6),
                 ("kerber_vorstadtnetz_kabel_1", pn.create_kerber_vorstadtnetz_kabel_1, 6),
                 ("mv_oberrhein (one substation)", pn.mv_oberrhein, 5)]
    return nets


def _dg_buses(net, k):
    import networkx as nx
    import pandapower.topology as top

    g = top.create_nxgraph(net, respect_switches=True)
    supply = int(net.ext_grid.bus.iloc[0])
    comp = nx.node_connected_component(g, supply)
    loads = sorted({int(b) for b in net.load.bus if int(b) in comp and int(b) != supply})
    idx = np.unique(np.linspace(0, len(loads) - 1, k).round().astype(int))
    return [loads[i] for i in idx]


def _row(name, make, kind, model, root=None):
    from retro_lmi.grids import feeder_from_pandapower, validate_against_runpp

    net = make()  # some pandapower generators are random (Kerber): validate on the same net
    kw = {"model": model, "root": root}
    if kind == "sgen":
        kw["dg_from_sgen"] = True
        dgs = None
    elif kind is None:
        dgs = ["Bus R11", "Bus R15", "Bus R16", "Bus R17", "Bus R18"]
    else:
        dgs = _dg_buses(net, kind)
    t0 = time.perf_counter()
    m = feeder_from_pandapower(net, dgs, **kw)
    t1 = time.perf_counter()
    v = validate_against_runpp(m, net)
    t2 = time.perf_counter()
    return {"net": name, "model": model + (" (root held)" if root is not None else ""),
            "N": m.network.N, "ports_max": max(c.ports for c in m.customers),
            "sens_err_fro": v["sensitivity_rel_error_fro"], "v_diff_v": v["max_abs_diff_v"],
            "build_s": t1 - t0, "validate_s": t2 - t1, "warnings": len(m.warnings)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="Six small nets only.")
    ap.add_argument("--out", help="Also write the rows as JSON.")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    rows = []
    for name, make, kind in _nets(args.quick):
        net = make()
        held = None
        if len(net.trafo) and kind is not None and kind != "sgen":
            held = int(net.trafo.lv_bus.iloc[0])
        runs = [("ac", None), ("lindistflow", None)] + ([("lindistflow", held)] if held
                                                         is not None else [])
        for model, root in runs:
            try:
                rows.append(_row(name, make, kind, model, root))
            except Exception as exc:  # noqa: BLE001 - report the refusal in the table
                rows.append({"net": name, "model": model, "error": str(exc)[:80]})
    print(f"{'net':38s} {'model':24s} {'N':>3s} {'ports':>5s} {'S err (Frob.)':>13s} "
          f"{'max dV [V]':>10s} {'build s':>8s} {'valid. s':>8s}")
    for r in rows:
        if "error" in r:
            print(f"{r['net']:38s} {r['model']:24s} refused: {r['error']}")
            continue
        print(f"{r['net']:38s} {r['model']:24s} {r['N']:3d} {r['ports_max']:5d} "
              f"{r['sens_err_fro']:13.2e} {r['v_diff_v']:10.3f} {r['build_s']:8.2f} "
              f"{r['validate_s']:8.2f}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
