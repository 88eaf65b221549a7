"""``verify`` with certificates on discrete-time networks (retrofit_verification).

For sampled feeders, random discrete networks that hold Assumption 1 and that fail it,
gains with a local loop that is not Schur and an ill-posed network: the verdict of
``rl.verify`` and of ``retro-lmi verify`` (exit 0 / 1) against an independent numpy
enumeration of the spectral radii of every sub-network's eq. 6 error matrix (the
explicit error system, and ``A_cl(I)`` assembled here from the raw matrices with the
local loops), the certificate written by the library
(:func:`retro_lmi.evidence.build_verification_certificate`) and by the command line,
its exact audit (:func:`retro_lmi.auditor.audit`, ``retro-lmi audit``), the time base in
the system hash the certificate names, and tampered certificates and systems (a
changed Stein ``P`` block, gains, evidence kind, dropped block, a changed or removed
``dt``), which must audit invalid.
"""

from __future__ import annotations

import copy
import functools
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_helpers import invoke
from model_helpers import acl_by_hand
from test_discrete import _random_discrete

import retro_lmi as rl
from retro_lmi import auditor, evidence
from retro_lmi.generators import radial_feeder
from retro_lmi.io import system_to_dict, write_gains, write_system
from retro_lmi.observers.realize import error_matrix
from retro_lmi.system import Network, Subsystem, discretize


# ------------------------------------------------------------------ the independent side
def enumerate_retrofit(net: Network, H: dict[str, Any]) -> dict[str, Any]:
    """Every sub-network by numpy: the largest ``rho - 1`` of the eq. 6 error matrix, the
    number of unstable and of ill-posed sub-networks, and whether every local loop
    ``A_i + H_i C_i`` is Schur. The explicit error system (realised by
    :func:`~retro_lmi.observers.realize.error_matrix`) and the hand-built spectrum
    ``spec A_cl(I) U spec(A_i + H_i C_i)`` must agree on each."""
    local = {k: float(np.abs(np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C)).max())
             for k in net.ids}
    worst, unstable, ill = -math.inf, 0, []
    for r in range(1, net.N + 1):
        for S in itertools.combinations(range(net.N), r):
            ids = [net.ids[k] for k in S]
            acl = acl_by_hand(net, S)
            if acl is None:
                ill.append(ids)
                continue
            rho = max(float(np.abs(np.linalg.eigvals(acl)).max()),
                      max(local[k] for k in ids))
            explicit = float(np.abs(np.linalg.eigvals(
                error_matrix(net, H, ids, kind="retrofit"))).max())
            assert abs(explicit - rho) < 1e-7 * max(1.0, rho), (ids, explicit, rho)
            worst = max(worst, rho - 1.0)
            unstable += rho >= 1.0
    return {"worst": worst, "unstable": unstable, "ill": ill,
            "locals_schur": all(v < 1 for v in local.values()),
            "holds": not ill and unstable == 0}


# ------------------------------------------------------------------ the networks
def _sampled(T: float) -> tuple[Network, dict[str, Any]]:
    net = discretize(radial_feeder(4), T)
    return net, rl.design(net, "retrofit").gains


def _sampled_kalman() -> tuple[Network, dict[str, Any]]:
    net = discretize(rl.load_example("path6"), 0.05)
    d = rl.design(net, "retrofit", noise_cov={"default": {"process": 0.01, "sensor": 0.1}})
    return net, d.gains


def _random(seed: int) -> tuple[Network, dict[str, Any]]:
    net = _random_discrete(seed, N=4, loops=seed % 3 == 0)
    return net, rl.design(net, "retrofit").gains


def _local_not_schur() -> tuple[Network, dict[str, Any]]:
    """Assumption 1 holds (seed 0), but ``A_s0 + H_s0 C_s0`` has spectral radius > 1."""
    net, H = _random(0)
    H = {k: np.asarray(v, dtype=float) for k, v in H.items()}
    H["s0"] = H["s0"] + 3.0
    return net, H


def _ill_posed() -> tuple[Network, dict[str, Any]]:
    """Two subsystems with ``Z = 1`` and ``M = 1`` both ways: ``I - Z M`` is singular for
    the pair."""
    s = [Subsystem(k, [[0.5]], [[1.0]], [[1.0]], [[1.0]], Z=[[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[1.0]], ("b", "a"): [[1.0]]}, dt=0.1)
    return net, rl.design(net, "retrofit").gains


CASES = {
    "sampled-0.01": lambda: _sampled(0.01),
    "sampled-0.1": lambda: _sampled(0.1),
    "sampled-0.5": lambda: _sampled(0.5),
    "sampled-kalman": _sampled_kalman,
    "random-holds-0": lambda: _random(0),
    "random-holds-3": lambda: _random(3),
    "random-holds-4": lambda: _random(4),
    "random-holds-6": lambda: _random(6),
    "random-fails-18": lambda: _random(18),
    "random-fails-21": lambda: _random(21),
    "local-not-schur": _local_not_schur,
    "ill-posed": _ill_posed,
}
#: What each case must be (so that every kind of answer is covered).
EXPECTED = {"random-fails-18": "unstable", "random-fails-21": "unstable",
            "local-not-schur": "local_unstable", "ill-posed": "ill_posed"}


@pytest.mark.parametrize("name", sorted(CASES))
def test_library_verdict_and_certificate_against_the_enumeration(name: str) -> None:
    net, H = CASES[name]()
    assert net.is_discrete
    ref = enumerate_retrofit(net, H)
    rep = rl.verify(net, H)
    r = rep.results["retrofit"]
    assert rep.passed == ref["holds"], (rep.verdict, ref)
    assert rep.n_ill_posed == len(ref["ill"])
    assert sorted(map(sorted, rep.ill_posed_subsets)) == sorted(map(sorted, ref["ill"]))
    if not ref["ill"]:
        assert r.n_unstable == ref["unstable"]
        assert abs(r.worst_abscissa - ref["worst"]) < 1e-9
    for k in net.ids:   # rho(A_i + H_i C_i) - 1
        want = float(np.abs(np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C)).max())
        assert abs(r.local_abscissa[k] - (want - 1.0)) < 1e-12
    # the certificate, written by the library, audited exactly
    cert = evidence.build_verification_certificate(net, H)
    assert cert["claim"] == "retrofit_verification"
    assert cert["verdict"] == ("holds" if ref["holds"] else "fails")
    sysd = system_to_dict(net)
    res = auditor.audit(sysd, cert)
    assert res.status == "valid", res.reason
    assert res.verdict == cert["verdict"]
    if cert["verdict"] == "holds":
        # certified: every sub-network's rho <= 1 - certified_margin (independently)
        assert 0 <= cert["certified_margin"] <= -ref["worst"] + 1e-12
        # only kinds of evidence that prove discrete-time stability, never a continuous
        # Lyapunov-type one
        for part in cert["parts"]:
            kind = part["evidence"]["kind"]
            assert kind in ("enumeration", "stein") or kind.startswith("discrete_"), kind
    else:
        kind = cert["witness"]["kind"]
        assert kind == EXPECTED.get(name, kind)
        J = cert["witness"]["subsystems"]
        pos = tuple(sorted(net.index[k] for k in J))
        if kind == "ill_posed":
            assert J in ref["ill"] or sorted(J) in map(sorted, ref["ill"])
        elif kind == "local_unstable":
            k = J[0]
            assert np.abs(np.linalg.eigvals(net[k].A + np.asarray(H[k]) @ net[k].C)).max() >= 1
        else:
            acl = acl_by_hand(net, pos)
            assert acl is not None and np.abs(np.linalg.eigvals(acl)).max() >= 1
    if name in EXPECTED:
        assert cert["witness"]["kind"] == EXPECTED[name]


def test_the_cases_cover_every_answer() -> None:
    verdicts = {name: evidence.build_verification_certificate(*CASES[name]())["verdict"]
                for name in ("random-holds-0", "random-fails-18", "local-not-schur",
                             "ill-posed", "sampled-kalman")}
    assert verdicts == {"random-holds-0": "holds", "random-fails-18": "fails",
                        "local-not-schur": "fails", "ill-posed": "fails",
                        "sampled-kalman": "holds"}


@pytest.mark.parametrize("name", ["sampled-0.1", "sampled-kalman", "random-holds-0",
                                  "random-fails-18", "local-not-schur", "ill-posed"])
def test_cli_verify_certificate_and_audit(name: str, tmp_path: Path) -> None:
    net, H = CASES[name]()
    ref = enumerate_retrofit(net, H)
    sysf = write_system(tmp_path / "sys.json", net)
    gf = write_gains(tmp_path / "gains.json", H)
    cf = tmp_path / "cert.json"
    rc, stdout, stderr = invoke("verify", sysf, gf, "--certificate", cf, "--json")
    assert rc == (0 if ref["holds"] else 1), (rc, stderr)
    out = json.loads(stdout)
    assert out["verdict"] == ("verified" if ref["holds"] else "fails")
    if not ref["ill"]:
        assert abs(out["retrofit"]["worst_abscissa"] - ref["worst"]) < 1e-9
    cert = json.loads(cf.read_text(encoding="utf-8"))
    assert cert["format"] == "retro-lmi/certificate@1"
    assert cert["claim"] == "retrofit_verification"
    assert cert["verdict"] == ("holds" if ref["holds"] else "fails")
    # the time base: the certificate names its system by a hash of the canonical
    # content, which holds dt (certificate@1 has no dt of its own)
    doc = json.loads(sysf.read_text(encoding="utf-8"))
    assert doc["dt"] == net.dt
    assert evidence.canonical_content(net)["dt"] == net.dt
    assert cert["system"]["sha256"] == auditor.system_sha256(doc) == evidence.system_sha256(net)
    assert "dt" not in cert and "dt" not in cert["system"]
    rc, stdout, stderr = invoke("audit", sysf, cf, "--json")
    assert rc == 0, (stdout, stderr)
    assert json.loads(stdout)["status"] == "valid"
    # the text output names the discrete growth
    rc, stdout, _ = invoke("verify", sysf, gf)
    assert "rho - 1" in stdout and "abscissa" not in stdout.split("\n")[1]


@pytest.mark.parametrize("margin", [0.0, 0.02, 0.05, 0.1, 0.3])
def test_margin_is_a_contraction_requirement(margin: float, tmp_path: Path) -> None:
    """``--margin m``: stable means every sub-network's rho < 1 - m (by enumeration)."""
    net, H = _random(3)
    ref = enumerate_retrofit(net, H)
    want = ref["worst"] < -margin
    rep = rl.verify(net, H, margin=margin)
    assert rep.passed == want
    cert = evidence.build_verification_certificate(net, H, margin=margin)
    assert cert["verdict"] == ("holds" if want else "fails")
    assert auditor.audit(system_to_dict(net), cert).status == "valid"
    sysf = write_system(tmp_path / "s.json", net)
    gf = write_gains(tmp_path / "g.json", H)
    rc, _, _ = invoke("verify", sysf, gf, "--margin", margin, "--certificate",
                      tmp_path / "c.json")
    assert rc == (0 if want else 1)
    assert invoke("audit", sysf, tmp_path / "c.json")[0] == 0


# ------------------------------------------------------------------ tampering
def test_tampered_certificates_and_systems_audit_invalid(tmp_path: Path) -> None:
    net, H = _sampled(0.1)
    cert = evidence.build_verification_certificate(net, H)
    sysd = system_to_dict(net)
    assert auditor.audit(sysd, cert).status == "valid"

    def status(c: dict[str, Any], s: dict[str, Any] | None = None) -> str:
        return auditor.audit(sysd if s is None else s, c).status

    # the system's time base changed or removed: another system (its hash covers dt)
    for change in ({"dt": 0.2}, {"dt": None}):
        assert status(cert, {**sysd, **change}) == "invalid"
    no_dt = {k: v for k, v in sysd.items() if k != "dt"}
    assert status(cert, no_dt) == "invalid"
    # the continuous original's certificate does not prove the sampled system either
    cont = radial_feeder(4)
    ccert = evidence.build_verification_certificate(cont, rl.design(cont).gains)
    assert auditor.audit(system_to_dict(cont), ccert).status == "valid"
    assert status(ccert) == "invalid"
    # a changed gain (hash mismatch), and a destabilising gain with its hash recomputed
    t = copy.deepcopy(cert)
    t["gains"][net.ids[0]][0][0] += 1e-9
    assert status(t) == "invalid"
    t = copy.deepcopy(cert)
    g = {k: np.asarray(v) for k, v in t["gains"].items()}
    g[net.ids[0]] = g[net.ids[0]] + 5.0
    t["gains"] = {k: v.tolist() for k, v in g.items()}
    t["gains_sha256"] = evidence.gains_sha256(g)
    assert status(t) == "invalid"
    # a continuous-time kind of evidence on the discrete system
    t = copy.deepcopy(cert)
    t["parts"][0]["evidence"]["kind"] = "lyapunov"
    assert status(t) == "invalid"
    # an enumeration block dropped, a certified margin above the proof
    t = copy.deepcopy(cert)
    t["parts"][0]["evidence"]["blocks"].pop()
    assert status(t) == "invalid"
    t = copy.deepcopy(cert)
    t["certified_margin"] = cert["certified_margin"] + 0.05
    # not proved; the audit answers undecided, not invalid: in discrete time it checks a
    # certified margin by the strict Schur test only, which cannot tell a false claim
    # from a tie on the circle
    assert status(t) != "valid"
    # a "fails" verdict without a true witness
    t = copy.deepcopy(cert)
    t.update(verdict="fails", witness={"subsystems": [net.ids[0]], "kind": "local_unstable",
                                       "enclosure": None})
    assert status(t) == "invalid"
    # on the command line: exit 1
    sysf = write_system(tmp_path / "s.json", net)
    (tmp_path / "nodt.json").write_text(json.dumps(no_dt), encoding="utf-8")
    (tmp_path / "c.json").write_text(json.dumps(cert), encoding="utf-8")
    assert invoke("audit", sysf, tmp_path / "c.json")[0] == 0
    assert invoke("audit", tmp_path / "nodt.json", tmp_path / "c.json")[0] == 1


@pytest.mark.parametrize("name", ["sampled-0.1", "sampled-kalman", "random-holds-4"])
def test_stein_evidence_and_a_changed_p_block(name: str, monkeypatch: pytest.MonkeyPatch
                                              ) -> None:
    """The Assumption 1 parts proved by Stein inequalities (blocks P_i; the certificate
    route of the check, chosen here: the auto route picks enumeration or a certificate
    by its predicted cost); a changed P block is invalid."""
    import retro_lmi.resilience as resilience

    monkeypatch.setattr(resilience, "check_assumption1",
                        functools.partial(resilience.check_assumption1, method="certificate"))
    net, H = CASES[name]()
    ref = enumerate_retrofit(net, H)
    cert = evidence.build_verification_certificate(net, H)
    assert cert["verdict"] == "holds" and ref["holds"]
    assert "stein" in {p["evidence"]["kind"] for p in cert["parts"]}, cert["parts"]
    assert 0 <= cert["certified_margin"] <= -ref["worst"] + 1e-12
    sysd = system_to_dict(net)
    assert auditor.audit(sysd, cert).status == "valid"
    part = max((k for k, p in enumerate(cert["parts"]) if p["evidence"]["kind"] == "stein"),
               key=lambda k: len(cert["parts"][k]["subsystems"]))
    ev = cert["parts"][part]["evidence"]
    k = sorted(ev["P"])[0]
    n = np.asarray(ev["P"][k]).shape[0]
    skew = np.triu(np.ones((n, n)), 1)
    # (in a part of two or more subsystems a tiny P_k cannot pay for the coupling out of
    # k; a larger P_k may well be another valid proof, so it is not a forgery)
    assert len(cert["parts"][part]["subsystems"]) >= 2
    for change in (lambda P: P * 1e-9, lambda P: -P, lambda P: P + skew * 1e-3):
        t = copy.deepcopy(cert)
        t["parts"][part]["evidence"]["P"][k] = change(np.asarray(ev["P"][k])).tolist()
        res = auditor.audit(sysd, t)
        assert res.status == "invalid", res.reason
    # a decay above the one proved
    t = copy.deepcopy(cert)
    t["parts"][part]["evidence"]["decay"] = 0.99
    assert auditor.audit(sysd, t).status == "invalid"


def test_a_local_loop_exactly_on_the_unit_circle() -> None:
    """The enclosure cannot decide a loop with eigenvalue exactly -1; the exact step of
    the certificate decides it as the audit does (on the circle is unstable)."""
    s = [Subsystem(k, [[0.5]], [[0.1]], [[1.0]], [[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[0.1]], ("b", "a"): [[0.1]]}, dt=0.1)
    H = {"a": np.array([[-1.5]]), "b": np.array([[-0.3]])}   # A_a + H_a C_a = -1 exactly
    assert rl.verify(net, H).verdict == "fails"
    cert = evidence.build_verification_certificate(net, H)
    assert cert["verdict"] == "fails"
    assert auditor.audit(system_to_dict(net), cert).status == "valid"


def test_a_continuous_local_loop_on_the_imaginary_axis() -> None:
    """The continuous counterpart: A_a stable, A_a + H_a C_a = [[0, 1], [-1, 0]]
    (eigenvalues +-i exactly), Assumption 1 holds."""
    s = [Subsystem("a", [[0.0, 1.0], [-1.0, -1.0]], [[0.1], [0.0]], [[1.0, 0.0]],
                   [[0.0, 1.0]]),
         Subsystem("b", [[-1.0]], [[0.1]], [[1.0]], [[1.0]])]
    net = Network(s, {("a", "b"): [[0.1]], ("b", "a"): [[0.1]]})
    H = {"a": np.array([[0.0], [1.0]]), "b": np.array([[-0.5]])}
    assert rl.check(net, "exact").holds
    assert rl.verify(net, H).verdict == "fails"
    cert = evidence.build_verification_certificate(net, H)
    assert cert["verdict"] == "fails" and cert["witness"]["kind"] == "local_unstable"
    assert cert["witness"]["subsystems"] == ["a"]
    assert auditor.audit(system_to_dict(net), cert).status == "valid"


def test_verify_json_names_the_time_base(tmp_path) -> None:
    s = [Subsystem(k, [[0.5]], [[0.1]], [[1.0]], [[1.0]]) for k in "ab"]
    net = Network(s, {("a", "b"): [[0.1]], ("b", "a"): [[0.1]]}, dt=0.1)
    H = {"a": np.array([[-0.2]]), "b": np.array([[-0.3]])}
    d = rl.verify(net, H).to_dict()
    assert d["time_base"] == "discrete" and d["dt"] == 0.1
    assert d["verdict"] == "verified"
    # worst_abscissa is rho - 1: the pair's A_cl has eigenvalues 0.5 +- 0.01
    assert abs(d["retrofit"]["worst_abscissa"] - (0.51 - 1.0)) < 1e-12
    cont = rl.verify(Network(s, {("a", "b"): [[0.1]], ("b", "a"): [[0.1]]}), H).to_dict()
    assert cont["time_base"] == "continuous" and cont["dt"] is None
