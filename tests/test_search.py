"""The certificate-guided search (issue 13): agreement with the exact check on many
small random networks, witnesses checked by numpy eigenvalues, certified margins never
above the true worst margin, one-way coupled components, interrupt and resume, CLI."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import pytest

from retro_lmi.generators import random_network
from retro_lmi.resilience import check_assumption1, check_exact, check_search
from retro_lmi.system import Network, Subsystem


# ------------------------------------------------- independent pattern certificate
@dataclass
class _RefCert:
    holds: bool
    members: tuple[int, ...]
    clusters: tuple[tuple[int, ...], ...]
    decay: float
    decay_bound: float
    max_eig: float
    n_cones: int
    status: str
    solver: str
    seconds: float
    reason: str = ""
    notes: list[str] = field(default_factory=list)


def reference_pattern_certificate(network, members, clusters=(), *, decay=0.0, eps=1.0,
                                  radius=0):
    """The pattern certificate of ISSUE13.md (radius 0) written directly in cvxpy and
    re-checked in numpy: a reference independent of retro_lmi.resilience.patterns."""
    import cvxpy as cp

    assert radius == 0
    members = sorted(int(k) for k in members)
    clusters = [sorted(int(k) for k in c) for c in clusters]
    st = network.stacked
    acl = st["A"] + st["L"] @ st["M"] @ st["W"]
    off = network.offsets["n"]
    g = network.graph
    nbr = {k: set(g.successors(k)) | set(g.predecessors(k)) for k in members}

    def idx(ks):
        return np.concatenate([np.arange(off[k], off[k + 1]) for k in ks]) if ks else \
            np.zeros(0, dtype=int)

    def amat(rows, cols):
        return acl[np.ix_(idx(rows), idx(cols))] + (decay * np.eye(len(idx(rows)))
                                                   if rows == cols else 0.0)

    in_cl = {k for c in clusters for k in c}
    far = [k for k in members if k not in in_cl]
    Pf = {k: cp.Variable((off[k + 1] - off[k],) * 2, symmetric=True) for k in far}
    cons = [Pf[k] >> np.eye(Pf[k].shape[0]) for k in far]
    inter = [sorted({j for k in c for j in nbr[k]} & set(far)) for c in clusters]
    D = [cp.Variable((len(idx(d)),) * 2, symmetric=True) if d else None for d in inter]
    cons += [Dm >> 0 for Dm in D if Dm is not None]

    def blkdiag(blocks, sizes):
        rows = []
        for i, b in enumerate(blocks):
            rows.append([b if i == j else np.zeros((sizes[i], sizes[j]))
                         for j in range(len(blocks))])
        return cp.bmat(rows)

    Pfar = blkdiag([Pf[k] for k in far], [Pf[k].shape[0] for k in far]) if far else None
    base = None
    cones = []
    if far:
        A = amat(far, far)
        base = A.T @ Pfar + Pfar @ A
        pos = {k: i for i, k in enumerate(far)}
        for d, Dm in zip(inter, D, strict=True):
            if Dm is None:
                continue
            E = np.zeros((len(idx(d)), len(idx(far))))
            r = 0
            for k in d:
                c0 = sum(off[j + 1] - off[j] for j in far[:pos[k]])
                nk = off[k + 1] - off[k]
                E[r:r + nk, c0:c0 + nk] = np.eye(nk)
                r += nk
            base = base + E.T @ Dm @ E
        cones.append(base)
    pats = []
    for c, d, Dm in zip(clusters, inter, D, strict=True):
        for size in range(1, len(c) + 1):
            for H in itertools.combinations(c, size):
                H = list(H)
                PH = cp.Variable((len(idx(H)),) * 2, symmetric=True)
                cons.append(PH >> np.eye(PH.shape[0]))
                X = amat(H, H).T @ PH + PH @ amat(H, H)
                if d:
                    Pd = blkdiag([Pf[k] for k in d], [Pf[k].shape[0] for k in d])
                    Xrd = PH @ amat(H, d) + amat(d, H).T @ Pd
                    X = cp.bmat([[X, Xrd], [Xrd.T, -Dm]])
                cones.append(X)
                pats.append(PH)
    for X in cones:
        Xs = (X + X.T) / 2
        cons.append(Xs << -eps * np.eye(Xs.shape[0]))
    obj = sum(cp.trace(v) for v in list(Pf.values()) + pats)
    prob = cp.Problem(cp.Minimize(obj), cons)
    try:
        prob.solve(solver="CLARABEL")
    except cp.SolverError as exc:
        return _RefCert(False, tuple(members), tuple(map(tuple, clusters)), decay, math.nan,
                        math.nan, len(cones), "error", "CLARABEL", 0.0, str(exc))
    if prob.status not in ("optimal", "optimal_inaccurate"):
        return _RefCert(False, tuple(members), tuple(map(tuple, clusters)), decay, math.nan,
                        math.nan, len(cones), prob.status, "CLARABEL", 0.0, prob.status)
    lmax = max(float(np.linalg.eigvalsh((X.value + X.value.T) / 2).max()) for X in cones)
    pv = [v.value for v in list(Pf.values()) + pats]
    pmin = min(float(np.linalg.eigvalsh((p + p.T) / 2).min()) for p in pv)
    pmax = max(float(np.linalg.eigvalsh((p + p.T) / 2).max()) for p in pv)
    dmin = min((float(np.linalg.eigvalsh(Dm.value).min()) for Dm in D if Dm is not None),
               default=0.0)
    form = 1e3 * acl.shape[0] * np.finfo(float).eps * (np.linalg.norm(acl) + decay)
    ok = pmin > 0.5 and dmin > -1e-9 and lmax + 2 * pmax * form < -0.5 * eps
    return _RefCert(bool(ok), tuple(members), tuple(map(tuple, clusters)), decay,
                    -decay + (lmax + 2 * pmax * form) / (2 * pmax) if ok else math.nan,
                    lmax, len(cones), prob.status, "CLARABEL", 0.0,
                    "" if ok else "re-check failed")


@pytest.fixture(autouse=True)
def _reference_patterns(monkeypatch):
    """Install the reference as the pattern certificate the search calls (the one
    :func:`retro_lmi.resilience.bounds.pattern_bound` looks up in its module)."""
    from retro_lmi.resilience import bounds

    monkeypatch.setattr(bounds, "pattern_certificate", reference_pattern_certificate)


def _no_pattern(monkeypatch):
    """Every pattern certificate fails: the branch and bound has to decide."""
    from retro_lmi.resilience import bounds

    def fail(network, members, clusters=(), *, decay=0.0, eps=1.0, radius=0):
        return _RefCert(False, tuple(members), (), decay, math.nan, math.nan, 0, "forced",
                        "", 0.0, "forced to fail")

    monkeypatch.setattr(bounds, "pattern_certificate", fail)


# ------------------------------------------------------------------ helpers
def _abscissa(net: Network, members) -> float:
    return float(np.linalg.eigvals(net.subnetwork(list(members)).A_cl).real.max())


def _sc(net: Network, members) -> bool:
    return nx.is_strongly_connected(net.graph.subgraph(members))


def _check_against_exact(net: Network, **kw) -> None:
    ex = check_exact(net)
    r = check_search(net, budget=60, **kw)
    assert r.verdict == ex.verdict, (r.verdict, ex.verdict, r.notes)
    assert r.method == "search" and r.components == nx.number_strongly_connected_components(
        net.graph)
    if r.verdict == "holds":
        assert r.certified_margin is not None
        # never above the true worst margin (numpy eigenvalues, with a rounding slack)
        assert r.certified_margin <= -ex.worst_abscissa + 1e-9
        assert all(p["by"] != "witness" for p in r.decided_by)
    else:
        w = r.witness
        assert w is not None
        pos = net.positions(w["subsystems"])
        if not net.has_algebraic_loops:
            assert _abscissa(net, pos) >= -1e-9
        if w["minimal"]:
            for size in range(1, len(pos)):
                for sub in itertools.combinations(pos, size):
                    if _sc(net, sub) and not net.has_algebraic_loops:
                        assert _abscissa(net, sub) < 0
        if w["smallest_proved"] and ex.smallest_unstable is not None:
            assert len(w["subsystems"]) == len(ex.smallest_unstable)


def _graphs():
    rng = np.random.default_rng(7)
    out = []
    for k in range(4):
        out.append(("tree", nx.random_labeled_tree(int(rng.integers(4, 11)), seed=k)))
    for k in range(3):
        out.append(("dense", nx.gnp_random_graph(int(rng.integers(4, 8)), 0.7, seed=k)))
    for _ in range(3):
        n = int(rng.integers(3, 10))
        out.append(("cycle", nx.cycle_graph(n, create_using=nx.DiGraph)))
    return out


@pytest.mark.parametrize("coupling", [0.2, 0.6])
def test_search_agrees_with_exact_on_random_networks(coupling):
    for j, (_kind, g) in enumerate(_graphs()):
        net = random_network(g, coupling=coupling, seed=j)
        _check_against_exact(net)
        # no exact enumeration of the parts: certificates, hardness, branch and bound
        _check_against_exact(net, exact_subsets=1, margin_steps=1)


def test_branch_and_bound_agrees_with_exact(monkeypatch):
    _no_pattern(monkeypatch)
    for j, (_kind, g) in enumerate(_graphs()):
        for coupling in (0.6, 0.9):
            net = random_network(g, coupling=coupling, seed=j + 1)
            _check_against_exact(net, exact_subsets=1, margin_steps=0)


def test_search_agrees_with_exact_with_algebraic_loops():
    for j in range(3):
        net = random_network(nx.path_graph(4 + j), algebraic=0.4, coupling=0.3, seed=j)
        assert net.has_algebraic_loops
        _check_against_exact(net, exact_subsets=1, margin_steps=1)


def _chain(n, a, name):
    return [Subsystem(f"{name}{i}", [[a]], [[1.0]], [[1.0]], [[1.0]]) for i in range(n)]


def test_one_way_coupled_components():
    """Three directed cycles coupled one way: three parts, decided one by one; an
    unstable cycle downstream is found as the witness."""
    for bad in (False, True):
        subs, cpl = [], {}
        for b in range(3):
            subs += _chain(4, -1.0, f"c{b}_")
            for i in range(4):
                gain = 1.2 if (bad and b == 2) else 0.5
                cpl[(f"c{b}_{(i + 1) % 4}", f"c{b}_{i}")] = [[gain]]
            if b:
                cpl[(f"c{b}_0", f"c{b - 1}_2")] = [[3.0]]
        net = Network(subs, cpl)
        r = check_search(net, exact_subsets=1)
        assert r.components == 3
        assert r.verdict == ("fails" if bad else "holds")
        if bad:
            assert sorted(r.witness["subsystems"]) == [f"c2_{i}" for i in range(4)]
            assert r.witness["minimal"]
        else:
            assert len(r.decided_by) == 3
            assert r.certified_margin <= -check_exact(net).worst_abscissa + 1e-9


def _bnb_network():
    """A stable tree where the block-diagonal certificate fails (strong couplings)."""
    for seed in range(40):
        net = random_network(nx.random_labeled_tree(9, seed=seed), coupling=0.9, seed=seed)
        if check_exact(net).holds:
            from retro_lmi.resilience import lyapunov_certificate

            if not lyapunov_certificate(net).holds:
                return net
    pytest.skip("no such network among the seeds")


def test_interrupt_and_resume_gives_the_same_answer(tmp_path, monkeypatch):
    _no_pattern(monkeypatch)
    net = _bnb_network()
    full = check_search(net, exact_subsets=1, margin_steps=2)
    ck = tmp_path / "search.json"
    rounds = 0
    while True:
        rounds += 1
        r = check_search(net, exact_subsets=1, margin_steps=2, budget=0.3, checkpoint=ck)
        if r.verdict != "undecided" or rounds > 100:
            break
        assert r.open_parts and r.reason and r.advice
    assert r.verdict == full.verdict == "holds"
    assert r.certified_margin == pytest.approx(full.certified_margin, rel=1e-6)
    assert json.loads(ck.read_text())["complete"] is True


def test_budget_gives_undecided_with_partial_result(monkeypatch):
    _no_pattern(monkeypatch)
    net = _bnb_network()
    r = check_search(net, exact_subsets=1, budget=1e-4)
    assert r.verdict == "undecided" and not r.holds
    assert r.open_parts and r.best_candidate is not None
    assert "budget" in r.reason


def test_routes_search_and_checkpoint_fingerprint(tmp_path):
    from retro_lmi.exceptions import FormatError

    net = random_network(nx.path_graph(5), coupling=0.2, seed=1)
    r = check_assumption1(net, method="search")
    assert r.method == "search" and r.verdict == "holds"
    ck = tmp_path / "c.json"
    check_search(net, checkpoint=ck)
    with pytest.raises(FormatError):
        check_search(net, checkpoint=ck, margin=0.1)


def test_cli_check_method_search_json_and_exit_codes(tmp_path):
    from typer.testing import CliRunner

    from retro_lmi.cli import app
    from retro_lmi.io import write_system

    runner = CliRunner()
    keys = {"decided_by", "certified_margin", "components", "witness", "open_parts",
            "best_candidate", "verdict", "assumption1", "worst_abscissa", "method"}
    ok = random_network(nx.path_graph(6), coupling=0.2, seed=2)
    bad = random_network(nx.path_graph(6), coupling=3.0, seed=2)
    for net, code in ((ok, 0), (bad, 1)):
        path = tmp_path / f"n{code}.json"
        write_system(path, net)
        res = runner.invoke(app, ["check", str(path), "--method", "search", "--json"])
        assert res.exit_code == code, res.output
        d = json.loads(res.output)
        assert keys <= set(d) and d["method"] == "search"
        assert isinstance(d["decided_by"], list)
        assert (d["witness"] is None) == (code == 0)
        text = runner.invoke(app, ["check", str(path), "--method", "search"])
        assert text.exit_code == code and "method:            search" in text.output
    res = runner.invoke(app, ["check", str(tmp_path / "n0.json"), "--method", "nope"])
    assert res.exit_code == 2
    res = runner.invoke(app, ["check", str(tmp_path / "n0.json"), "--method", "search",
                              "--budget", "1e-6", "--json"])
    assert res.exit_code in (0, 3)
