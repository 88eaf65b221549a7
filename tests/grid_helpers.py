"""Independent computations for the ``retro-lmi grid`` tests on pandapower nets.

Nothing here calls the code under test except the CLI itself (:func:`run`): the
finite-difference sensitivity is pandapower's own ``runpp`` on the net as saved plus one
static generator per DG, and the model's sensitivity is read back from the raw
``retro-lmi/system@1`` JSON (closed loop assembled here from the stacked blocks).

Units (per phase, SI): phase voltage ``vm_pu * 1000 * vn_kv / sqrt(3)`` V, DG powers in
W / var per phase injected as ``sgen(p_mw=3 P / 1e6, q_mvar=3 q / 1e6)``.
"""

from __future__ import annotations

import copy
import json
import math
import re
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from typer.testing import CliRunner

from retro_lmi.cli import app

runner = CliRunner()

#: Power-flow mismatch tolerance of the independent runs (MVA).
TOL_MVA = 1e-11
#: Finite-difference step: this fraction of the DG's rating per phase.
REL_STEP = 5e-3


def run(*args: Any):
    """``retro-lmi ARGS`` in-process (typer's CliRunner result)."""
    return runner.invoke(app, [str(a) for a in args])


def assert_bad_input(res) -> str:
    """Exit 2, one ``retro-lmi: error:`` line on stderr, no traceback; returns the line."""
    assert res.exit_code == 2, (res.exit_code, res.stdout, res.stderr, res.exception)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.stdout and "Traceback" not in res.stderr
    lines = res.stderr.rstrip("\n").split("\n")
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("retro-lmi: error: "), res.stderr
    return lines[0]


def grid_json(res) -> dict[str, Any]:
    """The ``--json`` summary of a successful ``grid`` run."""
    assert res.exit_code == 0, (res.exit_code, res.stderr, res.exception)
    return json.loads(res.stdout)


# ------------------------------------------------------------------ system file
def closed_loop(doc: dict[str, Any]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(ids, A_cl of the full network, B[0][0] per subsystem) from a raw system@1 document.

    ``A_cl = A + L M (I - Z M)^-1 W`` with the stacked blocks (Z zero where absent).
    """
    assert doc["format"] == "retro-lmi/system@1"
    subs = doc["subsystems"]
    ids = [s["id"] for s in subs]
    mats = []
    for s in subs:
        A = np.atleast_2d(np.array(s["A"], dtype=float))
        L = np.array(s["L"], dtype=float).reshape(A.shape[0], -1)
        W = np.array(s["W"], dtype=float).reshape(-1, A.shape[0])
        p, q = L.shape[1], W.shape[0]
        Z = np.array(s["Z"], dtype=float).reshape(q, p) if s.get("Z") is not None \
            else np.zeros((q, p))
        B = np.atleast_2d(np.array(s["B"], dtype=float))
        mats.append((A, L, W, Z, B))
    n_off = np.cumsum([0] + [m[0].shape[0] for m in mats])
    p_off = np.cumsum([0] + [m[1].shape[1] for m in mats])
    q_off = np.cumsum([0] + [m[2].shape[0] for m in mats])
    n, p, q = n_off[-1], p_off[-1], q_off[-1]
    A = np.zeros((n, n))
    L = np.zeros((n, p))
    W = np.zeros((q, n))
    Z = np.zeros((q, p))
    M = np.zeros((p, q))
    for k, (a, l_, w, z, _) in enumerate(mats):
        ns, ps, qs = (slice(o[k], o[k + 1]) for o in (n_off, p_off, q_off))
        A[ns, ns], L[ns, ps], W[qs, ns], Z[qs, ps] = a, l_, w, z
    for c in doc["couplings"]:
        i, j = ids.index(c["to"]), ids.index(c["from"])
        M[p_off[i]:p_off[i + 1], q_off[j]:q_off[j + 1]] = np.array(c["M"], dtype=float)
    Acl = A + L @ M @ np.linalg.solve(np.eye(q) - Z @ M, W)
    # one state per DG (the q_g deviation): the contract's form
    assert Acl.shape == (len(ids), len(ids)), Acl.shape
    b00 = np.array([m[4][0, 0] for m in mats])
    return ids, Acl, b00


def model_sensitivity(doc: dict[str, Any], summary: dict[str, Any]
                      ) -> tuple[list[str], np.ndarray]:
    """S = K^-1 (-T A_cl - I) in the system file's subsystem order, with
    ``kappa_i = B_i[0,0] tau_i`` and ``tau_i`` from the JSON ``customers[]``."""
    ids, Acl, b00 = closed_loop(doc)
    tau_of = {c["id"]: float(c["tau_s"]) for c in summary["customers"]}
    tau = np.array([tau_of[i] for i in ids])
    kap = b00 * tau
    assert np.all(kap > 0), kap
    S = (-(tau[:, None] * Acl) - np.eye(len(ids))) / kap[:, None]
    return ids, S


# ------------------------------------------------------------------ buses
def bus_labels(net: Any, b: int) -> set[str]:
    """Ways a report may name bus ``b``: its name, ``bus b`` or the index."""
    out = {f"bus {b}", str(b)}
    name = net.bus.name.get(b)
    if name is not None and not (isinstance(name, float) and math.isnan(name)) and name != "":
        out.add(str(name))
    return out


def resolve_bus(net: Any, key: str | int) -> int:
    """A CLI bus key (index or name) to the pandapower index, as a user would mean it."""
    if isinstance(key, int):
        return key
    hits = net.bus.index[net.bus.name.astype(str) == key].tolist()
    assert len(hits) == 1, key
    return int(hits[0])


def customer_buses(net: Any, summary: dict[str, Any], dg_index: Sequence[int]
                   ) -> dict[str, int]:
    """Map each customer id of the JSON summary to one of the DG bus indices given."""
    out: dict[str, int] = {}
    for c in summary["customers"]:
        hits = [b for b in dg_index if str(c["bus"]) in bus_labels(net, b)]
        assert len(hits) == 1, (c["bus"], dg_index)
        out[c["id"]] = hits[0]
    assert sorted(out.values()) == sorted(dg_index), (out, dg_index)
    return out


def mentions(text: str, word: str) -> bool:
    """``word`` occurs in ``text`` not as part of a longer name/number."""
    return re.search(rf"(?<![\w.]){re.escape(word)}(?![\w])", text) is not None


# ------------------------------------------------------------------ runpp
def phase_voltages(net: Any, buses: Sequence[int]) -> np.ndarray:
    vm = net.res_bus.vm_pu.loc[list(buses)].to_numpy(dtype=float)
    vn = net.bus.vn_kv.loc[list(buses)].to_numpy(dtype=float)
    return vm * 1000 * vn / math.sqrt(3)


def _runpp(net: Any, **kw: Any) -> None:
    import pandapower as pp

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pp.runpp(net, tolerance_mva=TOL_MVA, numba=False, max_iteration=50, **kw)


def fd_sensitivity(saved_net: Any, buses: Sequence[int], p_w: Sequence[float],
                   q_var: Sequence[float], rating_var: Sequence[float],
                   rel_step: float = REL_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(S_fd, v) on (a copy of) the saved net + one sgen per DG at (p_w, q_var) per phase.

    ``S_fd[i, j] = d(v_i^2)/d q_j`` by central differences (step ``rel_step`` of DG j's
    rating per phase); ``v`` the phase voltages of the DG buses at the operating point.
    """
    import pandapower as pp

    net = copy.deepcopy(saved_net)
    idx = [int(pp.create_sgen(net, int(b), p_mw=3 * float(p) / 1e6, q_mvar=3 * float(q) / 1e6,
                              name=f"fd-dg-{k}"))
           for k, (b, p, q) in enumerate(zip(buses, p_w, q_var, strict=True))]
    _runpp(net)
    v0 = phase_voltages(net, buses)
    n = len(buses)
    S = np.zeros((n, n))
    for j in range(n):
        dq = rel_step * max(abs(float(rating_var[j])), 1.0)
        v2 = []
        for sign in (1.0, -1.0):
            net.sgen.loc[idx[j], "q_mvar"] = 3 * (float(q_var[j]) + sign * dq) / 1e6
            _runpp(net, init="results")
            v2.append(phase_voltages(net, buses) ** 2)
        net.sgen.loc[idx[j], "q_mvar"] = 3 * float(q_var[j]) / 1e6
        S[:, j] = (v2[0] - v2[1]) / (2 * dq)
    return S, v0


def dg_active_power(customer: dict[str, Any]) -> float:
    """The DG's own active power per phase (W): ``p_dg_w`` where the summary gives it
    (then ``p_w`` is the customer's net injection, DG minus load), else ``p_w``."""
    if "p_dg_w" in customer:
        return float(customer["p_dg_w"] or 0.0)
    return float(customer.get("p_w") or 0.0)


def check_against_runpp(net: Any, summary: dict[str, Any], doc: dict[str, Any],
                        dg_index: Sequence[int]) -> dict[str, Any]:
    """Everything the tests compare: the model's S from the file, S_fd from runpp,
    the relative Frobenius error and per-column errors, the runpp voltages.

    ``net``: the net as loaded from the saved file (``pandapower.from_json``); not changed.
    """
    bus_of = customer_buses(net, summary, dg_index)
    cust = {c["id"]: (k, c) for k, c in enumerate(summary["customers"])}
    ids, S_model = model_sensitivity(doc, summary)
    buses = [bus_of[i] for i in ids]
    qg = [float(summary["q_g_nominal_var"][cust[i][0]]) for i in ids]
    pw = [dg_active_power(cust[i][1]) for i in ids]
    rat = [float(cust[i][1].get("rating_var") or 0.0) for i in ids]
    vnom = np.array([float(summary["v_nominal_v"][cust[i][0]]) for i in ids])
    S_fd, v_pp = fd_sensitivity(net, buses, pw, qg, rat)
    err = float(np.linalg.norm(S_model - S_fd) / np.linalg.norm(S_fd))
    col = [float(np.linalg.norm(S_model[:, j] - S_fd[:, j]) / np.linalg.norm(S_fd[:, j]))
           for j in range(len(ids))]
    return {"ids": ids, "buses": buses, "S_model": S_model, "S_fd": S_fd, "err": err,
            "col_err": dict(zip(ids, col, strict=True)), "v_runpp": v_pp,
            "v_nominal": vnom, "q_g": qg}
