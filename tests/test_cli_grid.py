"""Tests for ``retro-lmi grid``: the CIGRE LV default, pandapower JSON nets, bad input.

The system files written by ``grid`` are checked with ``retro-lmi check`` and compared
with a LinDistFlow closed form computed here (shared path reactances from the pandapower
line table), not with numbers taken from the code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

pp = pytest.importorskip("pandapower")
pn = pytest.importorskip("pandapower.networks")

from retro_lmi.cli import app  # noqa: E402

runner = CliRunner()


def run(*args: str):
    res = runner.invoke(app, list(args))
    return res


def assert_bad_input(res) -> str:
    assert res.exit_code == 2, (res.exit_code, res.stdout, res.stderr)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.stdout and "Traceback" not in res.stderr
    lines = res.stderr.rstrip("\n").split("\n")
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("retro-lmi: error: "), res.stderr
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("grid")
    net = pn.case33bw()
    pp.to_json(net, str(d / "case33.json"))
    mesh = pn.case33bw()
    mesh.line["in_service"] = True  # close the five tie lines
    pp.to_json(mesh, str(d / "mesh.json"))
    (d / "other.json").write_text(json.dumps({"format": "something else", "a": [1, 2]}))
    (d / "broken.json").write_text("{not json")
    return {"dir": d, "case33": d / "case33.json", "mesh": d / "mesh.json",
            "other": d / "other.json", "broken": d / "broken.json"}


@pytest.fixture(scope="module")
def cigre_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("cigre")
    out = d / "sys.json"
    res = run("grid", "cigre-lv", "-o", str(out))
    return res, out


# ------------------------------------------------------------------ cigre-lv
def test_cigre_writes_system_that_checks(cigre_run):
    res, out = cigre_run
    assert res.exit_code == 0, res.stderr
    assert out.is_file()
    assert "Assumption 1 holds" in res.stdout
    chk = run("check", str(out), "--json")
    assert chk.exit_code == 0, chk.stderr
    d = json.loads(chk.stdout)
    assert d["assumption1"] is True
    assert d["subsets_total"] == 31
    assert d["N"] == 5
    brute = run("check", str(out), "--json", "--method", "brute")
    assert brute.exit_code == 0
    assert json.loads(brute.stdout)["subsets_checked"] == 31


def test_cigre_system_file_matrices(cigre_run):
    """The written file's full closed loop is -T^-1 (I + 2 K X), X the shared path
    reactances of R11, R15, R16, R17, R18 from R1 (CIGRE line data, tau = 1)."""
    _, out = cigre_run
    doc = json.loads(out.read_text())
    assert doc["format"] == "retro-lmi/system@1"
    assert [s["id"] for s in doc["subsystems"]] == [f"dg{k}" for k in range(1, 6)]
    net = pn.create_cigre_network_lv()
    name = {str(v): k for k, v in net.bus.name.items()}
    g = nx.Graph()
    for _, ln in net.line.iterrows():
        g.add_edge(int(ln.from_bus), int(ln.to_bus),
                   x=float(ln.x_ohm_per_km) * float(ln.length_km))
    root = name["Bus R1"]
    paths = []
    for b in ("R11", "R15", "R16", "R17", "R18"):
        p = nx.shortest_path(g, root, name[f"Bus {b}"])
        paths.append({frozenset(e) for e in zip(p[:-1], p[1:], strict=True)})
    X = np.array([[sum(g.edges[tuple(e)]["x"] for e in a & b) for b in paths] for a in paths])
    # kappa from the file: L_i[0] = -kappa_i / tau_i (tau = 1); dg1 hangs at the
    # substation, so its own state matrix is -(1 + 2 kappa_1 X_11)
    kap = np.array([-s["L"][0][0] for s in doc["subsystems"]])
    assert_allclose(doc["subsystems"][0]["A"][0][0], -(1 + 2 * kap[0] * X[0, 0]),
                    rtol=1e-12)
    # kappa = rating / (2 * 230 * 11.5) with rating = |S_load| per phase
    s_load = []
    for b in ("R11", "R15", "R16", "R17", "R18"):
        ld = net.load[net.load.bus == name[f"Bus {b}"]].iloc[0]
        s_load.append(1e6 * math.hypot(ld.p_mw, ld.q_mvar) / 3)
    assert_allclose(kap, np.array(s_load) / (2 * 230.0 * 11.5), rtol=1e-12)
    # assemble A_cl(full) from the raw file (Z M is nilpotent on a tree)
    ids = [s["id"] for s in doc["subsystems"]]
    N = len(ids)
    A = np.zeros((N, N))
    L = np.zeros((N, 3 * N))
    W = np.zeros((3 * N, N))
    Z = np.zeros((3 * N, 3 * N))
    M = np.zeros((3 * N, 3 * N))
    for k, s in enumerate(doc["subsystems"]):
        A[k, k] = s["A"][0][0]
        L[k, 3 * k:3 * k + 3] = s["L"][0]
        W[3 * k:3 * k + 3, k] = np.array(s["W"])[:, 0]
        Z[3 * k:3 * k + 3, 3 * k:3 * k + 3] = s["Z"]
    for c in doc["couplings"]:
        i, j = ids.index(c["to"]), ids.index(c["from"])
        M[3 * i:3 * i + 3, 3 * j:3 * j + 3] = c["M"]
    Acl = A + L @ M @ np.linalg.solve(np.eye(3 * N) - Z @ M, W)
    assert_allclose(Acl, -(np.eye(N) + 2 * kap[:, None] * X), rtol=1e-10, atol=1e-12)


def test_cigre_json_summary():
    res = run("grid", "cigre-lv", "--json")
    assert res.exit_code == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["N"] == 5
    # against the net as saved: the paper's model holds R1 at 230 V, the net has its
    # transformer, so the levels differ by about a volt and the sensitivity by ~50 %
    assert 0.5 < d["runpp_max_abs_diff_v"] < 5.0
    assert d["validation"]["sensitivity_rel_error_fro"] > 0.2
    assert d["structural_certificate"]["holds"] is True
    assert [c["bus"] for c in d["customers"]] == [f"Bus R{k}" for k in (11, 15, 16, 17, 18)]
    assert [c["connection"] for c in d["customers"]] == [f"Bus R{k}"
                                                         for k in (3, 4, 6, 9, 10)]
    assert d["output"] is None
    v = np.array(d["v_nominal_v"])
    assert np.all((v > 200) & (v < 230))


def test_cigre_tau_option():
    res = run("grid", "cigre-lv", "--json", "--tau", "2.5")
    assert res.exit_code == 0, res.stderr
    assert {c["tau_s"] for c in json.loads(res.stdout)["customers"]} == {2.5}


def test_cigre_rejects_dg_bus_options():
    msg = assert_bad_input(run("grid", "cigre-lv", "--dg-buses", "Bus R11"))
    assert "cigre-lv fixes its DG buses" in msg


# ------------------------------------------------------------------ pandapower JSON
def test_pandapower_json_net(files):
    out = files["dir"] / "s.json"
    res = run("grid", str(files["case33"]), "--dg-buses", "6,12,17", "-o", str(out))
    assert res.exit_code == 0, res.stderr
    assert out.is_file()
    chk = run("check", str(out))
    assert chk.exit_code == 0, chk.stderr
    assert "HOLDS" in chk.stdout
    js = run("grid", str(files["case33"]), "--dg-buses", "6,12,17", "--json")
    assert js.exit_code == 0, js.stderr
    d = json.loads(js.stdout)
    assert d["N"] == 3 and d["system"] == "case33"
    vn = 12.66e3 / math.sqrt(3)
    assert math.isfinite(d["runpp_max_abs_diff_v"])
    assert d["runpp_max_abs_diff_v"] < 0.05 * vn
    # the default model is the linearised AC power flow: no structural certificate
    assert d["model"] == "ac"
    assert d["structural_certificate"]["holds"] is False
    assert d["validation"]["sensitivity_rel_error_fro"] < 1e-4
    lin = json.loads(run("grid", str(files["case33"]), "--dg-buses", "6,12,17", "--json",
                         "--model", "lindistflow").stdout)
    assert lin["structural_certificate"]["holds"] is True
    # per-phase conversion of the case33bw loads, independently
    net = pn.case33bw()
    for c, b in zip(d["customers"], (6, 12, 17), strict=True):
        ld = net.load[net.load.bus == b].iloc[0]
        assert_allclose(c["p_w"], -1e6 * ld.p_mw / 3, rtol=1e-12)
        assert_allclose(c["qc_var"], 1e6 * ld.q_mvar / 3, rtol=1e-12)


# ------------------------------------------------------------------ bad input
def test_missing_file(files):
    msg = assert_bad_input(run("grid", str(files["dir"] / "nope.json"), "--dg-buses", "6"))
    assert "no such file" in msg


def test_not_a_pandapower_net(files):
    for key in ("other", "broken"):
        msg = assert_bad_input(run("grid", str(files[key]), "--dg-buses", "6"))
        assert "not a pandapower JSON net" in msg


def test_dg_buses_missing(files):
    msg = assert_bad_input(run("grid", str(files["case33"])))
    assert "--dg-buses" in msg


def test_unknown_bus(files):
    msg = assert_bad_input(run("grid", str(files["case33"]), "--dg-buses", "6,99"))
    assert "99" in msg
    msg = assert_bad_input(run("grid", str(files["case33"]), "--dg-buses", "6,nowhere"))
    assert "nowhere" in msg


def test_meshed_net(files):
    msg = assert_bad_input(run("grid", str(files["mesh"]), "--dg-buses", "6,12"))
    assert "not radial" in msg


def test_connection_not_on_path(files):
    msg = assert_bad_input(run("grid", str(files["case33"]), "--dg-buses", "6,12",
                               "--connections", "6,24"))
    assert "not on the path" in msg


def test_duplicate_dg_bus(files):
    msg = assert_bad_input(run("grid", str(files["case33"]), "--dg-buses", "6,6"))
    assert "given twice" in msg
