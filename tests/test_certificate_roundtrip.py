"""Certificate files written by the checker and re-checked by the independent audit
(issue 20, items 3 and 4): round trips on the bundled examples, the CIGRE feeder and a
search-decided network of 200, and the refusals of a tampered system, a tampered
Lyapunov block, a certificate of another system and a witness that is not unstable.

The two hash implementations (``retro_lmi.evidence`` on the checker side,
``retro_lmi.auditor`` on the auditor side) are written independently from the rule of
docs/pages/certificates.md and are compared here, and both with a third one written in
this file.
"""

from __future__ import annotations

import copy
import hashlib
import json

import networkx as nx
import numpy as np
import pytest

import retro_lmi as rl
from retro_lmi import evidence
from retro_lmi.generators import random_network, random_tree_network
from retro_lmi.io import example_path, load_example, write_system
from retro_lmi.resilience import check_assumption1
from retro_lmi.system import Network, Subsystem
from tests.cli_helpers import invoke

audit_mod = pytest.importorskip("retro_lmi.auditor")

EXAMPLES = ("path6", "fragile3", "illposed3", "algebraic_ring3")


def _third_hash(doc: dict) -> str:
    """The canonical content rule, a third time: shapes from A, L, W, C and the first of
    B, U, D; absent optional blocks as zeros; couplings sorted; name left out."""
    subs = []
    for item in doc["subsystems"]:
        A = np.asarray(item["A"], float).reshape(len(item["A"]), -1)
        n = A.shape[0]

        def mat(key, rows, cols, item=item):
            v = item.get(key)
            if v is None or (isinstance(v, list) and len(v) == 0):
                return np.zeros((rows, cols))
            return np.asarray(v, float).reshape(rows, cols) if rows * cols else \
                np.zeros((rows, cols))

        L = np.asarray(item["L"], float).reshape(n, -1) if item["L"] else np.zeros((n, 0))
        p = L.shape[1]
        W = np.asarray(item["W"], float).reshape(-1, n) if item["W"] else np.zeros((0, n))
        C = np.asarray(item["C"], float).reshape(-1, n) if item["C"] else np.zeros((0, n))
        q, ll = W.shape[0], C.shape[0]
        m = 0
        for key, rows in (("B", n), ("U", q), ("D", ll)):
            v = item.get(key)
            if v is not None and len(v) and rows:
                m = np.asarray(v, float).reshape(rows, -1).shape[1]
                break
        out = {"id": item["id"]}
        for key, arr in (("A", A), ("L", L), ("W", W), ("C", C), ("B", mat("B", n, m)),
                         ("Z", mat("Z", q, p)), ("U", mat("U", q, m)),
                         ("E", mat("E", ll, p)), ("D", mat("D", ll, m))):
            out[key] = [[float(x) + 0.0 for x in row] for row in arr]
        subs.append(out)
    cpl = sorted(({"to": c["to"], "from": c["from"],
                   "M": [[float(x) + 0.0 for x in row] for row in c["M"]]}
                  for c in doc.get("couplings", [])), key=lambda c: (c["to"], c["from"]))
    blob = json.dumps({"format": "retro-lmi/system@1", "dt": doc.get("dt"),
                       "subsystems": subs, "couplings": cpl}, sort_keys=True,
                      separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()


def _nets():
    nets = {name: load_example(name) for name in EXAMPLES}
    nets["random_loops"] = random_network(nx.gnp_random_graph(6, 0.5, seed=3, directed=True),
                                          algebraic=0.3, feedthrough=0.2, seed=3)
    nets["with_D"] = Network([Subsystem("a", [[-1.0, 0.5], [0.0, -2.0]], [[1.0], [0.0]],
                                        [[0.0, 1.0]], [[1.0, 0.0]], B=[[0.0], [1.0]],
                                        D=[[0.25]], Z=[[0.5]]),
                              Subsystem("b", [[-3.0]], [[1.0]], [[1.0]], [[1.0]])],
                             {("a", "b"): [[1.0]], ("b", "a"): [[0.5]]})
    return nets


@pytest.mark.parametrize("name", list(_nets()))
def test_three_hash_implementations_agree(name, tmp_path):
    net = _nets()[name]
    path = tmp_path / "s.json"
    write_system(path, net)
    doc = json.loads(path.read_text())
    h = evidence.system_sha256(net)
    assert h == audit_mod.system_sha256(doc) == _third_hash(doc)
    # re-indenting or renaming does not change it; changing a number does
    doc2 = copy.deepcopy(doc)
    doc2["name"] = "renamed"
    assert audit_mod.system_sha256(doc2) == h
    doc2["subsystems"][0]["A"][0][0] += 2.0 ** -40
    assert audit_mod.system_sha256(doc2) != h


@pytest.mark.parametrize("name", ["path6", "fragile3", "illposed3", "algebraic_ring3"])
def test_bundled_examples_hash_from_the_shipped_file(name):
    doc = json.loads(example_path(name).read_text())
    assert audit_mod.system_sha256(doc) == evidence.system_sha256(load_example(name))


@pytest.mark.parametrize("method", ["auto", "exact", "brute", "certificate", "search"])
@pytest.mark.parametrize("name", EXAMPLES)
def test_round_trip_bundled_examples(name, method, tmp_path):
    net = load_example(name)
    cert = tmp_path / "cert.json"
    rep = rl.check(net, method=method, certificate=cert)
    assert rep.certificate == str(cert)
    res = audit_mod.audit(example_path(name), cert)
    assert res.status == "valid", (name, method, res.reason)
    assert res.verdict == rep.verdict
    data = json.loads(cert.read_text())
    assert data["format"] == "retro-lmi/certificate@1"
    if rep.verdict == "holds":
        assert len(data["parts"]) >= 1
        assert data.get("certified_margin") is None or \
            data["certified_margin"] <= (rep.certified_margin or 0) + 1e-9 or \
            method == "search"


def test_round_trip_with_margin(tmp_path):
    net = load_example("path6")
    for method in ("exact", "certificate"):
        cert = tmp_path / f"{method}.json"
        assert rl.check(net, method=method, margin=0.5, certificate=cert).verdict == "holds"
        assert audit_mod.audit(example_path("path6"), cert).status == "valid"
        # the same certificate claims margin 0.5: raising the claimed margin beyond what
        # the evidence proves is caught
        data = json.loads(cert.read_text())
        data["margin"] = 0.95
        res = audit_mod.audit(example_path("path6"), data)
        assert res.status != "valid", res.reason
    cert = tmp_path / "fails.json"
    assert rl.check(net, method="exact", margin=100.0, certificate=cert).verdict == "fails"
    assert audit_mod.audit(example_path("path6"), cert).status == "valid"


def test_round_trip_cigre_feeder(tmp_path):
    pytest.importorskip("pandapower")
    net = rl.cigre_lv_five().network
    sysfile = tmp_path / "cigre.json"
    write_system(sysfile, net)
    cert = tmp_path / "cert.json"
    rep = rl.check(net, certificate=cert)
    assert rep.verdict == "holds"
    res = audit_mod.audit(sysfile, cert)
    assert res.status == "valid", res.reason


def test_round_trip_search_decided_network_of_200(tmp_path):
    net = random_tree_network(200, seed=1)
    sysfile = tmp_path / "tree.json"
    write_system(sysfile, net)
    cert = tmp_path / "cert.json"
    rep = check_assumption1(net, method="search", budget=120)
    assert rep.verdict == "holds" and rep.method == "search"
    evidence.write_certificate(cert, net, rep, margin=0.0, budget=120)
    res = audit_mod.audit(sysfile, cert, budget=120)
    assert res.status == "valid", res.reason


@pytest.fixture()
def lyapunov_cert(tmp_path):
    net = load_example("path6")
    sysfile = tmp_path / "path6.json"
    write_system(sysfile, net)
    cert = tmp_path / "cert.json"
    rep = rl.check(net, method="certificate", certificate=cert)
    assert rep.decided_by == "block-diagonal Lyapunov certificate"
    assert audit_mod.audit(sysfile, cert).status == "valid"
    return sysfile, cert


def test_audit_refuses_a_tampered_coupling(lyapunov_cert):
    sysfile, cert = lyapunov_cert
    doc = json.loads(sysfile.read_text())
    doc["couplings"][0]["M"][0][0] *= 1.0 + 2.0 ** -30
    sysfile.write_text(json.dumps(doc))
    res = audit_mod.audit(sysfile, cert)
    assert res.status == "invalid" and res.exit_code == 1
    assert "sha256" in res.reason


def test_audit_refuses_a_tampered_p_block(lyapunov_cert):
    sysfile, cert = lyapunov_cert
    data = json.loads(cert.read_text())
    P = data["parts"][0]["evidence"]["P"]
    first = next(iter(P))
    P[first][0][0] = -P[first][0][0]   # no longer positive definite
    res = audit_mod.audit(sysfile, data)
    assert res.status == "invalid" and res.exit_code == 1, res.reason


def test_audit_refuses_a_certificate_of_another_system(lyapunov_cert):
    _, cert = lyapunov_cert
    res = audit_mod.audit(example_path("algebraic_ring3"), cert)
    assert res.status == "invalid" and "sha256" in res.reason


def test_audit_refuses_a_witness_that_is_not_unstable(tmp_path):
    net = load_example("fragile3")
    cert = tmp_path / "cert.json"
    assert rl.check(net, certificate=cert).verdict == "fails"
    data = json.loads(cert.read_text())
    assert data["witness"]["kind"] == "unstable"
    # a stable singleton named as the witness
    data["witness"]["subsystems"] = [net.ids[0]]
    assert check_assumption1(net.restrict([net.ids[0]])).verdict == "holds"
    res = audit_mod.audit(example_path("fragile3"), data)
    assert res.status == "invalid", res.reason


def test_cli_check_certificate_then_audit(tmp_path):
    cert = tmp_path / "cert.json"
    rc, out, _ = invoke("check", "--example", "path6", "--certificate", cert, "--quiet")
    assert rc == 0 and cert.exists() and "certificate:" in out
    rc, out, err = invoke("audit", example_path("path6"), cert)
    assert rc == 0, (out, err)
    rc, out, err = invoke("audit", example_path("fragile3"), cert)
    assert rc == 1, (out, err)


def test_cli_check_json_names_the_certificate(tmp_path):
    cert = tmp_path / "c.json"
    rc, out, _ = invoke("check", "--example", "illposed3", "--certificate", cert, "--json")
    assert rc == 1
    assert json.loads(out)["certificate"] == str(cert)
    assert json.loads(cert.read_text())["witness"]["kind"] == "ill_posed"


def test_verify_certificate_round_trip_and_tampered_gains(tmp_path):
    from retro_lmi.io import write_gains
    from retro_lmi.observers.designs import retrofit_design

    net = load_example("path6")
    sysfile = write_system(tmp_path / "path6.json", net)
    H = retrofit_design(net).gains
    gfile = write_gains(tmp_path / "g.json", H)
    cert = tmp_path / "v.json"
    rc, out, err = invoke("verify", sysfile, gfile, "--certificate", cert)
    assert rc == 0, (out, err)
    data = json.loads(cert.read_text())
    assert data["claim"] == "retrofit_verification" and data["verdict"] == "holds"
    assert audit_mod.audit(sysfile, cert).status == "valid"
    # every local block A_i + H_i C_i is stable: check it here independently
    for s in net.subsystems:
        assert np.linalg.eigvals(s.A + np.asarray(data["gains"][s.id]) @ s.C).real.max() < 0
    # a changed gain no longer matches the gains hash
    data["gains"][net.ids[0]][0][0] += 1.0
    assert audit_mod.audit(sysfile, data).status == "invalid"


def test_verify_certificate_of_a_destabilising_gain_fails_with_a_local_witness(tmp_path):
    net = load_example("path6")
    sysfile = write_system(tmp_path / "path6.json", net)
    # H_1 = +5 on the measured state: A_1 + H_1 C_1 has trace +3 > 0, so it is unstable
    H = {s.id: np.zeros((s.n, s.l)) for s in net.subsystems}
    H[net.ids[0]] = np.array([[5.0], [0.0]])
    assert np.linalg.eigvals(net.subsystems[0].A + H[net.ids[0]] @ net.subsystems[0].C
                             ).real.max() > 0
    data = evidence.build_verification_certificate(net, H)
    assert data["verdict"] == "fails"
    assert data["witness"] == {"subsystems": [net.ids[0]], "kind": "local_unstable",
                               "enclosure": data["witness"]["enclosure"]}
    res = audit_mod.audit(sysfile, data)
    assert res.status == "valid", res.reason


def test_negative_zero_hashes_as_zero(tmp_path):
    """An all-zero optional block holding -0.0 is left out of the written file (and read
    back as +0.0): the canonical content writes every -0.0 as 0.0, so an in-memory
    network and its own file have one hash."""
    net = Network([Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[-0.0]]),
                   Subsystem("b", [[-2.0]], [[1.0]], [[1.0]], [[1.0]])],
                  {("a", "b"): [[0.5]], ("b", "a"): [[-0.0]]})
    path = write_system(tmp_path / "s.json", net)
    doc = json.loads(path.read_text())
    assert evidence.system_sha256(net) == audit_mod.system_sha256(doc) == _third_hash(doc)
    cert = tmp_path / "c.json"
    assert rl.check(net, certificate=cert).verdict == "holds"
    assert audit_mod.audit(path, cert).status == "valid"
