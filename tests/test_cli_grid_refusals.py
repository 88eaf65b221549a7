"""``retro-lmi grid`` on what its model cannot represent, through the CLI: exit 2 and one
line naming the element (and the way out); and the options that make such nets usable
(``--asymmetric average``, ``--dg-from-sgen``, ``--dg-params``), plus the rating warning.
"""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

pp = pytest.importorskip("pandapower")
pn = pytest.importorskip("pandapower.networks")

from grid_helpers import (  # noqa: E402
    assert_bad_input,
    check_against_runpp,
    customer_buses,
    dg_active_power,
    grid_json,
    mentions,
    run,
)


@pytest.fixture(scope="module")
def base() -> dict[str, object]:
    """Each shipped net created once (pandapower's constructors are slow)."""
    return {"ieee": pn.ieee_european_lv_asymmetric(), "case33": pn.case33bw(),
            "synth": pn.create_synthetic_voltage_control_lv_network(),
            "dickert": pn.create_dickert_lv_network()}


@pytest.fixture(scope="module")
def nets(tmp_path_factory, base) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("refusals")
    out: dict[str, Path] = {}

    def save(key: str, net) -> None:
        out[key] = d / f"{key}.json"
        pp.to_json(net, str(out[key]))

    for key in ("ieee", "case33", "synth", "dickert"):
        save(key, base[key])
    mesh = copy.deepcopy(base["case33"])
    mesh.line["in_service"] = True  # the five tie lines in operation
    save("mesh", mesh)
    cut = copy.deepcopy(base["case33"])
    far = cut.line.index[(cut.line.from_bus == 16) & (cut.line.to_bus == 17)]
    cut.line.loc[far, "in_service"] = False  # bus 17 loses its only line
    cut.bus.loc[17, "name"] = "far_end"
    save("cut", cut)
    return out


def _ieee_dg_buses(base) -> list[int]:
    """Three buses that carry asymmetric loads: those of LOAD1, LOAD28, LOAD55."""
    al = base["ieee"].asymmetric_load
    return [int(al.bus.iloc[k]) for k in (0, 27, 54)]


# ------------------------------------------------------------------ asymmetric loads
def test_asymmetric_loads_refused_by_default(nets, base):
    al = base["ieee"].asymmetric_load
    dgs = ",".join(map(str, _ieee_dg_buses(base)))
    msg = assert_bad_input(run("grid", nets["ieee"], "--dg-buses", dgs))
    assert "--asymmetric" in msg, msg
    assert "asymmetric" in msg.replace("--asymmetric", ""), msg
    named = [n for n in al.name.astype(str) if mentions(msg, n)]
    by_index = re.search(r"asymmetric_load\D{0,3}\d+", msg)
    assert named or by_index, msg


def test_asymmetric_average_accepted(nets, base):
    dgs = _ieee_dg_buses(base)
    summary = grid_json(run("grid", nets["ieee"], "--dg-buses", ",".join(map(str, dgs)),
                            "--asymmetric", "average", "--json"))
    assert summary["N"] == 3
    notes = " ".join(summary["notes"]) if isinstance(summary["notes"], list) \
        else str(summary["notes"])
    assert "averag" in notes.lower(), notes
    assert math.isfinite(summary["validation"]["sensitivity_rel_error_fro"])


# ------------------------------------------------------------------ topology
def test_meshed_in_operation_refused(nets):
    msg = assert_bad_input(run("grid", nets["mesh"], "--dg-buses", "6,12"))
    assert re.search(r"\bline\b", msg.lower()), msg


def test_dg_without_path_to_supply_refused(nets):
    msg = assert_bad_input(run("grid", nets["cut"], "--dg-buses", "6,far_end"))
    assert "far_end" in msg, msg


# ------------------------------------------------------------------ --dg-params
def test_dg_params_unknown_bus(nets, tmp_path):
    f = tmp_path / "dg.json"
    f.write_text(json.dumps([{"bus": 6, "tau_s": 1.0}, {"bus": "nowhere", "tau_s": 1.0}]))
    msg = assert_bad_input(run("grid", nets["case33"], "--dg-params", f))
    assert "nowhere" in msg, msg


def test_dg_params_negative_tau(nets, tmp_path):
    f = tmp_path / "dg.csv"
    f.write_text("bus,tau_s\n6,1.0\n12,-0.5\n")
    msg = assert_bad_input(run("grid", nets["case33"], "--dg-params", f))
    assert "tau_s" in msg, msg
    assert mentions(msg, "12") or "-0.5" in msg, msg


def test_dg_params_applied(nets, base, tmp_path):
    """The file's per-DG values reach the customers (bus by index or name)."""
    f = tmp_path / "dg.csv"
    f.write_text("bus,id,tau_s,rating_var,p_w\n6,pv6,0.5,40000,10000\n12,pv12,2.0,25000,0\n")
    summary = grid_json(run("grid", nets["case33"], "--dg-params", f, "--json"))
    got = {c["id"]: c for c in summary["customers"]}
    assert set(got) == {"pv6", "pv12"}
    assert got["pv6"]["tau_s"] == 0.5 and got["pv12"]["tau_s"] == 2.0
    assert got["pv6"]["rating_var"] == 40000 and got["pv12"]["rating_var"] == 25000
    net = base["case33"]
    for cid, b, p_dg in (("pv6", 6, 10000.0), ("pv12", 12, 0.0)):
        assert dg_active_power(got[cid]) == p_dg
        if "p_dg_w" in got[cid]:  # then p_w is the customer's net injection
            load_w = 1e6 * float(net.load.p_mw[net.load.bus == b].sum()) / 3
            assert math.isclose(got[cid]["p_w"], p_dg - load_w, rel_tol=1e-12), got[cid]


def test_unknown_model(nets):
    msg = assert_bad_input(run("grid", nets["case33"], "--dg-buses", "6,12",
                               "--model", "foo"))
    assert "--model" in msg and "foo" in msg, msg


# ------------------------------------------------------------------ --dg-from-sgen
def test_dg_from_sgen(nets, base):
    net = base["synth"]
    n_sgen = int(net.sgen.in_service.astype(bool).sum())
    summary = grid_json(run("grid", nets["synth"], "--dg-from-sgen", "--json"))
    assert summary["N"] == n_sgen == 5
    assert len(summary["customers"]) == n_sgen
    assert math.isfinite(summary["validation"]["sensitivity_rel_error_fro"])


def test_dg_from_sgen_matches_runpp(nets, base, tmp_path):
    """The sgens become the DGs (at their active power): runpp on the net as saved with
    each PV sgen replaced by a DG at (p_dg, q_g_nominal) agrees with the model."""
    net = base["synth"]
    live = net.sgen[net.sgen.in_service.astype(bool)]
    out = tmp_path / "sys.json"
    summary = grid_json(run("grid", nets["synth"], "--dg-from-sgen", "-o", out, "--json"))
    bus_of = customer_buses(net, summary, [int(b) for b in live.bus])
    for c in summary["customers"]:
        sg = live[live.bus == bus_of[c["id"]]]
        p_sgen = 1e6 * float((sg.p_mw * sg.scaling).sum()) / 3
        assert math.isclose(dg_active_power(c), p_sgen, rel_tol=1e-9), (c, p_sgen)
    replaced = pp.from_json(str(nets["synth"]))
    replaced.sgen.loc[live.index, "in_service"] = False
    chk = check_against_runpp(replaced, summary, json.loads(out.read_text()),
                              [int(b) for b in live.bus])
    assert chk["err"] < 0.10, (chk["err"], chk["S_model"], chk["S_fd"])
    np.testing.assert_allclose(chk["v_nominal"], chk["v_runpp"], rtol=0, atol=0.05)


# ------------------------------------------------------------------ rating warning
def test_rating_warning_dickert(nets):
    """Dickert LV, its one load bus as the DG: a warning naming the DG iff the nominal
    reactive output exceeds the rating (the issue measured 1.78x)."""
    summary = grid_json(run("grid", nets["dickert"], "--dg-buses", "2", "--json"))
    (c,) = summary["customers"]
    (q,) = summary["q_g_nominal_var"]
    exceeded = abs(q) > c["rating_var"]
    labels = [c["id"]] + ([] if str(c["bus"]).isdigit() else [str(c["bus"])])
    warns = [w for w in summary["warnings"]
             if "rating" in w.lower() and any(mentions(w, x) for x in labels)]
    assert bool(warns) == exceeded, (q, c["rating_var"], summary["warnings"])
    # and in the text output
    text = run("grid", nets["dickert"], "--dg-buses", "2")
    assert text.exit_code == 0, text.stderr
    shown = text.stdout + text.stderr
    assert (("rating" in shown.lower()) and any(mentions(shown, x) for x in labels)) \
        or not exceeded
