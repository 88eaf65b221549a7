"""``retro-lmi grid`` on the nets pandapower ships, saved with ``pandapower.to_json``
exactly as they come (transformers, switches, PV, supply), with the default root.

The model's voltage sensitivity d(v^2)/dq_g is read back from the written system file
(S = K^-1 (-T A_cl - I), kappa_i = B_i[0,0] tau_i) and compared with central finite
differences of ``pandapower.runpp`` computed here on the saved net plus one static
generator per DG (see ``grid_helpers``), never with numbers of the code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pp = pytest.importorskip("pandapower")
pn = pytest.importorskip("pandapower.networks")

from grid_helpers import (  # noqa: E402
    assert_bad_input,
    bus_labels,
    check_against_runpp,
    closed_loop,
    grid_json,
    mentions,
    resolve_bus,
    run,
)

# net -> (factory, DG bus keys as given to --dg-buses). The DG buses are load buses far
# from the supply, one per feeder where the net has several (farthest load bus of the
# feeder, counted in branches from the ext_grid), so the DG paths stay radial and no DG
# sits at the supply.
NETS = {
    # one overhead chain: the far end, the middle, a quarter of the way out
    "kerber_landnetz": (pn.create_kerber_landnetz_freileitung_1,
                        ["bus_1_13", "bus_1_9", "bus_1_5"]),
    # six feeders off main_busbar: the far ends of feeders 1, 3, 4, 6
    "kerber_dorfnetz": (pn.create_kerber_dorfnetz,
                        ["loadbus_1_9", "loadbus_3_16", "loadbus_4_12", "loadbus_6_4"]),
    # ten cable feeders: the far ends of feeders 1, 4, 9 (294 buses: keep N small)
    "kerber_vorstadt": (pn.create_kerber_vorstadtnetz_kabel_1,
                        ["loadbus_1_14", "loadbus_4_19", "loadbus_9_32"]),
    # one customer behind one cable: its load bus (unnamed, index 2)
    "dickert_lv": (pn.create_dickert_lv_network, [2]),
    # the paper's five customers on the residential R feeder (closed bus-bus switches
    # between the MV bus and the transformers, three transformers)
    "cigre_lv": (pn.create_cigre_network_lv,
                 ["Bus R11", "Bus R15", "Bus R16", "Bus R17", "Bus R18"]),
    # two feeders under two 110/20 kV transformers, open line switches, PV and wind
    "cigre_mv": (lambda: pn.create_cigre_network_mv(with_der="pv_wind"),
                 ["Bus 11", "Bus 6", "Bus 14"]),
    # three feeders, five PV sgens: the far ends of the three feeders and a PV bus
    "synthetic_vc_lv": (pn.create_synthetic_voltage_control_lv_network, [3, 11, 22, 25]),
    # 12.66 kV, no transformer: the far ends of the four laterals
    "case33bw": (pn.case33bw, [17, 21, 24, 32]),
}

#: Relative Frobenius error of the default model against finite-difference runpp.
MAX_REL_ERR = 0.10


def _key(k: str | int) -> str:
    return str(k)


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("nets")
    out = {}
    for name, (factory, _) in NETS.items():
        path = d / f"{name}.json"
        pp.to_json(factory(), str(path))
        out[name] = path
    return out


def _grid(saved: dict[str, Path], name: str, tmp: Path, *extra: str):
    path = saved[name]
    keys = NETS[name][1]
    out = tmp / f"{name}{'-'.join(extra).replace('-', '_')}.sys.json"
    res = run("grid", path, "--dg-buses", ",".join(_key(k) for k in keys), "-o", out,
              "--json", *extra)
    summary = grid_json(res)
    doc = json.loads(out.read_text())
    net = pp.from_json(str(path))
    dg_index = [resolve_bus(net, k) for k in keys]
    chk = check_against_runpp(net, summary, doc, dg_index)
    return summary, doc, chk, net


@pytest.fixture(scope="module", params=list(NETS))
def ac_case(request, saved, tmp_path_factory):
    name = request.param
    summary, doc, chk, net = _grid(saved, name, tmp_path_factory.mktemp(name))
    reported = summary.get("validation", {}).get("sensitivity_rel_error_fro")
    print(f"\n[ac] {name}: N={summary['N']} sensitivity rel. error (Frobenius) "
          f"{chk['err']:.3e}, reported {reported}")
    return name, summary, doc, chk, net


# ------------------------------------------------------------------ default model (ac)
def test_accepted_with_default_root(ac_case):
    name, summary, doc, chk, _ = ac_case
    assert summary["N"] == len(NETS[name][1])
    assert len(doc["subsystems"]) == summary["N"]
    assert summary["model"] == "ac"
    assert summary["output"] is not None


def test_sensitivity_matches_runpp(ac_case):
    """||S_model - S_fd||_F / ||S_fd||_F < 10 % on the net as saved."""
    name, _, _, chk, _ = ac_case
    assert np.all(np.isfinite(chk["S_fd"])) and np.linalg.norm(chk["S_fd"]) > 0
    # raising q at a DG raises every DG voltage on a radial net
    assert np.all(np.diag(chk["S_fd"]) > 0), chk["S_fd"]
    assert chk["err"] < MAX_REL_ERR, (name, chk["err"], chk["S_model"], chk["S_fd"])


def test_validation_reported(ac_case):
    """The JSON's own validation: one entry per DG, numbers near the independent ones."""
    name, summary, _, chk, net = ac_case
    val = summary["validation"]
    assert math.isfinite(val["sensitivity_rel_error_fro"])
    assert abs(val["sensitivity_rel_error_fro"] - chk["err"]) < 0.02, (name, val, chk["err"])
    assert math.isfinite(val["max_abs_diff_v"]) and val["max_abs_diff_v"] >= 0
    per = val["per_dg"]
    assert len(per) == summary["N"]
    assert {e["id"] for e in per} == set(chk["ids"])
    bus_of = dict(zip(chk["ids"], chk["buses"], strict=True))
    for e in per:
        for key in ("sensitivity_rel_error", "v_model_v", "v_runpp_v", "v_diff_v"):
            assert math.isfinite(float(e[key])), (name, e)
        assert str(e["bus"]) in bus_labels(net, bus_of[e["id"]]), e
        assert abs(e["sensitivity_rel_error"] - chk["col_err"][e["id"]]) < 0.02, (
            name, e, chk["col_err"])
        assert abs(float(e["v_diff_v"])) <= val["max_abs_diff_v"] + 1e-9


def test_nominal_voltages_match_runpp(ac_case):
    """v_nominal_v = runpp's DG-bus phase voltages with the DGs at q_g_nominal."""
    name, summary, _, chk, _ = ac_case
    np.testing.assert_allclose(chk["v_nominal"], chk["v_runpp"], rtol=0, atol=0.05,
                               err_msg=name)
    assert summary["runpp_max_abs_diff_v"] < 0.05


def test_nominal_point_is_droop_equilibrium(ac_case):
    """q_g_nominal is the steady state of the droops on the AC power flow:
    q_i = kappa_i (v_ref_i^2 - v_i^2) with v_i from runpp (computed here) and kappa_i
    from the system file."""
    name, summary, doc, chk, _ = ac_case
    ids, _, b00 = closed_loop(doc)
    cust = {c["id"]: c for c in summary["customers"]}
    if any("v_ref_v" not in c for c in cust.values()):
        pytest.skip("the summary gives no v_ref_v")
    kap = b00 * np.array([cust[i]["tau_s"] for i in ids])
    vref = np.array([cust[i]["v_ref_v"] for i in ids])
    q_pred = kap * (vref**2 - chk["v_runpp"] ** 2)
    rating = np.array([cust[i]["rating_var"] for i in ids])
    np.testing.assert_allclose(chk["q_g"], q_pred, rtol=1e-6, atol=1e-4 * rating.max(),
                               err_msg=name)


def test_rating_warning_iff_exceeded(ac_case):
    """A warning naming the DG exactly when |q_g_nominal| > rating_var."""
    name, summary, _, _, _ = ac_case
    warns = summary["warnings"]
    assert isinstance(warns, list)
    for c, q in zip(summary["customers"], summary["q_g_nominal_var"], strict=True):
        exceeded = abs(q) > c["rating_var"]
        labels = [c["id"]] + ([] if str(c["bus"]).isdigit() else [str(c["bus"])])
        named = [w for w in warns if any(mentions(w, x) for x in labels)]
        rating_named = [w for w in named if "rating" in w.lower()]
        assert bool(rating_named) == exceeded, (name, c["id"], q, c["rating_var"], warns)


# ------------------------------------------------------------------ lindistflow
@pytest.mark.parametrize("name", ["cigre_lv", "kerber_dorfnetz"])
def test_lindistflow_error_reported(name, saved, tmp_path):
    summary, _, chk, _ = _grid(saved, name, tmp_path, "--model", "lindistflow")
    assert summary["model"] == "lindistflow"
    val = summary["validation"]
    print(f"\n[lindistflow] {name}: sensitivity rel. error (Frobenius) {chk['err']:.3e}, "
          f"reported {val['sensitivity_rel_error_fro']}")
    assert math.isfinite(chk["err"])
    assert math.isfinite(val["sensitivity_rel_error_fro"])
    assert abs(val["sensitivity_rel_error_fro"] - chk["err"]) < 0.02
    assert len(val["per_dg"]) == summary["N"]
    # a loose level check for the linear model: within a few volts of runpp
    np.testing.assert_allclose(chk["v_nominal"], chk["v_runpp"], rtol=0, atol=5.0)


# ------------------------------------------------------------------ switches
def _switch_net(*, loop_closed: bool | None, island: bool):
    """20 kV ext_grid - 20/0.4 kV transformer (tap +1 of +-2.5 %) - LV chain.

    LV0 (busbar) - LV1 - LV2 - LV3 - LV4 =[closed bus-bus switch]= LV5 - LV6, loads on
    LV1..LV6. ``loop_closed``: None no loop line; else a line 'loop' LV1 - LV6 with a
    line switch at LV6 (closed or open). ``island``: a bus 'LV_island' with a load,
    joined to LV2 by a line 'spur' whose switch at LV2 is open.
    """
    net = pp.create_empty_network(sn_mva=1.0)
    mv = pp.create_bus(net, 20.0, name="MV")
    pp.create_ext_grid(net, mv, vm_pu=1.0)
    lv = [pp.create_bus(net, 0.4, name=f"LV{k}") for k in range(7)]
    pp.create_transformer_from_parameters(
        net, mv, lv[0], sn_mva=0.25, vn_hv_kv=20.0, vn_lv_kv=0.4, vkr_percent=1.2,
        vk_percent=4.0, pfe_kw=0.6, i0_percent=0.3, tap_side="hv", tap_neutral=0,
        tap_min=-2, tap_max=2, tap_step_percent=2.5, tap_pos=1, tap_changer_type="Ratio",
        name="T1")
    for k in range(4):
        pp.create_line(net, lv[k], lv[k + 1], length_km=0.08, std_type="NAYY 4x150 SE",
                       name=f"L{k}{k + 1}")
    pp.create_switch(net, lv[4], lv[5], et="b", closed=True, name="coupler")
    pp.create_line(net, lv[5], lv[6], length_km=0.06, std_type="NAYY 4x50 SE", name="L56")
    for k in range(1, 7):
        pp.create_load(net, lv[k], p_mw=0.006, q_mvar=0.002, name=f"load{k}")
    if loop_closed is not None:
        ln = pp.create_line(net, lv[1], lv[6], length_km=0.2, std_type="NAYY 4x50 SE",
                            name="loop")
        pp.create_switch(net, lv[6], ln, et="l", closed=loop_closed, name="loop_sw")
    if island:
        isl = pp.create_bus(net, 0.4, name="LV_island")
        pp.create_load(net, isl, p_mw=0.004, q_mvar=0.001, name="load_island")
        ln = pp.create_line(net, lv[2], isl, length_km=0.05, std_type="NAYY 4x50 SE",
                            name="spur")
        pp.create_switch(net, lv[2], ln, et="l", closed=False, name="spur_sw")
    return net


SWITCH_DGS = ["LV3", "LV5", "LV6"]


def test_switches_followed(tmp_path):
    """Switches as pandapower applies them: the DG LV5 behind the closed bus-bus switch
    is accepted, the open loop switch makes the net radial, the open spur switch leaves
    LV_island (no DG) isolated without stopping the command; the model still matches
    runpp on the net as saved."""
    net = _switch_net(loop_closed=False, island=True)
    path = tmp_path / "sw.json"
    pp.to_json(net, str(path))
    out = tmp_path / "sw.sys.json"
    res = run("grid", path, "--dg-buses", ",".join(SWITCH_DGS), "-o", out, "--json")
    summary = grid_json(res)
    assert summary["N"] == 3
    doc = json.loads(out.read_text())
    chk = check_against_runpp(pp.from_json(str(path)), summary, doc,
                              [resolve_bus(net, b) for b in SWITCH_DGS])
    assert chk["err"] < MAX_REL_ERR, (chk["err"], chk["S_model"], chk["S_fd"])
    np.testing.assert_allclose(chk["v_nominal"], chk["v_runpp"], rtol=0, atol=0.05)


def test_closed_loop_switch_refused(tmp_path):
    net = _switch_net(loop_closed=True, island=False)
    path = tmp_path / "mesh.json"
    pp.to_json(net, str(path))
    msg = assert_bad_input(run("grid", path, "--dg-buses", ",".join(SWITCH_DGS)))
    assert "line" in msg.lower(), msg
    # the loop is LV1 - LV2 - LV3 - LV4 = LV5 - LV6 - LV1: one of its lines is named
    loop_lines = ["loop", "L12", "L23", "L34", "L56"] + [
        str(i) for i in net.line.index[net.line.name.isin(["loop", "L12", "L23", "L34",
                                                           "L56"])]]
    assert any(mentions(msg, w) for w in loop_lines), msg


def test_dg_behind_open_switch_refused(tmp_path):
    net = _switch_net(loop_closed=None, island=True)
    path = tmp_path / "island.json"
    pp.to_json(net, str(path))
    msg = assert_bad_input(run("grid", path, "--dg-buses", "LV3,LV_island"))
    assert "LV_island" in msg, msg
