"""The independent audit (issue 20, item 4): :mod:`retro_lmi.auditor` against a second,
independent implementation written here with :class:`fractions.Fraction` (the canonical
hash, exact ``A_cl``, positive definiteness by LDL^T, Hurwitz determinants of a
Faddeev-LeVerrier characteristic polynomial, brute-force strongly connected subsets), on
random certificates built here, near-boundary cases where floats decide wrongly, the
refusals, and the CLI's exit statuses."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import random
from fractions import Fraction as Fr
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_bad_input, invoke

import retro_lmi as rl
from retro_lmi.auditor import AuditInputError, AuditResult, audit, system_sha256

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "retro_lmi" / "examples"
NAMES = ("A", "L", "W", "C", "B", "Z", "U", "E", "D")

# --------------------------------------------------------------- reference (Fraction)


def ref_hash(sysd: dict) -> str:
    """The spec's canonical content, written again from docs/pages/certificates.md."""
    def given(s, k):
        v = s.get(k)
        # -0.0 is written as 0.0 (x + 0.0)
        return None if v is None or v == [] else [[float(x) + 0.0 for x in r] for r in v]

    subs = []
    for s in sysd["subsystems"]:
        A, L, W, C = (given(s, k) for k in "ALWC")
        n = len(A)
        p = len(L[0]) if L else 0
        q = len(W) if W else 0
        ll = len(C) if C else 0
        m = next((len(given(s, k)[0]) for k in "BUD" if given(s, k)), 0)
        shape = dict(A=(n, n), L=(n, p), W=(q, n), C=(ll, n), B=(n, m), Z=(q, p), U=(q, m),
                     E=(ll, p), D=(ll, m))
        item = {"id": s["id"]}
        for k, (r, c) in shape.items():
            item[k] = given(s, k) or [[0.0] * c for _ in range(r)]
        subs.append(item)
    cpl = sorted(({"to": c["to"], "from": c["from"],
                   "M": [[float(x) + 0.0 for x in r] for r in c["M"]]}
                  for c in sysd["couplings"]),
                 key=lambda c: (c["to"], c["from"]))
    obj = {"format": "retro-lmi/system@1", "dt": sysd.get("dt"), "subsystems": subs,
           "couplings": cpl}
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def mat(rows):
    return [[Fr(x) for x in r] for r in rows]


def zeros(r, c):
    return [[Fr(0)] * c for _ in range(r)]


def eye(k):
    return [[Fr(int(i == j)) for j in range(k)] for i in range(k)]


def mul(A, B):
    if not A or not B:
        return zeros(len(A), len(B[0]) if B else 0)
    Bt = list(zip(*B, strict=True)) if B[0] else []
    return [[sum((a * b for a, b in zip(r, c, strict=True)), Fr(0)) for c in Bt] if Bt else []
            for r in A]


def add(A, B, s=1):
    return [[a + s * b for a, b in zip(r, t, strict=True)] for r, t in zip(A, B, strict=True)]


def hcat(A, B):
    return [r1 + r2 for r1, r2 in zip(A, B, strict=True)]


def tr(A):
    return [list(c) for c in zip(*A, strict=True)] if A and A[0] else []


def blkdiag(blocks, shapes):
    R, C = sum(r for r, _ in shapes), sum(c for _, c in shapes)
    out, r0, c0 = zeros(R, C), 0, 0
    for B, (r, c) in zip(blocks, shapes, strict=True):
        for i in range(r):
            for j in range(c):
                out[r0 + i][c0 + j] = B[i][j]
        r0, c0 = r0 + r, c0 + c
    return out


def det(A):
    A, n, d = [r[:] for r in A], len(A), Fr(1)
    for k in range(n):
        piv = next((i for i in range(k, n) if A[i][k] != 0), None)
        if piv is None:
            return Fr(0)
        if piv != k:
            A[k], A[piv], d = A[piv], A[k], -d
        d *= A[k][k]
        for i in range(k + 1, n):
            f = A[i][k] / A[k][k]
            A[i] = [a - f * b for a, b in zip(A[i], A[k], strict=True)]
    return d


def solve(A, B):
    n = len(A)
    M = [A[i][:] + B[i][:] for i in range(n)]
    for k in range(n):
        piv = next(i for i in range(k, n) if M[i][k] != 0)
        M[k], M[piv] = M[piv], M[k]
        M[k] = [x / M[k][k] for x in M[k]]
        for i in range(n):
            if i != k and M[i][k] != 0:
                f = M[i][k]
                M[i] = [a - f * b for a, b in zip(M[i], M[k], strict=True)]
    return [r[n:] for r in M]


def pd(S):
    """LDL^T: every pivot > 0."""
    S = [r[:] for r in S]
    for k in range(len(S)):
        if S[k][k] <= 0:
            return False
        for i in range(k + 1, len(S)):
            f = S[i][k] / S[k][k]
            S[i] = [a - f * b for a, b in zip(S[i], S[k], strict=True)]
    return True


def psd(S):
    S = [r[:] for r in S]
    for k in range(len(S)):
        if S[k][k] < 0 or (S[k][k] == 0 and any(S[k][k + 1:])):
            return False
        if S[k][k] != 0:
            for i in range(k + 1, len(S)):
                f = S[i][k] / S[k][k]
                S[i] = [a - f * b for a, b in zip(S[i], S[k], strict=True)]
    return True


def charpoly(A):
    """Faddeev-LeVerrier: [1, c1, ..., cn], p(s) = s^n + c1 s^(n-1) + ... + cn."""
    n, c, M = len(A), [Fr(1)], zeros(len(A), len(A))
    for k in range(1, n + 1):
        M = add(mul(A, M), [[c[-1] * x for x in r] for r in eye(n)])
        AM = mul(A, M)
        c.append(-sum(AM[i][i] for i in range(n)) / k)
    return c


def hurwitz(A):
    a, n = charpoly(A), len(A)
    H = [[a[2 * j - i + 1] if 0 <= 2 * j - i + 1 <= n else Fr(0) for j in range(n)]
         for i in range(n)]
    return all(det([r[:m] for r in H[:m]]) > 0 for m in range(1, n + 1))


class RefNet:
    def __init__(self, sysd):
        self.ids = [s["id"] for s in sysd["subsystems"]]
        self.s = {}
        for s in sysd["subsystems"]:
            A, L, W = mat(s["A"]), mat(s["L"]), mat(s["W"])
            n, p, q = len(A), len(L[0]), len(W)
            Z = mat(s["Z"]) if s.get("Z") else zeros(q, p)
            self.s[s["id"]] = dict(A=A, L=L, W=W, Z=Z, n=n, p=p, q=q)
        self.M = {(c["to"], c["from"]): mat(c["M"]) for c in sysd["couplings"]}
        self.edges = {(f, t) for (t, f), M in self.M.items() if any(x for r in M for x in r)}

    def dg(self, key, J):
        dims = {"A": "nn", "L": "np", "W": "qn", "Z": "qp"}[key]
        return blkdiag([self.s[i][key] for i in J],
                       [(self.s[i][dims[0]], self.s[i][dims[1]]) for i in J])

    def MJ(self, J):
        rows = []
        for t in J:
            for r in range(self.s[t]["p"]):
                row = []
                for f in J:
                    M = self.M.get((t, f))
                    row += M[r] if M else [Fr(0)] * self.s[f]["q"]
                rows.append(row)
        return rows

    def imz(self, J):
        ZM = mul(self.dg("Z", J), self.MJ(J))
        return add(eye(len(ZM)), ZM, -1)

    def a_cl(self, J):
        return add(self.dg("A", J), mul(mul(self.dg("L", J), self.MJ(J)),
                                        solve(self.imz(J), self.dg("W", J))))

    def strong(self, J):
        J = set(J)
        reach = {i: {i} for i in J}
        for _ in J:
            for f, t in self.edges:
                if f in J and t in J:
                    for i in J:
                        if f in reach[i]:
                            reach[i].add(t)
        return all(reach[i] == J for i in J)

    def sccs(self):
        reach = {}
        for i in self.ids:
            seen, todo = {i}, [i]
            while todo:
                f = todo.pop()
                for g, t in self.edges:
                    if g == f and t not in seen:
                        seen.add(t)
                        todo.append(t)
            reach[i] = seen
        return {frozenset(j for j in self.ids if j in reach[i] and i in reach[j])
                for i in self.ids}

    def sc_subsets(self, part):
        return {frozenset(c) for k in range(1, len(part) + 1)
                for c in itertools.combinations(part, k) if self.strong(c)}


def ref_audit(sysd, cert):
    """The verdict of the independent reference: 'valid' or 'invalid'."""
    if cert["system"]["sha256"] != ref_hash(sysd) or cert["verdict"] not in ("holds", "fails"):
        return "invalid"
    net, margin = RefNet(sysd), Fr(cert["margin"])
    if cert["verdict"] == "fails":
        w = cert["witness"]
        J = w["subsystems"]
        d = det(net.imz(J))
        if w["kind"] == "ill_posed":
            return "valid" if d == 0 else "invalid"
        ok = d != 0 and not hurwitz(add(net.a_cl(J), [[margin * x for x in r]
                                                      for r in eye(len(net.a_cl(J)))]))
        return "valid" if ok else "invalid"
    if sorted(map(sorted, (p["subsystems"] for p in cert["parts"]))) != sorted(
            map(sorted, net.sccs())):
        return "invalid"
    for p in cert["parts"]:
        ev, part = p["evidence"], p["subsystems"]
        if ev["kind"] == "enumeration":
            blocks = [frozenset(b["subsystems"]) for b in ev["blocks"]]
            if len(set(blocks)) != len(blocks) or set(blocks) != net.sc_subsets(part):
                return "invalid"
            for B in blocks:
                J = [i for i in net.ids if i in B]
                if det(net.imz(J)) == 0:
                    return "invalid"
                A = net.a_cl(J)
                if not hurwitz(add(A, [[margin * x for x in r] for r in eye(len(A))])):
                    return "invalid"
        elif ev["kind"] == "lyapunov":
            a = Fr(ev["decay"])
            if a < margin or any(x for i in part for r in net.s[i]["Z"] for x in r):
                return "invalid"
            Ps = [mat(ev["P"][i]) for i in part]
            if any(P != tr(P) or not pd(P) for P in Ps):
                return "invalid"
            A = add(net.dg("A", part), mul(mul(net.dg("L", part), net.MJ(part)),
                                           net.dg("W", part)))
            A = add(A, [[a * x for x in r] for r in eye(len(A))])
            P = blkdiag(Ps, [(len(P), len(P)) for P in Ps])
            if not pd([[-x for x in r] for r in add(mul(tr(A), P), mul(P, A))]):
                return "invalid"
        elif ev["kind"] == "dissipativity":
            a = Fr(ev["decay"])
            if a < margin:
                return "invalid"
            for i in part:
                s = net.s[i]
                P, Q, S, R = (mat(ev[k][i]) for k in "PQSR")
                if not (pd(P) and psd(Q)):
                    return "invalid"
                n, p = s["n"], s["p"]
                Ap = add(s["A"], [[a * x for x in r] for r in eye(n)])
                K = hcat(add(mul(tr(Ap), P), mul(P, Ap)), mul(P, s["L"]))
                K += hcat(mul(tr(s["L"]), P), zeros(p, p))
                F = hcat(zeros(p, n), eye(p))
                F += hcat(s["W"], s["Z"])
                Pi = hcat(Q, S) + hcat(tr(S), R)
                if not pd([[-x for x in r] for r in add(K, mul(mul(tr(F), Pi), F), -1)]):
                    return "invalid"
            ps = [(net.s[i]["p"], net.s[i]["p"]) for i in part]
            qs = [(net.s[i]["q"], net.s[i]["q"]) for i in part]
            pq = [(net.s[i]["p"], net.s[i]["q"]) for i in part]
            Qb = blkdiag([mat(ev["Q"][i]) for i in part], ps)
            Sb = blkdiag([mat(ev["S"][i]) for i in part], pq)
            Rb = blkdiag([mat(ev["R"][i]) for i in part], qs)
            M = net.MJ(part)
            Cp = add(add(Rb, mul(mul(tr(M), Qb), M)), add(mul(tr(M), Sb), mul(tr(Sb), M)))
            if not pd([[-x for x in r] for r in Cp]):
                return "invalid"
    return "valid"


# ------------------------------------------------------------ building certificates


def cert_of(sysd, verdict="holds", parts=(), witness=None, margin=0.0, **extra):
    return {"format": "retro-lmi/certificate@1", "claim": "assumption1",
            "system": {"sha256": ref_hash(sysd), "ids": [s["id"] for s in sysd["subsystems"]]},
            "tool": {"name": "test_audit"}, "created": "2026-12-22T05:30:00Z",
            "margin": margin, "verdict": verdict, "method": "exact",
            "parts": list(parts), "witness": witness, **extra}


def rand_system(rng: random.Random, N: int, *, loops: bool, scale: float, dense=0.5):
    subs = []
    for k in range(N):
        n, p, q = rng.choice([1, 2, 2, 3]), rng.choice([1, 1, 2]), rng.choice([1, 1, 2])
        A = [[rng.uniform(-1, 1) * 0.4 - (rng.uniform(0.5, 2.0) if i == j else 0)
              for j in range(n)] for i in range(n)]
        s = {"id": f"s{k + 1}", "A": A,
             "L": [[rng.choice([0.5, 1.0, rng.uniform(-1, 1)]) for _ in range(p)]
                   for _ in range(n)],
             "W": [[rng.uniform(-1, 1) for _ in range(n)] for _ in range(q)],
             "C": [[1.0] + [0.0] * (n - 1)]}
        if loops and rng.random() < 0.7:
            s["Z"] = [[rng.uniform(-0.8, 0.8) for _ in range(p)] for _ in range(q)]
        subs.append(s)
    cpl = []
    for t, f in itertools.permutations(range(N), 2):
        if rng.random() < dense:
            p, q = len(subs[t]["L"][0]), len(subs[f]["W"])
            cpl.append({"to": subs[t]["id"], "from": subs[f]["id"],
                        "M": [[round(rng.uniform(-scale, scale), 3) for _ in range(q)]
                              for _ in range(p)]})
    rng.shuffle(cpl)
    return {"format": "retro-lmi/system@1", "name": "random", "subsystems": subs,
            "couplings": cpl}


def enumeration_parts(sysd, drop=False):
    net = RefNet(sysd)
    parts = []
    for C in sorted(net.sccs(), key=sorted):
        blocks = [sorted(b) for b in sorted(net.sc_subsets(sorted(C)), key=sorted)]
        parts.append({"subsystems": sorted(C), "evidence": {"kind": "enumeration", "blocks": [
            {"subsystems": b, "enclosure": None, "exact": None} for b in blocks]}})
    if drop:
        big = max(parts, key=lambda p: len(p["evidence"]["blocks"]))
        big["evidence"]["blocks"].pop()
    return parts


def lyapunov_parts(sysd, rng, decay, perturb):
    net = RefNet(sysd)
    parts = []
    for C in sorted(net.sccs(), key=sorted):
        P = {}
        for i in sorted(C):
            n = net.s[i]["n"]
            X = np.array([[rng.uniform(-1, 1) for _ in range(n)] for _ in range(n)])
            P[i] = (np.eye(n) + perturb * (X + X.T)).tolist()
        parts.append({"subsystems": sorted(C), "evidence": {"kind": "lyapunov", "decay": decay,
                                                           "P": P}})
    return parts


def random_case(seed: int):
    rng = random.Random(seed)
    kind = ["enumeration", "enumeration-loops", "lyapunov", "witness", "dissipativity"][seed % 5]
    N = rng.randint(2, 5)
    if kind == "lyapunov":
        sysd = rand_system(rng, N, loops=False, scale=rng.choice([0.2, 0.6, 1.5]))
        parts = lyapunov_parts(sysd, rng, rng.choice([0.0, 0.1, 0.4]),
                               rng.choice([0.0, 0.0, 0.2, 0.6]))
        return sysd, cert_of(sysd, parts=parts, margin=rng.choice([0.0, 0.05]))
    if kind == "dissipativity":
        sysd = rand_system(rng, N, loops=rng.random() < 0.5, scale=rng.choice([0.3, 0.8]))
        for s in sysd["subsystems"]:  # scalar subsystems, p = q = 1: a small-gain supply
            s.update(A=[[-rng.uniform(1.0, 3.0)]], L=[[1.0]], W=[[1.0]], C=[[1.0]])
            if "Z" in s:
                s["Z"] = [[rng.uniform(-0.3, 0.3)]]
        for c in sysd["couplings"]:
            c["M"] = [[c["M"][0][0]]]
        net = RefNet(sysd)
        ev = {"kind": "dissipativity", "decay": rng.choice([0.0, 0.2]),
              "P": {}, "Q": {}, "S": {}, "R": {}}
        for s in sysd["subsystems"]:
            ev["P"][s["id"]] = [[rng.choice([1.0, 0.5])]]
            ev["Q"][s["id"]] = [[1.0]]
            ev["S"][s["id"]] = [[rng.choice([0.0, 0.1])]]
            ev["R"][s["id"]] = [[-1.0]]
        if rng.random() < 0.3:  # one defect: P not > 0, Q = 0 (local fails), R too weak
            key, val = rng.choice([("P", -0.1), ("Q", 0.0), ("R", -0.05)])
            ev[key][rng.choice(sysd["subsystems"])["id"]] = [[val]]
        parts = [{"subsystems": sorted(C), "evidence": {
            k: ({i: v[i] for i in C} if isinstance(v, dict) else v) for k, v in ev.items()}}
            for C in sorted(net.sccs(), key=sorted)]
        return sysd, cert_of(sysd, parts=parts)
    sysd = rand_system(rng, N, loops=kind != "enumeration", scale=rng.choice([0.3, 1.0, 2.5]))
    if kind == "witness":
        J = sorted(rng.sample([s["id"] for s in sysd["subsystems"]], rng.randint(1, N)))
        w = {"subsystems": J, "kind": rng.choice(["unstable", "ill_posed"]), "enclosure": None}
        return sysd, cert_of(sysd, "fails", witness=w, margin=rng.choice([0.0, 0.3]))
    return sysd, cert_of(sysd, parts=enumeration_parts(sysd, drop=rng.random() < 0.2),
                         margin=rng.choice([0.0, 0.2]))


# ----------------------------------------------------------------------------- tests


def test_hash_follows_the_canonical_rule():
    for path in sorted(EXAMPLES.glob("*.json")):
        d = json.loads(path.read_text())
        assert system_sha256(d) == ref_hash(d), path.name
    d = json.loads((EXAMPLES / "path6.json").read_text())
    h = system_sha256(d)
    e = copy.deepcopy(d)  # name, meta, key order, integer spelling, explicit zero defaults
    e["name"], e["meta"] = "renamed", {"x": 1}
    e["subsystems"][0]["A"] = [[-1, 0.5], [-0.5, -1]]
    e["subsystems"][0]["Z"] = [[0.0]]
    e["subsystems"][1]["E"] = []
    e["couplings"].reverse()
    e["subsystems"] = [dict(reversed(list(s.items()))) for s in e["subsystems"]]
    assert system_sha256(e) == h
    assert system_sha256(json.loads(json.dumps(d, indent=7))) == h
    f = copy.deepcopy(d)
    f["couplings"][0]["M"][0][0] = np.nextafter(f["couplings"][0]["M"][0][0], 9.0)
    assert system_sha256(f) != h and system_sha256(f) == ref_hash(f)
    g = copy.deepcopy(d)
    g["dt"] = 0.1
    assert system_sha256(g) != h and system_sha256(g) == ref_hash(g)


def test_hash_equals_the_checker_side():
    ev = pytest.importorskip("retro_lmi.evidence")
    if not hasattr(ev, "system_sha256"):
        pytest.skip("retro_lmi.evidence has no system_sha256 yet")
    for path in sorted(EXAMPLES.glob("*.json")):
        d = json.loads(path.read_text())
        try:
            theirs = ev.system_sha256(d)
        except Exception:  # noqa: BLE001 - it may take a Network instead of a dict
            theirs = ev.system_sha256(rl.read_system(path))
        assert theirs == system_sha256(d), path.name
    # the optional blocks, empty and null matrices, zero couplings: both sides agree
    from retro_lmi.io.system_format import system_from_dict

    base = {"format": "retro-lmi/system@1", "name": "x", "subsystems": [
        {"id": "a", "A": [[-1, 0.5], [0, -2]], "L": [[1], [0]], "W": [[0, 1]], "C": [[1, 0]]},
        {"id": "b", "A": [[-1]], "L": [[1, 0.25]], "W": [[1]], "C": [[1], [2]]}],
        "couplings": [{"to": "b", "from": "a", "M": [[0.5], [0]]},
                      {"to": "a", "from": "b", "M": [[0.1]]}]}
    edits = [("a", "D", [[1.0, 2.0]]), ("a", "U", [[3.0]]), ("b", "E", [[1.0, 0.0], [0, 1]]),
             ("b", "Z", [[0.2, 0.0]]), ("a", "B", []), ("a", "Z", None), ("b", "C", [])]
    for sid, key, value in edits:
        d = copy.deepcopy(base)
        next(s for s in d["subsystems"] if s["id"] == sid)[key] = value
        assert ev.system_sha256(system_from_dict(d)) == system_sha256(d) == ref_hash(d), key


def test_random_certificates_agree_with_the_fraction_reference():
    seen = {"valid": 0, "invalid": 0}
    for seed in range(70):
        sysd, cert = random_case(seed)
        want = ref_audit(sysd, cert)
        got = audit(sysd, cert, budget=None)
        assert got.status == want, (seed, got.reason)
        assert got.exit_code == {"valid": 0, "invalid": 1}[want]
        seen[want] += 1
        kinds = {p["evidence"]["kind"] for p in cert["parts"]}
        if want == "valid" and kinds & {"lyapunov", "dissipativity"}:
            # soundness of the one-shot certificates: every strongly connected
            # sub-network is well-posed with abscissa < -decay (reference enumeration)
            net = RefNet(sysd)
            for p in cert["parts"]:
                a = Fr(p["evidence"]["decay"])
                for B in net.sc_subsets(p["subsystems"]):
                    J = [i for i in net.ids if i in B]
                    assert det(net.imz(J)) != 0
                    A = net.a_cl(J)
                    assert hurwitz(add(A, [[a * x for x in r] for r in eye(len(A))]))
    assert min(seen.values()) >= 15, seen


def _one(A, decay=0.0, margin=0.0, P=None):
    sysd = {"format": "retro-lmi/system@1", "subsystems": [
        {"id": "a", "A": A, "L": [[0.0]] * len(A), "W": [[0.0] * len(A)], "C": [[1.0] * len(A)]}],
        "couplings": []}
    ev = {"kind": "lyapunov", "decay": decay, "P": {"a": P or np.eye(len(A)).tolist()}}
    return sysd, cert_of(sysd, parts=[{"subsystems": ["a"], "evidence": ev}], margin=margin)


def test_near_boundary_exact_answers():
    eps = 2.0 ** -50
    # -(A + A^T) = [[2, -2], [-2, 2]] is singular: P = I is no certificate
    sysd, cert = _one([[-1.0, 2.0], [0.0, -1.0]])
    assert ref_audit(sysd, cert) == "invalid" and audit(sysd, cert).status == "invalid"
    # ... and with 2 - 2^-50 it is one (det = 4 - (2 - eps)^2 > 0, below float resolution)
    sysd, cert = _one([[-1.0, 2.0 - eps], [0.0, -1.0]])
    S = np.array([[2.0, -(2.0 - eps)], [-(2.0 - eps), 2.0]])
    assert np.linalg.eigvalsh(S)[0] < 1e-14  # floats cannot tell
    assert ref_audit(sysd, cert) == "valid" and audit(sysd, cert).status == "valid"
    # a double eigenvalue -(1 + 2^-40) (a Jordan block): stable against margin 1 exactly,
    # while the float eigenvalues are -1 - 2^-40 +- ~3e-8 (LAPACK here: one right of -1)
    lam = -(1.0 + 2.0 ** -40)
    A = [[lam + 5.0, 25.0], [-1.0, lam - 5.0]]  # lam I + a nilpotent matrix, entries exact
    assert Fr(A[0][0]) == Fr(lam) + 5 and Fr(A[1][1]) == Fr(lam) - 5
    floats_say_unstable = max(np.linalg.eigvals(np.array(A)).real) >= -1.0
    print("float eigenvalues decide wrongly:", floats_say_unstable)
    sysd = {"format": "retro-lmi/system@1", "subsystems": [
        {"id": "a", "A": A, "L": [[0.0], [0.0]], "W": [[0.0, 0.0]], "C": [[1.0, 0.0]]}],
        "couplings": []}
    cert = cert_of(sysd, parts=enumeration_parts(sysd), margin=1.0)
    assert ref_audit(sysd, cert) == "valid" and audit(sysd, cert).status == "valid"
    # the same matrix is no witness of instability at margin 1, but is at 1 + 2^-40
    w = {"subsystems": ["a"], "kind": "unstable", "enclosure": None}
    assert audit(sysd, cert_of(sysd, "fails", witness=w, margin=1.0)).status == "invalid"
    assert audit(sysd, cert_of(sysd, "fails", witness=w, margin=-lam)).status == "valid"


def test_certified_margin_ties_and_imaginary_axis():
    # eigenvalues -0.5 +- 2i: abscissa exactly -0.5, so certified_margin 0.5 holds
    sysd, cert = _one([[-0.5, 2.0], [-2.0, -0.5]])
    cert["parts"] = enumeration_parts(sysd)
    assert audit(sysd, dict(cert, certified_margin=0.5)).status == "valid"
    assert audit(sysd, dict(cert, certified_margin=0.5000000001)).status == "invalid"
    sysd, cert = _one([[-0.25]])
    cert["parts"] = enumeration_parts(sysd)
    assert audit(sysd, dict(cert, certified_margin=0.25)).status == "valid"
    assert audit(sysd, dict(cert, certified_margin=0.3)).status == "invalid"
    # a decay proves its certified margin, and no more
    sysd, cert = _one([[-1.0]], decay=0.5)
    assert audit(sysd, dict(cert, certified_margin=0.5)).status == "valid"
    assert audit(sysd, dict(cert, certified_margin=0.6)).status == "invalid"


def ring(N, order, coupling=0.3, loops=False):
    """A ring of ``order``-state subsystems, -(A + A^T) > 0 for small ``coupling``."""
    subs = []
    for k in range(N):
        A = [[(-2.0 - 0.01 * k if i == j else 0.3 * ((i * 7 + j * 3 + k) % 5 - 2) * (i < j) -
               0.3 * ((j * 7 + i * 3 + k) % 5 - 2) * (j < i)) for j in range(order)]
             for i in range(order)]
        s = {"id": f"s{k + 1}", "A": A, "L": [[1.0]] + [[0.0]] * (order - 1),
             "W": [[0.0] * (order - 1) + [1.0]], "C": [[1.0] + [0.0] * (order - 1)]}
        if loops:
            s["Z"] = [[0.2]]
        subs.append(s)
    cpl = [{"to": f"s{k + 1}", "from": f"s{(k + 1) % N + 1}", "M": [[coupling]]}
           for k in range(N)]
    cpl += [{"to": f"s{(k + 1) % N + 1}", "from": f"s{k + 1}", "M": [[-coupling / 2]]}
            for k in range(N)]
    return {"format": "retro-lmi/system@1", "name": f"ring{N}x{order}", "subsystems": subs,
            "couplings": cpl}


def lyap_cert(sysd, decay=0.0, P=None):
    ids = [s["id"] for s in sysd["subsystems"]]
    P = P or {s["id"]: np.eye(len(s["A"])).tolist() for s in sysd["subsystems"]}
    return cert_of(sysd, parts=[{"subsystems": ids, "evidence": {
        "kind": "lyapunov", "decay": decay, "P": P}}])


def test_lyapunov_ball_path_agrees_with_the_reference():
    """40 states: the congruence/Gershgorin test (proves) and the disproof vector (refutes),
    against Fraction LDL^T."""
    sysd = ring(10, 4)
    cert = lyap_cert(sysd, decay=0.5)
    assert ref_audit(sysd, cert) == "valid"
    assert audit(sysd, cert).status == "valid"
    bad = lyap_cert(sysd, decay=1.95)  # (A + aI) has a nearly zero symmetric part
    assert audit(sysd, bad).status == ref_audit(sysd, bad) == "invalid"
    # a P block that is positive definite but breaks the inequality
    P = {s["id"]: np.eye(4).tolist() for s in sysd["subsystems"]}
    P["s3"] = np.diag([1.0, 1.0, 1.0, 60.0]).tolist()
    tampered = lyap_cert(sysd, decay=0.5, P=P)
    assert ref_audit(sysd, tampered) == "invalid"
    res = audit(sysd, tampered)
    assert res.status == "invalid" and "(A + aI)^T P" in res.reason


def test_refusals():
    sysd = ring(4, 2)
    cert = lyap_cert(sysd, decay=0.2)
    assert audit(sysd, cert).status == "valid"
    # the system changed after the certificate: a coupling entry
    changed = copy.deepcopy(sysd)
    changed["couplings"][0]["M"] = [[0.31]]
    res = audit(changed, cert)
    assert res.status == "invalid" and res.exit_code == 1
    assert res.reason == (f"certificate is for system sha256 {ref_hash(sysd)[:12]}…, "
                          f"this system is {ref_hash(changed)[:12]}…")
    # a certificate of another system
    other = ring(5, 2)
    assert audit(other, cert).status == "invalid" and "sha256" in audit(other, cert).reason
    # a tampered P block that breaks the inequality
    P = copy.deepcopy(cert["parts"][0]["evidence"]["P"])
    P["s2"] = [[1.0, 0.0], [0.0, 40.0]]
    res = audit(sysd, lyap_cert(sysd, decay=0.2, P=P))
    assert res.status == "invalid" and res.parts[0]["status"] == "invalid"
    P["s2"] = [[1.0, 2.0], [2.0, 1.0]]  # not positive definite
    assert "P['s2'] is not positive definite" in audit(sysd, lyap_cert(sysd, 0.2, P)).reason
    # a witness that is not unstable
    w = {"subsystems": ["s1", "s2"], "kind": "unstable", "enclosure": [-1.0, -0.5]}
    res = audit(sysd, cert_of(sysd, "fails", witness=w))
    assert res.status == "invalid" and "is stable" in res.reason
    # an enumeration missing one block
    loops = ring(4, 2, loops=True)
    full = cert_of(loops, parts=enumeration_parts(loops))
    assert ref_audit(loops, full) == "valid" and audit(loops, full).status == "valid"
    missing = cert_of(loops, parts=enumeration_parts(loops, drop=True))
    res = audit(loops, missing)
    assert res.status == "invalid" and "misses the strongly connected block" in res.reason
    # lyapunov evidence on a part with algebraic loops
    assert "Z = 0" in audit(loops, lyap_cert(loops, 0.2)).reason
    # parts that are not the components, an undecided certificate
    two = cert_of(sysd, parts=[dict(cert["parts"][0], subsystems=["s1", "s2"])])
    assert "strongly connected components" in audit(sysd, two).reason
    res = audit(sysd, cert_of(sysd, "undecided"))
    assert res.status == "invalid" and "nothing to prove" in res.reason


def test_ill_posed_witness_and_unknown_kind_and_budget():
    d = json.loads((EXAMPLES / "illposed3.json").read_text())
    w = {"subsystems": ["s1", "s2"], "kind": "ill_posed", "enclosure": None}
    assert audit(EXAMPLES / "illposed3.json", cert_of(d, "fails", witness=w)).status == "valid"
    w["subsystems"] = ["s1"]
    assert audit(d, cert_of(d, "fails", witness=w)).status == "invalid"
    sysd = ring(3, 2)
    cert = lyap_cert(sysd)
    cert["parts"][0]["evidence"]["kind"] = "unsupported"
    res = audit(sysd, cert)
    assert (res.status, res.exit_code) == ("undecided", 3) and "unsupported" in res.reason
    res = audit(sysd, lyap_cert(sysd), budget=0.0)
    assert res.status == "undecided" and "budget" in res.reason
    assert isinstance(res, AuditResult) and res.to_dict()["exit_code"] == 3


def test_bad_input_and_the_lazy_export(tmp_path):
    sysd = ring(3, 2)
    with pytest.raises(AuditInputError, match="format"):
        audit(sysd, {"format": "retro-lmi/certificate@9"})
    with pytest.raises(AuditInputError, match="format"):
        audit(dict(sysd, format="x"), lyap_cert(sysd))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(AuditInputError, match="not JSON"):
        audit(sysd, tmp_path / "bad.json")
    with pytest.raises(AuditInputError, match="cannot read"):
        audit(tmp_path / "missing.json", lyap_cert(sysd))
    assert issubclass(AuditInputError, ValueError)
    assert rl.audit(sysd, lyap_cert(sysd)).status == "valid" and rl.AuditResult is AuditResult


def test_cli_exit_codes(tmp_path):
    sysd = ring(3, 2)
    (tmp_path / "sys.json").write_text(json.dumps(sysd))
    for name, cert in [("ok", lyap_cert(sysd)), ("bad", lyap_cert(sysd, decay=5.0)),
                       ("pattern", cert_of(sysd, parts=[{"subsystems": ["s1", "s2", "s3"],
                                                         "evidence": {"kind": "unsupported"}}]))]:
        (tmp_path / f"{name}.json").write_text(json.dumps(cert))
    s = tmp_path / "sys.json"
    rc, out, _ = invoke("audit", s, tmp_path / "ok.json")
    assert rc == 0 and "VALID" in out
    rc, out, _ = invoke("audit", s, tmp_path / "bad.json", "--json")
    assert rc == 1 and json.loads(out)["status"] == "invalid"
    rc, out, _ = invoke("audit", s, tmp_path / "pattern.json")
    assert rc == 3 and "UNDECIDED" in out
    assert_bad_input(*invoke("audit", s, tmp_path / "nope.json"))
    assert_bad_input(*invoke("audit", s, s))  # a system where the certificate goes
    assert_bad_input(*invoke("audit", s, tmp_path / "ok.json", "--budget", "0"))


def test_hurwitz_decisions_on_the_imaginary_axis():
    """Witnesses of instability against margin c: the audit's exact test (Routh on the
    exact characteristic polynomial) against the reference Hurwitz determinants, on
    matrices with eigenvalues exactly on, and a binary ulp off, the line Re = -c."""
    rng = random.Random(5)
    cases = 0
    for _ in range(40):
        n = rng.choice([2, 3, 4])
        c = rng.choice([0.0, 0.25, 0.5])
        w = rng.choice([1.0, 0.5, 3.0])
        off = rng.choice([0.0, 2.0 ** -45, -(2.0 ** -45)])
        A = [[0.0] * n for _ in range(n)]
        A[0][0] = A[1][1] = -c + off
        A[0][1], A[1][0] = w, -w  # eigenvalues -c + off +- i w
        for k in range(2, n):
            A[k][k] = -c - rng.choice([0.0, 1.0, 2.0])
            A[k][0] = rng.choice([0.0, 0.3])
        V = [[rng.choice([1.0, 0.0, 0.5]) if i > j else float(i == j) for j in range(n)]
             for i in range(n)]  # unit lower triangular: invertible
        # a similarity with exact rational arithmetic keeps the spectrum; its floats do
        # not, so the reference is computed on the matrix as stored
        B = np.array(V) @ np.array(A) @ np.linalg.inv(np.array(V))
        stored = [[float(x) for x in r] for r in B]
        sysd = {"format": "retro-lmi/system@1", "subsystems": [
            {"id": "a", "A": stored, "L": [[0.0]] * n, "W": [[0.0] * n],
             "C": [[1.0] * n]}], "couplings": []}
        Am = mat(stored)
        want = "invalid" if hurwitz(add(Am, [[Fr(c) * x for x in r] for r in eye(n)])) \
            else "valid"
        w_ = {"subsystems": ["a"], "kind": "unstable", "enclosure": None}
        assert audit(sysd, cert_of(sysd, "fails", witness=w_, margin=c)).status == want
        # without the similarity (exact spectrum): on the line exactly -> unstable
        sysd["subsystems"][0]["A"] = A
        on_line = off >= 0 or any(A[k][k] == -c for k in range(2, n))
        want = "valid" if on_line else "invalid"
        assert audit(sysd, cert_of(sysd, "fails", witness=w_, margin=c)).status == want
        cases += 1
    assert cases == 40


def gains_hash(gains):
    text = json.dumps({"gains": {k: [[float(x) for x in r] for r in v] for k, v in
                                 gains.items()}}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def test_retrofit_verification_certificates():
    sysd = ring(3, 2)
    base = lyap_cert(sysd, decay=0.2)
    H = {s["id"]: [[-1.0], [0.5]] for s in sysd["subsystems"]}  # A_i + H_i C_i
    local = [{"subsystems": [s["id"]], "enclosure": None} for s in sysd["subsystems"]]
    cert = dict(base, claim="retrofit_verification", gains=H, gains_sha256=gains_hash(H),
                local=local)
    net = RefNet(sysd)
    for s in sysd["subsystems"]:
        Ai = add(net.s[s["id"]]["A"], mul(mat(H[s["id"]]), mat(s["C"])))
        assert hurwitz(Ai)
    res = audit(sysd, cert)
    assert res.status == "valid" and res.parts[-1]["kind"] == "local"
    # the gains changed after the certificate
    bad = copy.deepcopy(cert)
    bad["gains"]["s2"] = [[-1.0], [0.6]]
    assert "gains_sha256" in audit(sysd, bad).reason
    # an unstable local block: refused when claimed stable, accepted as a witness
    H2 = dict(H, s2=[[4.0], [0.0]])  # A_2 + H_2 C_2 = A_2 + 4 e1 e1^T
    A2 = add(net.s["s2"]["A"], mul(mat(H2["s2"]), mat(sysd["subsystems"][1]["C"])))
    assert not hurwitz(A2)
    unstable = dict(cert, gains=H2, gains_sha256=gains_hash(H2))
    assert audit(sysd, unstable).status == "invalid"
    w = {"subsystems": ["s2"], "kind": "local_unstable", "enclosure": None}
    assert audit(sysd, dict(unstable, verdict="fails", parts=[], witness=w)).status == "valid"
    assert audit(sysd, dict(cert, verdict="fails", parts=[], witness=w)).status == "invalid"
    # a certified margin also bounds the local blocks
    assert audit(sysd, dict(cert, certified_margin=0.2)).status == ref_local(net, H, 0.2)


def ref_local(net, H, c):
    for i, Hi in H.items():
        s = net.s[i]
        C = [[Fr(1)] + [Fr(0)] * (s["n"] - 1)]
        Ai = add(s["A"], mul(mat(Hi), C))
        if not hurwitz(add(Ai, [[Fr(c) * x for x in r] for r in eye(len(Ai))])):
            return "invalid"
    return "valid"


def test_decay_below_the_margin_and_asymmetric_blocks():
    sysd = ring(3, 2)
    assert "decay" in audit(sysd, dict(lyap_cert(sysd, decay=0.1), margin=0.2)).reason
    P = {s["id"]: np.eye(2).tolist() for s in sysd["subsystems"]}
    P["s1"] = [[1.0, 0.1], [0.0, 1.0]]
    assert "symmetric" in audit(sysd, lyap_cert(sysd, P=P)).reason
    res = audit(sysd, cert_of(sysd, "holds", parts=[]))
    assert res.status == "invalid" and "has no part" in res.reason


def test_the_audit_imports_nothing_of_retro_lmi():
    import ast
    import subprocess
    import sys

    src = Path(rl.__file__).parent / "auditor.py"
    tree = ast.parse(src.read_text(encoding="utf-8"))
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mods.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
    assert not {m for m in mods if m.startswith(".") or m.startswith("retro_lmi")}, mods
    assert {m.split(".")[0] for m in mods} <= {
        "__future__", "collections", "contextlib", "dataclasses", "fractions", "hashlib",
        "json", "math", "os", "sys", "time", "types", "typing", "flint", "networkx"}, mods
    code = ("import sys, retro_lmi; a = 'retro_lmi.auditor' in sys.modules; "
            "retro_lmi.audit; print(a, 'retro_lmi.auditor' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False True"  # loaded on first use


def test_budget_discrete_time_and_malformed_evidence():
    sysd = ring(6, 1, loops=True)
    cert = cert_of(sysd, parts=enumeration_parts(sysd))
    assert audit(sysd, cert).status == "valid"
    res = audit(sysd, cert, budget=1e-9)
    assert res.status == "undecided" and "budget" in res.reason and res.exit_code == 3
    assert res.parts and res.parts[0]["status"] == "undecided"
    # the same enumeration on the system read as discrete time (issue 23): the blocks are
    # re-checked by the Schur test; this ring's blocks (continuous-stable) have
    # eigenvalues outside the unit circle, so the claim is invalid there
    dt = dict(sysd, dt=0.1)
    res = audit(dt, cert_of(dt, parts=enumeration_parts(sysd)))
    assert res.status == "invalid" and "modulus" in res.reason, res
    broken = lyap_cert(ring(3, 2))
    del broken["parts"][0]["evidence"]["P"]["s2"]
    res = audit(ring(3, 2), broken)
    assert res.status == "invalid" and "no P block for 's2'" in res.reason
    broken["parts"][0]["evidence"]["P"]["s2"] = [[1.0]]
    assert "is not 2x2" in audit(ring(3, 2), broken).reason
