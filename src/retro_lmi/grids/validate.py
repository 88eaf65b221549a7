"""The model against pandapower's AC power flow on the net as saved."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .lindistflow import FeederModel
from .operation import operated_net, run_power_flow

__all__ = ["validate_against_runpp"]

FloatArray = NDArray[np.float64]


def validate_against_runpp(model: FeederModel, net: Any, *,
                           q_g: Sequence[float] | None = None,
                           step: float = 1e-2) -> dict[str, Any]:
    """Compare the model with pandapower's AC power flow on the net as saved.

    The net as saved (its supply, transformers, switches, loads and other generation;
    the model's balanced replacement of asymmetric elements and the sgens that became
    DGs applied) gets the DGs as static generators at ``(P_k, q_g,k)`` (default: the
    model's nominal steady state); ``runpp`` gives the voltage levels, and central
    finite differences of ``runpp`` (``q_g,j +- step * rating_j``) the sensitivity
    ``S_runpp = d(v^2)/dq_g``, compared with the model's :meth:`FeederModel.sensitivity`.

    Parameters
    ----------
    model : FeederModel
    net : pandapower net
        The net the model was built from (not changed).
    q_g : sequence of float, optional
    step : float
        Finite-difference step relative to each DG's rating.

    Returns
    -------
    dict
        ``max_abs_diff_v``; ``per_customer`` ``{id: (model V, runpp V)}``; ``per_dg``
        (``id``, ``bus``, ``v_model_v``, ``v_runpp_v``, ``v_diff_v``,
        ``sensitivity_rel_error``: column ``j`` of ``S``, relative in the 2-norm);
        ``sensitivity_rel_error_fro`` (``||S - S_runpp||_F / ||S_runpp||_F``);
        ``sensitivity_model``, ``sensitivity_runpp`` (lists, V^2/var);
        ``reference`` (what runpp was run on).
    """
    import pandapower as pp
    from pandapower.pypower.idx_bus import VM

    op = operated_net(net, asymmetric=str(model.meta.get("asymmetric", "refuse")))
    work = op.net
    for i in model.meta.get("replaced_sgens", []):
        work.sgen.loc[int(i), "in_service"] = False
    qg = np.asarray(model.q_g_nominal if q_g is None else q_g, dtype=float)
    index = model.meta["dg_bus_index"]
    buses = [int(index[c.id]) for c in model.customers]
    p_dg = model.meta.get("p_dg_w", {})
    sg = [pp.create_sgen(work, b, p_mw=3 * float(p_dg.get(c.id, 0.0)) / 1e6, q_mvar=0.0,
                         name=f"retro_lmi DG {c.id}")
          for b, c in zip(buses, model.customers, strict=True)]
    vb = np.array([float(work.bus.vn_kv[b]) * 1000 / math.sqrt(3) for b in buses])
    def v2(qv: FloatArray) -> FloatArray:
        for s, qk in zip(sg, qv, strict=True):
            work.sgen.loc[s, "q_mvar"] = 3 * qk / 1e6
        run_power_flow(work, "the net as saved with the DGs")
        lookup = np.asarray(work._pd2ppc_lookups["bus"])
        vm = work._ppc["bus"][lookup[buses], VM].real
        return np.asarray((vm * vb) ** 2, dtype=float)

    v0 = np.sqrt(v2(qg))
    n = len(buses)
    S_fd = np.zeros((n, n))
    for j, c in enumerate(model.customers):
        h = step * max(c.rating_var, 1e-3 * abs(qg[j]), 1.0)
        e = np.zeros(n)
        e[j] = h
        S_fd[:, j] = (v2(qg + e) - v2(qg - e)) / (2 * h)
    S = model.sensitivity()
    col = np.linalg.norm(S - S_fd, axis=0) / np.maximum(np.linalg.norm(S_fd, axis=0), 1e-300)
    fro = float(np.linalg.norm(S - S_fd) / max(float(np.linalg.norm(S_fd)), 1e-300))
    ours = np.sqrt(np.maximum(model.squared_voltages(qg)
                              + np.asarray(model.meta.get("background_v2", 0.0)), 0.0))
    per_dg = [{"id": c.id, "bus": c.bus, "v_model_v": float(ours[k]),
               "v_runpp_v": float(v0[k]), "v_diff_v": float(ours[k] - v0[k]),
               "sensitivity_rel_error": float(col[k])}
              for k, c in enumerate(model.customers)]
    return {"max_abs_diff_v": float(np.max(np.abs(ours - v0))),
            "per_customer": {c.id: (float(ours[k]), float(v0[k]))
                             for k, c in enumerate(model.customers)},
            "per_dg": per_dg, "sensitivity_rel_error_fro": fro,
            "sensitivity_model": S.tolist(), "sensitivity_runpp": S_fd.tolist(),
            "reference": "pandapower runpp on the net as saved (supply, transformers, "
                         "switches, other generation) with the DGs as sgens; S by central "
                         f"differences, step {step:g} x rating"}

