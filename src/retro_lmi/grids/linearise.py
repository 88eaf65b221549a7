"""Each customer's map of the paper's interconnection signals, from pandapower's ppc.

Customer ``k`` sits between its upstream port ``u`` (the parent's connection point, or
the root) and its connection point ``c`` and DG bus ``d``. Its *hybrid map* ``H`` (4 x 6)
gives the deviations of its outputs ``(v'^2_k, P'_k, Q'_k, v_k^2)`` (squared voltage at
``c``, active and reactive power entering the customer's part of the feeder at ``u``,
squared voltage at ``d``) in terms of ``(v'^2_parent, P'_children, Q'_children, P_k,
q_g,k, q_c,k)`` (squared voltage at ``u``, the power drawn at ``c`` by the customers
below, the customer's net active injection, DG reactive power and reactive load).

Two maps, one form:

* :func:`lindistflow_hybrid`: LinDistFlow along the ppc paths (losses, charging and
  magnetising branches neglected), with each transformer's ratio:
  a branch with tap ``t`` at its upstream end gives
  ``v_down^2 = v_up^2 / t^2 - 2 (r P + x Q)``, at its downstream end
  ``v_down^2 = t^2 (v_up^2 - 2 (r P + x Q))``.
* :func:`ac_hybrid`: the exact linearisation of the AC power flow of the customer's
  territory (every bus whose supply path enters through the customer's first branch,
  down to the customers below) at pandapower's operating point: the territory's power
  balance ``V_i conj((Y V)_i) + S_load,i(|V_i|) - S_gen,i + [i = c] S_children
  - [i = d] S_k = 0`` linearised in polar coordinates (MATPOWER's ``dSbus_dV``),
  solved for the territory's voltages with ``|V_u|`` and the port powers given
  (``angle(V_u)`` drops out: the territory depends on angle differences only), PV buses
  with their magnitude held. On a radial feeder the composition of the territories'
  maps is the linearisation of the whole network's power flow.

Both are returned in per-phase SI units (V^2, W, var; see :func:`to_si`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .operation import PpcTree

__all__ = ["ac_hybrid", "lindistflow_hybrid", "lindistflow_path", "port_hybrid", "port_to_si",
           "to_si", "voltage_bases"]

FloatArray = NDArray[np.float64]


def voltage_bases(tree: PpcTree) -> FloatArray:
    """Phase-voltage base [V] of every ppc bus: ``1000 * BASE_KV / sqrt(3)``."""
    from pandapower.pypower.idx_bus import BASE_KV

    return np.asarray(tree.ppc["bus"][:, BASE_KV].real, dtype=float) * 1000 / math.sqrt(3)


def power_base(tree: PpcTree) -> float:
    """Per-phase power [W or var] of one p.u.: ``baseMVA * 1e6 / 3``."""
    return float(tree.ppc["baseMVA"]) * 1e6 / 3


def lindistflow_path(tree: PpcTree, a: int, b: int) -> tuple[float, float, float]:
    """LinDistFlow of the path from ppc bus ``a`` down to ``b`` (per unit).

    Returns
    -------
    rho, r, x : float
        ``v_b^2 = rho v_a^2 - 2 (r P + x Q)`` for a lossless flow ``P + jQ`` along the
        path (``r``, ``x`` referred to ``b``).
    """
    from pandapower.pypower.idx_brch import BR_R, BR_X, F_BUS, TAP

    br = tree.ppc["branch"]
    rho, r, x = 1.0, 0.0, 0.0
    path = tree.path(a, b)
    for up, down in zip(path[:-1], path[1:], strict=True):
        row = tree.branch_of[down]
        t = float(br[row, TAP].real) or 1.0
        if int(br[row, F_BUS].real) == up:
            alpha, beta = 1.0 / t**2, 1.0
        else:
            alpha, beta = t**2, t**2
        rho *= alpha
        r = alpha * r + beta * float(br[row, BR_R].real)
        x = alpha * x + beta * float(br[row, BR_X].real)
    return rho, r, x


def lindistflow_hybrid(rho_s: float, r_s: float, x_s: float, rho_b: float, r_b: float,
                       x_b: float) -> FloatArray:
    """The hybrid map of a customer in LinDistFlow (any consistent units).

    Segment ``v'^2_k = rho_s v'^2_parent - 2 (R' P'_k + X' Q'_k)`` with
    ``P'_k = P'_children - P_k``, ``Q'_k = Q'_children - q_g + q_c``; branch
    ``v_k^2 = rho_b v'^2_k + 2 R P_k + 2 X (q_g - q_c)``.
    """
    H = np.zeros((4, 6))
    H[1] = [0, 1, 0, -1, 0, 0]
    H[2] = [0, 0, 1, 0, -1, 1]
    H[0] = [rho_s, 0, 0, 0, 0, 0]
    H[0] += -2 * r_s * H[1] - 2 * x_s * H[2]
    H[3] = rho_b * H[0] + np.array([0, 0, 0, 2 * r_b, 2 * x_b, -2 * x_b])
    return H


def to_si(H: FloatArray, v2_u: float, v2_c: float, v2_d: float, s: float) -> FloatArray:
    """Convert a per-unit hybrid map to per-phase SI.

    ``v2_*`` are the squared phase-voltage bases [V^2] of ``u``, ``c``, ``d``; ``s`` the
    per-phase power of one p.u.
    """
    out_scale = np.array([v2_c, s, s, v2_d])
    in_scale = np.array([v2_u, s, s, s, s, s])
    return np.asarray(H * out_scale[:, None] / in_scale[None, :], dtype=float)


def _branch_stamps(tree: PpcTree) -> tuple[Any, Any, Any, Any]:
    from pandapower.pypower.makeYbus import branch_vectors

    br = tree.ppc["branch"]
    return branch_vectors(br, br.shape[0])  # Ytt, Yff, Yft, Ytf (0 when out of service)


def ac_hybrid(tree: PpcTree, territory: Sequence[int], u: int, c: int, d: int,
              entry: int | None, pv: set[int], stamps: tuple[Any, Any, Any, Any] | None = None
              ) -> FloatArray:
    """The linearised AC hybrid map of one customer (per unit), see the module docstring.

    Parameters
    ----------
    tree : PpcTree
        After a converged power flow (voltages in ``ppc["bus"]``).
    territory : sequence of int
        The customer's ppc buses (empty when ``u == c == d``).
    u, c, d : int
        Upstream port, connection point, DG bus (ppc buses).
    entry : int or None
        ppc bus at the far end of the customer's first branch (None: no branch).
    pv : set of int
        ppc buses whose voltage magnitude a generator holds.
    stamps : optional
        ``branch_vectors`` of the ppc (computed when not given).
    """
    return port_hybrid(tree, territory, u, [c], d, entry, pv, stamps, model="ac")


def _layout_of_map(m: int) -> tuple[list[int], list[int]]:
    """Row indices of the port voltages and column indices of the port powers."""
    rows = [0] + [2 + a for a in range(1, m)]
    return rows, [1 + 2 * a for a in range(m)]


def port_hybrid(tree: PpcTree, territory: Sequence[int], u: int, ports: Sequence[int],
                d: int, entry: int | None, pv: set[int],
                stamps: tuple[Any, Any, Any, Any] | None = None, *, model: str = "ac"
                ) -> FloatArray:
    """A customer's map with ``m`` ports where its children attach (per unit).

    Rows ``(v^2_port0, P'_k, Q'_k, v^2_port1, ..., v^2_d)``; columns ``(v^2_u,
    P_port0, Q_port0, P_port1, Q_port1, ..., P_k, q_g, q_c)``. With one port this is the
    paper's ``(v'^2_k, P'_k, Q'_k, v_k^2)`` of ``(v'^2_parent, P'_ch, Q'_ch, P_k, q_g,
    q_c)``. A port at ``u`` passes its children's power through (``v^2_port = v^2_u``).
    ``model``: ``"ac"`` (the territory's AC power flow linearised) or
    ``"lindistflow"``.
    """
    m = len(ports)
    n_out, n_in = m + 3, 2 * m + 4
    rows, pcols = _layout_of_map(m)
    H = np.zeros((n_out, n_in))
    iP, iq, iqc = n_in - 3, n_in - 2, n_in - 1
    through = [a for a, b in enumerate(ports) if b == u]
    for a in through:
        H[rows[a], 0] = 1.0
        H[1, pcols[a]] += 1.0
        H[2, pcols[a] + 1] += 1.0
    if entry is None:  # the customer is a bus of its parent: u == d
        H[1, iP] -= 1.0
        H[2, iq] -= 1.0
        H[2, iqc] += 1.0
        H[-1, 0] = 1.0
        return H
    inner = [a for a in range(m) if a not in through]
    if model == "lindistflow":
        return _lindistflow_ports(tree, u, ports, d, inner, H)
    return _ac_ports(tree, territory, u, ports, d, entry, pv, stamps, inner, H)


def _lindistflow_ports(tree: PpcTree, u: int, ports: Sequence[int], d: int,
                       inner: Sequence[int], H: FloatArray) -> FloatArray:
    from pandapower.pypower.idx_brch import BR_R, BR_X, F_BUS, TAP

    br = tree.ppc["branch"]
    m = len(ports)
    rows, pcols = _layout_of_map(m)
    n_in = H.shape[1]
    iP, iq, iqc = n_in - 3, n_in - 2, n_in - 1
    for a in inner:  # lossless: everything drawn in the territory enters at u
        H[1, pcols[a]] += 1.0
        H[2, pcols[a] + 1] += 1.0
    H[1, iP] -= 1.0
    H[2, iq] -= 1.0
    H[2, iqc] += 1.0
    sinks = {pcols[a]: ports[a] for a in inner}

    def row_for(b: int) -> FloatArray:
        out = np.zeros(n_in)
        path = tree.path(u, b)
        rho = 1.0
        gam: list[tuple[float, int]] = []
        for up, down in zip(path[:-1], path[1:], strict=True):
            row = tree.branch_of[down]
            t = float(br[row, TAP].real) or 1.0
            alpha, beta = (1 / t**2, 1.0) if int(br[row, F_BUS].real) == up else (t**2, t**2)
            rho *= alpha
            gam = [(g * alpha, e) for g, e in gam] + [(beta, down)]
        out[0] = rho
        for g, down in gam:
            row = tree.branch_of[down]
            r, x = float(br[row, BR_R].real), float(br[row, BR_X].real)
            for col, sink in sinks.items():
                if down in tree.path(u, sink):
                    out[col] -= 2 * g * r
                    out[col + 1] -= 2 * g * x
            if down in tree.path(u, d):
                out[iP] += 2 * g * r
                out[iq] += 2 * g * x
                out[iqc] -= 2 * g * x
        return out

    for a in inner:
        H[rows[a]] = row_for(ports[a])
    H[-1] = row_for(d)
    return H


def _ac_ports(tree: PpcTree, territory: Sequence[int], u: int, ports: Sequence[int], d: int,
              entry: int, pv: set[int], stamps: tuple[Any, Any, Any, Any] | None,
              inner: Sequence[int], H: FloatArray) -> FloatArray:
    from pandapower.pypower.idx_brch import F_BUS
    from pandapower.pypower.idx_bus import BS, CID_P, CID_Q, CZD_P, CZD_Q, GS, PD, QD, VA, VM

    ppc = tree.ppc
    bus, br = ppc["bus"], ppc["branch"]
    base = float(ppc["baseMVA"])
    m = len(ports)
    rows, pcols = _layout_of_map(m)
    n_in = H.shape[1]
    iP, iq, iqc = n_in - 3, n_in - 2, n_in - 1
    Ytt, Yff, Yft, Ytf = _branch_stamps(tree) if stamps is None else stamps
    nodes = [u] + [b for b in territory if b != u]
    loc = {b: i for i, b in enumerate(nodes)}
    nb = len(nodes)
    Y = np.zeros((nb, nb), dtype=complex)
    for b in nodes[1:]:
        row = tree.branch_of[b]
        f = int(br[row, F_BUS].real)
        i, j = loc[f], loc[tree.parent[b] if f == b else b]
        Y[i, i] += Yff[row]
        Y[i, j] += Yft[row]
        Y[j, i] += Ytf[row]
        Y[j, j] += Ytt[row]
    for b in nodes[1:]:
        Y[loc[b], loc[b]] += (bus[b, GS].real + 1j * bus[b, BS].real) / base
    V = np.array([bus[b, VM].real * np.exp(1j * math.radians(bus[b, VA].real)) for b in nodes])
    Vm = np.abs(V)
    current = Y @ V
    Vn = V / Vm
    dS_dVm = np.diag(V) @ np.conj(Y @ np.diag(Vn)) + np.diag(np.conj(current) * Vn)
    dS_dVa = 1j * np.diag(V) @ np.conj(np.diag(current) - Y @ np.diag(V))
    for b in nodes[1:]:  # voltage-dependent loads (pandapower's ZIP model of the ppc)
        i = loc[b]
        dp = bus[b, PD].real * (bus[b, CID_P].real + 2 * bus[b, CZD_P].real * Vm[i])
        dq = bus[b, QD].real * (bus[b, CID_Q].real + 2 * bus[b, CZD_Q].real * Vm[i])
        dS_dVm[i, i] += (dp + 1j * dq) / base
    idx = list(range(1, nb))
    held = [loc[b] for b in nodes[1:] if b in pv]
    free = [i for i in idx if i not in held]
    Jx = np.block([[dS_dVa[np.ix_(idx, idx)].real, dS_dVm[np.ix_(idx, free)].real],
                   [dS_dVa[np.ix_(free, idx)].imag, dS_dVm[np.ix_(free, free)].imag]])
    inputs = np.zeros((nb, n_in), dtype=complex)
    inputs[:, 0] = dS_dVm[:, 0] / (2 * Vm[0])
    for a in inner:
        inputs[loc[ports[a]], pcols[a]] += 1.0
        inputs[loc[ports[a]], pcols[a] + 1] += 1j
    # pandapower applies the ZIP fractions of the loads at a bus to the bus's whole PQ
    # injection (sgens included, see build_bus._calc_pq_elements_and_add_on_ppc), so the
    # customer's injections at d are voltage dependent in the same way
    vd = Vm[loc[d]]
    zip_p = 1 + bus[d, CID_P].real * (vd - 1) + bus[d, CZD_P].real * (vd**2 - 1)
    zip_q = 1 + bus[d, CID_Q].real * (vd - 1) + bus[d, CZD_Q].real * (vd**2 - 1)
    inputs[loc[d], iP] -= zip_p
    inputs[loc[d], iq] -= 1j * zip_q
    inputs[loc[d], iqc] += 1j * zip_q
    Jin = np.vstack([inputs[idx].real, inputs[free].imag])
    sol = -np.linalg.solve(Jx, Jin)  # (dVa, dVm of the free buses) per input
    dVa = np.zeros((nb, n_in))
    dVm = np.zeros((nb, n_in))
    dVa[idx] = sol[:len(idx)]
    dVm[free] = sol[len(idx):]
    dVm[0, 0] = 1 / (2 * Vm[0])
    for a in inner:
        H[rows[a]] = 2 * Vm[loc[ports[a]]] * dVm[loc[ports[a]]]
    H[-1] = 2 * Vm[loc[d]] * dVm[loc[d]]
    row = tree.branch_of[entry]
    e = loc[entry]
    if int(br[row, F_BUS].real) == u:
        y_uu, y_ue = Yff[row], Yft[row]
    else:
        y_uu, y_ue = Ytt[row], Ytf[row]
    i_u = y_uu * V[0] + y_ue * V[e]
    dS = (Vn[0] * np.conj(i_u) + V[0] * np.conj(y_uu * Vn[0])) * dVm[0] \
        + V[0] * np.conj(y_ue * 1j * V[e]) * dVa[e] + V[0] * np.conj(y_ue * Vn[e]) * dVm[e]
    H[1] += dS.real
    H[2] += dS.imag
    return H


def port_to_si(H: FloatArray, vb2: FloatArray, u: int, ports: Sequence[int], d: int,
               s: float) -> FloatArray:
    """Per-unit port map to per-phase SI (``vb2``: squared phase-voltage bases)."""
    m = len(ports)
    out_scale = np.array([vb2[ports[0]], s, s] + [vb2[b] for b in ports[1:]] + [vb2[d]])
    in_scale = np.array([vb2[u]] + [s] * (2 * m + 3))
    return np.asarray(H * out_scale[:, None] / in_scale[None, :], dtype=float)


def territories(tree: PpcTree, ports: Mapping[Any, tuple[int, int, int]]
                ) -> dict[Any, tuple[list[int], int | None]]:
    """Each customer's buses and entry bus.

    Parameters
    ----------
    ports : mapping
        ``{id: (u, c, d)}`` in ppc buses.

    Returns
    -------
    dict
        ``{id: (territory buses, entry bus or None)}``.
    """
    entry: dict[Any, int | None] = {}
    for k, (u, c, d) in ports.items():
        if u != c:
            entry[k] = tree.path(u, c)[1]
        elif c != d:
            entry[k] = tree.path(c, d)[1]
        else:
            entry[k] = None
    stops = {e for e in entry.values() if e is not None}
    out: dict[Any, tuple[list[int], int | None]] = {}
    for k, e in entry.items():
        if e is None:
            out[k] = ([], None)
            continue
        buses, stack = [], [e]
        while stack:
            v = stack.pop()
            buses.append(v)
            stack.extend(ch for ch in tree.children.get(v, []) if ch not in stops)
        out[k] = (buses, e)
    return out
