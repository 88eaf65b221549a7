"""The two feeder models against closed forms computed here.

* ``ac`` on a two-bus net (one line, or one transformer): the exact per-phase power
  flow ``y^2 + (2 (R P + X Q) - v1^2) y + |Z|^2 (P^2 + Q^2) = 0`` (``y = |V2|^2``,
  ``P + jQ`` drawn at bus 2) gives the voltage, and implicit differentiation the
  sensitivity ``dy/dq = (2 X y + 2 |Z|^2 Q) / (2 y + 2 (R P + X Q) - v1^2)``
  (``dQ = -dq``);
* ``lindistflow`` with a transformer: ``S_ij = 2 X_shared`` with the transformer's
  reactance referred to the LV side (closed form from ``vk``, ``vkr``, ``sn``) shared
  by every customer, whatever the ratio;
* the ``ac`` model's voltages read from a simulation's signals (``Z^-1 (w - W q)``)
  against its sensitivity (``A_cl``);
* DG parameter files, DGs from sgens, rating warnings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

pp = pytest.importorskip("pandapower")
pn = pytest.importorskip("pandapower.networks")

from retro_lmi.exceptions import BadInputError  # noqa: E402
from retro_lmi.grids import (  # noqa: E402
    feeder_from_pandapower,
    read_dg_params,
    validate_against_runpp,
)
from retro_lmi.resilience import check_exact  # noqa: E402

VK, VKR, SN = 4.0, 1.2, 0.4  # transformer data (percent, percent, MVA)


def two_bus(kind: str, p_mw: float = 0.03, q_mvar: float = 0.01):
    net = pp.create_empty_network()
    if kind == "line":
        a = pp.create_bus(net, 0.4, name="A")
        b = pp.create_bus(net, 0.4, name="B")
        pp.create_line_from_parameters(net, a, b, length_km=0.3, r_ohm_per_km=0.4,
                                       x_ohm_per_km=0.12, c_nf_per_km=0.0, max_i_ka=1.0)
        R, X, v1 = 0.12, 0.036, 400 / math.sqrt(3)
    else:
        a = pp.create_bus(net, 20.0, name="A")
        b = pp.create_bus(net, 0.4, name="B")
        pp.create_transformer_from_parameters(
            net, a, b, sn_mva=SN, vn_hv_kv=20.0, vn_lv_kv=0.4, vk_percent=VK,
            vkr_percent=VKR, pfe_kw=0.0, i0_percent=0.0, tap_side="hv",
            tap_step_percent=2.5, tap_pos=-2, tap_neutral=0, tap_changer_type="Ratio")
        zb = 0.4**2 / SN
        R, X = VKR / 100 * zb, math.sqrt((VK / 100) ** 2 - (VKR / 100) ** 2) * zb
        v1 = 20e3 / math.sqrt(3) / (20.0 * (1 - 0.05) / 0.4)
    pp.create_ext_grid(net, a, vm_pu=1.0)
    pp.create_load(net, b, p_mw=p_mw, q_mvar=q_mvar)
    return net, (R, X, v1)


def exact_two_bus(R, X, v1, P, Q):
    c = 2 * (R * P + X * Q) - v1**2
    y = (-c + math.sqrt(c * c - 4 * (R * R + X * X) * (P * P + Q * Q))) / 2
    dy_dq = (2 * X * y + 2 * (R * R + X * X) * Q) / (2 * y + 2 * (R * P + X * Q) - v1**2)
    return y, dy_dq


@pytest.mark.parametrize("kind", ["line", "transformer"])
def test_ac_two_bus_closed_form(kind):
    net, (R, X, v1) = two_bus(kind)
    m = feeder_from_pandapower(net, ["B"], kappa_var_per_v2=0.05, model="ac")
    (c,) = m.customers
    P = 0.03e6 / 3 - 0.0  # load per phase (DG active power 0)
    Q = 0.01e6 / 3 - float(m.q_g_nominal[0])
    y, dy_dq = exact_two_bus(R, X, v1, P, Q)
    assert_allclose(m.v_nominal[0] ** 2, y, rtol=1e-9)
    assert_allclose(m.sensitivity()[0, 0], dy_dq, rtol=1e-7)
    # the droop's steady state holds at the AC voltage
    assert_allclose(m.q_g_nominal[0], c.kappa_var_per_v2 * (c.v_ref_v**2 - y), rtol=1e-8)
    # LinDistFlow misses the loss term: 2X only
    lin = feeder_from_pandapower(net, ["B"], kappa_var_per_v2=0.05, model="lindistflow")
    assert_allclose(lin.sensitivity()[0, 0], 2 * X, rtol=1e-12)


def lv_feeder_with_transformer():
    """20 kV supply, transformer, LV busbar T, two feeders T-A1-A2 and T-B1."""
    net = pp.create_empty_network()
    mv = pp.create_bus(net, 20.0, name="MV")
    bus = {n: pp.create_bus(net, 0.4, name=n) for n in ("T", "A1", "A2", "B1")}
    pp.create_ext_grid(net, mv, vm_pu=1.02)
    pp.create_transformer_from_parameters(
        net, mv, bus["T"], sn_mva=SN, vn_hv_kv=20.0, vn_lv_kv=0.4, vk_percent=VK,
        vkr_percent=VKR, pfe_kw=0.5, i0_percent=0.2, tap_side="hv", tap_step_percent=2.5,
        tap_pos=1, tap_neutral=0, tap_changer_type="Ratio")
    lines = {("T", "A1"): (0.2, 0.08, 0.2), ("A1", "A2"): (0.3, 0.08, 0.15),
             ("T", "B1"): (0.25, 0.09, 0.3)}
    for (a, b), (r, x, length) in lines.items():
        pp.create_line_from_parameters(net, bus[a], bus[b], length_km=length,
                                       r_ohm_per_km=r, x_ohm_per_km=x, c_nf_per_km=0.0,
                                       max_i_ka=1.0)
    for b in ("A1", "A2", "B1"):
        pp.create_load(net, bus[b], p_mw=0.02, q_mvar=0.006)
    zb = 0.4**2 / SN
    xt = math.sqrt((VK / 100) ** 2 - (VKR / 100) ** 2) * zb
    xl = {k: v[1] * v[2] for k, v in lines.items()}
    return net, xt, xl


def test_lindistflow_shares_the_transformer_reactance():
    net, xt, xl = lv_feeder_with_transformer()
    m = feeder_from_pandapower(net, ["A1", "A2", "B1"], kappa_var_per_v2=0.02,
                               model="lindistflow")
    order = [c.bus for c in m.customers]
    xa1 = xl[("T", "A1")]
    X = {("A1", "A1"): xt + xa1, ("A2", "A2"): xt + xa1 + xl[("A1", "A2")],
         ("B1", "B1"): xt + xl[("T", "B1")], ("A1", "A2"): xt + xa1, ("A1", "B1"): xt,
         ("A2", "B1"): xt}
    want = np.array([[2 * X.get((a, b), X.get((b, a), 0.0)) for b in order] for a in order])
    # pandapower turns the transformer's T model (pfe, i0 > 0) into a pi: its series
    # element differs from the vk closed form by O(i0 * vk / 100) relative
    assert_allclose(m.sensitivity(), want, rtol=1e-4)
    assert m.structural_certificate()["holds"]
    assert check_exact(m.network).holds
    # the supply voltage as saved reaches the DGs through the transformer's ratio
    assert any("ratio 51.25" in n for n in m.notes), m.notes
    # the ac model matches runpp on the net as saved; LinDistFlow within a few percent
    ac = feeder_from_pandapower(net, ["A1", "A2", "B1"], kappa_var_per_v2=0.02)
    assert validate_against_runpp(ac, net)["sensitivity_rel_error_fro"] < 1e-5
    assert validate_against_runpp(m, net)["sensitivity_rel_error_fro"] < 0.05


def test_ac_voltages_from_signals_match_sensitivity():
    net, _, _ = lv_feeder_with_transformer()
    m = feeder_from_pandapower(net, ["A1", "A2", "B1"], kappa_var_per_v2=0.02)
    sub = m.network.subnetwork()
    dq = np.array([30.0, -20.0, 45.0])
    w = np.linalg.solve(sub.phi, sub.W @ dq)  # static outputs for the state dq
    fake = type("R", (), {"w": w[None, :], "x": dq[None, :]})()
    v = m.voltages_from_simulation(fake)[0]
    assert_allclose(v**2, m.v_nominal**2 + m.sensitivity() @ dq, rtol=1e-10)
    assert_allclose(v**2, m.squared_voltages(m.q_g_nominal + dq), rtol=1e-10)


def test_dg_params_file(tmp_path):
    net, _, _ = lv_feeder_with_transformer()
    f = tmp_path / "dg.csv"
    f.write_text("bus,id,tau_s,kappa_var_per_v2,rating_var,p_w\n"
                 "A2,pv_a2,0.5,0.03,,1500\nB1,pv_b1,2.0,,4000,\n")
    rows = read_dg_params(f)
    m = feeder_from_pandapower(net, dg_params=rows)
    by = {c.id: c for c in m.customers}
    assert by["pv_a2"].tau_s == 0.5 and by["pv_a2"].kappa_var_per_v2 == 0.03
    vb = 400 / math.sqrt(3)
    assert_allclose(by["pv_b1"].kappa_var_per_v2, 4000 / (2 * vb * 0.05 * vb), rtol=1e-12)
    # P_k = DG active power minus the load, per phase
    assert_allclose(by["pv_a2"].p_w, 1500 - 0.02e6 / 3, rtol=1e-12)
    assert_allclose(by["pv_b1"].p_w, -0.02e6 / 3, rtol=1e-12)
    bad = tmp_path / "bad.csv"
    bad.write_text("bus,tau_s\nA2,-1\n")
    with pytest.raises(BadInputError, match="tau_s"):
        read_dg_params(bad)
    bad.write_text("bus,color\nA2,red\n")
    with pytest.raises(BadInputError, match="unknown column"):
        read_dg_params(bad)


def test_dg_from_sgen_keeps_active_power():
    net = pn.create_synthetic_voltage_control_lv_network()
    m = feeder_from_pandapower(net, dg_from_sgen=True)
    live = net.sgen[net.sgen.in_service]
    assert m.network.N == live.bus.nunique()
    p = m.meta["p_dg_w"]
    for c in m.customers:
        b = m.meta["dg_bus_index"][c.id]
        assert_allclose(p[c.id], 1e6 * live[live.bus == b].p_mw.sum() / 3, rtol=1e-12)
    assert validate_against_runpp(m, net)["sensitivity_rel_error_fro"] < 1e-4


def test_rating_warning_iff_exceeded():
    net, _, _ = lv_feeder_with_transformer()
    m = feeder_from_pandapower(net, ["A1", "A2", "B1"], rating_var=[1e5, 1.0, 1e5],
                               kappa_var_per_v2=0.02)
    over = [c.id for c, q in zip(m.customers, m.q_g_nominal, strict=True)
            if abs(q) > c.rating_var]
    assert over and len(m.warnings) == len(over)
    assert all(any(i in w for w in m.warnings) for i in over)


def test_branching_without_dg_uses_ports():
    """case33bw with DGs whose paths branch at buses without a DG: the customer owning
    the branching bus gets several ports; LinDistFlow's sensitivity is still
    ``2 X_shared`` (shared path reactances from the line table, computed here)."""
    import networkx as nx

    net = pn.case33bw()
    dgs = [1, 7, 13, 20, 26, 32]
    m = feeder_from_pandapower(net, dgs, kappa_var_per_v2=1e-6, model="lindistflow")
    assert any(c.ports > 1 for c in m.customers)
    g = nx.Graph()
    for _, ln in net.line[net.line.in_service].iterrows():
        g.add_edge(int(ln.from_bus), int(ln.to_bus), x=ln.x_ohm_per_km * ln.length_km)
    bus = [m.meta["dg_bus_index"][c.id] for c in m.customers]
    paths = [set(map(frozenset, nx.utils.pairwise(nx.shortest_path(g, 0, b)))) for b in bus]
    X = np.array([[sum(g.edges[tuple(e)]["x"] for e in a & b) for b in paths] for a in paths])
    assert_allclose(m.sensitivity(), 2 * X, rtol=1e-10)
    assert m.structural_certificate()["holds"]
    assert check_exact(m.network).holds
    ac = feeder_from_pandapower(net, dgs, kappa_var_per_v2=1e-6)
    assert validate_against_runpp(ac, net)["sensitivity_rel_error_fro"] < 1e-5
    assert check_exact(ac.network).holds


def test_three_winding_transformer_supply():
    """110 kV supply, a three-winding transformer 110/20/10 kV (pandapower's star), DGs on
    the 20 kV and on the 10 kV side: accepted from the ext_grid, the ac model matches
    runpp, LinDistFlow within a few percent, Assumption 1 decided."""
    net = pp.create_empty_network()
    hv = pp.create_bus(net, 110.0, name="HV")
    mv = pp.create_bus(net, 20.0, name="MV")
    lv = pp.create_bus(net, 10.0, name="LV10")
    pp.create_ext_grid(net, hv, vm_pu=1.0)
    pp.create_transformer3w_from_parameters(
        net, hv, mv, lv, vn_hv_kv=110, vn_mv_kv=20, vn_lv_kv=10, sn_hv_mva=40,
        sn_mv_mva=25, sn_lv_mva=15, vk_hv_percent=10.1, vk_mv_percent=10.0,
        vk_lv_percent=10.2, vkr_hv_percent=0.3, vkr_mv_percent=0.3, vkr_lv_percent=0.3,
        pfe_kw=20, i0_percent=0.1)
    m1 = pp.create_bus(net, 20.0, name="M1")
    l1 = pp.create_bus(net, 10.0, name="L1")
    pp.create_line_from_parameters(net, mv, m1, length_km=3, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.12, c_nf_per_km=200, max_i_ka=0.4)
    pp.create_line_from_parameters(net, lv, l1, length_km=2, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.1, c_nf_per_km=250, max_i_ka=0.4)
    pp.create_load(net, m1, p_mw=2.0, q_mvar=0.6)
    pp.create_load(net, l1, p_mw=1.5, q_mvar=0.5)
    ac = feeder_from_pandapower(net, ["M1", "L1"])
    assert any("three-winding" in n for n in ac.notes)
    assert validate_against_runpp(ac, net)["sensitivity_rel_error_fro"] < 1e-5
    lin = feeder_from_pandapower(net, ["M1", "L1"], model="lindistflow")
    assert validate_against_runpp(lin, net)["sensitivity_rel_error_fro"] < 0.1
    assert lin.structural_certificate()["holds"]
    assert check_exact(ac.network).holds and check_exact(lin.network).holds


@pytest.mark.parametrize("case", ["gen", "shunt", "zip_p", "zip_q"])
def test_ac_model_follows_pandapower_elements(case):
    """A PV generator on a lateral, a shunt, voltage-dependent loads (pandapower applies
    the loads' ZIP fractions to the bus's whole injection, the DG's included): the ac
    model is pandapower's linearisation (finite differences of runpp agree)."""
    net, _, _ = lv_feeder_with_transformer()
    bus = {str(n): int(i) for i, n in net.bus.name.items()}
    if case == "gen":
        x = pp.create_bus(net, 0.4, name="X")
        pp.create_line_from_parameters(net, bus["A1"], x, length_km=0.1, r_ohm_per_km=0.3,
                                       x_ohm_per_km=0.08, c_nf_per_km=300, max_i_ka=1)
        pp.create_gen(net, x, p_mw=0.01, vm_pu=1.0)
    elif case == "shunt":
        pp.create_shunt(net, bus["B1"], q_mvar=-0.005, p_mw=0.001)
    elif case == "zip_p":
        net.load["const_z_p_percent"] = 30.0
        net.load["const_i_p_percent"] = 20.0
    else:
        net.load["const_i_q_percent"] = 40.0
        net.load["const_z_q_percent"] = 10.0
    m = feeder_from_pandapower(net, ["A1", "A2", "B1"], kappa_var_per_v2=0.02)
    val = validate_against_runpp(m, net)
    assert val["sensitivity_rel_error_fro"] < 1e-5
    assert val["max_abs_diff_v"] < 1e-6
    if case == "gen":
        with pytest.raises(BadInputError, match="gen 0 .*use model='ac'"):
            feeder_from_pandapower(net, ["A1", "A2", "B1"], model="lindistflow")


def test_open_bus_bus_switch_named_in_refusal():
    """An open breaker (bus-bus switch) between the supply and the DGs: refused with the
    switch named (this once crashed)."""
    net = pn.create_cigre_network_lv()
    net.switch.loc[0, "closed"] = False  # S1, the residential feeder's breaker
    with pytest.raises(BadInputError, match=r"not on the feeder .*switch 0 'S1'"):
        feeder_from_pandapower(net, ["Bus R11", "Bus R15"])
