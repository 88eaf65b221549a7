"""LinDistFlow on radial feeders, and the paper's inverter network as a retro_lmi model.

LinDistFlow (Baran & Wu 1989), per phase, losses neglected: for a line ``e = (i, j)``
(``i`` upstream) carrying ``P_e + j Q_e`` downstream,

    v_j^2 = v_i^2 - 2 (r_e P_e + x_e Q_e),

and ``P_e + j Q_e`` is the sum of the loads minus the injections downstream of ``e``.

The paper's subsystem ``Sigma_k`` is customer ``k`` with its DG, its branch
``Z_k = R_k + j X_k`` (connection point ``c_k`` to the customer bus) and its feeder
segment ``Z'_k = R'_k + j X'_k`` (from the connection point of its upstream customer,
or the substation, to ``c_k``). Buses without customers between connection points are
lumped (series impedances add). With ``S_k = P_k + j (q_g,k - q_c,k)`` the net
injection of customer ``k`` and ``S'_k = P'_k + j Q'_k`` the flow into segment ``k``:

    S'_k   = sum_{children c} S'_c - S_k
    v'_k^2 = v'_{parent}^2 - 2 (R'_k P'_k + X'_k Q'_k)
    v_k^2  = v'_k^2 + 2 (R_k P_k + X_k (q_g,k - q_c,k))
    tau_k q_g,k' = -q_g,k + kappa_k (vbar_k^2 - v_k^2)

All signals of the retro_lmi model are **deviations from the nominal operating point**
(references at their nominal values, DG powers at their steady state). This is what
makes the paper's disconnection ``w_j = 0`` physical: a disconnected subsystem's
neighbours see the nominal voltage and flow at the cut, not a zero voltage. Absolute
quantities are the operating point plus the deviations (:class:`FeederModel`).

Subsystem ``k``: state ``x = q_g,k`` [var]; ``v = (v'^2_parent, P'_children,
Q'_children)``; ``w = (v'^2_k, P'_k, Q'_k)``; ``r = (vbar_k^2, P_k, q_c,k)``;
``y = q_g,k``.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import BadInputError
from ..system import Network, Subsystem

__all__ = ["Customer", "FeederModel", "build_feeder_model", "sweep_voltages"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Customer:
    """One customer with a DG inverter (all quantities per phase, SI units).

    Attributes
    ----------
    id : str
        Subsystem id.
    bus : str
        Customer bus name.
    connection : str
        Connection point ``c_k`` on the feeder.
    parent : str or None
        Id of the upstream customer (None: the substation).
    r_seg_ohm, x_seg_ohm : float
        Feeder segment ``Z'_k`` (parent connection point, or substation, to ``c_k``).
    r_branch_ohm, x_branch_ohm : float
        Branch ``Z_k`` (``c_k`` to the customer bus).
    p_w : float
        Nominal net active injection ``P_k`` [W] (negative for a net load).
    qc_var : float
        Nominal reactive consumption ``q_c,k`` [var].
    tau_s : float
        Inverter time constant [s].
    kappa_var_per_v2 : float
        Droop gain ``kappa_k`` [var / V^2].
    rating_var : float
        DG reactive rating [var] (informational).
    v_ref_v : float
        Nominal voltage reference ``vbar_k`` [V].
    rho_seg, rho_branch : float
        Voltage ratios of the segment and the branch (``v_end^2 = rho v_start^2 - ...``;
        1 without transformers, ``1/n^2`` across an ``n:1`` transformer), with the
        impedances referred to the segment's and the branch's far end.
    hybrid : tuple of tuple of float, optional
        The customer's map of its interconnection signals (``(ports + 3) x (2 ports +
        4)``, see :func:`retro_lmi.grids.linearise.port_hybrid`) when it is given
        explicitly (the ``ac`` model, or several ports); the impedances above are then
        informational.
    ports : int
        Buses of the customer's part of the feeder where its children attach (1 in the
        paper's layout: the connection point).
    attach : int
        Which of its parent's ports the customer hangs from.
    """

    id: str
    bus: str
    connection: str
    parent: str | None
    r_seg_ohm: float
    x_seg_ohm: float
    r_branch_ohm: float
    x_branch_ohm: float
    p_w: float
    qc_var: float
    tau_s: float
    kappa_var_per_v2: float
    rating_var: float
    v_ref_v: float
    rho_seg: float = 1.0
    rho_branch: float = 1.0
    hybrid: tuple[tuple[float, ...], ...] | None = None
    ports: int = 1
    attach: int = 0

    def __post_init__(self) -> None:
        for name in ("r_seg_ohm", "x_seg_ohm", "r_branch_ohm", "x_branch_ohm", "p_w",
                     "qc_var", "tau_s", "kappa_var_per_v2", "rating_var", "v_ref_v"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise BadInputError(f"customer {self.id!r}: {name} == {v!r} must be finite")
        for name in ("r_seg_ohm", "x_seg_ohm", "r_branch_ohm", "x_branch_ohm"):
            if getattr(self, name) < 0:
                raise BadInputError(f"customer {self.id!r}: {name} must be >= 0")
        if not (self.tau_s > 0 and self.kappa_var_per_v2 > 0):
            raise BadInputError(f"customer {self.id!r}: tau_s and kappa must be > 0")
        if not (self.rho_seg > 0 and self.rho_branch > 0):
            raise BadInputError(f"customer {self.id!r}: voltage ratios must be > 0")
        if self.ports < 1 or self.attach < 0:
            raise BadInputError(f"customer {self.id!r}: ports >= 1 and attach >= 0")
        if self.hybrid is not None:
            h = np.asarray(self.hybrid, dtype=float)
            shape = (self.ports + 3, 2 * self.ports + 4)
            if h.shape != shape or not np.all(np.isfinite(h)):
                raise BadInputError(f"customer {self.id!r}: hybrid map must be a finite "
                                    f"{shape[0]} x {shape[1]} matrix")


    def hybrid_map(self) -> FloatArray:
        """The 4 x 6 map ``(v'^2_k, P'_k, Q'_k, v_k^2)`` of ``(v'^2_parent, P'_children,
        Q'_children, P_k, q_g, q_c)`` (deviations, per-phase SI)."""
        if self.hybrid is not None:
            return np.asarray(self.hybrid, dtype=float)
        if self.ports != 1:
            raise BadInputError(f"customer {self.id!r}: several ports need a hybrid map")
        from .linearise import lindistflow_hybrid

        return lindistflow_hybrid(self.rho_seg, self.r_seg_ohm, self.x_seg_ohm,
                                  self.rho_branch, self.r_branch_ohm, self.x_branch_ohm)


def _subsystem(c: Customer) -> Subsystem:
    """Subsystem ``k`` from its hybrid map ``H`` (rows ``w = (v'^2_k, P'_k, Q'_k, ...)``
    then ``v_k^2``; columns ``v = (v'^2_parent, P'_ch, Q'_ch, ...)`` then ``(P_k, q_g,
    q_c)``): ``tau q' = -q + kappa (vbar^2 - v_k^2)``, ``w = H[:-1] (v, r, q)``.

    In LinDistFlow (no transformer) ``A = -(1 + 2 kappa (X' + X)) / tau``,
    ``L = kappa/tau (-1, 2R', 2X')``, ``B = kappa/tau (1, -2(R' + R), 2(X' + X))``.
    """
    tau, kap = c.tau_s, c.kappa_var_per_v2
    H = c.hybrid_map()
    g = kap / tau
    nv = H.shape[1] - 3
    A = [[-(1.0 + kap * H[-1, nv + 1]) / tau]]
    L = [[-g * h for h in H[-1, :nv]]]
    B = [[g, -g * H[-1, nv], -g * H[-1, nv + 2]]]
    W = H[:-1, nv + 1:nv + 2]
    Z = H[:-1, :nv]
    U = np.column_stack([np.zeros(H.shape[0] - 1), H[:-1, nv], H[:-1, nv + 2]])
    return Subsystem(c.id, A, L, W, [[1.0]], B=B, Z=Z, U=U)


def _couplings(customers: Sequence[Customer]) -> dict[tuple[str, str], list[list[float]]]:
    by = {c.id: c for c in customers}
    cpl: dict[tuple[str, str], list[list[float]]] = {}
    for c in customers:
        if c.parent is None:
            continue
        par = by[c.parent]
        a = c.attach
        # the child receives the voltage of its port; the parent receives the child's S'
        down = np.zeros((2 * c.ports + 1, par.ports + 2))
        down[0, 0 if a == 0 else 2 + a] = 1.0
        up = np.zeros((2 * par.ports + 1, c.ports + 2))
        up[1 + 2 * a, 1] = 1.0
        up[2 + 2 * a, 2] = 1.0
        cpl[(c.id, c.parent)] = down.tolist()
        cpl[(c.parent, c.id)] = up.tolist()
    return cpl


@dataclass
class FeederModel:
    """A radial feeder with DG inverters as a retro_lmi :class:`Network` (deviations).

    Attributes
    ----------
    network : Network
        Deviation model (see the module docstring).
    customers : list of Customer
    v_substation_v : float
        Substation voltage [V] (fixed).
    q_g_nominal : ndarray
        Steady-state DG reactive powers [var] at the nominal references.
    v_nominal : ndarray
        Steady-state customer voltages [V].
    notes : list of str
        Modelling assumptions.
    warnings : list of str
        What the user should look at (for example a DG whose nominal reactive output
        exceeds its rating).
    meta : dict
        ``model`` ("lindistflow" or "ac"), ``root``, ``dg_bus_index`` and more.
    """

    network: Network
    customers: list[Customer]
    v_substation_v: float
    q_g_nominal: FloatArray = field(default_factory=lambda: np.zeros(0))
    v_nominal: FloatArray = field(default_factory=lambda: np.zeros(0))
    notes: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def kind(self) -> str:
        """``"lindistflow"`` or ``"ac"``."""
        return str(self.meta.get("model", "lindistflow"))

    def sensitivity(self) -> FloatArray:
        """The model's ``S = d(v^2)/dq_g`` [V^2/var], read back from the network.

        Every DG obeys ``tau q' = -q + kappa (vbar^2 - v^2)``, so the full network's
        closed loop is ``A_cl = -T^-1 (I + K S)`` and ``S = K^-1 (-T A_cl - I)``; this is
        how a script recovers it from the written system file (``kappa_i = tau_i
        B_i[0, 0]``).
        """
        tau = np.array([c.tau_s for c in self.customers])
        kap = np.array([c.kappa_var_per_v2 for c in self.customers])
        a_cl = self.network.subnetwork().A_cl
        return np.asarray((-tau[:, None] * a_cl - np.eye(len(tau))) / kap[:, None],
                          dtype=float)

    def reference_sensitivities(self) -> tuple[FloatArray, FloatArray]:
        """``d(v^2)/dP`` and ``d(v^2)/dq_c`` (N x N) of the network, like
        :meth:`sensitivity` (``B_cl = T^-1 K (E_vbar - d(v^2)/dr)``)."""
        tau = np.array([c.tau_s for c in self.customers])
        kap = np.array([c.kappa_var_per_v2 for c in self.customers])
        b_cl = self.network.subnetwork().B_cl
        dv = -(tau / kap)[:, None] * b_cl
        return np.asarray(dv[:, 1::3], dtype=float), np.asarray(dv[:, 2::3], dtype=float)

    @property
    def ids(self) -> list[str]:
        """Customer (subsystem) ids."""
        return [c.id for c in self.customers]

    @property
    def reference_nominal(self) -> dict[str, FloatArray]:
        """Nominal references ``r_k = (vbar_k^2, P_k, q_c,k)`` (absolute)."""
        return {c.id: np.array([c.v_ref_v**2, c.p_w, c.qc_var]) for c in self.customers}

    def structural_certificate(self) -> dict[str, Any]:
        """The radial-feeder argument for Assumption 1, checked on this model.

        For a sub-network ``I`` the disconnected subsystems' signals are held at their
        nominal values, so ``Sigma_I`` splits into islands that are feeders of their
        own. On an island LinDistFlow gives ``v_k^2 = 2 sum_j S_kj q_g,j + ...``. Refer
        every impedance through the transformers' ratios to one voltage base
        (``b_k^2`` = the product of the ratios ``rho`` on the path of ``k``): then
        ``S = diag(b^2) X``, ``X_kj = sum_e x_e [e on path k][e on path j]`` the shared
        referred path reactance (the transformer's reactance, upstream of every
        customer, included), a positive semidefinite matrix. The island's state matrix
        is ``-T^-1 (I + K diag(b^2) 2X) = -T^-1 D (D^-1 + 2X)`` with ``D = K diag(b^2)``
        positive diagonal and ``D^-1 + 2X`` positive definite: its eigenvalues are real
        and negative. Hence every ``A_cl(I)`` is Hurwitz. ``I - Z_I M_II`` is unit
        triangular after ordering (voltages flow downstream, powers upstream, no
        cycle), so every ``Sigma_I`` is well-posed. Conditions: LinDistFlow, a tree,
        ``tau_k > 0``, ``kappa_k > 0``, reactances ``>= 0``, ratios ``> 0``. The ``ac``
        model has losses and charging in its maps: the argument does not apply; use
        ``retro-lmi check`` (the general certificates and the exact check).

        Returns
        -------
        dict
            ``holds`` (bool), ``conditions`` (name -> bool), ``argument`` (str).
        """
        cond = {
            "LinDistFlow model": self.kind == "lindistflow",
            "radial (tree of customers)": all(
                c.parent is None or c.parent in self.ids for c in self.customers),
            "tau_k > 0": all(c.tau_s > 0 for c in self.customers),
            "kappa_k > 0": all(c.kappa_var_per_v2 > 0 for c in self.customers),
            "reactances >= 0": all(c.x_seg_ohm >= 0 and c.x_branch_ohm >= 0
                                   for c in self.customers),
            "voltage ratios > 0": all(c.rho_seg > 0 and c.rho_branch > 0
                                      for c in self.customers),
        }
        return {"holds": all(cond.values()), "conditions": cond,
                "argument": "island state matrix -T^-1 D (D^-1 + 2 X), D = K diag(b^2) "
                            "positive diagonal, X = shared referred path reactance (PSD, "
                            "the transformer's included): real negative spectrum; I - Z M "
                            "unit triangular (well-posed)"}

    def squared_voltages(self, q_g: FloatArray, *, p_w: FloatArray | None = None,
                         qc_var: FloatArray | None = None) -> FloatArray:
        """Absolute squared customer voltages ``v_k^2`` for DG powers ``q_g``.

        LinDistFlow: the customers' own injections only (add
        ``meta["background_v2"]`` for the other loads). ``ac``: the linearisation
        at the operating point, everything included (``background_v2`` is 0).
        """
        p0 = np.array([c.p_w for c in self.customers])
        qc0 = np.array([c.qc_var for c in self.customers])
        p = p0 if p_w is None else np.asarray(p_w, dtype=float)
        qc = qc0 if qc_var is None else np.asarray(qc_var, dtype=float)
        if any(c.hybrid is not None for c in self.customers):  # linear about nominal
            s_p, s_qc = self.reference_sensitivities()
            return np.asarray(self.v_nominal**2 + self.sensitivity() @ (
                np.asarray(q_g, dtype=float) - self.q_g_nominal) + s_p @ (p - p0)
                + s_qc @ (qc - qc0), dtype=float)
        return _customer_v2(self.customers, self.v_substation_v, p, np.asarray(q_g) - qc)

    def voltages_from_simulation(self, result: Any) -> FloatArray:
        """Absolute customer voltages ``(K, N)`` [V] along a simulation of the network.

        Uses each subsystem's own signals, ``v_k^2 = rho_b v'^2_k + 2 R_k P_k
        + 2 X_k (q_g,k - q_c,k)``, in deviations: ``dv_k^2 = rho_b dw_k[0] + 2 X_k
        dq_g,k`` (references ``P_k``, ``q_c,k`` at nominal), so it is also defined for
        disconnected (islanded) subsystems. With explicit hybrid maps (the ``ac`` model,
        or customers with several ports) the same comes from the maps with the inputs
        ``v = M w`` of the full network.
        """
        w = np.asarray(result.w)
        x = np.asarray(result.x)
        if all(c.hybrid is None for c in self.customers):
            dv2 = np.column_stack([c.rho_branch * w[:, 3 * k] + 2 * c.x_branch_ohm * x[:, k]
                                   for k, c in enumerate(self.customers)])
            return self.voltages_from_deviation(dv2)
        # v_k^2 = H[-1] (v, r, q) with the inputs v = M w (the full network connected;
        # references at nominal)
        st = self.network.stacked
        v = w @ np.asarray(st["M"]).T
        off = self.network.offsets
        cols = []
        for k, c in enumerate(self.customers):
            H = c.hybrid_map()
            nv = H.shape[1] - 3
            vk = v[:, off["p"][k]:off["p"][k + 1]]
            cols.append(vk @ H[-1, :nv] + H[-1, nv + 1] * x[:, k])
        return self.voltages_from_deviation(np.column_stack(cols))

    def voltages_from_deviation(self, dv2: FloatArray) -> FloatArray:
        """Absolute voltages from squared-voltage deviations (``(K, N)`` or ``(N,)``)."""
        return np.sqrt(np.maximum(np.asarray(self.v_nominal) ** 2 + dv2, 0.0))


def _customer_v2(customers: Sequence[Customer], v0: float, p: FloatArray,
                 qnet: FloatArray) -> FloatArray:
    """Squared customer voltages from net injections ``p + j qnet`` (tree recursion)."""
    ids = [c.id for c in customers]
    idx = {k: i for i, k in enumerate(ids)}
    children: dict[str | None, list[int]] = {}
    for i, c in enumerate(customers):
        children.setdefault(c.parent, []).append(i)
    # downstream flow into each segment: S'_k = sum children S'_c - S_k
    P = np.zeros(len(ids))
    Q = np.zeros(len(ids))

    def flow(i: int) -> tuple[float, float]:
        ps, qs = -p[i], -qnet[i]
        for ch in children.get(ids[i], []):
            a, b = flow(ch)
            ps += a
            qs += b
        P[i], Q[i] = ps, qs
        return ps, qs

    for root in children.get(None, []):
        flow(root)
    vp2 = np.zeros(len(ids))
    v2 = np.zeros(len(ids))
    for i, c in enumerate(customers):  # parents come first (ordered)
        up = v0**2 if c.parent is None else vp2[idx[c.parent]]
        vp2[i] = c.rho_seg * up - 2 * (c.r_seg_ohm * P[i] + c.x_seg_ohm * Q[i])
        v2[i] = c.rho_branch * vp2[i] + 2 * (c.r_branch_ohm * p[i] + c.x_branch_ohm * qnet[i])
    return v2


def build_feeder_model(customers: Sequence[Customer], *, v_substation_v: float = 230.0,
                       name: str = "feeder", notes: Sequence[str] = (),
                       background_v2: Sequence[float] | None = None) -> FeederModel:
    """Build the retro_lmi network and the nominal operating point of a feeder.

    Parameters
    ----------
    customers : sequence of Customer
        Parents must come before their children.
    v_substation_v : float
    name : str
    notes : sequence of str
    background_v2 : sequence of float, optional
        Constant change of each customer's squared voltage caused by loads that are not
        customers (they shift the operating point, not the deviation dynamics).

    Returns
    -------
    FeederModel

    Examples
    --------
    >>> c = Customer("dg1", "b1", "b1", None, 0.1, 0.05, 0.0, 0.0, -1e3, 300.0, 1.0,
    ...              0.05, 1e3, 230.0)
    >>> m = build_feeder_model([c])
    >>> m.network.N, round(float(m.v_nominal[0]), 3) < 230.0
    (1, True)
    """
    seen: set[str] = set()
    for c in customers:
        if c.parent is not None and c.parent not in seen:
            raise BadInputError(f"customer {c.id!r}: parent {c.parent!r} must come first")
        if c.id in seen:
            raise BadInputError(f"duplicate customer id {c.id!r}")
        seen.add(c.id)
    net = Network(tuple(_subsystem(c) for c in customers), _couplings(customers), name=name)
    # steady state: q = kappa (vbar^2 - v^2(q)), v^2 affine in q
    kap = np.array([c.kappa_var_per_v2 for c in customers])
    vbar2 = np.array([c.v_ref_v**2 for c in customers])
    p = np.array([c.p_w for c in customers])
    qc = np.array([c.qc_var for c in customers])
    n = len(customers)
    bg = np.zeros(n) if background_v2 is None else np.asarray(background_v2, dtype=float)
    base = _customer_v2(customers, v_substation_v, p, -qc) + bg
    Bm = np.column_stack([_customer_v2(customers, v_substation_v, p, np.eye(n)[k] - qc) + bg
                          - base for k in range(n)])
    q = np.linalg.solve(np.eye(n) + kap[:, None] * Bm, kap * (vbar2 - base))
    v2 = base + Bm @ q
    model = FeederModel(net, list(customers), float(v_substation_v), q, np.sqrt(v2),
                        list(notes))
    model.meta["background_v2"] = bg
    return model


def sweep_voltages(buses: Sequence[Hashable],
                   lines: Sequence[tuple[Hashable, Hashable, float, float]],
                   root: Hashable, v_root_v: float,
                   injections: Mapping[Any, complex]) -> dict[Any, float]:
    """LinDistFlow voltages at every bus of a radial network (backward/forward sweep).

    Parameters
    ----------
    buses : sequence of str
    lines : sequence of (from, to, r_ohm, x_ohm)
        The tree's edges (any orientation).
    root : str
        Substation bus.
    v_root_v : float
    injections : mapping
        ``{bus: P + jQ}`` net injections [W, var] per phase (loads negative).

    Returns
    -------
    dict
        ``{bus: voltage [V]}``.

    Examples
    --------
    >>> v = sweep_voltages(["a", "b"], [("a", "b", 0.1, 0.0)], "a", 230.0, {"b": -1000})
    >>> round(v["b"] ** 2, 6) == round(230.0**2 - 2 * 0.1 * 1000, 6)
    True
    """
    import networkx as nx

    g = nx.Graph()
    g.add_nodes_from(buses)
    for a, b, r, x in lines:
        g.add_edge(a, b, r=r, x=x)
    if not nx.is_tree(g):
        raise BadInputError("sweep_voltages needs a radial (tree) network")
    order = list(nx.bfs_tree(g, root))
    parent = {v: u for u, v in nx.bfs_edges(g, root)}
    P = {b: -injections.get(b, 0).real for b in buses}
    Q = {b: -injections.get(b, 0).imag for b in buses}
    for b in reversed(order):  # accumulate downstream demand
        if b in parent:
            P[parent[b]] += P[b]
            Q[parent[b]] += Q[b]
    v2 = {root: v_root_v**2}
    for b in order[1:]:
        e = g.edges[parent[b], b]
        v2[b] = v2[parent[b]] - 2 * (e["r"] * P[b] + e["x"] * Q[b])
    return {b: math.sqrt(max(v, 0.0)) for b, v in v2.items()}
