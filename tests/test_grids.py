"""Tests for ``retro_lmi.grids``: LinDistFlow inverter networks from pandapower nets.

Every expected value is computed here independently of the code under test:

* the subsystem matrices of a two-customer feeder are derived by hand from the
  LinDistFlow equations (in deviation variables);
* voltages come from the closed form of LinDistFlow on a tree,
  ``v_j^2 = v_0^2 + 2 sum_b (R_jb P_b + X_jb Q_b)`` with ``R_jb``, ``X_jb`` the resistance
  and reactance shared by the root paths of buses ``j`` and ``b`` (``P_b + j Q_b`` the
  net per-phase injection at ``b``), assembled from the pandapower line table;
* DG steady states solve ``q = kappa (vbar^2 - v^2(q))`` with that closed form;
* the AC reference is ``pandapower.runpp`` on a net built here.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from retro_lmi.exceptions import BadInputError

pp = pytest.importorskip("pandapower")
pn = pytest.importorskip("pandapower.networks")

from retro_lmi.grids import (  # noqa: E402
    cigre_lv_five,
    feeder_from_pandapower,
    sweep_voltages,
    validate_against_runpp,
)
from retro_lmi.resilience import check_brute_force, check_exact  # noqa: E402

V0 = 230.0  # substation / reference phase voltage used in the hand-built nets


# ============================================================ independent LinDistFlow
class ClosedForm:
    """LinDistFlow on the in-service lines of a radial pandapower feeder (closed form)."""

    def __init__(self, net, root: int) -> None:
        g = nx.Graph()
        for _, ln in net.line.iterrows():
            if not bool(ln.in_service):
                continue
            par = float(ln.parallel)
            g.add_edge(int(ln.from_bus), int(ln.to_bus),
                       r=float(ln.r_ohm_per_km) * float(ln.length_km) / par,
                       x=float(ln.x_ohm_per_km) * float(ln.length_km) / par)
        self.tree = g.subgraph(nx.node_connected_component(g, root)).copy()
        assert nx.is_tree(self.tree)
        self.root = root
        self.buses = sorted(self.tree.nodes)
        self._edges = {}
        for b in self.buses:
            path = nx.shortest_path(self.tree, root, b)
            self._edges[b] = {frozenset(e) for e in zip(path[:-1], path[1:], strict=True)}

    def shared(self, a: int, b: int) -> tuple[float, float]:
        """Resistance and reactance shared by the root paths of ``a`` and ``b``."""
        common = self._edges[a] & self._edges[b]
        r = sum(self.tree.edges[tuple(e)]["r"] for e in common)
        x = sum(self.tree.edges[tuple(e)]["x"] for e in common)
        return r, x

    def X(self, buses) -> np.ndarray:  # noqa: N802
        return np.array([[self.shared(a, b)[1] for b in buses] for a in buses])

    def v2(self, v0: float, injections: dict[int, complex], buses=None) -> np.ndarray:
        """Squared voltages at ``buses`` (default: all) for net injections [W, var]."""
        buses = self.buses if buses is None else buses
        out = []
        for j in buses:
            s = v0**2
            for b, inj in injections.items():
                r, x = self.shared(j, b)
                s += 2.0 * (r * inj.real + x * inj.imag)
            out.append(s)
        return np.array(out)


def load_injections(net, buses) -> dict[int, complex]:
    """Per-phase net injections of the loads [W + j var] on ``buses`` (loads negative)."""
    out: dict[int, complex] = {}
    for _, ld in net.load.iterrows():
        b = int(ld.bus)
        if bool(ld.in_service) and b in buses:
            s = -complex(float(ld.p_mw), float(ld.q_mvar)) * float(ld.scaling) * 1e6 / 3.0
            out[b] = out.get(b, 0) + s
    return out


def with_dgs(inj: dict[int, complex], dg_bus: list[int], q_g) -> dict[int, complex]:
    out = dict(inj)
    for b, q in zip(dg_bus, q_g, strict=True):
        out[b] = out.get(b, 0) + 1j * float(q)
    return out


def fixed_point(cf: ClosedForm, v0: float, inj: dict[int, complex], dg_bus: list[int],
                kappa, vbar2) -> np.ndarray:
    """Absolute DG steady state ``q = kappa (vbar^2 - v^2(q))`` (LinDistFlow closed form).

    ``v^2(q) = base + 2 X q`` with ``X`` the shared path reactances of the DG buses.
    """
    kappa = np.asarray(kappa, dtype=float)
    base = cf.v2(v0, inj, dg_bus)
    G = 2.0 * cf.X(dg_bus)
    return np.linalg.solve(np.eye(len(dg_bus)) + kappa[:, None] * G,
                           kappa * (np.asarray(vbar2, dtype=float) - base))


def model_bus_index(model) -> list[int]:
    """DG bus indices in the model's (network) order."""
    return [int(model.meta["dg_bus_index"][c.id]) for c in model.customers]


# ============================================================ two-customer feeder
# B0 -- B1 -- B2 on the feeder, C1 off B1, C2 off B2 (r, x per km, length km)
LINES_2 = {("B0", "B1"): (0.20, 0.08, 0.10), ("B1", "C1"): (0.50, 0.10, 0.04),
           ("B1", "B2"): (0.30, 0.07, 0.20), ("B2", "C2"): (0.80, 0.09, 0.05)}
LOADS_2 = {"C1": (0.012, 0.004), "C2": (0.009, 0.0025)}  # p_mw, q_mvar (three-phase)
TAU_2 = (0.5, 2.0)
KAPPA_2 = (0.02, 0.05)


def two_customer_net():
    net = pp.create_empty_network()
    bus = {n: pp.create_bus(net, 0.4, name=n) for n in ("B0", "B1", "B2", "C1", "C2")}
    for (a, b), (r, x, length) in LINES_2.items():
        pp.create_line_from_parameters(net, bus[a], bus[b], length_km=length,
                                       r_ohm_per_km=r, x_ohm_per_km=x, c_nf_per_km=0.0,
                                       max_i_ka=1.0, name=f"{a}-{b}")
    for b, (p, q) in LOADS_2.items():
        pp.create_load(net, bus[b], p_mw=p, q_mvar=q)
    pp.create_ext_grid(net, bus["B0"], vm_pu=1.0)
    return net, bus


def build_two(net, **kw):
    args = {"root": "B0", "connections": ["B1", "B2"], "tau_s": list(TAU_2),
            "model": "lindistflow",
            "kappa_var_per_v2": list(KAPPA_2), "v_ref_v": V0, "v_substation_v": V0}
    args.update(kw)
    return feeder_from_pandapower(net, ["C1", "C2"], **args)


@pytest.fixture(scope="module")
def two():
    net, bus = two_customer_net()
    return net, bus, build_two(net)


def _z(a: str, b: str) -> tuple[float, float]:
    r, x, length = LINES_2[(a, b)]
    return r * length, x * length


def test_two_customer_per_phase_conversion_and_impedances(two):
    _, _, model = two
    c1, c2 = model.customers
    assert [c.id for c in model.customers] == ["dg1", "dg2"]
    assert (c1.bus, c1.connection, c1.parent) == ("C1", "B1", None)
    assert (c2.bus, c2.connection, c2.parent) == ("C2", "B2", "dg1")
    for c, name in ((c1, "C1"), (c2, "C2")):
        p_mw, q_mvar = LOADS_2[name]
        assert_allclose(c.p_w, -1e6 * p_mw / 3, rtol=1e-12, atol=0)
        assert_allclose(c.qc_var, 1e6 * q_mvar / 3, rtol=1e-12, atol=0)
    assert_allclose([c1.r_seg_ohm, c1.x_seg_ohm], _z("B0", "B1"), rtol=1e-12, atol=0)
    assert_allclose([c1.r_branch_ohm, c1.x_branch_ohm], _z("B1", "C1"), rtol=1e-12, atol=0)
    assert_allclose([c2.r_seg_ohm, c2.x_seg_ohm], _z("B1", "B2"), rtol=1e-12, atol=0)
    assert_allclose([c2.r_branch_ohm, c2.x_branch_ohm], _z("B2", "C2"), rtol=1e-12, atol=0)
    assert_allclose([c1.tau_s, c2.tau_s], TAU_2, rtol=0, atol=0)
    assert_allclose([c1.kappa_var_per_v2, c2.kappa_var_per_v2], KAPPA_2, rtol=0, atol=0)
    assert model.v_substation_v == V0
    assert_allclose(model.reference_nominal["dg2"], [V0**2, c2.p_w, c2.qc_var], rtol=1e-15)


def test_two_customer_hand_derived_matrices(two):
    """A, L, B, W, Z, U, C and M_12, M_21 derived by hand from LinDistFlow.

    Deviations. x = q_g; v = (v'^2_parent, P'_ch, Q'_ch); r = (vbar^2, P, q_c).
      P'_k    = P'_ch - P
      Q'_k    = Q'_ch - (q_g - q_c)
      v'^2_k  = v'^2_par - 2 R' P'_k - 2 X' Q'_k
              = v'^2_par - 2R' P'_ch - 2X' Q'_ch + 2X' q_g + 2R' P - 2X' q_c
      v^2_k   = v'^2_k + 2 R P + 2 X (q_g - q_c)
      tau q_g' = -q_g + kappa (vbar^2 - v^2_k)
    """
    _, _, model = two
    net = model.network
    zs = [(_z("B0", "B1"), _z("B1", "C1")), (_z("B1", "B2"), _z("B2", "C2"))]
    for k, sid in enumerate(("dg1", "dg2")):
        (Rs, Xs), (Rb, Xb) = zs[k]
        tau, kap = TAU_2[k], KAPPA_2[k]
        g = kap / tau
        # dv^2_k/dq_g = 2X' + 2X, so dq_g'/dq_g = (-1 - kappa (2X' + 2X)) / tau
        A = [[(-1.0 - 2.0 * kap * (Xs + Xb)) / tau]]
        # -kappa/tau * dv^2_k / d(v'^2_par, P'_ch, Q'_ch) = -g * (1, -2R', -2X')
        L = [[-g, 2.0 * g * Rs, 2.0 * g * Xs]]
        # d/d(vbar^2, P, q_c): g * (1, -(2R' + 2R), +(2X' + 2X))
        B = [[g, -2.0 * g * (Rs + Rb), 2.0 * g * (Xs + Xb)]]
        W = [[2.0 * Xs], [0.0], [-1.0]]
        Z = [[1.0, -2.0 * Rs, -2.0 * Xs], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        U = [[0.0, 2.0 * Rs, -2.0 * Xs], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]
        s = net[sid]
        for name, expected in (("A", A), ("L", L), ("B", B), ("W", W), ("Z", Z),
                               ("U", U), ("C", [[1.0]])):
            assert_allclose(getattr(s, name), expected, rtol=1e-12, atol=1e-15,
                            err_msg=f"{sid}.{name}")
        assert_allclose(s.E, np.zeros((1, 3)), rtol=0, atol=0)
        assert_allclose(s.D, np.zeros((1, 3)), rtol=0, atol=0)
    # dg2's v'^2_parent is dg1's v'^2; dg1's children flows are dg2's (P', Q')
    M21 = [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    M12 = [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert set(net.couplings) == {("dg1", "dg2"), ("dg2", "dg1")}
    assert_allclose(net.couplings[("dg2", "dg1")], M21, rtol=0, atol=0)
    assert_allclose(net.couplings[("dg1", "dg2")], M12, rtol=0, atol=0)


def test_two_customer_closed_loop_matches_shared_reactance(two):
    """A_cl(full) = -T^-1 (I + 2 K X), X the shared path reactances of C1, C2;
    alone, Sigma_2 sees nominal (zero-deviation) signals at the cut."""
    _, _, model = two
    Xs1, Xb1 = _z("B0", "B1")[1], _z("B1", "C1")[1]
    Xs2, Xb2 = _z("B1", "B2")[1], _z("B2", "C2")[1]
    X = np.array([[Xs1 + Xb1, Xs1], [Xs1, Xs1 + Xs2 + Xb2]])
    T, K = np.diag(TAU_2), np.diag(KAPPA_2)
    expected = -np.linalg.solve(T, np.eye(2) + 2 * K @ X)
    assert_allclose(model.network.subnetwork().A_cl, expected, rtol=1e-12, atol=1e-15)
    alone = -(1 + 2 * KAPPA_2[1] * (Xs2 + Xb2)) / TAU_2[1]
    assert_allclose(model.network.subnetwork(["dg2"]).A_cl, [[alone]], rtol=1e-12,
                    atol=1e-15)


def test_two_customer_nominal_steady_state(two):
    net, bus, model = two
    cf = ClosedForm(net, bus["B0"])
    dg = [bus["C1"], bus["C2"]]
    inj = load_injections(net, cf.buses)
    q = fixed_point(cf, V0, inj, dg, KAPPA_2, [V0**2, V0**2])
    assert_allclose(model.q_g_nominal, q, rtol=1e-9, atol=1e-9)
    v2 = cf.v2(V0, with_dgs(inj, dg, q), dg)
    assert_allclose(model.v_nominal, np.sqrt(v2), rtol=1e-12, atol=1e-9)
    # the fixed point itself, with our own voltages
    assert_allclose(model.q_g_nominal, np.array(KAPPA_2) * (V0**2 - v2), rtol=1e-9,
                    atol=1e-9)


def _deviation_steady_state(model, sid: str, d_vbar2: float) -> np.ndarray:
    """Steady state of the deviation model for a step of vbar^2 at ``sid``."""
    sub = model.network.subnetwork()
    dr = np.zeros(sub.B_cl.shape[1])
    dr[3 * model.network.index[sid]] = d_vbar2
    return -np.linalg.solve(sub.A_cl, sub.B_cl @ dr)


def test_two_customer_reference_step_matches_absolute_fixed_points(two):
    net, bus, model = two
    cf = ClosedForm(net, bus["B0"])
    dg = [bus["C1"], bus["C2"]]
    inj = load_injections(net, cf.buses)
    q0 = fixed_point(cf, V0, inj, dg, KAPPA_2, [V0**2, V0**2])
    q1 = fixed_point(cf, V0, inj, dg, KAPPA_2, [V0**2, (V0 + 1) ** 2])
    dq = _deviation_steady_state(model, "dg2", (V0 + 1) ** 2 - V0**2)
    assert_allclose(dq, q1 - q0, rtol=1e-9, atol=1e-9)
    assert dq[1] > 0  # raising dg2's reference makes it produce more reactive power


def test_sweep_voltages_hand_values(two):
    """sweep_voltages on the two-customer feeder, downstream sums written out by hand."""
    net, _, _ = two
    lines = [(a, b, *_z(a, b)) for a, b in LINES_2]
    s1, s2 = complex(-3000.0, 500.0), complex(-2000.0, -700.0)
    v = sweep_voltages(["B0", "B1", "B2", "C1", "C2"], lines, "B0", V0, {"C1": s1, "C2": s2})
    r01, x01 = _z("B0", "B1")
    r1c, x1c = _z("B1", "C1")
    r12, x12 = _z("B1", "B2")
    r2c, x2c = _z("B2", "C2")
    d1, d2 = -s1, -s2  # demands
    vb1 = V0**2 - 2 * (r01 * (d1 + d2).real + x01 * (d1 + d2).imag)
    vc1 = vb1 - 2 * (r1c * d1.real + x1c * d1.imag)
    vb2 = vb1 - 2 * (r12 * d2.real + x12 * d2.imag)
    vc2 = vb2 - 2 * (r2c * d2.real + x2c * d2.imag)
    got = [v[b] ** 2 for b in ("B0", "B1", "C1", "B2", "C2")]
    assert_allclose(got, [V0**2, vb1, vc1, vb2, vc2], rtol=1e-12, atol=1e-9)


# ============================================================ random radial feeders
def random_feeder(seed: int, *, n_bus: int | None = None, all_junctions_dg: bool = True):
    """A random Pruefer tree as a 0.4 kV pandapower net, root bus 0.

    With ``all_junctions_dg`` every bus with two or more children carries a DG (so every
    branching point of the feeder is a connection point); other DGs are random.
    Returns (net, dg bus indices, tau, kappa).
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(6, 14)) if n_bus is None else n_bus
    tree = nx.from_prufer_sequence(rng.integers(0, n, size=n - 2).tolist())
    net = pp.create_empty_network()
    for k in range(n):
        pp.create_bus(net, 0.4, name=f"n{k}", index=k)
    for a, b in tree.edges:
        pp.create_line_from_parameters(net, a, b, length_km=float(rng.uniform(0.02, 0.1)),
                                       r_ohm_per_km=float(rng.uniform(0.1, 0.9)),
                                       x_ohm_per_km=float(rng.uniform(0.05, 0.3)),
                                       c_nf_per_km=0.0, max_i_ka=1.0)
    for k in range(1, n):
        if rng.random() < 0.8:
            pp.create_load(net, k, p_mw=float(rng.uniform(0.002, 0.02)),
                           q_mvar=float(rng.uniform(0.0, 0.008)))
    pp.create_ext_grid(net, 0, vm_pu=1.0)
    rooted = nx.bfs_tree(tree, 0)
    junctions = {b for b in rooted if b != 0 and rooted.out_degree(b) >= 2}
    others = [b for b in range(1, n) if b not in junctions]
    extra = rng.choice(others, size=int(rng.integers(1, max(2, len(others) // 2 + 1))),
                       replace=False).tolist()
    dg = sorted((junctions if all_junctions_dg else set()) | set(extra))
    tau = rng.uniform(0.2, 3.0, size=len(dg))
    kappa = rng.uniform(0.005, 0.1, size=len(dg))
    return net, dg, tau, kappa


def build_random(net, dg, tau, kappa):
    return feeder_from_pandapower(net, dg, tau_s=tau.tolist(), kappa_var_per_v2=kappa.tolist(),
                                  v_ref_v=V0, v_substation_v=V0, model="lindistflow")


def _model_params(model, dg, tau, kappa):
    """tau, kappa in the model's order (it may reorder the DG buses)."""
    pos = {b: k for k, b in enumerate(dg)}
    order = [pos[b] for b in model_bus_index(model)]
    return tau[order], kappa[order]


RANDOM_SEEDS = list(range(12))


@pytest.fixture(scope="module")
def random_feeders():
    out = []
    for seed in RANDOM_SEEDS:
        net, dg, tau, kappa = random_feeder(seed)
        out.append((seed, net, dg, tau, kappa, build_random(net, dg, tau, kappa)))
    return out


def test_random_feeders_voltages_match_closed_form(random_feeders):
    for seed, net, _, _, _, model in random_feeders:
        cf = ClosedForm(net, 0)
        bus = model_bus_index(model)
        inj = load_injections(net, cf.buses)
        rng = np.random.default_rng(1000 + seed)
        q = rng.uniform(-3000, 3000, size=len(bus))
        ours = model.squared_voltages(q) + model.meta["background_v2"]
        expected = cf.v2(V0, with_dgs(inj, bus, q), bus)
        assert_allclose(ours, expected, rtol=1e-11, atol=1e-7, err_msg=f"seed {seed}")
        # sweep_voltages at every bus
        lines = [(a, b, d["r"], d["x"]) for a, b, d in cf.tree.edges(data=True)]
        full = with_dgs(inj, bus, q)
        v = sweep_voltages(cf.buses, lines, 0, V0, full)
        assert set(v) == set(cf.buses)
        assert_allclose([v[b] for b in cf.buses], np.sqrt(cf.v2(V0, full)), rtol=1e-12,
                        atol=1e-9, err_msg=f"seed {seed}")


def test_random_feeders_closed_loop_matrix(random_feeders):
    """A_cl(full) = -T^-1 (I + 2 K X) with X the shared path reactances of the DG buses."""
    for seed, net, dg, tau, kappa, model in random_feeders:
        cf = ClosedForm(net, 0)
        t, k = _model_params(model, dg, tau, kappa)
        X = cf.X(model_bus_index(model))
        expected = -(np.eye(len(t)) + 2 * k[:, None] * X) / t[:, None]
        assert_allclose(model.network.subnetwork().A_cl, expected, rtol=1e-10, atol=1e-12,
                        err_msg=f"seed {seed}")


def test_random_feeders_steady_state_fixed_point(random_feeders):
    for seed, net, dg, tau, kappa, model in random_feeders:
        cf = ClosedForm(net, 0)
        bus = model_bus_index(model)
        _, k = _model_params(model, dg, tau, kappa)
        inj = load_injections(net, cf.buses)
        q = model.q_g_nominal
        v2 = cf.v2(V0, with_dgs(inj, bus, q), bus)
        scale = float(np.max(k)) * V0**2
        assert_allclose(q - k * (V0**2 - v2), 0.0, rtol=0, atol=1e-10 * scale,
                        err_msg=f"seed {seed}")
        assert_allclose(model.v_nominal, np.sqrt(v2), rtol=1e-11, atol=1e-8)


def test_random_feeders_reference_step(random_feeders):
    """Deviation steady state for vbar_j: 230 -> 231 V equals the difference of the two
    absolute LinDistFlow fixed points."""
    for seed, net, dg, tau, kappa, model in random_feeders:
        cf = ClosedForm(net, 0)
        bus = model_bus_index(model)
        _, k = _model_params(model, dg, tau, kappa)
        inj = load_injections(net, cf.buses)
        j = seed % len(bus)
        vbar = np.full(len(bus), V0)
        q0 = fixed_point(cf, V0, inj, bus, k, vbar**2)
        vbar[j] += 1.0
        q1 = fixed_point(cf, V0, inj, bus, k, vbar**2)
        dq = _deviation_steady_state(model, model.customers[j].id, (V0 + 1) ** 2 - V0**2)
        assert_allclose(dq, q1 - q0, rtol=1e-8, atol=1e-8 * np.max(np.abs(q1 - q0)),
                        err_msg=f"seed {seed}")


@pytest.mark.parametrize("seed", range(20, 30))
def test_structural_certificate_never_false(seed):
    """Random feeders, random DGs (any placement), random positive tau, kappa: the
    certificate's 'holds' is confirmed by the exact check, and the full closed loop has
    a real negative spectrum (-T^-1 K (K^-1 + 2X))."""
    net, dg, tau, kappa = random_feeder(seed, all_junctions_dg=bool(seed % 2))
    model = build_random(net, dg, tau, kappa)
    cert = model.structural_certificate()
    assert cert["holds"] is True
    assert all(cert["conditions"].values())
    rep = check_exact(model.network)
    assert rep.holds and rep.well_posed
    assert rep.worst_abscissa < 0
    ev = np.linalg.eigvals(model.network.subnetwork().A_cl)
    assert np.max(np.abs(ev.imag)) <= 1e-9 * np.max(np.abs(ev))
    assert np.all(ev.real < 0)


# ============================================================ known bugs (xfail)
def _junction_without_connection_net():
    """B0 - K - J1 - {a1, b1};  K - J2 - {a2, b2}. K branches but carries no DG and
    (with the default rule) is nobody's connection point."""
    net = pp.create_empty_network()
    names = ["B0", "K", "J1", "a1", "b1", "J2", "a2", "b2"]
    bus = {nm: pp.create_bus(net, 0.4, name=nm) for nm in names}
    for a, b in [("B0", "K"), ("K", "J1"), ("J1", "a1"), ("J1", "b1"), ("K", "J2"),
                 ("J2", "a2"), ("J2", "b2")]:
        pp.create_line_from_parameters(net, bus[a], bus[b], length_km=0.1, r_ohm_per_km=0.5,
                                       x_ohm_per_km=0.2, c_nf_per_km=0.0, max_i_ka=1.0)
    for nm in ["a1", "b1", "a2", "b2"]:
        pp.create_load(net, bus[nm], p_mw=0.01, q_mvar=0.003)
    pp.create_ext_grid(net, bus["B0"])
    return net, bus


def _shared_x(net, root, buses):
    g = nx.Graph()
    for _, ln in net.line[net.line.in_service].iterrows():
        g.add_edge(int(ln.from_bus), int(ln.to_bus),
                   x=float(ln.x_ohm_per_km) * float(ln.length_km))
    paths = [set(map(frozenset, nx.utils.pairwise(nx.shortest_path(g, root, b))))
             for b in buses]
    return np.array([[sum(g.edges[tuple(e)]["x"] for e in a & b) for b in paths]
                     for a in paths])


def test_junction_without_connection_point_gets_ports():
    """DG paths that branch at a bus that is no customer's connection point: the customer
    owning the branching bus gets a second port (its children attach at two buses), and
    the model is still LinDistFlow's closed form -(I + 2 K X). With the connection
    points given explicitly the paper's single-port layout is kept, and refused."""
    net, bus = _junction_without_connection_net()
    dgs = ["a1", "b1", "a2", "b2"]
    model = feeder_from_pandapower(net, dgs, tau_s=1.0, kappa_var_per_v2=[0.01] * 4,
                                   v_ref_v=V0, v_substation_v=V0, model="lindistflow")
    assert max(c.ports for c in model.customers) == 2
    X = _shared_x(net, bus["B0"], [bus[c.bus] for c in model.customers])
    assert_allclose(model.network.subnetwork().A_cl, -(np.eye(4) + 0.02 * X), rtol=1e-10)
    assert check_exact(model.network).holds == check_brute_force(model.network).holds
    with pytest.raises(ValueError, match="branch at .* which is no customer's connection"):
        feeder_from_pandapower(net, dgs, connections=["J1", "J1", "J2", "J2"],
                               kappa_var_per_v2=[0.01] * 4, model="lindistflow")


def test_case33bw_without_dg_at_junction_is_accepted():
    net = pn.case33bw()
    dgs = [6, 12, 17, 24, 29, 32]
    model = feeder_from_pandapower(net, dgs, tau_s=1.0, model="lindistflow")
    k = np.array([c.kappa_var_per_v2 for c in model.customers])
    X = _shared_x(net, 0, [model.meta["dg_bus_index"][c.id] for c in model.customers])
    assert_allclose(model.network.subnetwork().A_cl, -(np.eye(6) + 2 * k[:, None] * X),
                    rtol=1e-10)


def test_case33bw_closed_loop_matrix():
    """With a DG at the junction bus 5 the lumped model equals -(I + 2 K X)."""
    net = pn.case33bw()
    model = feeder_from_pandapower(net, [5, 12, 17, 24, 29, 32], tau_s=1.0, model="lindistflow")
    cf = ClosedForm(net, 0)
    k = np.array([c.kappa_var_per_v2 for c in model.customers])
    X = cf.X(model_bus_index(model))
    expected = -(np.eye(len(k)) + 2 * k[:, None] * X)
    assert_allclose(model.network.subnetwork().A_cl, expected, rtol=1e-9, atol=1e-12)


def test_bug_branch_overlapping_downstream_connection():
    net = pp.create_empty_network()
    bus = {nm: pp.create_bus(net, 0.4, name=nm) for nm in ("B0", "B1", "B2", "B3")}
    for a, b in [("B0", "B1"), ("B1", "B2"), ("B2", "B3")]:
        pp.create_line_from_parameters(net, bus[a], bus[b], length_km=1.0, r_ohm_per_km=0.2,
                                       x_ohm_per_km=0.1, c_nf_per_km=0.0, max_i_ka=1.0)
    for nm in ("B2", "B3"):
        pp.create_load(net, bus[nm], p_mw=0.01, q_mvar=0.003)
    pp.create_ext_grid(net, bus["B0"])
    # the lumped model cannot represent a connection branch that carries another
    # customer's power: refused, naming the line and what to do
    with pytest.raises(BadInputError, match=r"B1 - B2 .* also carries the power of B3"):
        feeder_from_pandapower(net, ["B2", "B3"], connections=["B1", "B2"],
                               tau_s=1.0, kappa_var_per_v2=0.01, v_ref_v=V0,
                               v_substation_v=V0)


# ============================================================ CIGRE LV (the paper)
@pytest.fixture(scope="module")
def cigre():
    return pn.create_cigre_network_lv(), cigre_lv_five()


def _bus(net, name: str) -> int:
    return int(net.bus.index[net.bus.name == name][0])


def test_cigre_customers(cigre):
    net, model = cigre
    assert model.ids == ["dg1", "dg2", "dg3", "dg4", "dg5"]
    assert [c.bus for c in model.customers] == [f"Bus R{k}" for k in (11, 15, 16, 17, 18)]
    assert [c.connection for c in model.customers] == [f"Bus R{k}" for k in (3, 4, 6, 9, 10)]
    assert [c.parent for c in model.customers] == [None, "dg1", "dg2", "dg3", "dg4"]
    cf = ClosedForm(net, _bus(net, "Bus R1"))

    def path_z(a: str, b: str) -> tuple[float, float]:
        p = nx.shortest_path(cf.tree, _bus(net, a), _bus(net, b))
        return (sum(cf.tree.edges[e]["r"] for e in zip(p[:-1], p[1:], strict=True)),
                sum(cf.tree.edges[e]["x"] for e in zip(p[:-1], p[1:], strict=True)))

    c2 = model.customers[1]  # R15 joined at R4: branch R4-R12-R13-R14-R15
    assert_allclose([c2.r_branch_ohm, c2.x_branch_ohm], path_z("Bus R4", "Bus R15"),
                    rtol=1e-12)
    assert_allclose([c2.r_branch_ohm], [0.822 * (3 * 0.035 + 0.030)], rtol=1e-12)
    c4 = model.customers[3]  # segment R6 -> R9
    assert_allclose([c4.r_seg_ohm, c4.x_seg_ohm], path_z("Bus R6", "Bus R9"), rtol=1e-12)
    for c in model.customers:
        ld = net.load[net.load.bus == _bus(net, c.bus)].iloc[0]
        assert_allclose(c.p_w, -1e6 * ld.p_mw / 3, rtol=1e-12)
        assert_allclose(c.qc_var, 1e6 * ld.q_mvar / 3, rtol=1e-12)
        assert c.v_ref_v == V0 and c.tau_s == 1.0
    assert model.v_substation_v == V0


def test_cigre_assumption1(cigre):
    _, model = cigre
    exact = check_exact(model.network)
    brute = check_brute_force(model.network)
    cert = model.structural_certificate()
    assert exact.holds and brute.holds and cert["holds"]
    assert exact.holds == brute.holds == cert["holds"]
    assert brute.subsets_checked == 31 and brute.subsets_total == 31
    assert_allclose(exact.worst_abscissa, brute.worst_abscissa, rtol=1e-9, atol=1e-12)


def test_cigre_steady_state_closed_form(cigre):
    net, model = cigre
    root = _bus(net, "Bus R1")
    cf = ClosedForm(net, root)
    dg = model_bus_index(model)
    inj = load_injections(net, set(cf.buses) - {root})
    k = [c.kappa_var_per_v2 for c in model.customers]
    q = fixed_point(cf, V0, inj, dg, k, [V0**2] * 5)
    assert_allclose(model.q_g_nominal, q, rtol=1e-9, atol=1e-6)
    assert_allclose(model.v_nominal, np.sqrt(cf.v2(V0, with_dgs(inj, dg, q), dg)),
                    rtol=1e-11, atol=1e-8)


def test_cigre_against_runpp(cigre):
    """The validation runs pandapower on the net as saved (the MV supply and the
    transformer included), not on the feeder with R1 held: the paper's root-held model
    then differs from it by about a volt, which the old root-held check hid."""
    net, model = cigre
    val = validate_against_runpp(model, net)
    full = pn.create_cigre_network_lv()
    for b, q in zip(model_bus_index(model), model.q_g_nominal, strict=True):
        pp.create_sgen(full, b, p_mw=0.0, q_mvar=3 * q / 1e6)
    pp.runpp(full, numba=False, tolerance_mva=1e-10)
    vbase = 400 / math.sqrt(3)
    v_pp = full.res_bus.vm_pu[model_bus_index(model)].to_numpy() * vbase
    per = val["per_customer"]
    assert_allclose([per[c.id][1] for c in model.customers], v_pp, rtol=1e-9, atol=1e-6)
    assert_allclose([per[c.id][0] for c in model.customers], model.v_nominal, rtol=1e-12)
    assert_allclose(val["max_abs_diff_v"], np.max(np.abs(model.v_nominal - v_pp)), rtol=1e-9)
    assert 0.5 < val["max_abs_diff_v"] < 5.0
    # the root-held sensitivity misses the transformer's shared reactance
    assert val["sensitivity_rel_error_fro"] > 0.2


def test_cigre_tau_sequence():
    model = cigre_lv_five(tau_s=[0.5, 1.0, 1.5, 2.0, 2.5])
    assert_allclose([c.tau_s for c in model.customers], [0.5, 1.0, 1.5, 2.0, 2.5])
    assert check_exact(model.network).holds


# ============================================================ case33bw
def test_case33bw_builds_and_holds():
    net = pn.case33bw()
    model = feeder_from_pandapower(net, [5, 12, 17, 24, 29, 32], model="lindistflow")
    assert model.network.N == 6
    assert sorted(model.meta["dg_bus_index"].values()) == [5, 12, 17, 24, 29, 32]
    # the default rating is the load apparent power per phase, kappa at a 5 % deviation
    vn = 12.66e3 / math.sqrt(3)
    for c in model.customers:
        ld = net.load[net.load.bus == model.meta["dg_bus_index"][c.id]].iloc[0]
        s = 1e6 * math.hypot(ld.p_mw, ld.q_mvar) / 3
        assert_allclose(c.rating_var, s, rtol=1e-12)
        assert_allclose(c.kappa_var_per_v2, s / (2 * vn * 0.05 * vn), rtol=1e-12)
    assert check_exact(model.network).holds
    assert model.structural_certificate()["holds"]
    diff = validate_against_runpp(model, net)["max_abs_diff_v"]
    assert math.isfinite(diff) and 0 <= diff < 0.05 * vn


# ============================================================ bad input
def test_meshed_net_rejected():
    net, bus = two_customer_net()
    pp.create_line_from_parameters(net, bus["B2"], bus["B0"], length_km=0.1, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.1, c_nf_per_km=0.0, max_i_ka=1.0)
    with pytest.raises(ValueError, match="not radial"):
        build_two(net)


def test_parallel_lines_rejected():
    net, bus = two_customer_net()
    pp.create_line_from_parameters(net, bus["B0"], bus["B1"], length_km=0.1, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.1, c_nf_per_km=0.0, max_i_ka=1.0)
    with pytest.raises(ValueError, match="not radial"):
        build_two(net)


def test_out_of_service_loop_line_is_ignored():
    net, bus = two_customer_net()
    pp.create_line_from_parameters(net, bus["B2"], bus["B0"], length_km=0.1, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.1, c_nf_per_km=0.0, max_i_ka=1.0,
                                   in_service=False)
    ref = build_two(two_customer_net()[0])
    assert_allclose(build_two(net).q_g_nominal, ref.q_g_nominal, rtol=1e-12)


def test_dg_bus_in_other_component_rejected():
    net, bus = two_customer_net()
    x = pp.create_bus(net, 0.4, name="X")
    y = pp.create_bus(net, 0.4, name="Y")
    pp.create_line_from_parameters(net, x, y, length_km=0.1, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.1, c_nf_per_km=0.0, max_i_ka=1.0)
    with pytest.raises(ValueError, match="not on the feeder"):
        feeder_from_pandapower(net, ["C1", "Y"], root="B0", tau_s=1.0, kappa_var_per_v2=0.01)


def test_dg_bus_behind_transformer_rejected(cigre):
    net, _ = cigre
    with pytest.raises(ValueError, match="not on the feeder"):
        feeder_from_pandapower(net, ["Bus R11", "Bus I2"], root="Bus R1", tau_s=1.0)


def test_unknown_buses_rejected():
    net, _ = two_customer_net()
    with pytest.raises(ValueError, match="no bus named 'C9'"):
        feeder_from_pandapower(net, ["C1", "C9"], root="B0", kappa_var_per_v2=0.01)
    with pytest.raises(ValueError, match="bus index 999"):
        feeder_from_pandapower(net, [999], root="B0", kappa_var_per_v2=0.01)
    with pytest.raises(ValueError, match="no bus named 'nowhere'"):
        feeder_from_pandapower(net, ["C1"], root="nowhere", kappa_var_per_v2=0.01)


def test_connection_not_on_path_rejected():
    net, _ = two_customer_net()
    with pytest.raises(ValueError, match="connection point B2 is not on the path"):
        build_two(net, connections=["B2", "B2"])
    with pytest.raises(ValueError, match="expected 2 buses, got 1"):
        build_two(net, connections=["B1"])


def test_duplicate_and_root_dg_buses_rejected():
    net, bus = two_customer_net()
    with pytest.raises(ValueError, match="given twice"):
        feeder_from_pandapower(net, ["C1", "C1"], root="B0", kappa_var_per_v2=0.01)
    with pytest.raises(ValueError, match="given twice"):
        feeder_from_pandapower(net, ["C1", bus["C1"]], root="B0", kappa_var_per_v2=0.01)
    with pytest.raises(ValueError, match="substation bus"):
        feeder_from_pandapower(net, ["B0", "C1"], root="B0", kappa_var_per_v2=0.01)
    with pytest.raises(ValueError, match="at least one DG bus"):
        feeder_from_pandapower(net, [], root="B0")


def test_bad_parameters_rejected():
    net, _ = two_customer_net()
    with pytest.raises(ValueError, match="tau_s: expected 2 values, got 3"):
        build_two(net, tau_s=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="tau_s and kappa must be > 0"):
        build_two(net, tau_s=[1.0, -1.0])
    with pytest.raises(ValueError, match="ids must be unique"):
        build_two(net, ids=["a", "a"])
    # a DG without load gets no default rating, hence no default droop gain
    with pytest.raises(ValueError, match="droop gain must be > 0"):
        feeder_from_pandapower(net, ["C1", "B2"], root="B0")
