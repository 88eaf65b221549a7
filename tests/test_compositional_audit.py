"""Certificate files of the compositional route (evidence kinds ``aggregate`` and
``compositional``, docs/pages/certificates.md) and their independent audit: round trips
(check -> certificate file -> audit) on seeded networks of both kinds and on a network
whose parts are decided by different kinds, and tampered certificates and systems that
the audit must refuse.

The audit's answers are compared with computations written here: the eigenvalues of the
closed loops of the sub-networks (numpy; the certified margin must bound them), and a
second exact check of both kinds in :class:`fractions.Fraction` with definiteness by
principal minors (a different criterion from the audit's elimination).

The check tries the whole-network SDPs first on networks of at most
``CERTIFICATE_SDP_FIRST_STATES`` states; the networks here are larger (more states per
subsystem on the small ones), so that the compositional route decides them.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import random
from fractions import Fraction as Fr

import numpy as np
import pytest
from cli_helpers import invoke

import retro_lmi as rl
from retro_lmi.auditor import audit, system_sha256
from retro_lmi.evidence import build_certificate, canonical_content
from retro_lmi.generators import passive_network, random_tree_network
from retro_lmi.io import write_system
from retro_lmi.numerics import CERTIFICATE_SDP_FIRST_STATES
from retro_lmi.system import Network, Subsystem

# ------------------------------------------------------------ reference (Fraction)


def fmat(rows):
    return [[Fr(x) for x in r] for r in rows]


def mul(A, B):
    cols = len(B[0]) if B else 0
    out = [[Fr(0)] * cols for _ in A]
    for i, row in enumerate(A):
        for k, x in enumerate(row):
            if x != 0:
                out[i] = [o + x * b for o, b in zip(out[i], B[k], strict=True)]
    return out


def tr(A, cols=0):
    return [list(r) for r in zip(*A, strict=True)] if A else [[] for _ in range(cols)]


def lin(*terms):
    """sum c * X over (c, X)."""
    r, c = len(terms[0][1]), len(terms[0][1][0]) if terms[0][1] else 0
    return [[sum((k * X[i][j] for k, X in terms), Fr(0)) for j in range(c)]
            for i in range(r)]


def eye(k):
    return [[Fr(int(i == j)) for j in range(k)] for i in range(k)]


def zeros(r, c):
    return [[Fr(0)] * c for _ in range(r)]


def det(A):
    A = [list(r) for r in A]
    k, out = len(A), Fr(1)
    for p in range(k):
        piv = next((i for i in range(p, k) if A[i][p] != 0), None)
        if piv is None:
            return Fr(0)
        if piv != p:
            A[p], A[piv] = A[piv], A[p]
            out = -out
        out *= A[p][p]
        for i in range(p + 1, k):
            f = A[i][p] / A[p][p]
            A[i] = [a - f * b for a, b in zip(A[i], A[p], strict=True)]
    return out


def psd(S):
    """Every principal minor >= 0 (S symmetric)."""
    k = len(S)
    return all(det([[S[i][j] for j in J] for i in J]) >= 0
               for h in range(1, k + 1) for J in itertools.combinations(range(k), h))


def pd(S):
    """Every leading principal minor > 0 (Sylvester)."""
    return all(det([r[:h] for r in S[:h]]) > 0 for h in range(1, len(S) + 1))


def symmetric(S):
    return all(S[i][j] == S[j][i] for i in range(len(S)) for j in range(len(S)))


def block(rows_of_blocks):
    out = []
    for row in rows_of_blocks:
        for r in range(len(row[0])):
            out.append([x for b in row for x in b[r]])
    return out


class Sys:
    """The system document's matrices as Fractions."""

    def __init__(self, sysd):
        self.sub = {}
        for s in sysd["subsystems"]:
            n, p, q = len(s["A"]), len(s["L"][0]) if s["L"] and s["L"][0] else 0, len(s["W"])
            self.sub[s["id"]] = dict(n=n, p=p, q=q, A=fmat(s["A"]), L=fmat(s["L"]),
                                     W=fmat(s["W"]), Z=fmat(s.get("Z") or []))
        self.M = {(c["to"], c["from"]): fmat(c["M"]) for c in sysd["couplings"]}


def ref_aggregate(sysd, ev):
    net = Sys(sysd)
    part, a = ev_members(ev), Fr(ev["decay"])
    inside = set(part)
    if any(x != 0 for i in part for r in net.sub[i]["Z"] for x in r):
        return False
    P = {i: fmat(ev["P"][i]) for i in part}
    mu = {i: Fr(ev["mu"][i]) for i in part}
    d = {i: Fr(ev["d"][i]) for i in part}
    g = {(t, f): Fr(x) for t, f, x in ev["gamma"]}
    if any(x < 0 for x in g.values()) or any(not d[i] > 0 for i in part):
        return False
    for i in part:
        s = net.sub[i]
        if not (symmetric(P[i]) and pd(P[i])):
            return False
        Ah = s["A"]
        if (i, i) in net.M:
            Ah = lin((1, Ah), (1, mul(mul(s["L"], net.M[(i, i)]), s["W"])))
        X = lin((2 * mu[i], P[i]), (-1, mul(tr(Ah), P[i])), (-1, mul(P[i], Ah)))
        if not psd(X):
            return False
    for (i, j), M in net.M.items():
        if i == j or i not in inside or j not in inside:
            continue
        K = mul(mul(net.sub[i]["L"], M), net.sub[j]["W"])
        gij = g.get((i, j))
        if gij is None:
            if any(x != 0 for r in K for x in r):
                return False
            continue
        if not psd(lin((gij * gij, P[j]), (-1, mul(mul(tr(K), P[i]), K)))):
            return False
    for i in part:
        row = mu[i] * d[i] + a * d[i] + sum((x * d[f] for (t, f), x in g.items() if t == i),
                                            Fr(0))
        if not row < 0:
            return False
    return True


def ref_compositional(sysd, ev):
    net = Sys(sysd)
    part, a = ev_members(ev), Fr(ev["decay"])
    if any(x != 0 for i in part for r in net.sub[i]["Z"] for x in r):
        return False
    Q, S, R = {}, {}, {}
    for i in part:
        s = net.sub[i]
        n, p, q = s["n"], s["p"], s["q"]
        P, Q[i], S[i], R[i] = (fmat(ev[k][i]) for k in "PQSR")
        Q[i] = Q[i] or zeros(p, p)
        S[i] = S[i] or zeros(p, q)
        R[i] = R[i] or zeros(q, q)
        tau = Fr(ev["tau"][i])
        if not (tau > 0 and symmetric(P) and pd(P) and symmetric(Q[i]) and psd(Q[i])
                and symmetric(R[i])):
            return False
        Ap = lin((1, s["A"]), (a, eye(n)))
        PL = mul(P, s["L"])
        top = block([[lin((1, mul(tr(Ap), P)), (1, mul(P, Ap)), (tau, eye(n))), PL],
                     [tr(PL, p), zeros(p, p)]])
        F = block([[zeros(p, n), eye(p)], [s["W"], zeros(q, p)]])
        Pi = block([[Q[i], S[i]], [tr(S[i], q), R[i]]])
        if not psd(lin((1, mul(mul(tr(F), Pi), F)), (-1, top))):
            return False
    # H over the part's channels, dense
    vo, wo, pt, qt = {}, {}, 0, 0
    for i in part:
        vo[i], wo[i] = pt, qt
        pt, qt = pt + net.sub[i]["p"], qt + net.sub[i]["q"]
    M, Qb, Sb, Rb = zeros(pt, qt), zeros(pt, pt), zeros(pt, qt), zeros(qt, qt)
    for (t, f), Mb in net.M.items():
        if t in vo and f in vo:
            for r, row in enumerate(Mb):
                for c, x in enumerate(row):
                    M[vo[t] + r][wo[f] + c] = x
    for i in part:
        for r in range(net.sub[i]["p"]):
            for c in range(net.sub[i]["p"]):
                Qb[vo[i] + r][vo[i] + c] = Q[i][r][c]
            for c in range(net.sub[i]["q"]):
                Sb[vo[i] + r][wo[i] + c] = S[i][r][c]
        for r in range(net.sub[i]["q"]):
            for c in range(net.sub[i]["q"]):
                Rb[wo[i] + r][wo[i] + c] = R[i][r][c]
    Mt = tr(M, qt)
    H = lin((1, mul(mul(Mt, Qb), M)), (1, mul(Mt, Sb)), (1, mul(tr(Sb, qt), M)), (1, Rb))
    return all(H[r][r] <= 0 and -H[r][r] >= sum(abs(x) for c, x in enumerate(H[r]) if c != r)
               for r in range(qt))


def ev_members(ev):
    return list(ev["P"])


# ------------------------------------------------------------ numpy abscissae


def a_cl(net: Network, J):
    """The closed loop of sub-network J (no algebraic loops): A_J + L_J M_JJ W_J."""
    subs = [net.subsystems[k] for k in J]
    no = np.cumsum([0] + [s.n for s in subs])
    A = np.zeros((no[-1], no[-1]))
    for t, s in enumerate(subs):
        A[no[t]:no[t + 1], no[t]:no[t + 1]] = s.A
    pos = {s.id: t for t, s in enumerate(subs)}
    for (to, frm), M in net.couplings.items():
        if to in pos and frm in pos:
            i, j = pos[to], pos[frm]
            A[no[i]:no[i + 1], no[j]:no[j + 1]] += subs[i].L @ np.asarray(M) @ subs[j].W
    return A


def worst_abscissa(net: Network, subsets):
    return max(float(np.max(np.linalg.eigvals(a_cl(net, J)).real)) for J in subsets)


def sample_subsets(net: Network, count: int, seed: int):
    """The whole network, every singleton and ``count`` random subsets of at most 48
    states (dense eigenvalues of larger ones are slow where BLAS threads compete)."""
    rng = random.Random(seed)
    N, order = net.N, max(s.n for s in net.subsystems)
    out = [tuple(range(N))] + [(k,) for k in range(N)]
    for _ in range(count):
        out.append(tuple(sorted(rng.sample(range(N), rng.randint(2, max(2, min(
            N, 48 // order)))))))
    return out


# ------------------------------------------------------------------- networks


def order_for(N: int) -> int:
    """States per subsystem so that the network has more than
    CERTIFICATE_SDP_FIRST_STATES states (the compositional route comes first)."""
    return max(2, math.ceil((CERTIFICATE_SDP_FIRST_STATES + 1) / N))


def combo(seed: int) -> Network:
    """Three parts: a tree of 20 (two-way couplings), 20 passive units, a singleton x;
    one-way couplings tree -> passive -> x."""
    subs, cpl = [], {}
    k = order_for(40)
    for pre, net in (("t", random_tree_network(20, seed=seed, order=k)),
                     ("p", passive_network(20, seed=seed + 1, order=k))):
        for s in net.subsystems:
            subs.append(Subsystem(pre + s.id, s.A, s.L, s.W, s.C))
        for (to, frm), M in net.couplings.items():
            cpl[(pre + to, pre + frm)] = M
    subs.append(Subsystem("x", [[-2.0]], [[1.0]], [[1.0]], [[1.0]]))
    cpl[("ps1", "ts1")] = [[0.7]]
    cpl[("x", "ps2")] = [[1.5]]
    return Network(subs, cpl, name=f"combo{seed}")


def certify(net: Network, margin: float = 0.0):
    rep = rl.check_assumption1(net, method="certificate", margin=margin)
    assert rep.verdict == "holds", rep.reason
    cert = json.loads(json.dumps(build_certificate(net, rep, margin=margin),
                                 allow_nan=False))
    return rep, cert


def kinds(cert):
    return [p["evidence"]["kind"] for p in cert["parts"]]


def check_against_reference(sysd, cert):
    """Every aggregate / compositional part by the Fraction reference."""
    for p in cert["parts"]:
        ev = p["evidence"]
        if ev["kind"] == "aggregate":
            assert ref_aggregate(sysd, ev), p["subsystems"]
        elif ev["kind"] == "compositional":
            assert ref_compositional(sysd, ev), p["subsystems"]


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize(("gen", "N", "seed", "margin", "kind"), [
    (random_tree_network, 5, 1, 0.0, "aggregate"),
    (random_tree_network, 26, 2, 0.1, "aggregate"),
    (random_tree_network, 60, 3, 0.0, "aggregate"),
    (passive_network, 15, 4, 0.0, "compositional"),
    (passive_network, 30, 5, 0.01, "compositional"),
    (passive_network, 60, 6, 0.0, "compositional"),
])
def test_round_trip_and_soundness(gen, N, seed, margin, kind):
    order = order_for(N)
    net = gen(N, seed=seed, order=order)
    rep, cert = certify(net, margin)
    assert kinds(cert) == [kind]
    assert cert["parts"][0]["subsystems"] == list(net.ids)
    ev = cert["parts"][0]["evidence"]
    assert set(ev["P"]) == set(net.ids)
    sysd = canonical_content(net)
    res = audit(sysd, cert)
    assert res.status == "valid", res.reason
    assert res.parts[0]["kind"] == kind
    cm = cert["certified_margin"]
    assert margin <= cm <= ev["decay"] and cm == pytest.approx(rep.certified_margin)
    # the claim itself, independently: no sub-network has abscissa >= -certified_margin
    worst = worst_abscissa(net, sample_subsets(net, 20, seed))
    assert worst < -cm + 1e-9
    if order <= 4:
        check_against_reference(sysd, cert)


@pytest.mark.parametrize("seed", [0, 3])
def test_parts_of_different_kinds(seed):
    net = combo(seed)
    rep, cert = certify(net)
    by_part = {tuple(p["subsystems"]): p["evidence"]["kind"] for p in cert["parts"]}
    assert by_part[("x",)] == "enumeration"
    assert by_part[tuple(f"ts{k}" for k in range(1, 21))] == "aggregate"
    assert by_part[tuple(f"ps{k}" for k in range(1, 21))] in ("aggregate", "compositional")
    if seed == 0:
        assert "compositional" in by_part.values()
    sysd = canonical_content(net)
    res = audit(sysd, cert)
    assert res.status == "valid", res.reason
    assert [e["status"] for e in res.parts] == ["valid"] * 3
    decays = [p["evidence"].get("decay") for p in cert["parts"]]
    assert cert["certified_margin"] <= min(d for d in decays if d is not None)
    assert worst_abscissa(net, sample_subsets(net, 20, seed)) < -cert["certified_margin"]
    check_against_reference(sysd, cert)


def test_cli_round_trip(tmp_path):
    for name, net, kind in (("passive", passive_network(60, seed=0), "compositional"),
                            ("tree", random_tree_network(60, seed=0), "aggregate")):
        s, c = tmp_path / f"{name}.json", tmp_path / f"{name}.cert.json"
        write_system(s, net)
        rc, out, err = invoke("check", s, "--certificate", c)
        assert rc == 0, (out, err)
        cert = json.loads(c.read_text())
        assert cert["method"] == "certificate" and kinds(cert) == [kind]
        rc, out, err = invoke("audit", s, c)
        assert rc == 0, (out, err)
        # a changed number of the evidence: exit 1
        ev = cert["parts"][0]["evidence"]
        ev["decay"] = ev["decay"] + 5.0
        cert["certified_margin"] = cert["margin"]
        c.write_text(json.dumps(cert))
        rc, out, err = invoke("audit", s, c)
        assert rc == 1, (out, err)


# --------------------------------------------------------------------- tampering


@pytest.fixture(scope="module")
def agg():
    net = random_tree_network(40, seed=3, order=order_for(40))
    _, cert = certify(net)
    assert kinds(cert) == ["aggregate"]
    return net, canonical_content(net), cert


@pytest.fixture(scope="module")
def comp():
    net = passive_network(40, seed=4, order=order_for(40))
    _, cert = certify(net)
    assert kinds(cert) == ["compositional"]
    return net, canonical_content(net), cert


def _tampered(cert, edit):
    c = copy.deepcopy(cert)
    edit(c["parts"][0]["evidence"], c)
    return c


def _expect(sysd, cert, ok, ref, word=""):
    ev = cert["parts"][0]["evidence"]
    assert ref(sysd, ev) is ok
    res = audit(sysd, cert)
    assert res.status == ("valid" if ok else "invalid"), res.reason
    assert word in res.reason, res.reason
    return res


def _coupled(net):
    """``(i, j)`` of the first nonzero coupling ``j -> i``, ``i != j``."""
    (to, frm), _ = next(((k, M) for k, M in sorted(net.couplings.items())
                         if k[0] != k[1] and np.any(M)))
    return to, frm


def test_aggregate_tampering(agg):
    net, sysd, cert = agg
    ev0 = cert["parts"][0]["evidence"]
    to, frm = _coupled(net)
    # P_to scaled up: K^T P_to K <= gamma^2 P_frm breaks (gamma is P-norm sized)
    _expect(sysd, _tampered(cert, lambda ev, c: ev["P"].__setitem__(
        to, (4 * np.asarray(ev["P"][to])).tolist())), False, ref_aggregate,
        "coupling bound")
    # mu below half the largest eigenvalue of P^-1/2 (A^T P + P A) P^-1/2: local bound fails
    s = net.subsystems[net.index[to]]
    Ah = s.A + (s.L @ np.asarray(net.couplings[(to, to)]) @ s.W
                if (to, to) in net.couplings else 0)
    P = np.asarray(ev0["P"][to])
    Ri = np.linalg.inv(np.linalg.cholesky(P))
    lam = float(np.linalg.eigvalsh(Ri @ (Ah.T @ P + P @ Ah) @ Ri.T)[-1]) / 2
    assert lam < ev0["mu"][to]
    _expect(sysd, _tampered(cert, lambda ev, c: ev["mu"].__setitem__(to, lam - 1e-3)),
            False, ref_aggregate, "local bound")
    # d_i negative
    _expect(sysd, _tampered(cert, lambda ev, c: ev["d"].__setitem__(to, -ev["d"][to])),
            False, ref_aggregate, "d[")
    # one gamma entry dropped
    def drop(ev, c):
        ev["gamma"] = [g for g in ev["gamma"] if (g[0], g[1]) != (to, frm)]
    _expect(sysd, _tampered(cert, drop), False, ref_aggregate, "no gamma")
    # a negative gamma
    def neg(ev, c):
        for g in ev["gamma"]:
            if (g[0], g[1]) == (to, frm):
                g[2] = -g[2]
    _expect(sysd, _tampered(cert, neg), False, ref_aggregate, "negative")
    # a gamma naming a non-member
    res = audit(sysd, _tampered(cert, lambda ev, c: ev["gamma"].append([to, "nobody", 0.0])))
    assert res.status == "invalid" and "two distinct members" in res.reason
    # a member without mu
    res = audit(sysd, _tampered(cert, lambda ev, c: ev["mu"].pop(to)))
    assert res.status == "invalid" and "mu" in res.reason


def test_aggregate_decay_boundary(agg):
    """The largest decay the row test allows, computed here in Fractions: just below it
    the certificate holds, at or above it it does not."""
    net, sysd, cert = agg
    ev = cert["parts"][0]["evidence"]
    d = {i: Fr(x) for i, x in ev["d"].items()}
    rows = {i: Fr(ev["mu"][i]) * d[i] for i in d}
    for t, f, g in ev["gamma"]:
        rows[t] += Fr(g) * d[f]
    bound = min(-rows[i] / d[i] for i in d)   # row test: decay < bound
    assert Fr(ev["decay"]) < bound
    hi = float(bound)
    if Fr(hi) < bound:
        hi = math.nextafter(hi, math.inf)
    lo = math.nextafter(float(bound), -math.inf)
    if Fr(lo) >= bound:
        lo = math.nextafter(lo, -math.inf)
    for a, ok in ((lo, True), (hi, False), (hi * 1.5, False)):
        c = _tampered(cert, lambda ev, c, a=a: ev.__setitem__("decay", a))
        _expect(sysd, c, ok, ref_aggregate, "" if ok else "row test")
    # a certified margin above the decay is refused
    c = _tampered(cert, lambda ev, c: c.__setitem__("certified_margin", ev["decay"] * 2))
    assert audit(sysd, c).status == "invalid"


def test_aggregate_system_changes(agg):
    net, sysd, cert = agg
    to, frm = _coupled(net)
    # a stronger coupling in the system (the hash follows the system)
    s2 = copy.deepcopy(sysd)
    for cp in s2["couplings"]:
        if (cp["to"], cp["from"]) == (to, frm):
            cp["M"] = [[3 * x for x in r] for r in cp["M"]]
    c = copy.deepcopy(cert)
    c["system"]["sha256"] = system_sha256(s2)
    _expect(s2, c, False, ref_aggregate, "coupling bound")
    # the unchanged certificate names another system
    assert audit(s2, cert).status == "invalid"
    # an algebraic loop
    s3 = copy.deepcopy(sysd)
    s3["subsystems"][0]["Z"] = [[0.5]]
    c = copy.deepcopy(cert)
    c["system"]["sha256"] = system_sha256(s3)
    res = audit(s3, c)
    assert res.status == "invalid" and "Z" in res.reason


def test_compositional_tampering(comp):
    net, sysd, cert = comp
    i = net.ids[3]
    # P_i scaled down: the storage no longer dominates the margin tau_i
    _expect(sysd, _tampered(cert, lambda ev, c: ev["P"].__setitem__(
        i, (1e-3 * np.asarray(ev["P"][i])).tolist())), False, ref_compositional,
        "local inequality")
    # tau_i = 0 (the proof needs tau_i > 0) and tau_i < 0
    for t in (0.0, -1e-3):
        _expect(sysd, _tampered(cert, lambda ev, c, t=t: ev["tau"].__setitem__(i, t)),
                False, ref_compositional, "tau")
    # Q_i < 0
    _expect(sysd, _tampered(cert, lambda ev, c: ev["Q"].__setitem__(
        i, (-1.0 - np.abs(np.asarray(ev["Q"][i]))).tolist())), False, ref_compositional,
        "Q[")
    # the decay raised: the shifted local inequality fails
    _expect(sysd, _tampered(cert, lambda ev, c: ev.__setitem__("decay", ev["decay"] + 1.0)),
            False, ref_compositional, "local inequality")
    # a missing S block, an asymmetric P block
    res = audit(sysd, _tampered(cert, lambda ev, c: ev["S"].pop(i)))
    assert res.status == "invalid" and "S block" in res.reason
    def skew(ev, c):
        P = np.asarray(ev["P"][i])
        P[0, 1] += 1e-3
        ev["P"][i] = P.tolist()
    res = audit(sysd, _tampered(cert, skew))
    assert res.status == "invalid" and "symmetric" in res.reason
    # a smaller tau is still a proof (the local inequality is monotone in tau)
    _expect(sysd, _tampered(cert, lambda ev, c: ev["tau"].__setitem__(i, ev["tau"][i] / 2)),
            True, ref_compositional)


def test_compositional_loses_dominance(comp):
    """The lossless interconnection M_ij = -M_ji^T makes the S = I cross terms of H
    cancel; a flipped sign makes them add up and H is no longer diagonally dominant
    (the local inequalities do not involve M: they still hold)."""
    net, sysd, cert = comp
    to, frm = next(k for k, M in sorted(net.couplings.items()) if k[0] != k[1] and np.any(M))
    s2 = copy.deepcopy(sysd)
    for cp in s2["couplings"]:
        if (cp["to"], cp["from"]) == (to, frm):
            cp["M"] = [[-x for x in r] for r in cp["M"]]
    c = copy.deepcopy(cert)
    c["system"]["sha256"] = system_sha256(s2)
    _expect(s2, c, False, ref_compositional, "diagonally dominant")


def test_budget_and_unknown_members(agg, comp):
    for _, sysd, cert in (agg, comp):
        res = audit(sysd, cert, budget=0.0)
        assert res.status == "undecided" and res.exit_code == 3
        # a member missing from tau / d: invalid
        key = "d" if cert["parts"][0]["evidence"]["kind"] == "aggregate" else "tau"
        first = cert["parts"][0]["subsystems"][0]
        res = audit(sysd, _tampered(cert, lambda ev, c, key=key, first=first:
                                    ev[key].pop(first)))
        assert res.status == "invalid" and key in res.reason


def test_positive_definite_storage_is_required(agg, comp):
    for (_, sysd, cert), ref in ((agg, ref_aggregate), (comp, ref_compositional)):
        i = cert["parts"][0]["subsystems"][1]
        n = len(cert["parts"][0]["evidence"]["P"][i])
        c = _tampered(cert, lambda ev, c, i=i, n=n: ev["P"].__setitem__(i, [[0.0] * n] * n))
        _expect(sysd, c, False, ref, f"P[{i!r}] is not positive definite")


# ------------------------------------------------- hand-made, exact boundaries


def _pair(m12, m21):
    """Two scalar units x' = -x + v, w = x, coupled by v1 = m12 w2, v2 = m21 w1."""
    subs = [{"id": k, "A": [[-1.0]], "L": [[1.0]], "W": [[1.0]], "C": [[1.0]]}
            for k in ("a", "b")]
    return {"format": "retro-lmi/system@1", "subsystems": subs,
            "couplings": [{"to": "a", "from": "b", "M": [[m12]]},
                          {"to": "b", "from": "a", "M": [[m21]]}]}


def _hand(sysd, ev):
    return {"format": "retro-lmi/certificate@1", "claim": "assumption1",
            "system": {"sha256": system_sha256(sysd)}, "margin": 0.0, "verdict": "holds",
            "certified_margin": ev["decay"],
            "parts": [{"subsystems": ["a", "b"], "evidence": ev}]}


def test_aggregate_row_test_is_strict():
    """A_cl = [[-1, 1/2], [1/2, -1]] has abscissa exactly -1/2; with P = 1, mu = -1,
    gamma = 1/2, d = 1 the row test reads -1/2 + a < 0: a = 1/2 would claim abscissa
    < -1/2 and must be refused, any smaller a is a proof."""
    sysd = _pair(0.5, 0.5)
    assert worst_abscissa(rl.Network(
        [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]]) for k in "ab"],
        {("a", "b"): [[0.5]], ("b", "a"): [[0.5]]}), [(0, 1)]) == pytest.approx(-0.5)
    for a, ok in ((0.5, False), (0.4999, True), (0.0, True)):
        ev = {"kind": "aggregate", "decay": a, "P": {"a": [[1.0]], "b": [[1.0]]},
              "mu": {"a": -1.0, "b": -1.0}, "gamma": [["a", "b", 0.5], ["b", "a", 0.5]],
              "d": {"a": 1.0, "b": 1.0}}
        _expect(sysd, _hand(sysd, ev), ok, ref_aggregate, "" if ok else "row test")
    # the coupling bound with equality (gamma = |K| exactly) is accepted, below it not
    ev["gamma"] = [["a", "b", 0.4999], ["b", "a", 0.5]]
    _expect(sysd, _hand(sysd, ev), False, ref_aggregate, "coupling bound")


def test_compositional_equalities_are_allowed():
    """Lossless pair M = [[0, 1], [-1, 0]], passive supplies Q = 0, S = 1, R = 0, P = 1:
    the local inequality reads diag(2(a - 1) + tau, 0) <= 0 and H = M + M^T = 0 (every
    row dominant with equality). Equality in both is a proof (the abscissa is -1); tau = 0
    is not (the proof needs tau > 0)."""
    sysd = _pair(1.0, -1.0)

    def ev(a, tau):
        return {"kind": "compositional", "decay": a, "P": {"a": [[1.0]], "b": [[1.0]]},
                "Q": {"a": [[0.0]], "b": [[0.0]]}, "S": {"a": [[1.0]], "b": [[1.0]]},
                "R": {"a": [[0.0]], "b": [[0.0]]}, "tau": {"a": tau, "b": tau}}

    _expect(sysd, _hand(sysd, ev(0.5, 1.0)), True, ref_compositional)
    _expect(sysd, _hand(sysd, ev(0.5, 1.0 + 2 ** -40)), False, ref_compositional,
            "local inequality")
    _expect(sysd, _hand(sysd, ev(1.0, 0.0)), False, ref_compositional, "tau")
    # M = [[0, 1], [1, 0]]: H = 2 M, rows 0 >= 2 fail
    sysd2 = _pair(1.0, 1.0)
    _expect(sysd2, _hand(sysd2, ev(0.5, 1.0)), False, ref_compositional,
            "diagonally dominant")
